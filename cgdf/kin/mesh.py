"""Triangle meshes with BVH-accelerated ray casts, closest points and signed distances."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from cgdf import _kin
from cgdf.kin._arrays import as_batch, as_float, as_int, unbatch


def _faces_array(faces: Any) -> np.ndarray:
    array = np.asarray(faces)
    if array.dtype.kind == "f":
        # Beyond int64 the cast is undefined (and warns): no such index exists anyway.
        if (not np.all(np.isfinite(array)) or np.any(array != np.round(array))
                or np.any(np.abs(array) > 2.0**62)):
            raise ValueError("faces: expected integer vertex indices")
    elif array.dtype.kind not in "iu":
        raise ValueError(f"faces: expected integer vertex indices, got dtype {array.dtype}")
    if array.ndim != 2 or array.shape[1:] != (3,):
        raise ValueError(f"faces: expected shape (F, 3), got {array.shape}")
    return np.ascontiguousarray(array, dtype=np.int64)


class SignAudit(NamedTuple):
    """What :meth:`Mesh.sign_audit` found on one mesh."""

    method: str
    """The mesh's :attr:`Mesh.sign_method`."""
    certified_faces: int
    """Faces on which the pseudo-normal sign is proven (:attr:`Mesh.certified_faces`)."""
    n_faces: int
    """Faces of the mesh."""
    drawn: int
    """Probe points drawn."""
    probes: int
    """Probes kept: farther than the band from the surface."""
    disagreements: int
    """Kept probes where :meth:`Mesh.contains` or the sign of :meth:`Mesh.signed_distance`
    differs from the exact winding number > 1/2. Anything but 0 means the mesh's sign is not to
    be trusted; report the mesh rather than score it."""
    inside: int
    """Kept probes inside by the exact winding number."""
    ambiguous: int
    """Kept probes whose exact winding number is farther than 0.1 from every integer: the
    surface does not close around them (holes, open sheets), so inside is decided by the 1/2 cut."""
    worst_distance: float
    """Largest distance (m) to the surface of a disagreeing probe; 0 when none disagrees."""
    max_winding_error: float
    """Largest difference between :meth:`Mesh.fast_winding_number` and the exact winding number
    over the kept probes."""

    @property
    def ok(self) -> bool:
        """No kept probe disagrees."""
        return self.disagreements == 0


class Mesh:
    """A validated triangle mesh in metres.

    Construction checks that vertices are finite and non-empty and that face indices are in
    range; exactly coincident vertices are merged and zero-area faces dropped (counted in
    :attr:`dropped_faces`). An inside-out closed mesh is flipped (:attr:`flipped`).

    Inside means: the generalised winding number of the surface around the point exceeds 1/2.
    That is the ordinary interior of a closed surface, and stays well defined where the surface
    self-intersects (a thin wall whose sheets cross), where closed pieces overlap, nest or are
    inside out, and where it has holes. :meth:`contains`, the sign of :meth:`signed_distance`,
    gripper collision and jaw contacts all use it. How fast it is evaluated depends on the mesh
    (:attr:`sign_method`): from the pseudo-normal at the closest point on faces where that is
    proven to agree (:attr:`certified_faces`), otherwise by a hierarchical winding-number sum
    (exact near the surface). :meth:`sign_audit` checks a mesh against the exact sum.

    Args:
        vertices: ``(V, 3)`` float coordinates.
        faces: ``(F, 3)`` integer vertex indices, counter-clockwise seen from outside.

    Vertices and every query's points must lie within ±``MAX_COORDINATE`` (1e6 m) and a query
    may hold at most ``MAX_BATCH_ROWS`` points (see :mod:`cgdf.kin.limits`); beyond, and for NaN or
    infinity, the call raises ``ValueError`` naming the argument.

    Raises:
        ValueError: naming ``vertices`` or ``faces`` for empty, non-finite, out-of-range (beyond
            ±1e6 m), or all degenerate input.
    """

    def __init__(self, vertices: Any, faces: Any) -> None:
        v, _ = as_batch(vertices, (3,), "vertices")
        f = _faces_array(faces)
        self._inner = _kin.Mesh(v, f)
        self.vertices = v
        """``(V, 3)`` vertices as given."""
        self.faces = f
        """``(F, 3)`` faces as given (before dropping degenerate ones)."""

    @classmethod
    def from_trimesh(cls, mesh: Any) -> Mesh:
        """From a ``trimesh.Trimesh``."""
        return cls(np.asarray(mesh.vertices), np.asarray(mesh.faces))

    n_faces = property(lambda self: self._inner.n_faces, doc="Faces kept after validation.")
    n_vertices = property(lambda self: self._inner.n_vertices, doc="Distinct vertices.")
    dropped_faces = property(
        lambda self: self._inner.dropped_faces, doc="Degenerate faces dropped."
    )
    is_watertight = property(
        lambda self: self._inner.is_watertight,
        doc="Every edge shared by exactly two consistently oriented faces.",
    )
    flipped = property(
        lambda self: self._inner.flipped, doc="Faces were flipped (input inside out)."
    )
    sign_method = property(
        lambda self: self._inner.sign_method,
        doc='How the sign is evaluated: "pseudo_normals" (every face certified), "mixed" (some) '
        'or "fast_winding_number" (none: open or nowhere clean). All compute winding number > 1/2.',
    )
    certified_faces = property(
        lambda self: self._inner.certified_faces,
        doc="Faces on which the closest-point pseudo-normal sign is proven to equal the winding "
        "number's: closed and consistently wound around them, no other triangle touching them, no "
        "folded edge or pinched vertex, winding number 0 in front and 1 behind.",
    )

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 3)`` axis-aligned bounds ``[min, max]``."""
        return np.array(self._inner.bounds)

    def ray_cast(self, origins: Any, dirs: Any, max_dist: float = np.inf):
        """First hit of each ray ``origin + t * dir / |dir|``, ``0 <= t <= max_dist``.

        Returns:
            ``(hit (N,) bool, t (N,), normal (N, 3), face (N,) int)``: distance along the unit
            direction, outward unit normal of the face hit, its index. Misses give ``t = inf``,
            normal 0 and face -1.
        """
        o, single = as_batch(origins, (3,), "origins")
        d, _ = as_batch(dirs, (3,), "dirs")
        out = self._inner.ray_cast(o, d, as_float(max_dist, "max_dist"))
        return tuple(unbatch(x, single) for x in out)

    def closest_point(self, points: Any):
        """Closest surface points: ``(points (N, 3), distance (N,), face (N,))``."""
        p, single = as_batch(points, (3,), "points")
        closest, dist, face, _ = self._inner.closest_point(p)
        return unbatch(closest, single), unbatch(dist, single), unbatch(face, single)

    def signed_distance(self, points: Any) -> np.ndarray:
        """Signed distance ``(N,)`` to the surface, negative inside."""
        p, single = as_batch(points, (3,), "points")
        return unbatch(self._inner.signed_distance(p), single)

    def contains(self, points: Any) -> np.ndarray:
        """Whether each point ``(N, 3)`` lies inside the solid."""
        p, single = as_batch(points, (3,), "points")
        return unbatch(self._inner.contains(p), single)

    def winding_number(self, points: Any) -> np.ndarray:
        """Exact generalised winding number ``(N,)`` (1 inside a closed outward surface, 0
        outside): the sum of every triangle's solid angle, O(faces) per point."""
        p, single = as_batch(points, (3,), "points")
        return unbatch(self._inner.winding_number(p), single)

    def fast_winding_number(self, points: Any) -> np.ndarray:
        """Generalised winding number ``(N,)`` by a hierarchical far-field expansion (Barill et
        al. 2018), O(log faces) per point: exact near the surface, within about 0.01 of
        :meth:`winding_number` elsewhere."""
        p, single = as_batch(points, (3,), "points")
        return unbatch(self._inner.fast_winding_number(p), single)

    def sign_audit(self, n_points: int = 1000, seed: int = 0, band: float = 1e-3) -> SignAudit:
        """Checks this mesh's inside/outside sign against the exact winding number.

        Draws ``n_points`` probes uniformly (from ``seed``) in the bounding box grown by ``band``
        plus 5 % of its diagonal, drops those within ``band`` (m) of the surface, and counts the
        rest where :meth:`contains` or the sign of :meth:`signed_distance` disagrees with the exact
        winding number. Costs ``n_points * n_faces`` solid angles (1000 probes on a 20k-face mesh:
        about a second on one core). Record ``method`` with any labels made from the mesh, and
        report a mesh with ``disagreements > 0`` instead of scoring it.

        Raises:
            ValueError: naming ``n_points`` (< 1 or > ``MAX_AUDIT_PROBES`` = 100 000), ``seed``
                (negative or >= 2**64) or ``band`` (negative, not finite or > ``MAX_COORDINATE``).
        """
        n = as_int(n_points, "n_points")
        if n < 1:
            raise ValueError(f"n_points: must be at least 1, got {n_points}")
        s = as_int(seed, "seed")
        if s < 0:
            raise ValueError(f"seed: must be >= 0, got {seed}")
        return SignAudit(**self._inner.sign_audit(n, s, as_float(band, "band")))

    def __repr__(self) -> str:
        return repr(self._inner)
