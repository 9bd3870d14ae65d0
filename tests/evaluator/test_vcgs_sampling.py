"""``cgdf sample`` with a VCGS checkpoint: many draws per region, the evaluator keeps the best and
ranks the arm sets, and the run log has the CGDF sampler's layout (one step), so `cgdf eval` and
`cgdf-explore` read it beside a CGDF run."""

from __future__ import annotations

import numpy as np
import pytest

import json

from cgdf.checkpoints import VCGS_EVALUATOR
from cgdf.cli import main
from cgdf.evaluator import grasp_log_success, load_evaluator
from cgdf.model.checkpoint import model_hash
from cgdf.model.vcgs import load_vcgs
from cgdf.runlog.mcap_log import read_run
from cgdf.sampling.vcgs_run import KEEP_THRESHOLD, run_vcgs
from cgdf.train.vcgs import VcgsTrainer
from cgdf.train.vcgs_config import VcgsTrainConfig
from tests.model.conftest import VCGS_TINY, chair_regions  # noqa: F401


@pytest.fixture(scope="module")
def vcgs_chair(chair_only, chair_regions, tmp_path_factory):  # noqa: F811
    config = VcgsTrainConfig(steps=40, batch_objects=1, regions_per_object=4,
                             grasps_per_region=16, cloud_points=256, lr=3e-3, warmup_steps=5,
                             val_every=10**6, checkpoint_every=10**6, seed=1)
    out = tmp_path_factory.mktemp("vcgs_chair")
    VcgsTrainer(chair_only, out, VCGS_TINY, config, regions=chair_regions).run(progress=False)
    return out / "model.pt"


def test_the_evaluator_keeps_the_best_of_the_draws(vcgs_chair, slab_evaluator, chair_only,
                                                  monkeypatch):
    from cgdf.sampling.inputs import load_input

    model, _ = load_vcgs(vcgs_chair)
    evaluator, _ = load_evaluator(slab_evaluator)
    inp = load_input(chair_only / "grasps" / "chair_000000.h5")
    regions = [np.arange(0, 100), np.arange(500, 600)]
    one = run_vcgs(model, inp.cloud, regions, n_grasps=8, evaluator=evaluator, draws=1)
    best = run_vcgs(model, inp.cloud, regions, n_grasps=8, evaluator=evaluator, draws=6)
    assert best.result.object_from_grasp.shape == (2, 8, 4, 4) and best.result.steps == 1
    # The same first draws plus more: the kept eight score at least as well.
    assert best.result.e_full.mean() <= one.result.e_full.mean() + 1e-9
    score = -grasp_log_success(evaluator, inp.cloud, best.result.object_from_grasp)
    assert np.allclose(score, best.result.e_full, atol=1e-5)
    assert np.array_equal(best.result.kept, best.result.e_full < KEEP_THRESHOLD)
    # The summary reads the scores the keeping computed; conclude does not score them again.
    import cgdf.sampling.run as run_module

    def scored_again(*args, **kwargs):
        raise AssertionError("the kept draws were scored a second time")

    monkeypatch.setattr(run_module, "regions_log_success", scored_again)
    ranked = run_vcgs(model, inp.cloud, regions, n_grasps=8, evaluator=evaluator, draws=6,
                      rank_by="evaluator")
    assert np.array_equal(ranked.result.e_full, best.result.e_full)
    assert ranked.summary.best_success_per_region == pytest.approx(
        {f"region_{i}": float(np.exp(-row.min())) for i, row in enumerate(score)})
    with pytest.raises(ValueError, match="no unconstrained mode"):
        run_vcgs(model, inp.cloud, [], n_grasps=8, evaluator=evaluator)


def test_a_vcgs_run_through_the_command_line_reads_like_a_cgdf_run(
        vcgs_chair, fitted_chair, slab_evaluator, chair_only, tmp_path, capsys):
    h5 = str(chair_only / "grasps" / "chair_000000.h5")
    vcgs, cgdf = tmp_path / "vcgs.mcap", tmp_path / "cgdf.mcap"
    assert main(["sample", h5, "--model", str(vcgs_chair), "--out", str(vcgs), "--n-grasps", "12",
                 "--evaluator", str(slab_evaluator), "--rank", "evaluator", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "in 1 step;" in text and "the evaluator's P(success) >= 0.5" in text
    log = read_run(vcgs)
    assert log.complete and len(log.steps) == 1 and log.final.object_from_grasp.shape[:2] == (2, 12)
    assert log.metadata["arch"] == "vcgs" and log.metadata["sampler"]["method"] == "vcgs"
    assert main(["sample", h5, "--model", str(fitted_chair), "--out", str(cgdf), "--n-grasps",
                 "12", "--steps", "3", "--fit-steps", "1", "--threshold", "1e9",
                 "--no-progress"]) == 0
    capsys.readouterr()
    own = tmp_path / "own.mcap"  # without --evaluator: VCGS's own evaluator keeps the draws
    assert main(["sample", h5, "--model", str(vcgs_chair), "--out", str(own), "--n-grasps", "12",
                 "--rank", "evaluator", "--no-progress"]) == 0
    assert read_run(own).metadata["evaluator"] == str(VCGS_EVALUATOR)
    capsys.readouterr()
    assert main(["eval", str(vcgs), str(cgdf), "--metrics", "tg,se"]) == 0
    table = capsys.readouterr().out
    assert "arch=vcgs" in table and "arch=cgdf" in table
    from explorer.cli import main as explore

    assert explore(["diff", str(vcgs), str(cgdf)]) == 0
    assert "arch" in capsys.readouterr().out
    for flags in (["--evaluator-guidance", "1"], ["--recall-strays", "1"],
                  ["--reseed-by", "energy"], ["--reseed-keep", "0.25"]):
        assert main(["sample", h5, "--model", str(vcgs_chair), "--out", str(vcgs), "--overwrite",
                     *flags, "--no-progress"]) == 2
        assert "draws its grasps in one step" in capsys.readouterr().err
    assert main(["sample", h5, "--model", str(vcgs_chair), "--out", str(vcgs), "--overwrite",
                 "--unconstrained", "--no-progress"]) == 2
    assert "needs a CGDF model" in capsys.readouterr().err


def test_the_eval_table_has_a_vcgs_column(vcgs_chair, fitted_chair, slab_evaluator, chair_only,
                                          tmp_path):
    import shutil

    from cgdf.diffusion.schedule import LangevinSchedule
    from cgdf.eval.table import TableConfig, run_table

    vcgs = shutil.copy(vcgs_chair, tmp_path / "vcgs.pt")  # a label of its own beside "model"
    config = TableConfig(n_grasps=6, schedule=LangevinSchedule(steps=3, fit_steps=1), workers=1)
    table = run_table([fitted_chair, vcgs], chair_only, tmp_path / "t", splits=("test",),
                      config=config, progress=False, evaluator=slab_evaluator,
                      vcgs_evaluator=slab_evaluator)
    assert table.models == {"model": "cgdf", "vcgs": "vcgs"}
    (result,) = table.per_object[("vcgs", "test")]
    assert {"object", "constrained", "pipeline_evaluator"} <= set(result)
    assert "unconstrained" not in result and "reconstruction" not in result
    assert 0 <= result["constrained"]["tg"] <= 1 and result["constrained"]["gsr_pairs"] == 6
    means = table.means()[("vcgs", "test")]
    assert means["unconstrained/fc"] is None and means["reconstruction/no_surface"] == 0
    assert means["constrained/tg"] == result["constrained"]["tg"]
    md = (tmp_path / "t" / "table.md").read_text()
    assert "paper VCGS" in md and "76.2" in md
    assert (tmp_path / "t" / "objects" / "vcgs" / "test" / "chair_000000.json").is_file()
    alone = run_table([vcgs], chair_only, tmp_path / "v", splits=("test",), config=config,
                      progress=False, evaluator=None,
                      vcgs_evaluator=slab_evaluator)  # the table of VCGS alone
    assert alone.per_object[("vcgs", "test")] == [result]
    with pytest.raises(ValueError, match="ranks its grasps by the grasp evaluator"):
        run_table([vcgs], chair_only, tmp_path / "u", splits=("test",), config=config,
                  progress=False, vcgs_evaluator=None)
    # By default a VCGS model is judged by VCGS's own evaluator (the region bit fed), the CGDF
    # model beside it by the shared one (its results come from the cache, VCGS's are redone).
    own = run_table([fitted_chair, vcgs], chair_only, tmp_path / "t", splits=("test",),
                    config=config, progress=False, evaluator=slab_evaluator)
    assert own.per_object[("model", "test")] == table.per_object[("model", "test")]
    (mine,) = own.per_object[("vcgs", "test")]
    assert mine["constrained"] != result["constrained"]
    key = json.loads(json.loads((tmp_path / "t" / "objects" / "vcgs" / "test" /
                                 "chair_000000.json").read_text())["settings"])
    assert key["evaluator"] == model_hash(VCGS_EVALUATOR)


def test_a_region_bit_evaluator_judges_each_regions_draws_with_that_region(vcgs_chair,
                                                                            chair_only):
    import torch

    from cgdf.evaluator import EvaluatorConfig, GraspEvaluator, region_masks, set_log_success
    from cgdf.sampling.inputs import load_input
    from cgdf.sampling.run import evaluator_ranking

    torch.manual_seed(0)
    evaluator = GraspEvaluator(EvaluatorConfig(region_bit=True, local_points=16)).eval()
    model, _ = load_vcgs(vcgs_chair)
    inp = load_input(chair_only / "grasps" / "chair_000000.h5")
    regions = [np.arange(0, 300), np.arange(500, 800)]
    masks = region_masks(len(inp.cloud), regions)
    out = run_vcgs(model, inp.cloud, regions, n_grasps=8, evaluator=evaluator, draws=2,
                   rank_by="evaluator")
    poses = out.result.object_from_grasp
    for r, other in ((0, 1), (1, 0)):
        own = -grasp_log_success(evaluator, inp.cloud, poses[r], masks[r])
        assert np.allclose(out.result.e_full[r], own, atol=1e-5)
        # Read with the other region's flags, the same grasps score otherwise.
        assert not np.allclose(own, -grasp_log_success(evaluator, inp.cloud, poses[r],
                                                       masks[other]), atol=1e-4)
    # Arm sets are ranked with arm k read on region k.
    ranking = evaluator_ranking(evaluator, inp.cloud, poses, regions)
    assert np.allclose(ranking["cost"], out.result.e_full, atol=1e-5)
    sets = poses[:, :4].transpose(1, 0, 2, 3)
    scores = ranking["score_sets"](sets)
    assert np.allclose(scores, set_log_success(evaluator, inp.cloud, sets, masks))
    assert not np.allclose(scores, set_log_success(evaluator, inp.cloud, sets, masks[::-1]),
                           atol=1e-4)
    best = sets[:1]
    with pytest.raises(ValueError, match=r"region_mask: expected shape \(\d+,\) or \(2, \d+\)"):
        set_log_success(evaluator, inp.cloud, best, masks[:1])
