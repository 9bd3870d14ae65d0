"""Force-closure tests for k point contacts with inward normals (k = 4 for two grippers).

- :func:`da2_qualities`: DA²'s estimator (forces approximated by normals): ``Force_closure =
  1 - |G n|^2``, ``Dexterity = 2 / sqrt(lambda_max(G G^T))``. Its rank test
  (``lambda_min(G G^T) >= 0.01 m^2``) never fires at gripper scale: four contacts inside two
  8.5 cm jaws scatter at most ~0.007 m^2 about a line, so the penalty ``l_a`` stays below 6e-4
  and acceptance reduces to ``|G n|^2 < 1``. It is kept for compatibility with DA² labels.
- :func:`friction_cone_closure`: the physical test. Coulomb cones (friction ``mu``) linearised by
  ``cone_edges`` edges; force closure iff the origin lies strictly inside the convex hull of the
  primitive wrenches, with the Ferrari–Canny epsilon (largest origin-centered ball in the hull) as
  quality. This is the test that actually sees rank deficiency and friction.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from cgdf import _kin
from cgdf.kin._arrays import as_batch, as_float, as_int

DA2_RANK_EPSILON: float = _kin.DA2_RANK_EPSILON
FRICTION_MU: float = 0.4
"""The Coulomb friction coefficient μ of every friction-cone test in the project: the labelling's
antipodal cone, the labels' and the metrics' force closure, antipodality checks (DA²'s value)."""


def _contact_sets(points: Any, normals: Any) -> tuple[np.ndarray, np.ndarray, bool]:
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(
            f"points: expected an array of numbers, got {type(points).__name__}"
        ) from exc
    if p.ndim not in (2, 3) or p.shape[-1] != 3:
        raise ValueError(f"points: expected shape (N, k, 3) or (k, 3), got {p.shape}")
    k = p.shape[-2]
    p, single = as_batch(p, (k, 3), "points")
    n, _ = as_batch(normals, (k, 3), "normals")
    return p, n, single


class Da2Quality(NamedTuple):
    """DA² scores, each ``(N,)``."""

    force_closure: np.ndarray
    dexterity: np.ndarray
    torque_optimization: np.ndarray
    accepted: np.ndarray
    l_a: np.ndarray
    l_b: np.ndarray


def da2_qualities(points: Any, normals: Any) -> Da2Quality:
    """DA² quality scores of contact sets ``(N, k, 3)`` with inward unit normals ``(N, k, 3)``,
    positions in metres in the object frame (about its center)."""
    p, n, single = _contact_sets(points, normals)
    d = _kin.da2_qualities(p, n)
    fields = {k: (v[0] if single else v) for k, v in d.items()}
    return Da2Quality(**fields)


class FrictionClosure(NamedTuple):
    """Friction-cone force closure, each ``(N,)``."""

    force_closure: np.ndarray
    epsilon: np.ndarray
    """Ferrari–Canny epsilon where closed; a non-positive margin (0 if rank < 6) otherwise."""
    rank: np.ndarray


def friction_cone_closure(
    points: Any,
    normals: Any,
    *,
    mu: float = FRICTION_MU,
    cone_edges: int = 8,
    torque_radius: float | None = None,
) -> FrictionClosure:
    """Friction-cone force closure of contact sets ``(N, k, 3)``.

    Args:
        points: contact points (m), object frame.
        normals: unit normals pointing into the object.
        mu: Coulomb friction coefficient, in ``[0, MAX_FRICTION]`` (10).
        cone_edges: edges of the linearised cone, in ``[3, MAX_CONE_EDGES]`` (32), and at most
            ``MAX_CONTACT_WRENCHES`` (128) contacts times edges per set: the hull's cost grows
            with about the cube of that number.
        torque_radius: torques are divided by it (m), in ``[MIN_TORQUE_RADIUS, MAX_COORDINATE]``;
            default the farthest contact's distance from the origin, which makes epsilon
            scale-free.

    Raises:
        ValueError: naming the argument, for bad shapes, non-finite values, coordinates beyond
            ±``MAX_COORDINATE`` or parameters beyond the limits of :mod:`cgdf.kin.limits`.
    """
    p, n, single = _contact_sets(points, normals)
    radius = None if torque_radius is None else as_float(torque_radius, "torque_radius")
    fc, eps, rank = _kin.friction_cone_closure(
        p, n, as_float(mu, "mu"), as_int(cone_edges, "cone_edges"), radius
    )
    if single:
        return FrictionClosure(fc[0], eps[0], rank[0])
    return FrictionClosure(fc, eps, rank)
