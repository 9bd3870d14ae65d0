"""Parts named by mesh files (OBJ groups, GLB node names, PLY face labels): real small files
written here and read through ``load_input``; a region by name holds exactly the cloud points on
the faces written for that part, unknown names list the parts, ``cgdf parts`` prints them, bad
labels are errors that say what is wrong, and files without parts load as before."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from cgdf.objects.surface import sample_surface
from cgdf.sampling.inputs import load_input
from cgdf.sampling.job import RegionRequest, choose_regions
from cgdf.sampling.part_names import PartNameError

CORNERS = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
"""A unit box's corners; corner ``i`` has x, y, z signs from the bits of ``i`` (x highest)."""
QUADS = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))
"""The box's six sides as corner indices."""
CENTERS = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [6.0, 0.0, 0.0]])
"""Where the test files put their boxes: apart, so each point lies on one box only."""


def _box_of(points: np.ndarray) -> np.ndarray:
    """Which of the boxes at :data:`CENTERS` each point lies on the surface of (-1: none)."""
    offset = np.abs(points[:, None, :] - CENTERS[None])  # (N, boxes, 3)
    on = (offset.max(axis=2) > 0.5 - 1e-9) & (offset.max(axis=2) < 0.5 + 1e-9)
    return np.where(on.any(axis=1), on.argmax(axis=1), -1)


def _v_lines(center) -> list[str]:
    return [f"v {x:.1f} {y:.1f} {z:.1f}" for x, y, z in CORNERS + center]


def _write_obj(path):
    """Three boxes: one before any group (quads), one in ``g seat`` under ``o chair`` (triangles
    with ``v/vt/vn`` corners), one in ``o legs`` (quads with negative indices)."""
    tris = [(a, b, c) for q in QUADS for (a, b, c) in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
    lines = ["# three boxes", "vt 0 0", "vn 0 0 1", *_v_lines(CENTERS[0])]
    lines += ["f " + " ".join(str(i + 1) for i in q) for q in QUADS]
    lines += ["o chair", *_v_lines(CENTERS[1]), "g seat"]
    lines += ["f " + " ".join(f"{i + 9}/1/1" for i in t) for t in tris]
    lines += ["o legs", *_v_lines(CENTERS[2])]
    lines += ["f " + " ".join(str(i - 8) for i in q) for q in QUADS]
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_glb(path, names=("seat", "backrest", "legs")):
    """Three unit boxes at the origin, moved to :data:`CENTERS` by their nodes' transforms."""
    scene = trimesh.Scene()
    for name, center in zip(names, CENTERS):
        scene.add_geometry(trimesh.creation.box(), node_name=name, geom_name=f"{name}_mesh",
                           transform=trimesh.transformations.translation_matrix(center))
    scene.export(path)
    return path


def _edit_glb(path, edit) -> None:
    """Rewrites a GLB's JSON chunk through ``edit(gltf)``, keeping its binary chunk."""
    data = path.read_bytes()
    (length,) = struct.unpack("<I", data[12:16])
    gltf = json.loads(data[20:20 + length])
    edit(gltf)
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + length:]
    path.write_bytes(b"glTF" + struct.pack("<II", 2, 20 + len(text) + len(rest))
                     + struct.pack("<I", len(text)) + b"JSON" + text + rest)


def _write_ply(path, label_property="property int part_id", labels=None):
    """Two boxes as ASCII PLY: the first of quads labelled 3, the second of triangles
    labelled 0 (or ``labels``, one string per face)."""
    quads = [list(q) for q in QUADS]
    tris = [[i + 8 for i in t] for t in trimesh.creation.box().faces.tolist()]
    labels = labels or ["3"] * len(quads) + ["0"] * len(tris)
    vertices = np.vstack([CORNERS + CENTERS[0], CORNERS + CENTERS[1]])
    header = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x",
              "property float y", "property float z", f"element face {len(quads) + len(tris)}",
              "property list uchar int vertex_indices", label_property, "end_header"]
    rows = [f"{len(f)} {' '.join(map(str, f))} {label}"
            for f, label in zip(quads + tris, labels)]
    path.write_text("\n".join(header + [" ".join(map(str, v)) for v in vertices] + rows) + "\n")
    return path


def _assert_regions_are_the_boxes(inp, prompts, boxes):
    """The regions named by ``prompts`` are exactly the cloud points on ``boxes``."""
    regions, names, _ = choose_regions(RegionRequest(names=prompts), inp, 0)
    on = _box_of(inp.cloud)
    assert (on >= 0).all()  # every cloud point lies on one of the boxes written
    for region, box in zip(regions, boxes):
        assert len(region) > 0 and np.array_equal(region, np.flatnonzero(on == box))
    return names


def test_obj_groups_and_objects_name_parts(tmp_path):
    inp = load_input(_write_obj(tmp_path / "chair.obj"))
    assert inp.part_names == ("default", "seat", "legs")  # "chair" holds no face of its own
    assert len(inp.faces) == 36 and np.bincount(inp.point_parts).sum() == len(inp.cloud)
    names = _assert_regions_are_the_boxes(inp, ("legs", "seat", "default"), (2, 1, 0))
    assert names == ["legs", "seat", "default"]
    with pytest.raises(PartNameError,
                       match=r"'wheels': no such part; the object has \['default', 'seat', "
                             r"'legs'\]"):
        choose_regions(RegionRequest(names=("wheels",)), inp, 0)


def test_glb_nodes_name_parts_with_their_transforms_applied(tmp_path):
    path = _write_glb(tmp_path / "chair.glb")
    inp = load_input(path)
    assert inp.part_names == ("seat", "backrest", "legs")
    flat = trimesh.load(path, process=False).to_geometry()
    assert np.array_equal(inp.vertices, flat.vertices) and np.array_equal(inp.faces, flat.faces)
    names = _assert_regions_are_the_boxes(inp, ("the chair's back", "seat", "legs"), (1, 0, 2))
    assert names == ["backrest", "seat", "legs"]


def test_glb_unnamed_nodes_take_mesh_names_and_primitives_their_node(tmp_path):
    path = _write_glb(tmp_path / "chair.glb")

    def edit(gltf):
        by_name = {n["name"]: n for n in gltf["nodes"]}
        seat, back, legs = (gltf["meshes"][by_name[n]["mesh"]] for n in
                            ("seat", "backrest", "legs"))
        seat["primitives"] += back["primitives"]  # the seat node's mesh: seat and back boxes
        del by_name["backrest"]["mesh"]
        del by_name["legs"]["name"]
        assert legs["name"] == "legs_mesh"

    _edit_glb(path, edit)
    inp = load_input(path)
    assert inp.part_names == ("seat", "legs_mesh")
    on = _box_of(inp.cloud)
    regions, _, _ = choose_regions(RegionRequest(names=("seat", "legs_mesh")), inp, 0)
    assert np.array_equal(regions[0], np.flatnonzero(on == 0))  # the seat node's two boxes,
    assert np.array_equal(regions[1], np.flatnonzero(on == 2))  # both at its transform
    assert not (on == 1).any()


def test_ply_face_labels_name_parts(tmp_path):
    inp = load_input(_write_ply(tmp_path / "two.ply"))
    assert inp.part_names == ("part_0", "part_3")
    assert len(inp.faces) == 24  # six quads split in two, twelve triangles
    assert _assert_regions_are_the_boxes(inp, ("part 3", "part_0"), (0, 1)) == ["part_3",
                                                                               "part_0"]
    with pytest.raises(PartNameError, match=r"the object has \['part_0', 'part_3'\]"):
        choose_regions(RegionRequest(names=("part 7",)), inp, 0)


def test_binary_ply_labels(tmp_path):
    boxes = [trimesh.creation.box().apply_translation(c) for c in CENTERS[:2]]
    mesh = trimesh.util.concatenate(boxes)
    mesh.face_attributes["label"] = np.repeat(np.array([5, 2], dtype=np.int32), 12)
    path = tmp_path / "two.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary",
                                                      include_attributes=True))
    inp = load_input(path)
    assert inp.part_names == ("part_2", "part_5")
    _assert_regions_are_the_boxes(inp, ("part_5", "part_2"), (0, 1))


@pytest.mark.parametrize(("prop", "labels", "message"), [
    ("property int segment", ["-1"] * 6 + ["0"] * 12, r"'segment' must be >= 0 .* got -1"),
    ("property float label", ["1.0"] * 6 + ["0.0"] * 12,
     r"'label' must be one integer per face \(18 faces\), got float32"),
    ("property list uchar int part", ["2 1 1"] * 18,
     r"'part' must be one integer per face \(18 faces\), got int32 values of shape \(18, 2\)"),
    ("property int part\nproperty int label", ["1 1"] * 18,
     r"face properties \['part', 'label'\] could each be part labels"),
])
def test_bad_ply_labels_are_errors(tmp_path, prop, labels, message):
    with pytest.raises(ValueError, match=message):
        load_input(_write_ply(tmp_path / "bad.ply", prop, labels))


@pytest.mark.parametrize(("line", "message"), [
    ("f 1 2", r"bad.obj:21: a face needs 3 or more vertices, got 2"),
    ("f 0 1 2", r"bad.obj:21: face corner '0' refers to no vertex \(the file has 16 vertices"),
    ("v 1 2", r"bad.obj:21: a vertex needs three coordinates, got 2"),
    ("f 1 2 17", r"bad.obj: not a readable mesh"),  # trimesh, which reads the file first
])
def test_bad_obj_faces_are_errors(tmp_path, line, message):
    path = tmp_path / "bad.obj"
    path.write_text("\n".join(["g a", *_v_lines(CENTERS[0]), "f 1 2 3", "g b",
                               *_v_lines(CENTERS[1]), "f 9 10 11", line]) + "\n")
    with pytest.raises(ValueError, match=message):
        load_input(path)


def test_a_ply_face_outside_the_vertices_is_an_error(tmp_path):
    path = _write_ply(tmp_path / "bad.ply")
    path.write_text(path.read_text().replace("\n3 8 ", "\n3 99 ", 1))
    with pytest.raises(ValueError, match=r"bad.ply: a face refers to vertex index 99 \(0-based\), "
                                         r"but the file has 16 vertices"):
        load_input(path)


def _plain_files(tmp_path) -> list:
    """Mesh files without parts: no group, a lone object name, one GLB node, one PLY label."""
    box = trimesh.creation.box()
    faces = "\n".join("f " + " ".join(str(i + 1) for i in q) for q in QUADS)
    (tmp_path / "plain.obj").write_text("\n".join(_v_lines(CENTERS[0])) + "\n" + faces + "\n")
    (tmp_path / "cube.obj").write_text("o Cube\n" + "\n".join(_v_lines(CENTERS[0])) + "\n"
                                       + faces + "\n")
    box.export(tmp_path / "one.glb")
    box.export(tmp_path / "plain.ply")
    _write_ply(tmp_path / "one.ply", labels=["4"] * 18)
    return [tmp_path / n for n in ("plain.obj", "cube.obj", "one.glb", "plain.ply", "one.ply")]


def test_meshes_without_parts_load_as_before(tmp_path):
    for path in _plain_files(tmp_path):
        inp = load_input(path, seed=3)
        assert inp.point_parts is None and inp.part_names == (), path.name
        loaded = trimesh.load(path, process=False)
        mesh = loaded.to_geometry() if isinstance(loaded, trimesh.Scene) else loaded
        cloud, _ = sample_surface(np.asarray(mesh.vertices, dtype=np.float64),
                                  np.asarray(mesh.faces), 1000, np.random.default_rng(3))
        assert np.array_equal(inp.cloud, cloud), path.name


def test_cgdf_parts_lists_a_mesh_files_parts(tmp_path, capsys):
    from cgdf.cli import main

    assert main(["parts", str(_write_obj(tmp_path / "chair.obj"))]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "chair: 3 parts (cloud points of 1000)"
    counts = {line.split()[0]: int(line.split()[1]) for line in lines[1:]}
    assert list(counts) == ["default", "seat", "legs"] and sum(counts.values()) == 1000
    assert main(["parts", str(_write_glb(tmp_path / "chair.glb"))]) == 0
    assert "backrest" in capsys.readouterr().out
    assert main(["parts", str(_plain_files(tmp_path)[1])]) == 0
    out = capsys.readouterr().out
    assert out.startswith("cube: no part labels (") and "OBJ g/o groups" in out
    assert main(["parts", str(_write_ply(tmp_path / "bad.ply", labels=["-2"] * 18))]) == 2
    assert "'part_id' must be >= 0 (a part label), got -2" in capsys.readouterr().err
