"""Single-grasp checks against the exact mesh (Rust core): collision, jaw contacts, antipodality;
and the energy AUC used to validate a model."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cgdf import kin


@dataclass
class GraspCheck:
    """Per-grasp results, each ``(N,)`` bool."""

    collision: np.ndarray
    contacts: np.ndarray
    """Both pads touch a surface facing them within the opening."""
    antipodal: np.ndarray
    """Contacts made and both inward normals within the friction cone of the closing axis."""

    @property
    def success(self) -> np.ndarray:
        """Antipodal and collision-free."""
        return self.antipodal & ~self.collision


def check_grasps(mesh: kin.Mesh, poses: np.ndarray, *, gripper: str = "da2",
                 mu: float = 0.4) -> GraspCheck:
    """Checks gripper poses ``(N, 4, 4)`` in the mesh frame."""
    g = kin.Gripper.named(gripper)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    collision = g.in_collision(mesh, poses)
    jaws = g.contacts(mesh, poses)
    axis = poses[:, :3, 0]
    cos = np.abs(np.einsum("nj,nkj->nk", axis, jaws.normals))
    antipodal = jaws.ok & np.all(cos >= 1.0 / math.sqrt(1 + mu * mu), axis=1)
    return GraspCheck(collision, jaws.ok, antipodal)


def energy_auc(good: np.ndarray, bad: np.ndarray) -> float:
    """Probability that a good grasp has lower energy than a bad one (ties count half)."""
    good, bad = np.asarray(good, float).ravel(), np.asarray(bad, float).ravel()
    if len(good) == 0 or len(bad) == 0:
        raise ValueError("energy_auc: need at least one good and one bad energy")
    values = np.concatenate([good, bad])
    order = values.argsort(kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    # Average ranks over ties.
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ranks)
    ranks = (sums / counts)[inverse]
    r_bad = ranks[len(good):].sum()
    return float((r_bad - len(bad) * (len(bad) + 1) / 2) / (len(good) * len(bad)))
