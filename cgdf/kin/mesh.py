"""Triangle meshes with BVH-accelerated ray casts, closest points and signed distances."""

from __future__ import annotations

from typing import Any

import numpy as np

from cgdf import _kin
from cgdf.kin._arrays import as_batch, unbatch


def _faces_array(faces: Any) -> np.ndarray:
    array = np.asarray(faces)
    if array.dtype.kind == "f":
        if not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
            raise ValueError("faces: expected integer vertex indices")
    elif array.dtype.kind not in "iu":
        raise ValueError(f"faces: expected integer vertex indices, got dtype {array.dtype}")
    if array.ndim != 2 or array.shape[1:] != (3,):
        raise ValueError(f"faces: expected shape (F, 3), got {array.shape}")
    return np.ascontiguousarray(array, dtype=np.int64)


class Mesh:
    """A validated triangle mesh in metres.

    Construction checks that vertices are finite and non-empty and that face indices are in
    range; exactly coincident vertices are merged and zero-area faces dropped (counted in
    :attr:`dropped_faces`). An inside-out closed mesh is flipped (:attr:`flipped`).

    Inside/outside (:meth:`contains`, the sign of :meth:`signed_distance`) is decided by
    pseudo-normals on watertight meshes and by the generalised winding number (> 1/2) otherwise;
    :attr:`sign_method` says which. The winding number is O(faces) per point.

    Args:
        vertices: ``(V, 3)`` float coordinates.
        faces: ``(F, 3)`` integer vertex indices, counter-clockwise seen from outside.

    Raises:
        ValueError: naming ``vertices`` or ``faces`` for empty, non-finite, out-of-range or all
            degenerate input.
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
    def from_trimesh(cls, mesh: Any) -> "Mesh":
        """From a ``trimesh.Trimesh``."""
        return cls(np.asarray(mesh.vertices), np.asarray(mesh.faces))

    n_faces = property(lambda self: self._inner.n_faces, doc="Faces kept after validation.")
    n_vertices = property(lambda self: self._inner.n_vertices, doc="Distinct vertices.")
    dropped_faces = property(lambda self: self._inner.dropped_faces, doc="Degenerate faces dropped.")
    is_watertight = property(
        lambda self: self._inner.is_watertight,
        doc="Every edge shared by exactly two consistently oriented faces.",
    )
    flipped = property(lambda self: self._inner.flipped, doc="Faces were flipped (input inside out).")
    sign_method = property(
        lambda self: self._inner.sign_method, doc='"pseudo_normals" or "winding_number".'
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
        out = self._inner.ray_cast(o, d, float(max_dist))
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
        """Generalised winding number ``(N,)`` (1 inside a closed outward surface, 0 outside)."""
        p, single = as_batch(points, (3,), "points")
        return unbatch(self._inner.winding_number(p), single)

    def __repr__(self) -> str:
        return repr(self._inner)
