"""Single-grasp checks against the exact mesh (Rust core): collision, jaw contacts, antipodality;
the energy AUC used to validate a model, and how much of a reference grasp set samples cover."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cgdf import kin
from cgdf.eval.metrics import grasp_centres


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


COVERAGE_DISTANCE = 0.02
"""Grasp centres (m) within this distance may count as the same grasp (:func:`grasp_coverage`)."""
COVERAGE_ANGLE = math.radians(30.0)
"""Rotations within this angle may count as the same grasp (:func:`grasp_coverage`)."""
_FINGER_SWAP = np.diag([-1.0, 1.0, -1.0])
"""A half turn about the approach axis (y): the same parallel-jaw grasp with the fingers swapped."""


def grasp_coverage(reference: np.ndarray, samples: np.ndarray, *, gripper: str = "da2",
                   distance: float = COVERAGE_DISTANCE, angle: float = COVERAGE_ANGLE) -> float:
    """Share of the ``reference`` poses ``(G, 4, 4)`` that some pose of ``samples`` ``(S, 4, 4)``
    reproduces: grasp centres within ``distance`` and rotations within ``angle``, either finger
    order. A sampler that collapses onto a few grasps covers little however many succeed."""
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 4, 4)
    samples = np.asarray(samples, dtype=np.float64).reshape(-1, 4, 4)
    if len(reference) == 0:
        raise ValueError("grasp_coverage: the reference set is empty")
    if len(samples) == 0:
        return 0.0
    d = np.linalg.norm(grasp_centres(reference, gripper)[:, None]
                       - grasp_centres(samples, gripper)[None], axis=-1)
    cos_max = 1.0 + 2.0 * math.cos(angle)  # trace of a rotation by `angle`
    r_ref, r_s = reference[:, :3, :3], samples[:, :3, :3]
    close = np.zeros(d.shape, dtype=bool)
    for r in (r_s, r_s @ _FINGER_SWAP):
        close |= np.einsum("gij,sij->gs", r_ref, r) >= cos_max  # trace(R_refᵀ R)
    return float(((d <= distance) & close).any(axis=1).mean())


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
