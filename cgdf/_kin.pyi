"""Type stub of the Rust extension ``cgdf._kin`` (built by maturin from ``rust/py``).

Import it through :mod:`cgdf.kin`, never directly. Array arguments must be C-contiguous float64
(int64 for faces) numpy arrays of the shapes named; bad shapes or values raise ``ValueError``
naming the argument. Checked against the built module by ``tests/kin/test_stub.py``
(``python -m mypy.stubtest cgdf._kin``).

Input limits (``rust/kin/src/limits.rs``, explained in :mod:`cgdf.kin.limits`), refused with
``ValueError`` naming the argument; within them results are finite and nothing panics:

- ``MAX_COORDINATE`` (1e6): every float array entry (vertices, points, origins, directions,
  poses, contacts, normals, tangent vectors), sweep distances, audit bands, torque radii;
  e.g. ``ValueError: points: coordinates beyond ±1e6 m (row 0; limit MAX_COORDINATE)``;
- ``MAX_BATCH_ROWS`` (2**24): rows of one batched call;
- ``MAX_QUERY_POINTS`` (1e6): ``Gripper.query_points(n)``;
- ``MAX_CONE_EDGES`` (32), ``MAX_CONTACT_WRENCHES`` (128 contacts x edges per set),
  ``MAX_FRICTION`` (10), ``MIN_TORQUE_RADIUS`` (1e-6 m): ``friction_cone_closure``;
- ``MAX_AUDIT_PROBES`` (100 000): ``Mesh.sign_audit(n_points)``.

Integer arguments beyond their range, however large, raise ``ValueError``, not ``OverflowError``.
"""

from typing import Any, TypeAlias, final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "AMBIGUOUS_WINDING",
    "DA2_RANK_EPSILON",
    "GRIPPERS",
    "MAX_AUDIT_PROBES",
    "MAX_BATCH_ROWS",
    "MAX_CONE_EDGES",
    "MAX_CONTACT_WRENCHES",
    "MAX_COORDINATE",
    "MAX_FRICTION",
    "MAX_QUERY_POINTS",
    "MIN_TORQUE_RADIUS",
    "ORTHONORMAL_TOLERANCE",
    "SMALL_ANGLE",
    "Gripper",
    "Mesh",
    "__version__",
    "da2_qualities",
    "friction_cone_closure",
    "se3_adjoint",
    "se3_compose",
    "se3_exp",
    "se3_inv",
    "se3_left_jacobian",
    "se3_log",
    "so3_exp",
    "so3_left_jacobian",
    "so3_log",
]

__version__: str
ORTHONORMAL_TOLERANCE: float
SMALL_ANGLE: float
DA2_RANK_EPSILON: float
AMBIGUOUS_WINDING: float
GRIPPERS: list[str]
MAX_COORDINATE: float
MAX_BATCH_ROWS: int
MAX_QUERY_POINTS: int
MAX_CONE_EDGES: int
MAX_CONTACT_WRENCHES: int
MAX_FRICTION: float
MIN_TORQUE_RADIUS: float
MAX_AUDIT_PROBES: int

_F64: TypeAlias = NDArray[np.float64]
_I64: TypeAlias = NDArray[np.int64]
_Bool: TypeAlias = NDArray[np.bool_]

def so3_exp(w: _F64) -> _F64:
    """``(N, 3)`` rotation vectors to ``(N, 3, 3)`` rotations."""

def so3_log(r: _F64) -> _F64:
    """``(N, 3, 3)`` rotations to ``(N, 3)`` rotation vectors, angle in [0, pi]."""

def se3_exp(xi: _F64) -> _F64:
    """``(N, 6)`` tangent vectors ``[rho, omega]`` to ``(N, 4, 4)`` transforms; entries within
    ±``MAX_COORDINATE`` (beyond, ``ValueError``: the result would not be finite)."""

def se3_log(h: _F64) -> _F64:
    """``(N, 4, 4)`` transforms to ``(N, 6)`` tangent vectors ``[rho, omega]``."""

def se3_inv(h: _F64) -> _F64:
    """``(N, 4, 4)`` inverses."""

def se3_compose(a: _F64, b: _F64) -> _F64:
    """``a[i] @ b[i]`` for ``(N, 4, 4)`` batches; a batch of one broadcasts."""

def se3_adjoint(h: _F64) -> _F64:
    """``(N, 4, 4)`` transforms to ``(N, 6, 6)`` adjoints."""

def so3_left_jacobian(w: _F64, inverse: bool) -> _F64:
    """``(N, 3)`` rotation vectors to ``(N, 3, 3)`` left Jacobians (or their inverses)."""

def se3_left_jacobian(xi: _F64, inverse: bool) -> _F64:
    """``(N, 6)`` tangent vectors to ``(N, 6, 6)`` left Jacobians (or their inverses)."""

def da2_qualities(points: _F64, normals: _F64) -> dict[str, NDArray[Any]]:
    """DA² scores of ``(N, k, 3)`` contact sets: ``l_a``, ``l_b``, ``force_closure``,
    ``dexterity``, ``torque_optimization`` (float) and ``accepted`` (bool), each ``(N,)``."""

def friction_cone_closure(
    points: _F64,
    normals: _F64,
    mu: float,
    cone_edges: int,
    torque_radius: float | None = None,
) -> tuple[_Bool, _F64, _I64]:
    """Friction-cone force closure of ``(N, k, 3)`` contact sets: ``(closure, epsilon, rank)``.
    ``0 <= mu <= MAX_FRICTION``, ``3 <= cone_edges <= MAX_CONE_EDGES``,
    ``k * cone_edges <= MAX_CONTACT_WRENCHES``, ``torque_radius`` in
    ``[MIN_TORQUE_RADIUS, MAX_COORDINATE]``."""

@final
class Mesh:
    """A validated triangle mesh with BVH-accelerated queries."""

    def __new__(cls, vertices: _F64, faces: _I64) -> Mesh: ...
    @property
    def n_faces(self) -> int: ...
    @property
    def n_vertices(self) -> int: ...
    @property
    def dropped_faces(self) -> int: ...
    @property
    def is_watertight(self) -> bool: ...
    @property
    def flipped(self) -> bool: ...
    @property
    def sign_method(self) -> str:
        """``"pseudo_normals"``, ``"mixed"`` or ``"fast_winding_number"``."""
    @property
    def certified_faces(self) -> int: ...
    @property
    def bounds(self) -> tuple[list[float], list[float]]:
        """``(min, max)`` corners of the axis-aligned bounds."""
    def ray_cast(
        self, origins: _F64, dirs: _F64, max_dist: float
    ) -> tuple[_Bool, _F64, _F64, _I64]:
        """``(hit (N,), distance (N,), normal (N, 3), face (N,))``."""
    def closest_point(self, points: _F64) -> tuple[_F64, _F64, _I64, _Bool]:
        """``(closest (N, 3), distance (N,), face (N,), inside (N,))``."""
    def signed_distance(self, points: _F64) -> _F64: ...
    def contains(self, points: _F64) -> _Bool: ...
    def winding_number(self, points: _F64) -> _F64: ...
    def fast_winding_number(self, points: _F64) -> _F64: ...
    def sign_audit(self, n_points: int, seed: int, band: float) -> dict[str, Any]:
        """The fields of ``cgdf.kin.SignAudit``; ``1 <= n_points <= MAX_AUDIT_PROBES``,
        ``0 <= seed < 2**64``, ``0 <= band <= MAX_COORDINATE``."""

@final
class Gripper:
    """A parallel-jaw gripper model, made by :meth:`named`."""

    @staticmethod
    def named(name: str) -> Gripper: ...
    @property
    def name(self) -> str: ...
    @property
    def max_opening(self) -> float: ...
    @property
    def contact_depth(self) -> float: ...
    @property
    def parts(self) -> list[tuple[str, list[float], list[float]]]:
        """``[(name, center, half_extents), ...]`` boxes in the gripper frame."""
    def swept_back(self, distance: float) -> Gripper:
        """``0 <= distance <= MAX_COORDINATE`` (m)."""
    def marker_segments(self) -> _F64: ...
    def query_points(self, n: int) -> _F64:
        """``(n, 3)`` points, ``1 <= n <= MAX_QUERY_POINTS``."""
    def in_collision(self, mesh: Mesh, poses: _F64) -> _Bool: ...
    def overlaps(self, poses_a: _F64, poses_b: _F64) -> _Bool: ...
    def contacts(self, mesh: Mesh, poses: _F64) -> tuple[_Bool, _F64, _F64]:
        """``(ok (N,), points (N, 2, 3), inward_normals (N, 2, 3))``."""
