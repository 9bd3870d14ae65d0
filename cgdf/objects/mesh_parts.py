"""Part labels stored in mesh files, so that ``cgdf sample --region PART`` works on meshes made
elsewhere: OBJ ``g``/``o`` groups, GLB/GLTF scene nodes, and a per-face integer property of a PLY
file. :func:`read_mesh_parts` returns a file's triangles with the part of each one.

A file names parts when its labels name two or more; a file with one name (an exporter's lone
``o Cube``, a GLB of one node, a PLY whose faces all carry one label) or none has no parts and is
read as an unlabelled mesh."""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

OBJ_DEFAULT_PART = "default"
"""The part of OBJ faces before any ``g`` or ``o`` line (and after a bare ``g``): the name the
OBJ format gives its default group."""
PLY_PART_PROPERTIES = ("part_id", "part", "label", "segment")
"""Face properties of a PLY file read as part labels (integers >= 0, one per face); a file may
carry only one of them. PLY has no standard place for names, so label ``i`` is part ``part_i``."""
_PLY_INDEX_PROPERTIES = ("vertex_indices", "vertex_index")


@dataclass(frozen=True)
class MeshParts:
    """A file's triangles and the part of each."""

    vertices: np.ndarray
    """``(V, 3)`` float64, in the file's frame and units."""
    faces: np.ndarray
    """``(F, 3)`` int64 vertex indices."""
    part_ids: np.ndarray
    """``(F,)`` int32 index into :attr:`part_names` for each face."""
    part_names: tuple[str, ...]


def read_mesh_parts(path: Path, loaded) -> MeshParts | None:
    """The parts of the mesh file ``path``, which ``trimesh.load`` read as ``loaded``.

    OBJ files are read again as text (trimesh does not keep a face's group); GLB/GLTF scenes and
    PLY meshes are read from ``loaded``. Returns None for other formats and for files that name
    fewer than two parts.

    Raises:
        ValueError: labels that cannot be used (a PLY label property that is not one integer
            >= 0 per face, an OBJ face line that does not index its vertices, ...).
    """
    import trimesh

    suffix = path.suffix.lower()
    if suffix == ".obj":
        parts = _obj_parts(path)
    elif suffix in (".glb", ".gltf") and isinstance(loaded, trimesh.Scene):
        parts = _scene_parts(path, loaded)
    elif suffix == ".ply" and isinstance(loaded, trimesh.Trimesh):
        parts = _ply_parts(path, loaded)
    else:
        return None
    return parts if parts is not None and len(parts.part_names) >= 2 else None


def _labelled(path: Path, vertices, faces, labels, names: list[str]) -> MeshParts:
    """Checks the face indices and bundles faces, labels (indices into ``names``) and names."""
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    bad = faces[(faces < 0) | (faces >= len(vertices))]
    if len(bad):
        raise ValueError(f"{path}: a face refers to vertex index {int(bad[0])} (0-based), but "
                         f"the file has {len(vertices)} vertices")
    return MeshParts(vertices, faces, np.asarray(labels, dtype=np.int32).reshape(-1),
                     tuple(names))


def _fan(polygon: list[int]) -> list[list[int]]:
    """The triangles ``(0, k, k + 1)`` of a polygon's vertex indices."""
    return [[polygon[0], polygon[k], polygon[k + 1]] for k in range(1, len(polygon) - 1)]


# --- OBJ ---------------------------------------------------------------------------------------

def _obj_parts(path: Path) -> MeshParts | None:
    """Each face takes the name of the latest ``g`` or ``o`` line above it; parts are ordered
    as they first appear. None when the file has no ``g``/``o`` line."""
    text = path.read_bytes().decode("utf-8", errors="replace")
    if not re.search(r"^[ \t]*[go]([ \t]|$)", text, flags=re.MULTILINE):
        return None
    vertices, faces, labels, names = [], [], [], {}
    current = OBJ_DEFAULT_PART
    for number, fields in _obj_lines(text):
        if fields[0] == "v":
            vertices.append(_obj_vertex(path, number, fields))
        elif fields[0] in ("g", "o"):
            current = " ".join(fields[1:]) or OBJ_DEFAULT_PART
        elif fields[0] == "f":
            polygon = [_obj_index(path, number, token, len(vertices)) for token in fields[1:]]
            if len(polygon) < 3:
                raise ValueError(f"{path}:{number}: a face needs 3 or more vertices, got "
                                 f"{len(polygon)}")
            triangles = _fan(polygon)
            faces += triangles
            labels += [names.setdefault(current, len(names))] * len(triangles)
    return _labelled(path, vertices, faces, labels, list(names))


def _obj_lines(text: str):
    """``(line number, fields)`` of each non-empty, non-comment line, ``\\`` continuations
    joined."""
    pending, start = "", 0
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0]
        if not pending:
            start = number
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        fields = (pending + line).split()
        pending = ""
        if fields:
            yield start, fields


def _obj_vertex(path: Path, number: int, fields: list[str]) -> list[float]:
    """The ``x y z`` of a ``v`` line (a ``w`` or colour after them is ignored)."""
    if len(fields) < 4:
        raise ValueError(f"{path}:{number}: a vertex needs three coordinates, got "
                         f"{len(fields) - 1}")
    try:
        return [float(x) for x in fields[1:4]]
    except ValueError:
        raise ValueError(f"{path}:{number}: vertex coordinates are not numbers: "
                         f"{' '.join(fields[1:4])!r}") from None


def _obj_index(path: Path, number: int, token: str, seen: int) -> int:
    """A face corner ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn`` as a 0-based vertex index; a
    negative ``v`` counts back from the latest vertex."""
    try:
        i = int(token.split("/", 1)[0])
    except ValueError:
        raise ValueError(f"{path}:{number}: face corner {token!r} is not a vertex index") from None
    if i == 0 or (i < 0 and -i > seen):
        raise ValueError(f"{path}:{number}: face corner {token!r} refers to no vertex (the file "
                         f"has {seen} vertices above it)")
    return i - 1 if i > 0 else seen + i


# --- GLB / GLTF --------------------------------------------------------------------------------

def _scene_parts(path: Path, scene) -> MeshParts | None:
    """One part per scene node that holds a mesh, named by the nearest node, from the mesh's own
    up through its parents, that the file names; a mesh under no named node is named by its
    mesh's name. The triangles are those of ``scene.to_geometry()`` (node transforms applied),
    in the same order; parts are ordered as the file lists their nodes. None without meshes."""
    import trimesh

    named = _gltf_node_names(path)
    parents = scene.graph.transforms.parents
    meshes = [m for m in scene.dump() if isinstance(m, trimesh.Trimesh) and len(m.faces)]
    if not meshes:
        return None
    part_of = [_node_part(m.metadata["node"], m.metadata["name"], named, parents)
               for m in meshes]
    rank = {n: i for i, n in reversed(list(enumerate(named)))}
    order = sorted(set(part_of), key=lambda n: (rank.get(n, len(named)), n))
    index = {n: i for i, n in enumerate(order)}
    labels = np.repeat([index[n] for n in part_of], [len(m.faces) for m in meshes])
    joined = trimesh.util.concatenate(meshes)
    return _labelled(path, joined.vertices, joined.faces, labels, order)


def _node_part(node: str, mesh_name: str, named: list[str], parents: dict) -> str:
    """The first of ``node`` and its ancestors whose name the file gives, else ``mesh_name``
    (trimesh calls unnamed nodes by their index, and the primitives of a node's mesh by the
    node's name and a random suffix)."""
    given, seen = set(named), set()
    while node is not None and node not in seen:
        if node in given:
            return node
        seen.add(node)
        node = parents.get(node)
    return mesh_name


def _gltf_node_names(path: Path) -> list[str]:
    """The node names a GLB or GLTF file gives, in the file's node order (unnamed nodes left
    out)."""
    data = path.read_bytes()
    if data[:4] == b"glTF":
        if len(data) < 20 or data[16:20] != b"JSON":
            raise ValueError(f"{path}: GLB without a JSON chunk")
        (length,) = struct.unpack("<I", data[12:16])
        data = data[20:20 + length]
    try:
        nodes = json.loads(data.decode("utf-8")).get("nodes", [])
    except (UnicodeDecodeError, json.JSONDecodeError, AttributeError) as exc:
        raise ValueError(f"{path}: unreadable glTF JSON ({exc})") from exc
    return [n["name"] for n in nodes if isinstance(n, dict) and isinstance(n.get("name"), str)
            and n["name"]]


# --- PLY ---------------------------------------------------------------------------------------

def _ply_parts(path: Path, mesh) -> MeshParts | None:
    """Faces labelled by the one :data:`PLY_PART_PROPERTIES` property the file has; polygons are
    split into triangle fans that keep their label. None without such a property."""
    element = mesh.metadata.get("_ply_raw", {}).get("face")  # trimesh's parsed PLY elements
    if element is None:
        return None
    found = [p for p in PLY_PART_PROPERTIES if p in element["properties"]]
    if not found:
        return None
    if len(found) > 1:
        raise ValueError(f"{path}: face properties {found} could each be part labels; keep one "
                         f"of them")
    polygons = _ply_polygons(path, element)
    labels = _ply_labels(path, element["data"][found[0]], found[0], len(polygons))
    ids, part = np.unique(labels, return_inverse=True)
    faces, per_face = _fans(path, polygons, part)
    return _labelled(path, mesh.vertices, faces, per_face, [f"part_{int(i)}" for i in ids])


def _fans(path: Path, polygons: list[np.ndarray], labels: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """The triangle fans of ``polygons``, each triangle with its polygon's label; triangles come
    grouped by polygon size (a file of triangles keeps its order)."""
    sizes = np.array([len(p) for p in polygons], dtype=np.int64)
    if len(sizes) and sizes.min() < 3:
        raise ValueError(f"{path}: face {int(np.argmin(sizes))} has {int(sizes.min())} vertices; "
                         f"a face needs 3 or more")
    faces, out = [np.zeros((0, 3), dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    for size in np.unique(sizes):
        pick = np.flatnonzero(sizes == size)
        block = np.stack([polygons[i] for i in pick])
        for k in range(1, int(size) - 1):
            faces.append(block[:, [0, k, k + 1]])
            out.append(labels[pick])
    return np.concatenate(faces), np.concatenate(out)


def _ply_polygons(path: Path, element) -> list:
    """Each face's vertex indices, from trimesh's parse of the face element (an array per
    property for ASCII files, a structured array for binary ones)."""
    name = next((p for p in _PLY_INDEX_PROPERTIES if p in element["properties"]), None)
    if name is None:
        raise ValueError(f"{path}: the face element has no vertex_indices property")
    column = element["data"][name]
    if getattr(column, "dtype", None) is not None and column.dtype.names:
        column = column["f1"]  # binary: (count, indices) per face
    return [np.asarray(p, dtype=np.int64).reshape(-1) for p in column]


def _ply_labels(path: Path, column, name: str, n_faces: int) -> np.ndarray:
    """The label property as one integer >= 0 per face."""
    labels = np.asarray(column)
    if labels.ndim == 2 and labels.shape[1] == 1:
        labels = labels[:, 0]  # ASCII files parse scalar properties as one column
    if labels.shape != (n_faces,) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"{path}: face property {name!r} must be one integer per face "
                         f"({n_faces} faces), got {labels.dtype} values of shape {labels.shape}")
    if len(labels) and labels.min() < 0:
        raise ValueError(f"{path}: face property {name!r} must be >= 0 (a part label), got "
                         f"{int(labels.min())}")
    return labels.astype(np.int64)
