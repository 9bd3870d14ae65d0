"""Mesh files: DA² normalisation, repairs, rejections with reasons, and the pybullet corpus."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cgdf.objects import MeshRejected, area_weighted_centroid
from cgdf.objects.external import (
    PYBULLET_NAMED,
    SIZE_RANGE,
    draw_scale,
    load_mesh_file,
    pybullet_corpus,
    split_slivers,
)


def _export(tmp_path, mesh, name="m.stl"):
    path = tmp_path / name
    mesh.export(path)
    return path


def test_da2_normalisation_centers_at_the_surface_centroid_and_scales(tmp_path):
    raw = trimesh.creation.box(extents=(30.0, 10.0, 5.0))
    raw.apply_translation((3.0, -4.0, 8.0))
    obj = load_mesh_file(_export(tmp_path, raw), seed=1)
    assert SIZE_RANGE[0] <= obj.extents.max() <= SIZE_RANGE[1]
    np.testing.assert_allclose(obj.scale, obj.extents.max() / 30.0)
    np.testing.assert_allclose(area_weighted_centroid(obj.vertices, obj.faces), 0, atol=1e-12)
    np.testing.assert_allclose(obj.centroid, [3.0, -4.0, 8.0], atol=1e-12)
    np.testing.assert_allclose(np.sort(obj.to_file_frame(obj.vertices), axis=0),
                               np.sort(raw.vertices, axis=0), atol=1e-9)
    poses = np.tile(np.eye(4), (2, 1, 1))
    assert np.allclose(obj.poses_to_file_frame(poses)[:, :3, 3], obj.centroid)
    assert obj.to_kin().is_watertight and obj.source.endswith("m.stl")


def test_scale_rules():
    rng = np.random.default_rng(0)
    assert draw_scale(0.8, "da2", rng) == 1.0  # DA² keeps objects up to 1 unit as they are
    assert 0.6 / 30 <= draw_scale(30.0, "da2", rng) <= 1.0 / 30
    assert 0.6 / 0.2 <= draw_scale(0.2, "fit", rng) <= 1.0 / 0.2
    assert draw_scale(30.0, "none", rng) == 1.0
    with pytest.raises(ValueError, match="scale rule"):
        draw_scale(1.0, "metric", rng)


def test_overlapping_pieces_become_one_solid(tmp_path):
    a = trimesh.creation.box(extents=(0.5, 0.05, 0.05))
    b = trimesh.creation.box(extents=(0.05, 0.5, 0.05))
    both = trimesh.util.concatenate([a, b])  # two closed boxes crossing each other
    obj = load_mesh_file(_export(tmp_path, both), scale_rule="none")
    k = obj.to_kin()
    assert k.is_watertight
    assert len(trimesh.Trimesh(obj.vertices, obj.faces).split()) == 1
    union_area = trimesh.Trimesh(obj.vertices, obj.faces).area
    assert union_area < a.area + b.area - 0.004  # the crossing faces are gone


def test_slivers_are_split_without_opening_the_surface():
    box = trimesh.creation.box(extents=(0.4, 0.2, 0.1))
    v = np.asarray(box.vertices)
    f = np.asarray(box.faces)
    # Put a vertex on the middle of an edge and add the zero-area face (a, c, b) there.
    a, b = f[0][0], f[0][1]
    c = len(v)
    v = np.vstack([v, 0.5 * (v[a] + v[b])])
    other = next(i for i, face in enumerate(f)
                 if i != 0 and {a, b} <= set(face.tolist()))
    f = f.tolist()
    x = next(w for w in f[0] if w not in (a, b))
    f[0] = [a, c, x]
    f.append([c, b, x])
    d = next(w for w in f[other] if w not in (a, b))
    f[other] = [b, a, d]  # other face keeps the long edge; a sliver (a, b, c) closes the gap
    f.append([a, b, c])
    fixed = split_slivers(v, np.array(f))
    from cgdf import kin

    assert not kin.Mesh(v, np.array(f)).is_watertight  # the sliver gets dropped: open
    k = kin.Mesh(v, fixed)
    assert k.is_watertight and k.dropped_faces == 0


def test_big_meshes_are_simplified(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.4)  # 5120 faces
    obj = load_mesh_file(_export(tmp_path, sphere), scale_rule="none", max_faces=1500)
    assert len(obj.faces) <= 1500
    assert obj.to_kin().is_watertight
    np.testing.assert_allclose(obj.extents.max(), 0.8, rtol=0.02)


@pytest.mark.parametrize(
    "content,reason",
    [
        ("", "cannot read mesh|no triangles"),
        ("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "non-finite"),
        ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "degenerate"),
        ("this is not a mesh\n", "cannot read mesh|no triangles"),
    ],
)
def test_bad_files_are_rejected_with_the_reason(tmp_path, content, reason):
    path = tmp_path / "bad.obj"
    path.write_text(content)
    with pytest.raises(MeshRejected, match=reason) as info:
        load_mesh_file(path)
    assert str(path) in str(info.value)


def test_an_open_surface_is_rejected(tmp_path):
    tube = trimesh.creation.cylinder(radius=0.05, height=0.5, sections=24)
    keep = np.abs(tube.face_normals[:, 2]) < 0.5  # drop both caps: a tube open at the ends
    open_tube = trimesh.Trimesh(tube.vertices, tube.faces[keep])
    with pytest.raises(MeshRejected, match="not watertight after repair"):
        load_mesh_file(_export(tmp_path, open_tube))
    with pytest.raises(FileNotFoundError):
        load_mesh_file(tmp_path / "nope.obj")


def test_pybullet_corpus_loads_from_the_installed_wheel():
    paths = pybullet_corpus(random_urdfs=3)
    assert len(paths) == len(PYBULLET_NAMED) + 3
    assert all(p.is_file() for p in paths)
    loaded = [load_mesh_file(p, scale_rule="fit", seed=0)
              for p in paths if "random_urdfs" in str(p)]
    for obj in loaded:
        assert SIZE_RANGE[0] <= obj.extents.max() <= SIZE_RANGE[1]
        np.testing.assert_allclose(area_weighted_centroid(obj.vertices, obj.faces), 0, atol=1e-9)


def test_a_mesh_file_in_another_text_encoding_reads(tmp_path):
    # One Latin-1 byte in a comment: trimesh falls back to detecting the encoding.
    box = trimesh.creation.box(extents=(0.3, 0.2, 0.1))
    text = box.export(file_type="obj")
    path = tmp_path / "latin1.obj"
    path.write_bytes(b"# caf\xe9 table\n" + text.encode())
    obj = load_mesh_file(path, seed=0)
    assert len(obj.faces) == 12 and obj.to_kin().is_watertight
    from cgdf.sampling.inputs import load_input

    assert load_input(path).has_mesh


def test_a_point_cloud_file_that_is_not_a_numeric_array_is_refused_by_name(tmp_path):
    from cgdf.sampling.inputs import load_input

    cases = {"objects.npy": "holds Python objects, not a numeric array",
             "text.npy": r"not a .npy file \(no NumPy header\)",
             "archive.npy": r"not a .npy file \(no NumPy header\)",
             "empty.npy": r"not a .npy file \(no NumPy header\)",
             "words.npy": "holds <U1 values, not point coordinates",
             "cut.npy": r"not a readable .npy array \("}
    np.save(tmp_path / "objects.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "text.npy").write_text("0.1 0.2 0.3\n")
    np.savez(tmp_path / "archive.npz", points=np.zeros((10, 3)))
    (tmp_path / "archive.npz").rename(tmp_path / "archive.npy")
    (tmp_path / "empty.npy").write_bytes(b"")
    np.save(tmp_path / "words.npy", np.array(["a", "b", "c"]))
    np.save(tmp_path / "cut.npy", np.zeros((500, 3)))
    (tmp_path / "cut.npy").write_bytes((tmp_path / "cut.npy").read_bytes()[:100])
    for name, message in cases.items():
        with pytest.raises(ValueError, match=f"{name}: {message}"):
            load_input(tmp_path / name)
