"""The grasp evaluator: it learns the exact checks' verdicts from the cloud alone, its checkpoints
read back or fail clearly, and its scores are what the ranking and the guidance use."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cgdf import kin
from cgdf.evaluator import (EvaluatorConfig, GraspEvaluator, grasp_log_success, load_evaluator,
                            save_evaluator, set_log_success)
from cgdf.grasp import check_grasps
from cgdf.model.checkpoint import CheckpointError
from cgdf.objects.surface import sample_surface
from cgdf.train.evaluator import auc
from tests.evaluator.conftest import slab_grasps


def test_after_a_short_fit_good_grasps_outscore_colliding_slipping_and_floating_ones(
        slab, slab_evaluator):
    evaluator, meta = load_evaluator(slab_evaluator)
    rng = np.random.default_rng(7)  # grasps and a cloud the fit never saw
    poses = slab_grasps(rng, 400)
    cloud, _ = sample_surface(np.asarray(slab.vertices), np.asarray(slab.faces), 1000, rng)
    check = check_grasps(kin.Mesh.from_trimesh(slab), poses)
    score = grasp_log_success(evaluator, cloud, poses)
    assert score.shape == (400,) and np.all(score <= 0)
    classes = {"colliding": check.collision, "no contact": ~check.contacts,
               "slipping": check.contacts & ~check.antipodal & ~check.collision}
    good = score[check.success]
    for name, mask in classes.items():
        assert mask.sum() >= 20, name
        assert np.median(good) > np.median(score[mask]), name
        both = mask | check.success
        assert auc(score[both], check.success[both]) > 0.85, name
    assert auc(score, check.success) > 0.9
    assert meta["history"][-1]["success_auc"] > 0.9  # its own validation agrees


def test_set_scores_add_the_arms_and_their_closure(slab, slab_evaluator):
    evaluator, _ = load_evaluator(slab_evaluator)
    rng = np.random.default_rng(3)
    poses = slab_grasps(rng, 8)
    cloud, _ = sample_surface(np.asarray(slab.vertices), np.asarray(slab.faces), 500, rng)
    sets = np.stack([poses[:4], poses[4:]], axis=1)
    scores = set_log_success(evaluator, cloud, sets)
    arms = grasp_log_success(evaluator, cloud, sets)
    assert scores.shape == (4,)
    assert np.all(scores <= arms.sum(axis=1) + 1e-6)  # the closure term is a log-probability
    three = set_log_success(evaluator, cloud, np.stack([poses[:2], poses[2:4], poses[4:6]], 1))
    assert three.shape == (2,)  # one head for any number of arms
    with pytest.raises(ValueError, match=r"sets: expected shape \(S, K, 4, 4\)"):
        set_log_success(evaluator, cloud, poses)
    with pytest.raises(ValueError, match=r"cloud: expected shape \(N, 3\)"):
        grasp_log_success(evaluator, np.zeros((0, 3)), poses)


def test_scores_are_differentiable_in_the_poses():
    evaluator = GraspEvaluator()
    cloud = torch.rand(1, 200, 3) * 0.2
    poses = torch.eye(4).repeat(1, 5, 1, 1)
    poses[..., :3, 3] = torch.rand(1, 5, 3) * 0.2
    poses.requires_grad_(True)
    logits = evaluator.grasp_logits(evaluator.embed(cloud, poses))
    (grad,) = torch.autograd.grad(logits.sum(), poses)
    assert torch.isfinite(grad).all() and grad[..., :3, 3].abs().sum() > 0


def test_the_region_bit_is_required_where_the_evaluator_reads_it():
    evaluator = GraspEvaluator(EvaluatorConfig(region_bit=True))
    cloud = np.random.default_rng(0).random((100, 3)) * 0.2
    poses = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match="pass region_mask"):
        grasp_log_success(evaluator, cloud, poses)
    inside = grasp_log_success(evaluator, cloud, poses, region_mask=np.ones(100, bool))
    outside = grasp_log_success(evaluator, cloud, poses, region_mask=np.zeros(100, bool))
    assert not np.allclose(inside, outside)


def test_checkpoints_read_back_and_bad_ones_are_refused(tmp_path, slab_evaluator, fitted_chair):
    evaluator = GraspEvaluator(EvaluatorConfig(local_points=16))
    path = save_evaluator(tmp_path / "e.pt", evaluator, extra={"note": "x"})
    back, meta = load_evaluator(path)
    assert back.config == evaluator.config and meta["note"] == "x"
    for a, b in zip(evaluator.state_dict().values(), back.state_dict().values()):
        assert torch.equal(a, b)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_evaluator(tmp_path / "missing.pt")
    with pytest.raises(CheckpointError, match="not a grasp evaluator checkpoint"):
        load_evaluator(fitted_chair)
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_evaluator(damaged)
    with pytest.raises(ValueError, match="local_points must be >= 1"):
        EvaluatorConfig(local_points=0)
    with pytest.raises(ValueError, match="unknown gripper"):
        EvaluatorConfig(gripper="claw")
