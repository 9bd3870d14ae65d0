"""What ``cgdf sample`` runs on: a mesh file, one of our grasp files (mesh with part labels), or a
point cloud (PLY or NPY, the method's real input). Units are metres; the cloud and everything
logged stay in the file's own frame (the model centers internally)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cgdf import kin
from cgdf.objects.mesh_parts import read_mesh_parts
from cgdf.objects.surface import sample_surface

CLOUD_POINTS = 1000


UNIT_RANGE = (0.05, 5.0)
"""Object sizes (m, the bounding box's largest side) outside which ``cgdf sample`` asks about
units."""


@dataclass
class SampleInput:
    name: str
    cloud: np.ndarray  # (N, 3)
    point_parts: np.ndarray | None
    """Part index of each cloud point (procedural objects, our grasp files, and mesh files that
    name parts: :mod:`cgdf.objects.mesh_parts`)."""
    part_names: tuple[str, ...]
    vertices: np.ndarray | None
    faces: np.ndarray | None

    @property
    def has_mesh(self) -> bool:
        return self.vertices is not None

    def mesh(self) -> kin.Mesh | None:
        return kin.Mesh(self.vertices, self.faces) if self.has_mesh else None

    @property
    def extent(self) -> float:
        """The largest side of the object's bounding box (m)."""
        points = self.vertices if self.has_mesh else self.cloud
        return float(np.max(points.max(axis=0) - points.min(axis=0)))

    def scaled(self, scale: float) -> "SampleInput":
        """The object with every coordinate multiplied by ``scale`` (a mesh in millimetres
        becomes one in metres with ``0.001``)."""
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"--scale must be a positive number, got {scale}")
        return replace(self, cloud=self.cloud * scale,
                       vertices=None if self.vertices is None else self.vertices * scale)

    def unit_hint(self) -> str | None:
        """A hint when the object's size is far from those the models know (0.05–5 m)."""
        size = self.extent
        if UNIT_RANGE[0] <= size <= UNIT_RANGE[1] or size <= 0:
            return None
        guess = 10.0 ** round(math.log10(0.5 / size))
        units = {1e-3: "millimetres", 1e-2: "centimetres", 1e-1: "decimetres"}.get(guess)
        question = f"is this mesh in {units}? " if units else ""
        return (f"{self.name} is {size:.3g} m across, outside the {UNIT_RANGE[0]}–"
                f"{UNIT_RANGE[1]} m of the objects the models know: {question}pass "
                f"--scale {guess:g}")


def from_object(obj, seed: int = 0, n_points: int = CLOUD_POINTS) -> SampleInput:
    """A cloud sampled from an :class:`~cgdf.objects.ObjectMesh` surface, with part labels."""
    cloud, face = sample_surface(obj.vertices, obj.faces, n_points, np.random.default_rng(seed))
    return SampleInput(obj.name, cloud, obj.part_ids[face], tuple(obj.part_names),
                       obj.vertices, obj.faces)


def load_input(path: str | os.PathLike, seed: int = 0, n_points: int = CLOUD_POINTS) -> SampleInput:
    """Reads a mesh (OBJ/STL/PLY/GLB), a grasp file (.h5) or a point cloud (.npy, or a PLY with
    points only). Cloud points take the part of the face they lie on where the input has parts
    (a grasp file; an OBJ, GLB/GLTF or PLY file that names them, see
    :mod:`cgdf.objects.mesh_parts`).

    Raises:
        FileNotFoundError: no such file.
        ValueError: unreadable, empty or non-finite content.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".h5":
        from cgdf.data.grasp_file import read_grasp_file

        f = read_grasp_file(path)
        if f.mesh is None:
            raise ValueError(f"{path}: the grasp file's mesh was not found")
        return from_object(f.mesh, seed, n_points)
    if suffix == ".npy":
        return _cloud_input(path, _read_npy(path), seed, n_points)
    import trimesh

    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for bad files
        raise ValueError(f"{path}: not a readable mesh or point cloud ({exc})") from exc
    if isinstance(loaded, trimesh.PointCloud):
        return _cloud_input(path, np.asarray(loaded.vertices), seed, n_points)
    parts = read_mesh_parts(path, loaded)
    if parts is None:
        vertices, faces = _triangles(path, loaded)
        part_ids, part_names = None, ()
    else:
        vertices, faces, part_ids, part_names = (parts.vertices, parts.faces, parts.part_ids,
                                                 parts.part_names)
    if len(faces) == 0:
        raise ValueError(f"{path}: holds no triangles")
    if not np.isfinite(vertices).all():
        raise ValueError(f"{path}: non-finite vertex coordinates")
    cloud, face = sample_surface(vertices, faces, n_points, np.random.default_rng(seed))
    return SampleInput(path.stem, cloud, None if part_ids is None else part_ids[face],
                       part_names, vertices, faces)


def _triangles(path: Path, loaded) -> tuple[np.ndarray, np.ndarray]:
    """The vertices and faces of a file trimesh loaded, scenes flattened."""
    import trimesh

    mesh = loaded.to_geometry() if isinstance(loaded, trimesh.Scene) else loaded
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: holds no triangles")
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _read_npy(path: Path) -> np.ndarray:
    """A numeric array from a ``.npy`` file, or a ValueError naming what the file holds
    instead (numpy's own words for some of these advise loading the file unsafely)."""
    with open(path, "rb") as fh:
        if fh.read(6) != b"\x93NUMPY":
            raise ValueError(f"{path}: not a .npy file (no NumPy header)")
        fh.seek(0)
        try:
            points = np.load(fh, allow_pickle=False)
        except ValueError as exc:
            if "Object arrays" in str(exc):
                raise ValueError(f"{path}: holds Python objects, not a numeric array") from exc
            raise ValueError(f"{path}: not a readable .npy array ({exc})") from exc
        except (OSError, EOFError) as exc:  # cut off
            raise ValueError(f"{path}: not a readable .npy array ({exc})") from exc
    if points.dtype.kind not in "biuf":
        raise ValueError(f"{path}: holds {points.dtype} values, not point coordinates")
    return points


def _cloud_input(path: Path, points: np.ndarray, seed: int, n_points: int) -> SampleInput:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"{path}: expected an (N, 3) point cloud, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError(f"{path}: non-finite point coordinates")
    if len(points) > n_points:
        points = points[np.random.default_rng(seed).choice(len(points), n_points, replace=False)]
    return SampleInput(path.stem, points, None, (), None, None)
