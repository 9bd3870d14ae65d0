"""One h5 file per object in the DA² layout, plus our extras under ``cgdf/``.

DA² keys (all in the object's centered, scaled frame, metres)::

    grasps/transforms            (N, 2, 4, 4)  gripper frame -> object frame, origin at the palm
    grasps/center, grasps/axis   (N, 2, 3)
    grasps/angle                 (N, 2)
    grasps/end_points            (N, 2, 2, 3)  center ± half opening · axis
    grasps/grasp_points          (N, 4, 3)     contacts [g1 left, g1 right, g2 left, g2 right]
    grasps/qualities/{Force_closure, Dexterity, Torque_optimization}  (N, 1)
    object/file, object/scale    mesh file (file units) and its scale to metres

Our extras::

    cgdf/contacts/normals        (N, 4, 3) inward unit normals at grasp_points
    cgdf/contacts/parts          (N, 4)    part id of the face under each contact
    cgdf/friction_cone/closed    (N,)      friction-cone force closure (attrs: mu, cone_edges)
    cgdf/friction_cone/epsilon   (N,)      Ferrari–Canny epsilon
    cgdf/mesh/{vertices, faces, part_ids}  the object in the centered metric frame
    cgdf attrs: generator_version, seed, gripper, config, stats (JSON), name, category,
                source, part_names (JSON), centroid (file units); scale_rule (mesh files
                of ``dataset make``)

A real DA² file has no ``cgdf`` group: its mesh is read from ``object/file`` under a mesh
directory, centered at its area-weighted centroid and scaled by ``object/scale``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cgdf.data.labelling import GENERATOR_VERSION, LabelConfig, PairLabels, config_dict
from cgdf.objects import ObjectMesh

QUALITY_KEYS = ("Force_closure", "Dexterity", "Torque_optimization")
_SHAPES = {
    "transforms": (2, 4, 4),
    "center": (2, 3),
    "axis": (2, 3),
    "angle": (2,),
    "end_points": (2, 2, 3),
    "grasp_points": (4, 3),
}


class GraspFileError(ValueError):
    """A grasp file that is missing, unreadable or not in the expected layout."""


@dataclass
class GraspFile:
    """The contents of one grasp file. Arrays are float64 in the object frame (m)."""

    path: Path
    format: str
    """``"cgdf"`` (written by us) or ``"da2"`` (the published dataset)."""
    transforms: np.ndarray
    center: np.ndarray
    axis: np.ndarray
    angle: np.ndarray
    end_points: np.ndarray
    grasp_points: np.ndarray
    qualities: dict[str, np.ndarray]
    """``Force_closure``, ``Dexterity``, ``Torque_optimization``, each ``(N,)``."""
    object_file: str
    scale: float
    mesh: ObjectMesh | None
    """The object, when embedded (ours) or found under the mesh directory (DA²)."""
    contact_normals: np.ndarray | None = None
    contact_parts: np.ndarray | None = None
    fc_closed: np.ndarray | None = None
    fc_epsilon: np.ndarray | None = None
    attrs: dict | None = None
    """Our generator's metadata (version, seed, gripper, config, stats), if present."""

    def __len__(self) -> int:
        return len(self.transforms)

    def cgdf_quality(self) -> np.ndarray:
        """``0.5·Force_closure + 0.4·Dexterity + 0.1·Torque_optimization`` per pair, the score the
        paper's training code thresholds at 0.5."""
        q = self.qualities
        return 0.5 * q["Force_closure"] + 0.4 * q["Dexterity"] + 0.1 * q["Torque_optimization"]


def good_arm_indices(f: GraspFile, min_quality: float = 0.5) -> np.ndarray:
    """Indices into ``f.transforms.reshape(-1, 4, 4)`` of the arms of pairs scoring at least
    ``min_quality`` (:meth:`GraspFile.cgdf_quality`), one per distinct pose (the first)."""
    arms = np.flatnonzero(np.repeat(f.cgdf_quality() >= min_quality, 2))
    if len(arms) == 0:
        return arms
    poses = f.transforms.reshape(-1, 16)[arms]
    _, first = np.unique(np.round(poses, 9), axis=0, return_index=True)
    return arms[np.sort(first)]


def write_grasp_file(
    path: str | os.PathLike, obj: ObjectMesh, labels: PairLabels, *,
    config: LabelConfig, seed: int, object_file: str, sign: dict | None = None,
    attrs: dict | None = None,
) -> Path:
    """Writes atomically: a temporary file renamed into place, so a killed run never leaves a
    half-written file where a finished one is expected. ``sign`` is the mesh's inside/outside
    record (:func:`cgdf.grasp.sign_record`), kept beside the labels made with it; ``attrs`` are
    further attributes of the ``cgdf`` group."""
    import h5py

    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    with h5py.File(tmp, "w") as f:
        g = f.create_group("grasps")
        for key in _SHAPES:
            g[key] = getattr(labels, key)
        q = g.create_group("qualities")
        q["Force_closure"] = labels.force_closure.reshape(-1, 1)
        q["Dexterity"] = labels.dexterity.reshape(-1, 1)
        q["Torque_optimization"] = labels.torque_optimization.reshape(-1, 1)
        o = f.create_group("object")
        o["file"] = object_file
        o["scale"] = float(obj.scale)
        ours = f.create_group("cgdf")
        ours["contacts/normals"] = labels.contact_normals
        ours["contacts/parts"] = labels.contact_parts
        ours["friction_cone/closed"] = labels.fc_closed
        ours["friction_cone/epsilon"] = labels.fc_epsilon
        ours["friction_cone"].attrs.update(mu=config.mu, cone_edges=config.fc_cone_edges)
        ours.create_dataset("mesh/vertices", data=obj.vertices, compression="gzip")
        ours.create_dataset("mesh/faces", data=obj.faces, compression="gzip")
        ours.create_dataset("mesh/part_ids", data=obj.part_ids, compression="gzip")
        ours.attrs.update(
            generator_version=GENERATOR_VERSION, seed=int(seed), gripper=config.gripper,
            config=json.dumps(config_dict(config)), stats=json.dumps(labels.stats),
            name=obj.name, category=obj.category, source=obj.source,
            part_names=json.dumps(list(obj.part_names)), centroid=obj.centroid,
        )
        if sign is not None:
            ours.attrs["sign"] = json.dumps(sign)
        ours.attrs.update(attrs or {})
    os.replace(tmp, path)
    return path


def read_grasp_file(path: str | os.PathLike,
                    mesh_dir: str | os.PathLike | None = None) -> GraspFile:
    """Reads one of our files or a real DA² file.

    Args:
        path: the h5 file.
        mesh_dir: where DA² meshes (``object/file``) live; default the file's directory and its
            ``../meshes``. Unused for our files, which embed the mesh.

    Raises:
        GraspFileError: naming the file and what is wrong (missing, not h5, missing key, wrong
            shape, non-finite values, mesh not found when ``mesh_dir`` was given).
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise GraspFileError(f"{path}: no such grasp file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise GraspFileError(f"{path}: not a readable h5 file ({exc})") from exc
    with f:
        try:
            return _read(path, f, mesh_dir)
        except KeyError as exc:
            raise GraspFileError(f"{path}: not a DA² grasp file: missing {exc}") from exc


def _read(path: Path, f, mesh_dir) -> GraspFile:
    if "grasps" not in f or "transforms" not in f["grasps"]:
        raise GraspFileError(f"{path}: not a DA² grasp file: missing 'grasps/transforms'")
    g = f["grasps"]
    n = g["transforms"].shape[0] if g["transforms"].ndim else 0
    arrays = {k: _array(path, g, k, (n, *shape)) for k, shape in _SHAPES.items()}
    qualities = {k: _array(path, g["qualities"], k, (n, 1)).reshape(n) for k in QUALITY_KEYS}
    object_file = _string(f["object/file"][()])
    scale = float(np.asarray(f["object/scale"][()]).reshape(-1)[0])
    if not (np.isfinite(scale) and scale > 0):
        raise GraspFileError(f"{path}: object/scale must be positive, got {scale}")
    if "cgdf" in f:
        return GraspFile(path, "cgdf", **arrays, qualities=qualities, object_file=object_file,
                         scale=scale, mesh=_embedded_mesh(path, f["cgdf"], scale),
                         **_extras(path, f["cgdf"], n))
    mesh = _da2_mesh(path, object_file, scale, mesh_dir)
    return GraspFile(path, "da2", **arrays, qualities=qualities, object_file=object_file,
                     scale=scale, mesh=mesh)


def _array(path: Path, group, key: str, shape: tuple[int, ...]) -> np.ndarray:
    data = group[key]
    a = np.asarray(data[()], dtype=np.float64)
    if shape[0] == 0 and a.size == 0:
        return np.zeros(shape)
    if a.shape != shape:
        raise GraspFileError(f"{path}: {group.name}/{key} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise GraspFileError(f"{path}: {group.name}/{key} holds non-finite values")
    return a


def _string(value) -> str:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return _string(value.reshape(-1)[0])
    return str(value)


def _extras(path: Path, ours, n: int) -> dict:
    return dict(
        contact_normals=_array(path, ours["contacts"], "normals", (n, 4, 3)),
        contact_parts=np.asarray(ours["contacts/parts"][()], dtype=np.int64).reshape(n, 4),
        fc_closed=np.asarray(ours["friction_cone/closed"][()], dtype=bool).reshape(n),
        fc_epsilon=_array(path, ours["friction_cone"], "epsilon", (n,)),
        attrs={
            "generator_version": _string(ours.attrs["generator_version"]),
            "seed": int(ours.attrs["seed"]),
            "gripper": _string(ours.attrs["gripper"]),
            "config": json.loads(ours.attrs["config"]),
            "stats": json.loads(ours.attrs["stats"]),
            "friction_mu": float(ours["friction_cone"].attrs["mu"]),
            **({"sign": json.loads(ours.attrs["sign"])} if "sign" in ours.attrs else {}),
        },
    )


def _embedded_mesh(path: Path, ours, scale: float) -> ObjectMesh:
    try:
        return ObjectMesh(
            name=_string(ours.attrs["name"]),
            category=_string(ours.attrs["category"]),
            vertices=ours["mesh/vertices"][()],
            faces=ours["mesh/faces"][()],
            part_ids=ours["mesh/part_ids"][()],
            part_names=tuple(json.loads(ours.attrs["part_names"])),
            scale=scale,
            centroid=np.asarray(ours.attrs["centroid"]),
            source=_string(ours.attrs["source"]),
        )
    except ValueError as exc:
        raise GraspFileError(f"{path}: embedded mesh is invalid: {exc}") from exc


def _da2_mesh(path: Path, object_file: str, scale: float, mesh_dir) -> ObjectMesh | None:
    """The DA² mesh centered and scaled into the grasps' frame, or None when it is not found
    in the default places (an explicit ``mesh_dir`` without the mesh is an error)."""
    from cgdf.objects.external import load_mesh_file

    name = Path(object_file).name
    candidates = ([Path(mesh_dir) / name] if mesh_dir is not None
                  else [path.parent / name, path.parent.parent / "meshes" / name])
    for candidate in candidates:
        if candidate.is_file():
            return load_mesh_file(candidate, scale=scale, category="da2")
    if mesh_dir is not None:
        raise GraspFileError(f"{path}: mesh {name!r} not found in {mesh_dir}")
    return None
