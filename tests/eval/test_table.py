"""`cgdf eval table`: the protocol on a tiny model, resuming by object, and the aggregation."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.eval.table import (RESULTS_VERSION, TableConfig, aggregate, dataset_arms_on_regions,
                             run_table)
from cgdf.sampling.reseed import Reseeding

QUICK = TableConfig(n_grasps=4, schedule=LangevinSchedule(steps=2, fit_steps=1), workers=1)


def test_the_table_runs_and_resumes_by_object(fitted_chair, chair_only, tmp_path):
    out = tmp_path / "table"
    table = run_table([fitted_chair], chair_only, out, splits=("test",), config=QUICK,
                      progress=False)
    (result,) = table.per_object[("model", "test")]
    assert result["object"] == "chair_000000"
    assert result["constrained"]["fc_pairs"] == 4 and result["unconstrained"]["gsr_pairs"] == 4
    assert result["constrained"]["regions"] == 2
    cache = out / "objects" / "model" / "test" / "chair_000000.json"
    doc = json.loads(cache.read_text())
    doc["result"]["constrained"]["tg"] = 0.123  # a value the sampler cannot produce with 8 grasps
    cache.write_text(json.dumps(doc))
    again = run_table([fitted_chair], chair_only, out, splits=("test",), config=QUICK,
                      progress=False)
    assert again.means()[("model", "test")]["constrained/tg"] == 0.123  # resumed, not rerun
    md = (out / "table.md").read_text()
    assert "| 12.3 |" in md and "91.86" in md  # ours beside the paper's TG
    # A result cached by another version of the code (here: before the version keyed them) is
    # computed again, not mixed into the table.
    key = json.loads(doc["settings"])
    assert key["results_version"] == RESULTS_VERSION
    del key["results_version"]
    cache.write_text(json.dumps({**doc, "settings": json.dumps(key, sort_keys=True)}))
    rerun = run_table([fitted_chair], chair_only, out, splits=("test",), config=QUICK,
                      progress=False)
    assert rerun.means()[("model", "test")]["constrained/tg"] == result["constrained"]["tg"]
    assert json.loads(cache.read_text())["settings"] == doc["settings"]  # rewritten, this version
    cache.write_text(json.dumps(doc))  # the 0.123 again, under this version
    other = run_table([fitted_chair], chair_only, out, splits=("test",),
                      config=replace(QUICK, seed=1), progress=False)
    assert other.means()[("model", "test")]["constrained/tg"] != 0.123  # new settings: rerun
    reseeded = run_table([fitted_chair], chair_only, out, splits=("test",),
                         config=replace(QUICK, reseed=Reseeding(at=(1,), by="energy")),
                         progress=False)
    assert reseeded.means()[("model", "test")]["constrained/tg"] != 0.123
    (arms,) = [r["dataset_arms"] for r in reseeded.per_object[("model", "test")]]
    assert len(arms) == 2 and all(a > 0 for a in arms)  # the chair's good arms reach both
    assert json.loads((out / "table.json").read_text())["models"] == {"model": "cgdf"}
    assert json.loads(json.loads(cache.read_text())["settings"])["gradient"] == "direct"
    run_table([fitted_chair], chair_only, out, splits=("test",),
              config=replace(QUICK, gradient="autograd"), progress=False)
    assert json.loads(json.loads(cache.read_text())["settings"])["gradient"] == "autograd"


def test_aggregate_averages_objects_and_counts_missing_surfaces():
    a = {"constrained": {"fc_cone": 0.2, "gsr": 0.5}, "reconstruction": {"cd": 10.0}}
    b = {"constrained": {"fc_cone": 0.4, "gsr": 1.0}, "reconstruction": {"cd": None}}
    m = aggregate([a, b])
    assert m["constrained/fc"] == pytest.approx(0.3) and m["constrained/gsr"] == 0.75
    assert m["reconstruction/cd"] == 10.0 and m["reconstruction/no_surface"] == 1
    assert m["naive/se"] is None


def test_bad_table_inputs(fitted_chair, chair_only, tmp_path, capsys):
    from cgdf.cli import main

    base = ["eval", "table", "--models", str(fitted_chair), "--data", str(chair_only),
            "--out", str(tmp_path / "t"), "--no-progress"]
    assert main(base + ["--steps", "0"]) == 2
    assert "--steps must be >= 1" in capsys.readouterr().err
    assert main(base + ["--fit-step", "0"]) == 2
    assert "--fit-step > 0" in capsys.readouterr().err
    for bad in (["-0.1"], ["0.5", "nan"], ["0.5", "0.3", "0.2"]):
        assert main(base + ["--noise-scale", *bad]) == 2
        assert "--noise-scale takes one or two finite values >= 0" in capsys.readouterr().err
    assert main(base + ["--n-grasps", "0"]) == 2
    assert "--n-grasps must be >= 1" in capsys.readouterr().err
    # The default re-seeding ranks by the evaluator: without one, the table says how to go on.
    assert main(base + ["--no-evaluator"]) == 2
    assert "add --reseed none, or --reseed-by energy" in capsys.readouterr().err
    with pytest.raises(ValueError, match="both named 'model'"):
        run_table([fitted_chair, fitted_chair], chair_only, tmp_path, config=QUICK, progress=False)
    with pytest.raises(ValueError, match="max_objects: expected at least 1"):
        run_table([fitted_chair], chair_only, tmp_path, config=QUICK, max_objects=0,
                  progress=False)
    with pytest.raises(ValueError, match="split 'test_category' has no objects"):
        run_table([fitted_chair], chair_only, tmp_path, config=QUICK, progress=False)


def test_fc_on_graspable_objects_leaves_out_regions_without_a_dataset_arm(chair_only):
    import numpy as np

    from cgdf.data.grasp_file import read_grasp_file
    from cgdf.objects.surface import sample_surface

    f = read_grasp_file(chair_only / "grasps" / "chair_000000.h5")
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 200, np.random.default_rng(0))
    away = cloud[:20] + np.array([2.0, 0.0, 0.0])  # 2 m from the chair: no grasp reaches it
    both = np.concatenate([cloud, away])
    near, far = np.arange(200), np.arange(200, 220)
    assert dataset_arms_on_regions(f, both, [near, far])[1] == 0
    assert dataset_arms_on_regions(f, both, [near, far])[0] > 0
    means = aggregate([{"constrained": {"fc_cone": 0.2}, "dataset_arms": [3, 0]},
                       {"constrained": {"fc_cone": 0.6}, "dataset_arms": [2, 5]},
                       {"constrained": {"fc_cone": 0.1}}])  # cached before it was counted
    assert means["constrained/fc_graspable"] == pytest.approx(0.6)
    assert means["graspable_objects"] == 1
    assert means["constrained/fc"] == pytest.approx(0.3)


def test_objects_whose_mesh_fails_the_sign_audit_are_left_out_of_the_means():
    def result(fc, trusted):
        sign = {"mesh_sign": {"trusted": trusted}}
        return {"unconstrained": {"fc_cone": fc, **sign}, "constrained": {"fc_cone": fc, **sign}}

    means = aggregate([result(0.2, True), result(0.9, False), result(0.4, True)])
    assert means["objects"] == 2 and means["untrusted_meshes"] == 1
    assert means["unconstrained/fc"] == pytest.approx(0.3)


def test_a_cached_result_is_reused_only_under_the_same_key(tmp_path):
    from cgdf.eval.table import _cached

    path = tmp_path / "object.json"
    result = {"constrained": {"gsr": 0.5}}
    assert _cached(path, "key") is None  # nothing cached yet
    path.write_text(json.dumps({"settings": "key", "result": result}))
    assert _cached(path, "key") == result and _cached(path, "other key") is None
    for garbled in ("{not json", json.dumps([1]), json.dumps({"settings": "key", "result": [1]})):
        path.write_text(garbled)
        assert _cached(path, "key") is None  # recomputed, not read
