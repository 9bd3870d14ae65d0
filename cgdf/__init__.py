"""CGDF: constrained dual-arm grasp generation with SE(3) grasp diffusion fields.

The geometry core (Lie groups, meshes, grippers, force closure) is `cgdf.kin`, backed by the
Rust extension `cgdf._kin`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cgdf")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
