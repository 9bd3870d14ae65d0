"""The paper's analytic metrics on sampled grasps: TG (target grasps) and FC (dual-arm force
closure), plus SE (sample efficiency) from the energy filter.

- **TG**: a grasp is on target when its grasp centre lies within 6 cm (the finger length) of the
  nearest point of its target region.
- **FC**: an arm pair fails if either gripper collides with the exact mesh (the kinematics
  core); otherwise both jaws are closed by ray casts to get four contacts with inward normals,
  scored by DA²'s estimator (pass: ``Force_closure`` accepted) and, stricter, by the friction-cone
  test (μ = 0.4). Colliding pairs and pairs whose jaws miss count as failures, as the paper does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgdf import kin

TARGET_DISTANCE = 0.06


def grasp_centres(poses: np.ndarray, gripper: str = "da2") -> np.ndarray:
    """Grasp centres ``(..., 3)`` of poses ``(..., 4, 4)``."""
    g = kin.Gripper.named(gripper)
    poses = np.asarray(poses, dtype=np.float64)
    return poses[..., :3, :3] @ g.grasp_center + poses[..., :3, 3]


def target_grasps(poses: np.ndarray, region_points: np.ndarray, *, gripper: str = "da2",
                  distance: float = TARGET_DISTANCE) -> np.ndarray:
    """Whether each grasp ``(G, 4, 4)`` has its centre within ``distance`` of a region point."""
    from scipy.spatial import cKDTree

    region_points = np.asarray(region_points, dtype=np.float64)
    if region_points.ndim != 2 or region_points.shape[1] != 3 or len(region_points) == 0:
        raise ValueError(f"region_points: expected (M, 3) with M > 0, got {region_points.shape}")
    d, _ = cKDTree(region_points).query(grasp_centres(poses, gripper).reshape(-1, 3))
    return (d <= distance).reshape(np.shape(poses)[:-2])


@dataclass
class PairClosure:
    """Per pair ``(N,)``: collision, closed jaws, DA² and friction-cone verdicts, ε."""

    collides: np.ndarray
    contacts: np.ndarray
    da2_pass: np.ndarray
    cone_pass: np.ndarray
    epsilon: np.ndarray

    def shares(self) -> dict:
        """Pass rates over all pairs (colliding ones count as failures)."""
        n = len(self.collides)
        if n == 0:
            raise ValueError("FC: no arm pairs to score")
        return {"pairs": n, "collision": float(self.collides.sum() / n),
                "fc_da2": float(self.da2_pass.sum() / n), "fc_cone": float(self.cone_pass.sum() / n)}


def dual_arm_force_closure(mesh: kin.Mesh, pairs: np.ndarray, *, gripper: str = "da2",
                           mu: float = 0.4) -> PairClosure:
    """FC of arm pairs ``(N, 2, 4, 4)`` on the exact mesh (see the module docstring)."""
    pairs = np.asarray(pairs, dtype=np.float64)
    if pairs.ndim != 4 or pairs.shape[1:] != (2, 4, 4):
        raise ValueError(f"pairs: expected shape (N, 2, 4, 4), got {pairs.shape}")
    n = len(pairs)
    hand = kin.Gripper.named(gripper)
    flat = pairs.reshape(-1, 4, 4)
    collides = hand.in_collision(mesh, flat).reshape(n, 2).any(axis=1) if n else np.zeros(0, bool)
    da2_pass, cone_pass = np.zeros(n, bool), np.zeros(n, bool)
    epsilon = np.full(n, -np.inf)
    contacts = np.zeros(n, bool)
    if n:
        jaws = hand.contacts(mesh, flat)
        contacts = jaws.ok.reshape(n, 2).all(axis=1) & ~collides
        if contacts.any():
            points = jaws.points.reshape(n, 4, 3)[contacts]
            normals = jaws.normals.reshape(n, 4, 3)[contacts]
            da2_pass[contacts] = kin.da2_qualities(points, normals).accepted
            cone = kin.friction_cone_closure(points, normals, mu=mu)
            cone_pass[contacts], epsilon[contacts] = cone.force_closure, cone.epsilon
    return PairClosure(collides, contacts, da2_pass, cone_pass, epsilon)


def sample_efficiency(kept: np.ndarray) -> float:
    """Share of grasps kept by the energy threshold (the paper's SE)."""
    kept = np.asarray(kept, dtype=bool)
    if kept.size == 0:
        raise ValueError("sample_efficiency: no grasps")
    return float(kept.mean())
