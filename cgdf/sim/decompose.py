"""Convex decomposition of object meshes for the simulator, computed once and cached.

MuJoCo collides every mesh geom as its convex hull, so a chair given as one mesh would be a solid
block. CoACD splits the mesh into approximately convex parts; a mesh that is already convex
(its volume within 1 % of its hull's) is used as its hull without running CoACD. Results are
cached under ``$CGDF_CACHE/coacd`` (default ``~/.cache/cgdf/coacd``), keyed by the mesh's bytes
and the decomposition settings.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

CONCAVITY_THRESHOLD = 0.05
"""CoACD's concavity threshold: lower gives more, tighter parts."""
MAX_PARTS = 32


def cache_dir() -> Path:
    return Path(os.environ.get("CGDF_CACHE", Path.home() / ".cache" / "cgdf")) / "coacd"


def convex_parts(vertices: np.ndarray, faces: np.ndarray, *, threshold: float = CONCAVITY_THRESHOLD,
                 max_parts: int = MAX_PARTS, cache: bool = True) -> list[np.ndarray]:
    """Vertex sets ``(n_i, 3)`` of the convex parts of a mesh (same frame and units).

    Raises:
        ValueError: the mesh is empty, non-finite or has no volume.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise ValueError(f"mesh vertices: expected (V >= 4, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"mesh faces: expected (F > 0, 3), got {faces.shape}")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh vertices: non-finite values")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"mesh faces: indices must lie in 0..{len(vertices) - 1}")
    key = hashlib.sha256(vertices.tobytes() + faces.tobytes()
                         + f"{threshold}/{max_parts}/r1000-i60-n10".encode()).hexdigest()[:24]
    path = cache_dir() / f"{key}.npz"
    if cache and path.is_file():
        try:
            with open(path, "rb") as fh, np.load(fh) as z:  # fh: closed on failure
                return np.split(z["points"], np.cumsum(z["sizes"])[:-1])
        except Exception:  # noqa: BLE001 - any damaged cache entry is recomputed and overwritten
            pass
    parts = _decompose(vertices, faces, threshold, max_parts)
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, points=np.concatenate(parts), sizes=[len(p) for p in parts])
        os.replace(tmp, path)
    return parts


def _decompose(vertices: np.ndarray, faces: np.ndarray, threshold: float,
               max_parts: int) -> list[np.ndarray]:
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True)
    try:
        hull = mesh.convex_hull
    except Exception as exc:  # Qhull's own error for flat or degenerate input
        raise ValueError(f"mesh has no volume to simulate as a solid ({exc})") from exc
    if not hull.volume > 0:
        raise ValueError("mesh has no volume to simulate as a solid")
    if mesh.is_volume and abs(mesh.volume) >= 0.99 * hull.volume:
        return [np.asarray(hull.vertices)]
    import coacd

    coacd.set_log_level("error")
    # Fewer tree-search iterations and a coarser voxelisation than CoACD's defaults: about half
    # the time (30 s instead of 50 s for an 11k-face lamp) for parts that are as good for
    # box-shaped fingers.
    result = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
                             threshold=threshold, max_convex_hull=max_parts, resolution=1000,
                             mcts_iterations=60, mcts_nodes=10, seed=0)
    parts = [np.asarray(v, dtype=np.float64) for v, _ in result if len(v) >= 4]
    if not parts:
        raise ValueError("convex decomposition produced no parts")
    return parts
