"""The evaluator at work: ranking arm sets (``--rank evaluator``), guiding the fit steps
(``--evaluator-guidance``), the labelling and training commands, and the eval table's pipeline
rows."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.evaluator import grasp_log_success, load_evaluator
from cgdf.model.checkpoint import load_model
from cgdf.objects import make_procedural
from cgdf.runlog.mcap_log import read_run
from cgdf.sampling.inputs import from_object
from cgdf.sampling.regions import random_regions
from cgdf.sampling.sampler import SamplerConfig, sample

SHORT = LangevinSchedule(steps=6, fit_steps=6)


@pytest.fixture(scope="module")
def chair():
    return from_object(make_procedural("chair", 0), seed=0)


def test_guidance_raises_the_evaluators_success_of_the_final_grasps(fitted_chair, slab_evaluator,
                                                                    chair):
    model, meta = load_model(fitted_chair)
    evaluator, _ = load_evaluator(slab_evaluator)
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(0))
    config = SamplerConfig(n_grasps=24, schedule=SHORT, seed=1)
    plain = sample(model, chair.cloud, regions, config, threshold=1e9)
    guided = sample(model, chair.cloud, regions, replace(config, evaluator_weight=3.0),
                    threshold=1e9, evaluator=evaluator)
    before = grasp_log_success(evaluator, chair.cloud, plain.object_from_grasp)
    after = grasp_log_success(evaluator, chair.cloud, guided.object_from_grasp)
    assert after.mean() > before.mean() + 0.05
    # Only the fit steps are guided: the annealed steps alone give the same grasps.
    anneal = replace(config, schedule=replace(SHORT, fit_steps=0))
    a = sample(model, chair.cloud, regions, anneal, threshold=1e9)
    b = sample(model, chair.cloud, regions, replace(anneal, evaluator_weight=3.0), threshold=1e9,
               evaluator=evaluator)
    assert np.array_equal(a.object_from_grasp, b.object_from_grasp)
    with pytest.raises(ValueError, match="needs an evaluator"):
        sample(model, chair.cloud, regions, replace(config, evaluator_weight=1.0), threshold=1e9)
    with pytest.raises(ValueError, match="evaluator_weight must be a finite number >= 0"):
        SamplerConfig(evaluator_weight=-1.0)


def test_a_region_bit_evaluator_ranks_a_cgdf_run_by_region_but_does_not_guide(fitted_chair,
                                                                               chair):
    import torch

    from cgdf.evaluator import EvaluatorConfig, GraspEvaluator, region_masks, set_log_success
    from cgdf.sampling.run import run

    torch.manual_seed(0)
    judge = GraspEvaluator(EvaluatorConfig(region_bit=True, local_points=16)).eval()
    model, _ = load_model(fitted_chair)
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(0))
    config = SamplerConfig(n_grasps=12, schedule=SHORT, seed=1)
    out = run(model, chair.cloud, regions, config, threshold=1e9, rank_by="evaluator",
              evaluator=judge)
    assert out.sets
    # Each set is scored with arm k read on region k (not on the other's flags).
    masks = region_masks(len(chair.cloud), regions)
    best = out.sets[0].object_from_grasp[None]
    assert np.isclose(out.sets[0].score, set_log_success(judge, chair.cloud, best, masks)[0])
    assert not np.isclose(out.sets[0].score,
                          set_log_success(judge, chair.cloud, best, masks[::-1])[0])
    from cgdf.sampling.reseed import Reseeding

    for steering in ({"evaluator_weight": 1.0}, {"reseed": Reseeding(at=(3,))}):
        with pytest.raises(ValueError, match="re-seeding take one that judges grasps from the"):
            sample(model, chair.cloud, regions, replace(config, **steering), threshold=1e9,
                   evaluator=judge)
    with pytest.raises(ValueError, match="an unconstrained run has none"):
        run(model, chair.cloud, [], replace(config, guidance="none"), threshold=1e9,
            rank_by="evaluator", evaluator=judge)


def test_rank_evaluator_and_guidance_through_the_command_line(fitted_chair, slab_evaluator,
                                                              chair_only, tmp_path, capsys):
    import h5py

    from cgdf.cli import main

    h5 = chair_only / "grasps" / "chair_000000.h5"
    out = tmp_path / "run.mcap"
    common = ["sample", str(h5), "--model", str(fitted_chair), "--out", str(out),
              "--n-grasps", "16", "--steps", "6", "--fit-steps", "4", "--threshold", "1e9",
              "--no-progress", "--evaluator", str(slab_evaluator)]
    assert main(common + ["--rank", "evaluator", "--evaluator-guidance", "2"]) == 0
    assert "the evaluator gives the best" in capsys.readouterr().out
    log = read_run(out)
    assert log.metadata["rank"] == "evaluator"
    assert log.metadata["sampler"]["evaluator_weight"] == 2.0
    assert log.metadata["evaluator"] == str(slab_evaluator) and log.metadata["evaluator_hash"]
    evaluator, _ = load_evaluator(slab_evaluator)
    with h5py.File(out.with_suffix(".h5")) as f:
        poses, sets = f["cgdf/samples/poses"][()], f["cgdf/set_grasps"][()]
    assert len(sets) > 1
    # The sets come best first by the evaluator: the first set's arms score at least as well
    # as the last set's.
    arm = grasp_log_success(evaluator, log.cloud, poses)
    first = sum(arm[r, g] for r, g in enumerate(sets[0]))
    last = sum(arm[r, g] for r, g in enumerate(sets[-1]))
    assert first >= last - 1.0
    # The summary keeps each region's best score by the evaluator.
    best = log.final.summary.best_success_per_region
    assert list(best) == log.region_names
    assert np.allclose(list(best.values()), np.exp(arm.max(axis=1)), rtol=1e-5)
    assert main(common + ["--overwrite", "--evaluator-guidance", "-1"]) == 2
    assert "--evaluator-guidance must be a finite number >= 0" in capsys.readouterr().err
    assert main(common[:-1] + [str(tmp_path / "none.pt"), "--overwrite", "--rank",
                               "evaluator"]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    from cgdf.evaluator import EvaluatorConfig, GraspEvaluator, save_evaluator

    vcgs_judge = save_evaluator(tmp_path / "bit.pt",
                                GraspEvaluator(EvaluatorConfig(region_bit=True, local_points=8)))
    fresh = tmp_path / "refused.mcap"
    refused = common[:-1] + [str(vcgs_judge), "--reseed", "none", "--evaluator-guidance", "1"]
    refused[refused.index("--out") + 1] = str(fresh)
    assert main(refused) == 2
    assert "re-seeding take one that judges grasps from the cloud alone" in \
        capsys.readouterr().err
    assert not list(tmp_path.glob("refused*"))  # refused before the log opened
    # It can rank, but not re-seed: the default re-seeding refuses it and says how to go on.
    ranked = refused[:refused.index("--reseed")] + ["--rank", "evaluator"]
    assert main(ranked) == 2
    assert "sample with --reseed none" in capsys.readouterr().err
    assert main(ranked + ["--reseed", "none"]) == 0


def test_a_region_the_evaluator_scores_low_everywhere_is_named_in_the_summary(tmp_path, capsys):
    from cgdf.cli.sample import print_summary
    from cgdf.runlog.records import NO_GRASP_P, RunSummary
    from cgdf.sampling.job import SampleJob

    summary = RunSummary(grasps=20, threshold=-5.0, kept=0.5, steps=120, sets=0,
                         best_success_per_region={"seat": 0.93, "bottom": NO_GRASP_P - 0.01})
    print_summary(SampleJob(out=tmp_path / "run.mcap"), summary, has_mesh=False)
    lines = [x for x in capsys.readouterr().out.splitlines() if "few or no grasps" in x]
    assert lines == ["  bottom: the evaluator expects few or no grasps here to hold (best "
                     "P(success) 0.49 < 0.5); another region may serve better"]


def test_reseeding_by_the_evaluator_raises_its_success_and_is_logged(fitted_chair,
                                                                     slab_evaluator, chair,
                                                                     chair_only, tmp_path,
                                                                     capsys):
    from cgdf.cli import main
    from cgdf.runlog.settings import run_settings
    from cgdf.sampling.reseed import Reseeding

    model, _ = load_model(fitted_chair)
    evaluator, _ = load_evaluator(slab_evaluator)
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(0))
    config = SamplerConfig(n_grasps=32, schedule=SHORT, seed=2)
    plain = sample(model, chair.cloud, regions, config, threshold=1e9)
    seeded = sample(model, chair.cloud, regions, replace(config, reseed=Reseeding(at=(5, 8))),
                    threshold=1e9, evaluator=evaluator)
    before = grasp_log_success(evaluator, chair.cloud, plain.object_from_grasp)
    after = grasp_log_success(evaluator, chair.cloud, seeded.object_from_grasp)
    assert np.median(after) > np.median(before)

    out = tmp_path / "run.mcap"
    common = ["sample", str(chair_only / "grasps" / "chair_000000.h5"), "--model",
              str(fitted_chair), "--out", str(out), "--n-grasps", "8", "--steps", "4",
              "--fit-steps", "2", "--threshold", "1e9", "--no-progress", "--evaluator",
              str(slab_evaluator)]
    assert main(common + ["--reseed", "1,3", "--reseed-keep", "0.25"]) == 0
    capsys.readouterr()
    log = read_run(out)
    # The default recall of strays comes after the annealed stage's last step (3 of 4 here).
    assert log.metadata["sampler"]["reseed"] == {"at": [1, 3], "keep": 0.25, "by": "evaluator",
                                                 "strays": [3]}
    assert log.metadata["evaluator"] == str(slab_evaluator)
    assert run_settings(log.metadata)["reseed"] == "1,3 keep 0.25 by evaluator; strays 3"
    assert main(common + ["--overwrite", "--reseed", "none", "--recall-strays", "none"]) == 0
    capsys.readouterr()
    assert run_settings(read_run(out).metadata)["reseed"] == "none"
    # By default the evaluator re-seeds after the annealed stage's last step too (3 of 4).
    assert main(common + ["--overwrite", "--recall-strays", "none"]) == 0
    capsys.readouterr()
    assert run_settings(read_run(out).metadata)["reseed"] == "3 keep 0.5 by evaluator"
    for flags, message in ((["--reseed", "1,x"], "--reseed takes comma-separated step numbers"),
                           (["--reseed", "5"], "steps must lie before the schedule's last (5)"),
                           (["--reseed", "1", "--reseed-keep", "0"], "keeps a share in (0, 1]"),
                           (["--reseed", "none", "--reseed-by", "energy"],
                            "shape the re-seeding of --reseed STEPS"),
                           (["--recall-strays", "late"], "step numbers or none or auto"),
                           (["--recall-strays", "2,5"], "before the schedule's last (5)")):
        assert main(common + ["--overwrite"] + flags) == 2
        assert message in capsys.readouterr().err


def test_label_then_train_commands_resume_and_record_their_lineage(fitted_chair, tiny_data,
                                                                   tmp_path, capsys):
    from cgdf.cli import main

    labels = tmp_path / "labels"
    args = ["evaluator", "label", "--data", str(tiny_data), "--out", str(labels), "--model",
            str(fitted_chair), "--part-grasps", "3", "--free-grasps", "6", "--no-progress"]
    assert main(args) == 0
    files = sorted((labels / "labels").glob("*.h5"))
    assert [f.stem for f in files] == ["chair_000000", "stool_000001"]
    stamps = [f.stat().st_mtime_ns for f in files]
    assert main(args) == 0  # resumed: nothing to redo
    assert [f.stat().st_mtime_ns for f in files] == stamps
    other = [a if a != "3" else "4" for a in args]  # --part-grasps 4
    assert main(other) == 2
    assert "made with other settings" in capsys.readouterr().err
    assert [f.stat().st_mtime_ns for f in files] == stamps  # nothing redone or lost
    from cgdf.train.evaluator_data import read_labels

    one = read_labels(files[0])
    # 3 per region x 2 regions and 6 free, each final + 3 snapshots + perturbed.
    assert len(one.object_from_grasp) == (6 + 6) * 5
    assert one.pairs.max() < len(one.object_from_grasp) and one.pair_closed.dtype == bool
    run = tmp_path / "run"
    train = ["evaluator", "train", "--labels", str(labels), "--val", str(labels), "--out",
             str(run), "--steps", "4", "--eval-every", "2", "--batch-objects", "2",
             "--surface-normals", "--adversarial-grasps", "2", "--local-points", "16",
             "--no-progress"]
    assert main(train) == 0
    capsys.readouterr()
    evaluator, meta = load_evaluator(run / "evaluator.pt")
    assert evaluator.config.surface_normals and evaluator.config.local_points == 16
    assert meta["command"].endswith("--local-points 16 --surface-normals")
    assert meta["train_config"]["adversarial_grasps"] == 2
    assert 0 <= meta["history"][-1]["climbed_success"] <= 1
    assert [h["step"] for h in meta["history"]] == [2, 4]
    assert "success_auc" in meta["history"][-1]
    assert meta["command"].startswith(f"cgdf evaluator train --labels {labels} --out {run}")
    assert "--steps 4 " in meta["command"] and "--lr 0.001" in meta["command"]
    assert meta["label_settings"]["split"] == "train"
    assert json.loads((run / "history.json").read_text()) == meta["history"]
    assert main(train) == 2  # an evaluator is there: not replaced without --overwrite
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["evaluator", "train", "--labels", str(tmp_path), "--out", str(tmp_path / "x"),
                 "--no-progress"]) == 2
    assert "no label files" in capsys.readouterr().err
    too_many = train[:-1] + ["--grasps-per-object", "4", "--adversarial-grasps", "5",
                             "--overwrite", "--no-progress"]
    assert main(too_many) == 2
    assert "adversarial_grasps must lie in [0, grasps_per_object = 4]" in capsys.readouterr().err


def test_guided_labels_then_a_fine_tune_on_two_label_directories(fitted_chair, tiny_data,
                                                                  slab_evaluator, tmp_path,
                                                                  capsys):
    """Labels of the guided sampler's poses (the evaluator's own false positives among them),
    and an evaluator fine-tuned from another on those and the plain labels together."""
    from cgdf.cli import main
    from cgdf.train.evaluator_config import LabelSettings
    from cgdf.train.evaluator_data import make_labels, read_labels

    common = ["--data", str(tiny_data), "--model", str(fitted_chair), "--part-grasps", "3",
              "--free-grasps", "6", "--max-objects", "1", "--no-progress"]
    plain, guided = tmp_path / "plain", tmp_path / "guided"
    assert main(["evaluator", "label", "--out", str(plain), *common]) == 0
    assert main(["evaluator", "label", "--out", str(guided), *common, "--evaluator",
                 str(slab_evaluator), "--evaluator-guidance", "1", "--reseed", "49"]) == 0
    capsys.readouterr()
    settings = json.loads((guided / "labels.json").read_text())["settings"]
    assert settings["evaluator_weight"] == 1 and settings["reseed"]["at"] == [49]
    assert len(settings["evaluator"]) == 16
    assert "evaluator_weight" not in LabelSettings().key()  # plain labels keep their old key
    a, b = (read_labels(d / "labels" / "chair_000000.h5") for d in (plain, guided))
    assert a.object_from_grasp.shape == b.object_from_grasp.shape
    assert not np.allclose(a.object_from_grasp, b.object_from_grasp)  # another sampler's poses
    assert main(["evaluator", "label", "--out", str(tmp_path / "x"), *common, "--evaluator",
                 str(slab_evaluator)]) == 2
    assert "--evaluator-guidance above 0 or --reseed" in capsys.readouterr().err
    assert main(["evaluator", "label", "--source", "dataset", "--data", str(tiny_data), "--out",
                 str(tmp_path / "x"), "--reseed", "49", "--no-progress"]) == 2
    assert "--reseed: options of --source generator" in capsys.readouterr().err
    assert main(["evaluator", "label", "--source", "dataset", "--data", str(tiny_data), "--out",
                 str(tmp_path / "x"), "--recall-strays", "auto", "--no-progress"]) == 2
    assert "--recall-strays: options of --source generator" in capsys.readouterr().err
    with pytest.raises(ValueError, match="needs an evaluator"):
        make_labels(fitted_chair, tiny_data, tmp_path / "y",
                    settings=LabelSettings(evaluator_weight=1), max_objects=1, progress=False)

    run = tmp_path / "run"
    train = ["evaluator", "train", "--labels", str(plain), str(guided), "--out", str(run),
             "--steps", "1", "--eval-every", "1", "--batch-objects", "2", "--lr", "1e-12",
             "--init", str(slab_evaluator), "--no-progress"]
    assert main(train) == 0
    tuned, meta = load_evaluator(run / "evaluator.pt")
    start, _ = load_evaluator(slab_evaluator)
    for name, value in start.state_dict().items():  # one step at a vanishing rate: the start
        assert np.allclose(tuned.state_dict()[name], value, atol=1e-6), name
    assert meta["labels"] == [str(plain), str(guided)]
    assert [s["settings"].get("evaluator_weight") for s in meta["label_settings"]] == [None, 1]
    assert meta["init"]["path"] == str(slab_evaluator) and meta["init"]["step"] == 500
    assert f"--labels {plain} {guided} " in meta["command"]
    assert main(train[:-3] + ["--out", str(tmp_path / "bit"), "--region-bit", "--init",
                              str(slab_evaluator), "--no-progress"]) == 2
    assert "without the region bit cannot start one with the region bit" in \
        capsys.readouterr().err
    assert main(train[:-3] + ["--out", str(tmp_path / "normals"), "--surface-normals", "--init",
                              str(slab_evaluator), "--no-progress"]) == 2
    assert "without surface normals cannot start one with surface normals" in \
        capsys.readouterr().err
    assert main(train[:-1] + ["--local-points", "16", "--out", str(tmp_path / "sizes"),
                              "--no-progress"]) == 2
    assert "--local-points: a fine-tune keeps the sizes of its --init" in capsys.readouterr().err


def test_the_eval_tables_pipeline_rows(fitted_chair, slab_evaluator, chair_only, tmp_path):
    from cgdf.eval.table import TableConfig, run_table

    config = TableConfig(n_grasps=8, schedule=LangevinSchedule(steps=3, fit_steps=2), workers=1)
    table = run_table([fitted_chair], chair_only, tmp_path / "t", splits=("test",),
                      config=config, progress=False, evaluator=slab_evaluator)
    (result,) = table.per_object[("model", "test")]
    for row in ("pipeline_energy", "pipeline_exact", "pipeline_evaluator"):
        assert 0.0 <= result[row]["fc_cone"] <= 1.0 and result[row]["sets"] <= 10
    md = (tmp_path / "t" / "table.md").read_text()
    assert "by the evaluator (cloud only)" in md and "on the worst object" in md
    none = run_table([fitted_chair], chair_only, tmp_path / "n", splits=("test",),
                     config=config, progress=False, evaluator=None)
    assert "pipeline_evaluator" not in none.per_object[("model", "test")][0]
