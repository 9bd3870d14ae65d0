"""SO(3) and SE(3) maps, batched, in float64 (Rust core, GIL released).

Every function takes one item or a batch (leading axis N) and returns the same. Tangent vectors
of SE(3) are ordered ``[rho, omega]`` (translation part first) and :func:`se3_exp` is the true
group exponential. Rotation blocks within ``ORTHONORMAL_TOLERANCE`` (Frobenius norm of
``R^T R - I``) of a rotation are projected onto the nearest rotation; anything further off raises
``ValueError``. Every entry of an input must be finite and within ±``MAX_COORDINATE`` (1e6: m
for translations, rad for rotation vectors; see :mod:`cgdf.kin.limits`), and the results are then
finite; beyond, the call raises ``ValueError`` naming the argument.
"""

from __future__ import annotations

import numpy as np

from cgdf import _kin
from cgdf.kin._arrays import as_batch, unbatch

ORTHONORMAL_TOLERANCE: float = _kin.ORTHONORMAL_TOLERANCE


def so3_exp(w) -> np.ndarray:
    """Rotation vectors ``(N, 3)`` (axis times angle, rad) to rotation matrices ``(N, 3, 3)``."""
    w, single = as_batch(w, (3,), "w")
    return unbatch(_kin.so3_exp(w), single)


def so3_log(R) -> np.ndarray:
    """Rotation matrices ``(N, 3, 3)`` to rotation vectors ``(N, 3)`` with angle in [0, pi]."""
    R, single = as_batch(R, (3, 3), "R")
    return unbatch(_kin.so3_log(R), single)


def se3_exp(xi) -> np.ndarray:
    """Twists ``(N, 6)`` ordered ``[rho, omega]`` to transforms ``(N, 4, 4)``."""
    xi, single = as_batch(xi, (6,), "xi")
    return unbatch(_kin.se3_exp(xi), single)


def se3_log(H) -> np.ndarray:
    """Transforms ``(N, 4, 4)`` to twists ``(N, 6)`` ordered ``[rho, omega]``, ``|omega| <= pi``."""
    H, single = as_batch(H, (4, 4), "H")
    return unbatch(_kin.se3_log(H), single)


def se3_inv(H) -> np.ndarray:
    """Inverse transforms ``(N, 4, 4)``."""
    H, single = as_batch(H, (4, 4), "H")
    return unbatch(_kin.se3_inv(H), single)


def se3_compose(A, B) -> np.ndarray:
    """``A @ B`` for transforms ``(N, 4, 4)``; a single transform on either side broadcasts."""
    A, single_a = as_batch(A, (4, 4), "A")
    B, single_b = as_batch(B, (4, 4), "B")
    return unbatch(_kin.se3_compose(A, B), single_a and single_b)


def se3_adjoint(H) -> np.ndarray:
    """Adjoints ``(N, 6, 6)`` for ``[rho, omega]`` twists: ``H exp(xi) H^-1 = exp(Ad_H xi)``."""
    H, single = as_batch(H, (4, 4), "H")
    return unbatch(_kin.se3_adjoint(H), single)


def so3_left_jacobian(w, *, inverse: bool = False) -> np.ndarray:
    """SO(3) left Jacobians ``(N, 3, 3)`` (or their inverses); also the ``V`` of ``se3_exp``."""
    w, single = as_batch(w, (3,), "w")
    return unbatch(_kin.so3_left_jacobian(w, inverse), single)


def se3_left_jacobian(xi, *, inverse: bool = False) -> np.ndarray:
    """SE(3) left Jacobians ``(N, 6, 6)``: ``exp(xi + d) ~= exp(J(xi) d) exp(xi)``."""
    xi, single = as_batch(xi, (6,), "xi")
    return unbatch(_kin.se3_left_jacobian(xi, inverse), single)
