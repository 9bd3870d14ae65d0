"""``cgdf dataset regions``: region files hold exactly the on-region good grasps of each region,
read back, resume, and refuse bad input and runs made otherwise."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import h5py
import numpy as np
import pytest

from cgdf.cli import main
from cgdf.data.grasp_file import read_grasp_file
from cgdf.grasp import grasp_centers
from cgdf.train.region_data import RegionSettings, make_regions
from cgdf.train.region_file import (ObjectRegions, RegionFileError, read_region_file,
                                    write_region_file)
from tests.model.conftest import REGIONS_FAST

SETTINGS = RegionSettings(**REGIONS_FAST)


def test_each_region_holds_exactly_the_good_arms_centred_on_it(tiny_data, tiny_regions):
    for name in ("chair_000000", "stool_000001"):
        regions = read_region_file(tiny_regions / f"{name}.h5")
        f = read_grasp_file(tiny_data / "grasps" / f"{name}.h5")
        assert regions.name == name and regions.cloud.shape == (SETTINGS.points, 3)
        assert len(regions) + regions.dropped == SETTINGS.per_object and len(regions) > 0
        good = np.repeat(f.cgdf_quality() >= SETTINGS.min_quality, 2)
        arms = f.transforms.reshape(-1, 4, 4)
        centers = grasp_centers(arms)
        # Brute force: every arm's distance to every point of the region.
        for points, grasps, radius, seed in zip(regions.points, regions.grasps, regions.radii,
                                                regions.seeds):
            near = np.linalg.norm(centers[:, None] - regions.cloud[points][None], axis=-1)
            on = good & (near.min(axis=1) <= SETTINGS.distance)
            listed = np.zeros(len(arms), dtype=bool)
            listed[grasps] = True
            assert not (listed & ~on).any()  # every listed arm is a good one on the region
            # and every good pose on the region is listed once (duplicates of a pose are not)
            unique_on = {tuple(np.round(arms[i].ravel(), 9)) for i in np.flatnonzero(on)}
            assert len(grasps) == len(unique_on)
            to_seed = np.linalg.norm(regions.cloud - regions.cloud[seed], axis=1)
            if np.isnan(radius):
                assert len(points) == SETTINGS.knn
                assert to_seed[points].max() <= np.sort(to_seed)[SETTINGS.knn - 1] + 1e-12
            else:
                assert set(points) == set(np.flatnonzero(to_seed <= radius)) | {seed}
    kinds = np.concatenate([read_region_file(p).radii for p in tiny_regions.glob("*.h5")])
    assert np.isnan(kinds).any() and (~np.isnan(kinds)).any()  # both kinds drawn


def test_reruns_skip_finished_objects_and_redo_damaged_ones(tiny_data, tmp_path):
    out = tmp_path / "regions"
    first = make_regions(tiny_data, out, settings=SETTINGS, progress=False)
    assert [r.status for r in first] == ["done", "done"]
    again = make_regions(tiny_data, out, settings=SETTINGS, progress=False)
    assert [r.status for r in again] == ["skipped", "skipped"]
    before = read_region_file(out / "chair_000000.h5")
    (out / "stool_000001.h5").write_bytes(b"cut short")
    redo = make_regions(tiny_data, out, settings=SETTINGS, progress=False)
    assert {r.name: r.status for r in redo} == {"chair_000000": "skipped", "stool_000001": "done"}
    after = read_region_file(out / "chair_000000.h5")
    assert all(np.array_equal(a, b) for a, b in zip(before.points, after.points))
    doc = json.loads((out / "regions.json").read_text())
    assert doc["finished"] and doc["settings"] == SETTINGS.to_dict()
    assert not list(out.glob("*.part"))


def test_other_settings_and_changed_dataset_files_are_refused(tiny_data, tmp_path):
    out = tmp_path / "regions"
    make_regions(tiny_data, out, settings=SETTINGS, progress=False)
    with pytest.raises(ValueError, match=r"--knn 30 -> 40.*--overwrite"):
        make_regions(tiny_data, out, settings=replace(SETTINGS, knn=40), progress=False)
    redone = make_regions(tiny_data, out, settings=replace(SETTINGS, knn=40), progress=False,
                          overwrite=True)
    assert [r.status for r in redone] == ["done", "done"]
    assert read_region_file(out / "chair_000000.h5").settings["knn"] == 40
    # A dataset whose file changes after its regions were made.
    data = tmp_path / "data"
    shutil.copytree(tiny_data, data, ignore=shutil.ignore_patterns("cache"))
    make_regions(data, settings=SETTINGS, progress=False)
    with h5py.File(data / "grasps" / "stool_000001.h5", "r+") as f:
        f["grasps/qualities/Dexterity"][0] = 1 - f["grasps/qualities/Dexterity"][0]
    with pytest.raises(ValueError, match="stool_000001.*its dataset file changed"):
        make_regions(data, settings=SETTINGS, progress=False)


def test_bad_input_is_refused_clearly(tiny_data, tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="not a dataset directory"):
        make_regions(tmp_path / "missing", progress=False)
    (tmp_path / "empty" / "grasps").mkdir(parents=True)
    with pytest.raises(ValueError, match="no grasp files"):
        make_regions(tmp_path / "empty", progress=False)
    for bad, message in ((dict(knn=0), "knn must be positive"),
                         (dict(knn=400), r"knn \(400\) exceeds the cloud's points \(300\)"),
                         (dict(distance=-0.01), "distance must be positive"),
                         (dict(radius_share=1.5), "radius_share is a share")):
        with pytest.raises(ValueError, match=message):
            replace(SETTINGS, **bad)
    assert main(["dataset", "regions", str(tmp_path / "missing")]) == 2
    assert "not a dataset directory" in capsys.readouterr().err
    assert main(["dataset", "regions", str(tiny_data), "--out", str(tmp_path / "r"),
                 "--knn", "0"]) == 2
    assert "knn must be positive" in capsys.readouterr().err


def test_a_file_with_an_empty_region_does_not_read(tmp_path):
    cloud = np.zeros((4, 3))
    regions = ObjectRegions("thing", cloud, [np.array([0, 1]), np.array([], dtype=np.int64)],
                            [np.array([3]), np.array([5])], np.array([0, 2]),
                            np.array([np.nan, 0.1]))
    write_region_file(tmp_path / "thing.h5", regions)
    with pytest.raises(RegionFileError, match="region 1 is empty"):
        read_region_file(tmp_path / "thing.h5")
    regions.points[1] = np.array([7])
    write_region_file(tmp_path / "thing.h5", regions)
    with pytest.raises(RegionFileError, match="region 1 has an index off the cloud's 4 points"):
        read_region_file(tmp_path / "thing.h5")
    (tmp_path / "other.h5").write_bytes(b"no")
    with pytest.raises(RegionFileError, match="not a readable h5 file"):
        read_region_file(tmp_path / "other.h5")
    with pytest.raises(RegionFileError, match="no such region file"):
        read_region_file(tmp_path / "none.h5")


def test_the_command_writes_files_that_read_back(tiny_data, tmp_path, capsys):
    out = tmp_path / "regions"
    argv = ["dataset", "regions", str(tiny_data), "--out", str(out), "--points", "300",
            "--per-object", "12", "--knn", "30", "--seed", "4", "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"{out}: 2 objects done" in printed and "0 rejected" in printed
    files = sorted(out.glob("*.h5"))
    assert [p.stem for p in files] == ["chair_000000", "stool_000001"]
    regions = read_region_file(files[0])
    assert regions.settings == {**SETTINGS.to_dict(), "seed": 4}
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "0 objects done" in printed and "2 already done" in printed
