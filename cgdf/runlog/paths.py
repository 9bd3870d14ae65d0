"""One naming scheme for what a run log holds, shared by the MCAP topics (``/`` + path) and the
rerun entity paths (the run's prefix + ``/`` + path). Region ``i`` is ``region_<i>`` everywhere;
its human name (a part, a file's label) travels in the run's metadata and ``region_names``."""

from __future__ import annotations

OBJECT_CLOUD = "object/cloud"
OBJECT_MESH = "object/mesh"
MARKERS = "markers"
TRANSFORMS = "tf"


def region_key(i: int) -> str:
    """The key of region ``i`` (``region_0``, ``region_1``, …)."""
    return f"region_{int(i)}"


def region_points(i: int) -> str:
    """The cloud points of region ``i``."""
    return f"object/{region_key(i)}"


def region_grasps(i: int) -> str:
    """The grasps sampled for region ``i`` (poses, or gripper markers beneath in rerun)."""
    return f"grasps/{region_key(i)}"


def region_energy(i: int, series: str) -> str:
    """A per-step energy series of region ``i`` (rerun)."""
    return f"energy/{region_key(i)}/{series}"


def region_final(i: int) -> str:
    """The kept final grasps of region ``i`` (rerun)."""
    return f"final/{region_key(i)}"


def region_stats(i: int) -> str:
    """Per-step scalar statistics of region ``i`` (MCAP, JSON for plot panels)."""
    return f"stats/{region_key(i)}"
