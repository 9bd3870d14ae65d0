"""What happens to a run's grasps at every step: energies, the on-target, kept and colliding
shares, the grasp centers' distance to their region and to the surface, and each grasp's
status at the end. Computed once per run from the log alone (numpy, scipy, the kinematics core;
no model)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgdf import kin
from cgdf.grasp import TARGET_DISTANCE, grasp_centers
from cgdf.runlog.mcap_log import RunLog
from cgdf.runlog.records import kept_mask

SHARES = ("on_target", "kept", "colliding", "active_part")
"""Per-step series that are shares (0–1)."""

SERIES = ("e_full_mean", "e_full_min", "e_part_mean", "e_part_min", "on_target", "kept",
          "colliding", "region_distance", "surface_distance", "active_part", "step_size")
"""Every per-step series, in the order plots and tables show them."""

# Final status classes (one meaning in every run and at every step; see ``final_status``).
STATUS = {0: ("on target and kept", (40, 180, 80)),
          1: ("kept, off target", (230, 190, 30)),
          2: ("on target, not kept", (90, 150, 230)),
          3: ("off target, not kept", (200, 50, 60)),
          4: ("colliding", (200, 40, 200))}


@dataclass
class RunStats:
    """Per-step series ``(T,)`` (NaN where a run lacks what a series needs), the grasp centers
    ``(T, R, G, 3)`` and the final status ``(R, G)`` of every grasp."""

    steps: np.ndarray
    k: np.ndarray
    series: dict[str, np.ndarray]
    centers: np.ndarray
    status: np.ndarray | None
    """:data:`STATUS` class of each grasp at the end; ``None`` without a final record."""
    part_guided: bool


def run_stats(log: RunLog) -> RunStats:
    """Every series of :data:`SERIES` for ``log``, one value per logged step (averaged over
    regions and grasps)."""
    gripper = log.metadata.get("gripper", "da2")
    steps = log.steps
    t = len(steps)
    nan = np.full(t, np.nan)
    series = {name: nan.copy() for name in SERIES}
    if t == 0:
        return RunStats(np.zeros(0, int), nan, series, np.zeros((0, 0, 0, 3)), None, False)
    poses = np.stack([s.object_from_grasp for s in steps])  # (T, R, G, 4, 4)
    centers = grasp_centers(poses, gripper)
    e_full = np.stack([s.e_full for s in steps]).astype(np.float64)
    e_part = np.stack([s.e_part for s in steps]).astype(np.float64)
    _energy_series(series, e_full, e_part)
    kept = _kept(log, e_full, e_part)
    if kept is not None:
        series["kept"] = kept.mean(axis=(1, 2))
    region_d = _region_distance(log, centers)
    if region_d is not None:
        series["region_distance"] = region_d.mean(axis=(1, 2))
        series["on_target"] = (region_d <= TARGET_DISTANCE).mean(axis=(1, 2))
    mesh = _mesh(log)
    if mesh is not None:
        flat = poses.reshape(-1, 4, 4)
        colliding = kin.Gripper.named(gripper).in_collision(mesh, flat).reshape(e_full.shape)
        series["colliding"] = colliding.mean(axis=(1, 2))
        _, d, _ = mesh.closest_point(centers.reshape(-1, 3))
        series["surface_distance"] = d.reshape(e_full.shape).mean(axis=(1, 2))
    else:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(log.cloud).query(centers.reshape(-1, 3))
        series["surface_distance"] = d.reshape(e_full.shape).mean(axis=(1, 2))
    part_guided = log.metadata.get("guidance") == "part"
    if part_guided:
        series["active_part"] = np.array([np.mean(s.active_part) for s in steps])
    series["step_size"] = np.array([s.step_size for s in steps], dtype=np.float64)
    return RunStats(np.array([s.step for s in steps]), np.array([s.k for s in steps]), series,
                    centers, final_status(log, region_d, gripper), part_guided)


def final_status(log: RunLog, region_distance: np.ndarray | None,
                 gripper: str) -> np.ndarray | None:
    """Each grasp's :data:`STATUS` class from the final record: colliding (with a mesh), else
    by whether it is kept and on target (every grasp of an unconstrained run is on target)."""
    end = log.final
    if end is None:
        return None
    if region_distance is not None and len(log.steps):
        final_d = _distances(log, grasp_centers(end.object_from_grasp, gripper))
        on = final_d <= TARGET_DISTANCE
    else:
        on = np.ones(end.kept.shape, bool)
    kept = np.asarray(end.kept, bool)
    status = np.where(kept, np.where(on, 0, 1), np.where(on, 2, 3))
    if end.collision_free is not None:
        status = np.where(np.asarray(end.collision_free, bool), status, 4)
    return status.astype(np.int64)


def _energy_series(series: dict, e_full: np.ndarray, e_part: np.ndarray) -> None:
    for name, e in (("e_full", e_full), ("e_part", e_part)):
        flat = e.reshape(len(e), -1)
        finite = np.isfinite(flat)
        has = finite.any(axis=1)
        with np.errstate(invalid="ignore"):
            series[f"{name}_mean"] = np.where(
                has, np.where(finite, flat, 0).sum(1) / np.maximum(finite.sum(1), 1), np.nan)
            series[f"{name}_min"] = np.where(has, np.where(finite, flat, np.inf).min(1), np.nan)


def _kept(log: RunLog, e_full: np.ndarray, e_part: np.ndarray) -> np.ndarray | None:
    """``(T, R, G)``: e′ under the threshold δ, and e″ too where it is defined."""
    threshold = log.metadata.get("threshold")
    if threshold is None:
        return None
    return kept_mask(e_full, e_part, threshold)


def _distances(log: RunLog, centers: np.ndarray) -> np.ndarray:
    """Distance ``(…, R, G)`` from each center ``(…, R, G, 3)`` to its region's nearest point."""
    from scipy.spatial import cKDTree

    out = np.empty(centers.shape[:-1])
    for i, region in enumerate(log.regions):
        d, _ = cKDTree(log.cloud[region]).query(centers[..., i, :, :].reshape(-1, 3))
        out[..., i, :] = d.reshape(centers.shape[:-3] + centers.shape[-2:-1])
    return out


def _region_distance(log: RunLog, centers: np.ndarray) -> np.ndarray | None:
    if not log.regions or centers.shape[1] != len(log.regions):
        return None
    return _distances(log, centers)


def _mesh(log: RunLog) -> kin.Mesh | None:
    if log.mesh_vertices is None or log.mesh_faces is None:
        return None
    return kin.Mesh(log.mesh_vertices, log.mesh_faces)
