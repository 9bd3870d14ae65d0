"""``dataset make`` end to end on a procedural chair and a box file: files, resume, rejections,
splits, ``dataset info``, and the torch dataset on top."""

from __future__ import annotations

import json
from dataclasses import replace

import h5py
import numpy as np
import pytest
import torch
import trimesh

from cgdf import kin
from cgdf.cli import main
from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import ObjectSpec, make_dataset, object_specs, shard, write_split
from cgdf.data.torch_dataset import GraspBatch, GraspDataset, ItemConfig
from cgdf.objects import CATEGORIES
from tests.data.conftest import FAST

SMALL = ItemConfig(n_points=256, n_sdf=300, n_grasps=16, pool_points=2000, pool_sdf=3000)


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    box = trimesh.creation.box(extents=(60.0, 5.0, 4.0))  # raw units: DA² rescales it
    box.export(root / "beam.stl")
    (root / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    specs = [ObjectSpec("chair_000001", "chair", seed=11),
             ObjectSpec("beam", "external", seed=5, mesh_path=str(root / "beam.stl")),
             ObjectSpec("broken", "external", seed=6, mesh_path=str(root / "broken.obj"))]
    out = root / "out"
    results = make_dataset(out, specs, workers=2, config=FAST, holdout=("external",),
                           progress=False)
    return out, specs, results


def test_each_good_object_gets_a_file_and_the_bad_one_a_reason(dataset_dir):
    out, _, results = dataset_dir
    status = {r.name: r.status for r in results}
    assert status == {"chair_000001": "done", "beam": "done", "broken": "rejected"}
    rejected = [json.loads(line) for line in (out / "rejected.jsonl").read_text().splitlines()]
    assert rejected[0]["name"] == "broken" and "non-finite" in rejected[0]["reason"]
    assert sorted(p.name for p in (out / "grasps").glob("*")) == ["beam.h5", "chair_000001.h5"]
    assert (out / "meshes" / "chair_000001.obj").is_file()
    # Each labelled mesh records how its inside/outside was decided, and that it passed the audit.
    made = {r["name"]: r for r in json.loads((out / "make.json").read_text())["results"]}
    for name in ("chair_000001", "beam"):
        sign = read_grasp_file(out / "grasps" / f"{name}.h5").attrs["sign"]
        assert sign["trusted"] and sign["disagreements"] == 0 and sign["probes"] > 500
        assert sign["method"] == made[name]["sign_method"] in ("pseudo_normals", "mixed",
                                                                "fast_winding_number")


def test_chair_file_is_a_valid_da2_file_with_checked_grasps(dataset_dir):
    out, _, _ = dataset_dir
    f = read_grasp_file(out / "grasps" / "chair_000001.h5")
    assert len(f) == FAST.target_pairs
    assert f.mesh.category == "chair" and {"legs", "seat", "back"} <= set(f.mesh.part_names)
    mesh = f.mesh.to_kin()
    gripper = kin.Gripper.named("da2")
    poses = f.transforms.reshape(-1, 4, 4)
    assert not gripper.in_collision(mesh, poses).any()
    _, dist, _ = mesh.closest_point(f.grasp_points.reshape(-1, 3))
    assert dist.max() < 1e-9
    q = kin.da2_qualities(f.grasp_points, f.contact_normals)
    np.testing.assert_allclose(q.force_closure, f.qualities["Force_closure"], atol=1e-12)
    assert f.object_file == "chair_000001.obj"
    # The contacts' part labels are the parts of the faces they sit on.
    _, _, face = mesh.closest_point(f.grasp_points.reshape(-1, 3))
    np.testing.assert_array_equal(f.mesh.part_ids[face].reshape(-1, 4), f.contact_parts)


def test_mesh_file_keeps_its_raw_file_and_scale(dataset_dir):
    out, specs, _ = dataset_dir
    f = read_grasp_file(out / "grasps" / "beam.h5")
    assert f.object_file == specs[1].mesh_path
    assert 0.6 <= f.mesh.extents.max() <= 1.0
    np.testing.assert_allclose(f.scale, f.mesh.extents.max() / 60.0)


def test_second_run_skips_finished_objects_and_redoes_corrupt_ones(dataset_dir):
    out, specs, _ = dataset_dir
    chair = out / "grasps" / "chair_000001.h5"
    before = chair.stat().st_mtime_ns
    beam = out / "grasps" / "beam.h5"
    beam.write_bytes(b"truncated")
    results = make_dataset(out, specs[:2], workers=1, config=FAST, holdout=("external",),
                           progress=False)
    assert {r.name: r.status for r in results} == {"chair_000001": "skipped", "beam": "done"}
    assert chair.stat().st_mtime_ns == before
    assert len(read_grasp_file(beam)) > 0


def test_split_holds_every_object_once_and_holds_out_the_category(dataset_dir):
    out, _, _ = dataset_dir
    split = json.loads((out / "split.json").read_text())
    assert split["test_category"] == ["beam"]
    names = split["train"] + split["val"] + split["test"] + split["test_category"]
    assert sorted(names) == ["beam", "chair_000001"]
    again = write_split(out, holdout=("external",))
    assert again["train"] == split["train"]


def test_object_specs_cycle_categories_and_deduplicate_names(tmp_path):
    specs = object_specs(len(CATEGORIES) + 1, ["a/x.obj", "b/x.obj"], seed=0)
    assert [s.category for s in specs[: len(CATEGORIES)]] == list(CATEGORIES)
    assert specs[len(CATEGORIES)].category == CATEGORIES[0]
    names = [s.name for s in specs]
    assert len(set(names)) == len(names)
    assert object_specs(3, [], seed=0) == object_specs(3, [], seed=0)
    assert object_specs(3, [], seed=0)[0].seed != object_specs(3, [], seed=1)[0].seed


def test_torch_dataset_rotates_cloud_sdf_and_grasps_together(dataset_dir):
    out, _, _ = dataset_dir
    ds = GraspDataset(out, "all", config=SMALL, seed=1)
    item = ds[ds.names.index("chair_000001")]
    assert item.points.shape == (256, 3) and item.sdf.shape == (300,)
    assert item.grasps.shape == (16, 4, 4) and item.points.dtype == torch.float32
    f = read_grasp_file(out / "grasps" / "chair_000001.h5")
    r = item.rotation.double().numpy()
    rotated = kin.Mesh(f.mesh.vertices @ r.T, f.mesh.faces)
    # The cloud lies on the rotated surface, the SDF values hold there, and grasp centers
    # (rotated with their poses) sit where the stored ones sit after the same rotation.
    _, dist, _ = rotated.closest_point(item.points.double().numpy())
    assert dist.max() < 1e-5
    sdf = rotated.signed_distance(item.sdf_points.double().numpy())
    np.testing.assert_allclose(sdf, item.sdf.double().numpy(), atol=1e-5)
    assert (item.sdf < 0).any() and (item.sdf > 0).any()
    g = item.grasps.double().numpy()
    centers = g[:, :3, :3] @ kin.Gripper.named("da2").grasp_center + g[:, :3, 3]
    stored = (f.center.reshape(-1, 3)) @ r.T
    gap = np.linalg.norm(centers[:, None] - stored[None], axis=-1).min(axis=1)
    assert gap.max() < 1e-5


def test_torch_dataset_is_deterministic_and_caches_geometry(dataset_dir):
    out, _, _ = dataset_dir
    a = GraspDataset(out, "all", config=SMALL, seed=2)
    x = a[0]
    assert list((out / "cache").glob(f"{a.names[0]}-*.npz"))
    b = GraspDataset(out, "all", config=SMALL, seed=2)  # reads the cache
    torch.testing.assert_close(b[0].points, x.points)
    b.set_epoch(1)
    assert not torch.equal(b[0].points, x.points)
    plain = GraspDataset(out, "all", config=SMALL, seed=2, augment=False)[0]
    torch.testing.assert_close(plain.rotation, torch.eye(3))
    loader = torch.utils.data.DataLoader(a, batch_size=2, collate_fn=GraspBatch.stack)
    batch = next(iter(loader))
    assert batch.grasps.shape == (2, 16, 4, 4) and batch.negatives is None


def test_a_damaged_cache_entry_is_recomputed_and_replaced(dataset_dir):
    out, _, _ = dataset_dir
    fresh = GraspDataset(out, "all", config=SMALL, seed=11, cache=False)[0]
    warm = GraspDataset(out, "all", config=SMALL, seed=11)
    warm[0]
    entry = warm._cache_path(out / "grasps" / f"{warm.names[0]}.h5")
    entry.write_bytes(entry.read_bytes()[:100])  # a cut-off copy
    again = GraspDataset(out, "all", config=SMALL, seed=11)[0]
    torch.testing.assert_close(again.points, fresh.points)
    assert entry.stat().st_size > 100  # written anew


def _load_with_the_rename_held(root, barrier) -> None:
    """Loads object 0 with a cold cache, holding its final rename until the other process has
    written its cache file too (the torchrun race: every rank fills the same cache at once)."""
    import os

    rename = os.replace

    def held(src, dst):
        barrier.wait(timeout=120)
        rename(src, dst)

    os.replace = held  # this child process only
    GraspDataset(root, "all", config=SMALL, seed=9)[0]  # seed 9: a key no other test uses


def test_two_processes_can_fill_the_same_cache_at_once(dataset_dir):
    import multiprocessing

    out, _, _ = dataset_dir
    spawn = multiprocessing.get_context("spawn")
    barrier = spawn.Barrier(2)
    children = [spawn.Process(target=_load_with_the_rename_held, args=(out, barrier))
                for _ in range(2)]
    for child in children:
        child.start()
    for child in children:
        child.join(timeout=300)
    assert [child.exitcode for child in children] == [0, 0]
    name = GraspDataset(out, "all", config=SMALL).names[0]
    assert len(list((out / "cache").glob(f"{name}-*.npz"))) >= 1
    assert not list((out / "cache").glob("*.part.npz"))  # no temporary file left behind
    cached = GraspDataset(out, "all", config=SMALL, seed=9)
    torch.testing.assert_close(cached[0].points, GraspDataset(
        out, "all", config=SMALL, seed=9, cache=False)[0].points)


def test_hard_negatives_are_near_misses_rotated_with_the_item(dataset_dir):
    from cgdf.grasp import check_grasps

    out, _, _ = dataset_dir
    ds = GraspDataset(out, "all", config=replace(SMALL, n_negatives=12, pool_negatives=300),
                      seed=3, augment=False)
    index = ds.names.index("chair_000001")
    pools = ds.pools(index)
    f = read_grasp_file(out / "grasps" / "chair_000001.h5")
    mesh = f.mesh.to_kin()
    assert pools.negatives.shape == (300, 4, 4)
    assert not check_grasps(mesh, pools.negatives).success.any()
    assert check_grasps(mesh, pools.grasps).success.mean() > 0.9
    center = kin.Gripper.named("da2").grasp_center
    near = pools.negatives[:, :3, :3] @ center + pools.negatives[:, :3, 3]
    good = pools.grasps[:, :3, :3] @ center + pools.grasps[:, :3, 3]
    assert np.linalg.norm(near[:, None] - good[None], axis=-1).min(axis=1).max() < 0.1
    item = GraspDataset(out, "all", config=replace(SMALL, n_negatives=12, pool_negatives=300),
                        seed=3)[index]
    r = item.rotation.double().numpy()
    rotated = kin.Mesh(f.mesh.vertices @ r.T, f.mesh.faces)
    assert item.negatives.shape == (12, 4, 4)
    assert not check_grasps(rotated, item.negatives.double().numpy()).success.any()


def test_torch_dataset_errors_name_the_problem(dataset_dir, tmp_path):
    out, _, _ = dataset_dir
    with pytest.raises(FileNotFoundError, match="split"):
        GraspDataset(tmp_path, "train")
    with pytest.raises(ValueError, match="unknown split 'nope'"):
        GraspDataset(out, "nope")
    strict = GraspDataset(out, "all", config=replace(SMALL, min_quality=2.0), cache=False)
    with pytest.raises(ValueError, match="no grasp pair reaches quality 2.0"):
        strict[0]


def test_cli_info_prints_counts_and_histograms(dataset_dir, capsys):
    out, _, _ = dataset_dir
    path = out / "grasps" / "chair_000001.h5"
    assert main(["dataset", "info", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["pairs"] == FAST.target_pairs and doc["format"] == "cgdf"
    assert sum(doc["qualities"]["Force_closure"]["histogram"]) == FAST.target_pairs
    assert doc["object"]["category"] == "chair"
    assert set(doc["contacts_per_part"]) <= set(doc["object"]["parts"])
    assert main(["dataset", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "Force_closure" in text and "friction-cone" in text
    assert doc["mesh_sign"]["trusted"] and "audit passed" in text
    assert main(["dataset", "info", str(out / "nope.h5")]) == 2
    assert "no such grasp file" in capsys.readouterr().err


def test_cli_make_labels_and_reports(tmp_path, capsys):
    box = trimesh.creation.box(extents=(0.5, 0.06, 0.05))
    box.export(tmp_path / "bar.stl")
    code = main(["dataset", "make", "--out", str(tmp_path / "ds"), "--meshes",
                 str(tmp_path / "*.stl"), "--pairs", "30", "--no-progress", "--seed", "1"])
    assert code == 0
    assert "1 labelled, 0 already done, 0 rejected" in capsys.readouterr().out
    with h5py.File(tmp_path / "ds" / "grasps" / "bar.h5") as f:
        assert f["grasps/transforms"].shape == (30, 2, 4, 4)
    assert main(["dataset", "make", "--out", str(tmp_path / "ds2"),
                 "--meshes", "/nonexistent/*.obj"]) == 2
    assert "matches no file" in capsys.readouterr().err


def test_shards_partition_the_objects():
    specs = object_specs(7, [], seed=0)
    parts = [shard(specs, i, 3) for i in range(3)]
    assert sorted(s.name for p in parts for s in p) == sorted(s.name for s in specs)
    assert shard(specs, 0, 1) == specs
    with pytest.raises(ValueError, match="shard"):
        shard(specs, 3, 3)


def test_same_seed_makes_the_same_files(tmp_path):
    box = trimesh.creation.box(extents=(0.5, 0.06, 0.05))
    box.export(tmp_path / "bar.stl")
    arrays = []
    for run in ("a", "b", "c"):
        seed = 1 if run != "c" else 2
        specs = object_specs(0, [str(tmp_path / "bar.stl")], seed=seed)
        make_dataset(tmp_path / run, specs, config=FAST, seed=seed, progress=False)
        arrays.append(read_grasp_file(tmp_path / run / "grasps" / "bar.h5").transforms)
    np.testing.assert_array_equal(arrays[0], arrays[1])
    assert not np.array_equal(arrays[0], arrays[2])


def test_cli_shards_then_split_cover_every_object(tmp_path, capsys):
    for k in range(3):
        box = trimesh.creation.box(extents=(0.4 + 0.05 * k, 0.06, 0.05))
        box.export(tmp_path / f"bar{k}.stl")
    out = tmp_path / "ds"
    for i in range(2):
        assert main(["dataset", "make", "--out", str(out), "--meshes", str(tmp_path / "*.stl"),
                     "--pairs", "15", "--shard", f"{i}/2", "--no-progress"]) == 0
    assert sorted(p.stem for p in (out / "grasps").glob("*.h5")) == ["bar0", "bar1", "bar2"]
    assert main(["dataset", "split", str(out), "--holdout", "external"]) == 0
    assert "test_category 3" in capsys.readouterr().out
    assert main(["dataset", "make", "--out", str(out), "--meshes", str(tmp_path / "*.stl"),
                 "--shard", "2/2"]) == 2
    assert "shard" in capsys.readouterr().err
