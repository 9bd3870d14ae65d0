"""Arm sets: one grasp per region combined into a set for K arms, keeping only sets whose
grippers do not intersect and stay apart, ranked by energy (or by force closure on a mesh, or by
a scorer), and no set twice (near-copies of a taken set are skipped)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from cgdf import kin
from cgdf.grasp.centers import grasp_centers
from cgdf.grasp.checks import check_grasps
from cgdf.grasp.coverage import same_grasps

FAILED_GRASP_COST = 1e6
"""Ranking with a mesh, added to a grasp's cost once for each tier it falls below: collision-free
and antipodal first, then collision-free with both jaws touching (alone it slips, but a set's
other arms may still close it), then the rest (a set with such an arm never closes); energy
orders each tier."""
MAX_COMBINATIONS = 200_000
"""Candidates per region are cut so that candidates^K stays below this."""
SHORTLIST_PER_SET = 20
"""Valid sets per set asked for that are ranked (by the mesh or a scorer) and thinned to
distinct ones (:func:`distinct_sets`)."""


@dataclass
class ArmSet:
    grasps: tuple[int, ...]
    """Index of each arm's grasp within its region's grasps."""
    object_from_grasp: np.ndarray  # (K, 4, 4)
    energy: float
    """Sum of the arms' full-object energies e′ at k_min."""
    fc_closed: bool | None = None
    """Friction-cone force closure of all 2K jaw contacts (when ranked by force closure; a set
    whose jaws miss the object or whose grippers collide is not closed)."""
    fc_epsilon: float | None = None
    """Its Ferrari–Canny ε (a non-positive margin when not closed, -inf when the jaws miss or a
    gripper collides)."""
    score: float | None = None
    """What ``score_sets`` gave it (when ranked by a scorer such as the grasp evaluator)."""


def assemble(poses: np.ndarray, energy: np.ndarray, usable: np.ndarray | None = None, *,
             gripper: str = "da2", min_distance: float = 0.05, candidates: int = 40,
             max_sets: int = 10, mesh: kin.Mesh | None = None,
             mu: float = kin.FRICTION_MU, cost: np.ndarray | None = None,
             score_sets: Callable[[np.ndarray], np.ndarray] | None = None) -> list[ArmSet]:
    """Best arm sets from per-region grasps ``poses (K, G, 4, 4)`` with energies ``(K, G)``.

    Only ``usable`` grasps (e.g. kept by the threshold, collision-free) take part; from each
    region the ``candidates`` of lowest ``cost`` (``(K, G)``, lower is better; the energy by
    default) are combined, and valid sets are ordered by their summed cost. A set is valid when
    no two of its grippers intersect and their grasp centers are at least ``min_distance``
    apart. A shortlist of the best (:data:`SHORTLIST_PER_SET` × ``max_sets``) can then be
    re-ranked: with a ``mesh``, by the friction-cone ε of their jaw contacts (sets whose jaws
    miss or whose grippers collide count as failures), the candidates then taken tier by tier
    of the exact single-grasp check (:data:`FAILED_GRASP_COST`); with ``score_sets`` (poses
    ``(S, K, 4, 4)`` → scores ``(S,)``, higher is better), by its scores. The summed cost breaks
    ties. The first ``max_sets`` distinct sets of the shortlist are returned
    (:func:`distinct_sets`). A single region gives one-arm sets.
    """
    if mesh is not None and score_sets is not None:
        raise ValueError("arm sets are re-ranked by the mesh's force closure or by a scorer, "
                         "not both")
    poses = np.asarray(poses, dtype=np.float64)
    energy = np.asarray(energy, dtype=np.float64)
    k_arms, g = energy.shape
    usable = np.ones_like(energy, dtype=bool) if usable is None else np.asarray(usable, bool)
    if cost is None and mesh is not None:
        check = check_grasps(mesh, poses.reshape(-1, 4, 4), gripper=gripper, mu=mu)
        touching = check.contacts & ~check.collision
        tier = (~check.success).astype(float) + (~touching).astype(float)
        cost = energy + FAILED_GRASP_COST * tier.reshape(energy.shape)
    cost = energy if cost is None else np.asarray(cost, dtype=np.float64)
    if cost.shape != energy.shape:
        raise ValueError(f"cost: expected shape {energy.shape} (the energies'), got {cost.shape}")
    per_region = min(candidates, max(1, int(MAX_COMBINATIONS ** (1 / k_arms))))
    picks = []
    for r in range(k_arms):
        idx = np.flatnonzero(usable[r] & np.isfinite(energy[r]) & np.isfinite(cost[r]))
        picks.append(idx[np.argsort(cost[r, idx], kind="stable")][:per_region])
    if any(len(p) == 0 for p in picks):
        return []
    hand = kin.Gripper.named(gripper)
    total = np.zeros([len(p) for p in picks])
    total_energy = np.zeros(total.shape)
    valid = np.ones(total.shape, dtype=bool)
    for r, p in enumerate(picks):
        total += _along(cost[r, p], r, k_arms)
        total_energy += _along(energy[r, p], r, k_arms)
    centers = [grasp_centers(poses[r, p], gripper) for r, p in enumerate(picks)]
    for a, b in itertools.combinations(range(k_arms), 2):
        ia, ib = np.meshgrid(np.arange(len(picks[a])), np.arange(len(picks[b])), indexing="ij")
        pa, pb = poses[a, picks[a]][ia.ravel()], poses[b, picks[b]][ib.ravel()]
        apart = (np.linalg.norm(centers[a][ia.ravel()] - centers[b][ib.ravel()], axis=1)
                 >= min_distance)
        ok = (apart & ~hand.overlaps(pa, pb)).reshape(ia.shape)
        shape = [1] * k_arms
        shape[a], shape[b] = ok.shape
        valid &= ok.reshape(shape)
    flat = np.flatnonzero(valid.ravel())
    if len(flat) == 0:
        return []
    order = flat[np.argsort(total.ravel()[flat], kind="stable")]
    shortlist = order[: max_sets * SHORTLIST_PER_SET]
    sets = []
    for f in shortlist:
        local = np.unravel_index(f, total.shape)
        chosen = tuple(int(picks[r][i]) for r, i in enumerate(local))
        sets.append(ArmSet(chosen, np.stack([poses[r, i] for r, i in enumerate(chosen)]),
                           float(total_energy[local])))
    if mesh is not None:
        _rank_by_force_closure(sets, hand, mesh, mu)
    elif score_sets is not None:
        _rank_by_score(sets, score_sets)
    return distinct_sets(sets, max_sets, gripper)


def distinct_sets(sets: list[ArmSet], n: int, gripper: str = "da2") -> list[ArmSet]:
    """The first ``n`` of ``sets`` (in order) that differ from every set taken before them: a
    set is skipped when each of its arms is the same grasp (:func:`~cgdf.grasp.coverage.
    same_grasps`) as that arm of a taken set. Re-seeding fills a region with near-copies of its
    best grasps, and ten copies of one set are one option to a robot, not ten."""
    if not sets:
        return []
    arms = np.stack([s.object_from_grasp for s in sets])  # (S, K, 4, 4)
    same = np.stack([same_grasps(arms[:, k], arms[:, k], gripper=gripper)
                     for k in range(arms.shape[1])]).all(axis=0)  # (S, S): the same set
    taken: list[int] = []
    for i in range(len(sets)):
        if not same[i, taken].any():
            taken.append(i)
            if len(taken) == n:
                break
    return [sets[i] for i in taken]


def _rank_by_score(sets: list[ArmSet], score_sets: Callable[[np.ndarray], np.ndarray]) -> None:
    scores = np.asarray(score_sets(np.stack([s.object_from_grasp for s in sets])), np.float64)
    if scores.shape != (len(sets),):
        raise ValueError(f"score_sets: expected {len(sets)} scores, got shape {scores.shape}")
    for s, v in zip(sets, scores):
        s.score = float(v)
    sets.sort(key=lambda s: -s.score if np.isfinite(s.score) else np.inf)


def _along(values: np.ndarray, axis: int, ndim: int) -> np.ndarray:
    shape = [1] * ndim
    shape[axis] = len(values)
    return values.reshape(shape)


def _rank_by_force_closure(sets: list[ArmSet], hand: kin.Gripper, mesh: kin.Mesh,
                           mu: float) -> None:
    all_poses = np.concatenate([s.object_from_grasp for s in sets])
    jaws = hand.contacts(mesh, all_poses)
    k = sets[0].object_from_grasp.shape[0]
    free = ~hand.in_collision(mesh, all_poses).reshape(len(sets), k).any(axis=1)
    ok = jaws.ok.reshape(len(sets), k).all(axis=1) & free  # a colliding set fails, as in FC
    points = jaws.points.reshape(len(sets), 2 * k, 3)
    normals = jaws.normals.reshape(len(sets), 2 * k, 3)
    eps = np.full(len(sets), -np.inf)
    closed = np.zeros(len(sets), dtype=bool)
    if ok.any():
        fc = kin.friction_cone_closure(points[ok], normals[ok], mu=mu)
        eps[ok], closed[ok] = fc.epsilon, fc.force_closure
    for s, c, e in zip(sets, closed, eps):
        s.fc_closed, s.fc_epsilon = bool(c), float(e)
    sets.sort(key=lambda s: (not s.fc_closed, -s.fc_epsilon, s.energy))
