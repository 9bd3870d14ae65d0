"""Grasps checked against the exact mesh (Rust core): one grasp (collision, jaw contacts,
antipodality) and a dual-arm pair (the paper's FC).

- **Single grasps** (:func:`check_grasps`): a grasp succeeds when its gripper is collision-free
  and both jaw contacts' inward normals lie within the friction cone of the closing axis.
- **Pairs** (:func:`dual_arm_force_closure`): a pair fails if either gripper collides; otherwise
  both jaws are closed by ray casts to get four contacts with inward normals, scored by DA²'s
  estimator (pass: ``Force_closure`` accepted) and, stricter, by the friction-cone test.
  Colliding pairs and pairs whose jaws miss count as failures, as the paper does.
"""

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


def check_grasps(mesh: kin.Mesh, object_from_grasp: np.ndarray, *, gripper: str = "da2",
                 mu: float = kin.FRICTION_MU) -> GraspCheck:
    """Checks gripper poses ``(N, 4, 4)`` in the mesh frame."""
    g = kin.Gripper.named(gripper)
    poses = np.asarray(object_from_grasp, dtype=np.float64).reshape(-1, 4, 4)
    collision = g.in_collision(mesh, poses)
    jaws = g.contacts(mesh, poses)
    axis = poses[:, :3, 0]
    cos = np.abs(np.einsum("nj,nkj->nk", axis, jaws.normals))
    antipodal = jaws.ok & np.all(cos >= 1.0 / math.sqrt(1 + mu * mu), axis=1)
    return GraspCheck(collision, jaws.ok, antipodal)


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
                "fc_da2": float(self.da2_pass.sum() / n),
                "fc_cone": float(self.cone_pass.sum() / n)}


def dual_arm_force_closure(mesh: kin.Mesh, pairs: np.ndarray, *, gripper: str = "da2",
                           mu: float = kin.FRICTION_MU) -> PairClosure:
    """FC of arm pairs ``(N, 2, 4, 4)`` (``object_from_grasp`` of each arm) on the exact mesh."""
    pairs = np.asarray(pairs, dtype=np.float64)
    if pairs.ndim != 4 or pairs.shape[1:] != (2, 4, 4):
        raise ValueError(f"pairs: expected shape (N, 2, 4, 4), got {pairs.shape}")
    return arm_set_force_closure(mesh, pairs, gripper=gripper, mu=mu)


def arm_set_force_closure(mesh: kin.Mesh, sets: np.ndarray, *, gripper: str = "da2",
                          mu: float = kin.FRICTION_MU) -> PairClosure:
    """FC of K-arm sets ``(N, K, 4, 4)``, K ≥ 2: the 2K jaw contacts of all arms together in
    DA²'s test and the friction-cone test (both take any number of contacts; DA²'s estimator
    was defined for two arms, so for K > 2 it is its natural extension, not the paper's)."""
    sets = np.asarray(sets, dtype=np.float64)
    if sets.ndim != 4 or sets.shape[2:] != (4, 4) or sets.shape[1] < 2:
        raise ValueError(f"sets: expected shape (N, K, 4, 4) with K >= 2, got {sets.shape}")
    n, k = sets.shape[:2]
    hand = kin.Gripper.named(gripper)
    flat = sets.reshape(-1, 4, 4)
    collides = hand.in_collision(mesh, flat).reshape(n, k).any(axis=1) if n else np.zeros(0, bool)
    da2_pass, cone_pass = np.zeros(n, bool), np.zeros(n, bool)
    epsilon = np.full(n, -np.inf)
    contacts = np.zeros(n, bool)
    if n:
        jaws = hand.contacts(mesh, flat)
        contacts = jaws.ok.reshape(n, k).all(axis=1) & ~collides
        if contacts.any():
            points = jaws.points.reshape(n, 2 * k, 3)[contacts]
            normals = jaws.normals.reshape(n, 2 * k, 3)[contacts]
            da2_pass[contacts] = kin.da2_qualities(points, normals).accepted
            cone = kin.friction_cone_closure(points, normals, mu=mu)
            cone_pass[contacts], epsilon[contacts] = cone.force_closure, cone.epsilon
    return PairClosure(collides, contacts, da2_pass, cone_pass, epsilon)


SIGN_PROBES = 1000
"""Probe points of the inside/outside audit of each mesh that is labelled or scored."""


def sign_record(mesh: kin.Mesh, seed: int = 0) -> dict:
    """How ``mesh`` decides inside from outside and whether that held against the exact winding
    number (:meth:`cgdf.kin.Mesh.sign_audit`): what dataset files and eval results record.
    ``trusted`` is false when any probe away from the surface disagreed; such a mesh is reported
    (a dataset rejects it), never scored as if nothing were wrong."""
    audit = mesh.sign_audit(n_points=SIGN_PROBES, seed=seed)
    return {"method": audit.method, "certified_faces": audit.certified_faces,
            "faces": audit.n_faces, "probes": audit.probes,
            "disagreements": audit.disagreements, "worst_distance": audit.worst_distance,
            "trusted": audit.ok}
