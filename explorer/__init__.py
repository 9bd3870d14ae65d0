"""cgdf-explore: replays and compares cgdf sampling runs (MCAP) in the rerun viewer."""

from cgdf import __version__

__all__ = ["__version__"]
