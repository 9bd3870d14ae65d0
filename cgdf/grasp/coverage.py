"""When two poses are the same grasp, and how much of a reference grasp set (a dataset's good
grasps) a set of samples reproduces."""

from __future__ import annotations

import math

import numpy as np

from cgdf.grasp.centers import grasp_centers

COVERAGE_DISTANCE = 0.02
"""Grasp centers (m) within this distance may count as the same grasp (:func:`grasp_coverage`)."""
COVERAGE_ANGLE = math.radians(30.0)
"""Rotations within this angle may count as the same grasp (:func:`grasp_coverage`)."""
_FINGER_SWAP = np.diag([-1.0, 1.0, -1.0])
"""A half turn about the approach axis (y): the same parallel-jaw grasp with the fingers swapped."""


def grasp_coverage(reference: np.ndarray, samples: np.ndarray, *, gripper: str = "da2",
                   distance: float = COVERAGE_DISTANCE, angle: float = COVERAGE_ANGLE) -> float:
    """Share of the ``reference`` poses ``(G, 4, 4)`` that some pose of ``samples`` ``(S, 4, 4)``
    reproduces (:func:`same_grasps`). A sampler that collapses onto a few grasps covers little
    however many succeed."""
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 4, 4)
    samples = np.asarray(samples, dtype=np.float64).reshape(-1, 4, 4)
    if len(reference) == 0:
        raise ValueError("grasp_coverage: the reference set is empty")
    if len(samples) == 0:
        return 0.0
    return float(same_grasps(reference, samples, gripper=gripper, distance=distance,
                             angle=angle).any(axis=1).mean())


def same_grasps(a: np.ndarray, b: np.ndarray, *, gripper: str = "da2",
                distance: float = COVERAGE_DISTANCE, angle: float = COVERAGE_ANGLE) -> np.ndarray:
    """``(A, B)``: whether pose ``a[i]`` and pose ``b[j]`` (``(…, 4, 4)`` each) are the same
    grasp: grasp centers within ``distance`` and rotations within ``angle``, either finger
    order."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4, 4)
    d = np.linalg.norm(grasp_centers(a, gripper)[:, None] - grasp_centers(b, gripper)[None],
                       axis=-1)
    cos_max = 1.0 + 2.0 * math.cos(angle)  # trace of a rotation by `angle`
    r_a, r_b = a[:, :3, :3], b[:, :3, :3]
    close = np.zeros(d.shape, dtype=bool)
    for r in (r_b, r_b @ _FINGER_SWAP):
        close |= np.einsum("gij,sij->gs", r_a, r) >= cos_max  # trace(R_aᵀ R_b)
    return (d <= distance) & close
