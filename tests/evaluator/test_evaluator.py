"""The grasp evaluator: it learns the exact checks' verdicts from the cloud alone, its checkpoints
read back or fail clearly, and its scores are what the ranking and the guidance use."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cgdf import kin
from cgdf.evaluator import (EvaluatorConfig, GraspEvaluator, grasp_log_success, load_evaluator,
                            save_evaluator, set_log_success)
from cgdf.diffusion.lie import random_rotations
from cgdf.evaluator.network import cloud_normals
from cgdf.grasp import check_grasps
from cgdf.model.checkpoint import CheckpointError
from cgdf.objects.surface import sample_surface
from cgdf.train.evaluator import auc
from tests.evaluator.conftest import SLAB, slab_grasps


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


def test_each_grasp_reads_the_cloud_points_nearest_its_axis_segment():
    """The matmul form of the distance to the gripper's axis segment picks the same points as
    the distance computed in each gripper's frame in float64, also for a cloud far from the
    origin."""
    net = GraspEvaluator(EvaluatorConfig(local_points=16))
    g = torch.Generator().manual_seed(0)
    for shift in (0.0, 2.0):
        cloud = shift + 0.3 * torch.rand(2, 400, 3, generator=g)
        centers = cloud[:, :50] + 0.03 * torch.randn(2, 50, 3, generator=g)
        rot = random_rotations((2, 50), g)
        local = torch.einsum("bgnj,bgjl->bgnl",
                             (cloud[:, None] - centers[:, :, None]).double(), rot.double())
        on_axis = local[..., 1].clamp(*net.axis)
        distance = (local - torch.stack([0 * on_axis, on_axis, 0 * on_axis], -1)).norm(dim=-1)
        expected = distance.topk(16, dim=-1, largest=False).indices.sort(-1).values
        got = net._nearest_to_axis(cloud, rot, centers, 16).sort(-1).values
        assert torch.equal(got, expected)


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


def test_cloud_normals_are_the_faces_normals_of_a_box(slab):
    cloud, face = sample_surface(np.asarray(slab.vertices), np.asarray(slab.faces), 1000,
                                 np.random.default_rng(0))
    normals = cloud_normals(torch.as_tensor(cloud, dtype=torch.float32)[None])[0].numpy()
    assert normals.shape == (1000, 3) and np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-5)
    agree = np.abs((normals * slab.face_normals[face]).sum(axis=1))
    big = np.abs(cloud[:, 2]) > SLAB[2] / 2 - 1e-6  # the two large faces, away from an edge
    inner = big & (np.abs(cloud[:, :2]) < np.array(SLAB[:2]) / 2 - 0.03).all(axis=1)
    assert inner.sum() > 300 and np.median(agree[inner]) > 0.99


def test_a_normals_evaluator_reads_lines_not_signs_and_stays_differentiable(slab):
    evaluator = GraspEvaluator(EvaluatorConfig(surface_normals=True))
    assert GraspEvaluator().normals_of(torch.zeros(1, 5, 3)) is None
    cloud, _ = sample_surface(np.asarray(slab.vertices), np.asarray(slab.faces), 500,
                              np.random.default_rng(1))
    c = torch.as_tensor(cloud, dtype=torch.float32)[None]
    poses = torch.as_tensor(slab_grasps(np.random.default_rng(2), 8), dtype=torch.float32)[None]
    normals = evaluator.normals_of(c)
    features = evaluator.local_features(c, poses, normals=normals)
    assert features.shape == (1, 8, 48, 8)
    offset, n = features[..., :3], features[..., 4:7]
    assert torch.all((offset * n).sum(dim=-1) <= 1e-6)  # each normal faces the grasp center
    flipped = evaluator.embed(c, poses, normals=-normals)
    assert torch.allclose(evaluator.embed(c, poses, normals=normals), flipped, atol=1e-6)
    assert torch.allclose(evaluator.embed(c, poses), flipped, atol=1e-6)  # computed if not given
    assert not torch.allclose(evaluator.embed(c, poses, normals=torch.roll(normals, 1, 1)),
                              flipped)
    poses.requires_grad_(True)
    logits = evaluator.grasp_logits(evaluator.embed(c, poses, normals=normals))
    (grad,) = torch.autograd.grad(logits.sum(), poses)
    assert torch.isfinite(grad).all() and grad[..., :3, :3].abs().sum() > 0
    with pytest.raises(ValueError, match="normals: expected the cloud's shape"):
        evaluator.embed(c, poses, normals=normals[:, :10])
    with pytest.raises(ValueError, match="normal_neighbours must be >= 3"):
        EvaluatorConfig(normal_neighbours=2)
    assert EvaluatorConfig.from_dict({"gripper": "da2", "local_points": 48}).surface_normals \
        is False  # checkpoints written before the field read as before


def test_climbing_raises_the_evaluators_score_and_exact_labels_undo_the_batch_turn(
        slab, slab_evaluator):
    from cgdf.grasp import random_rotations
    from cgdf.train.adversarial import climb, exact_labels

    evaluator, _ = load_evaluator(slab_evaluator)
    rng = np.random.default_rng(5)
    poses = slab_grasps(rng, 64)
    cloud, _ = sample_surface(np.asarray(slab.vertices), np.asarray(slab.faces), 600, rng)
    turn = random_rotations(1, rng)[0]
    lift = np.eye(4)
    lift[:3, :3] = turn
    c = torch.as_tensor(cloud @ turn.T, dtype=torch.float32)[None]
    start = torch.as_tensor(lift @ poses, dtype=torch.float32)[None]
    climbed = climb(evaluator, c, start, 5, (0.004, 0.04))
    before = grasp_log_success(evaluator, c[0].numpy(), start[0].numpy())
    after = grasp_log_success(evaluator, c[0].numpy(), climbed[0].numpy())
    assert np.mean(after) > np.mean(before) + 0.1 and np.mean(after > before) > 0.7
    rot = climbed[0, :, :3, :3].double()
    assert torch.allclose(rot @ rot.transpose(1, 2), torch.eye(3, dtype=rot.dtype), atol=1e-5)
    center = evaluator.grasp_center.double()
    moved = (rot @ center + climbed[0, :, :3, 3] - (start[0, :, :3, :3] @ evaluator.grasp_center
                                                    + start[0, :, :3, 3])).norm(dim=-1)
    assert float(moved.max()) <= 5 * 0.004 + 1e-5  # five steps of at most 4 mm each
    mesh = kin.Mesh.from_trimesh(slab)
    labels = exact_labels([mesh], turn[None], climbed, "da2")[0].numpy()
    check = check_grasps(mesh, np.linalg.inv(lift) @ climbed[0].double().numpy())
    assert labels.shape == (64, 3)
    assert np.array_equal(labels.astype(bool), np.stack([check.collision, check.contacts,
                                                         check.antipodal], axis=1))
    assert not np.array_equal(labels.astype(bool)[:, 0], check_grasps(
        mesh, climbed[0].double().numpy()).collision)  # the turn matters


def test_twenty_steps_train(slab_labels, tmp_path):
    """At 20 steps the 5 % warm-up is one step, a phase of length zero to the scheduler."""
    from cgdf.train.evaluator import train_evaluator
    from cgdf.train.evaluator_config import EvaluatorTrainConfig

    config = EvaluatorTrainConfig(steps=20, batch_objects=1, grasps_per_object=8,
                                  pairs_per_object=2, eval_every=20)
    path = train_evaluator(slab_labels / "train", tmp_path, config=config, progress=False)
    assert [h["step"] for h in load_evaluator(path)[1]["history"]] == [20]


def test_a_stopped_run_resumes_to_the_same_evaluator(slab_labels, tmp_path, capsys):
    """The label draws are sequential; their state rides in last.pt, so a run stopped after
    step 3 and resumed ends where one never stopped does, history included."""
    from cgdf.cli import main
    from cgdf.train.evaluator import EvaluatorTrainer, train_evaluator
    from cgdf.train.evaluator_config import EvaluatorTrainConfig

    config = EvaluatorTrainConfig(steps=6, batch_objects=1, grasps_per_object=8,
                                  pairs_per_object=2, eval_every=2, seed=3)
    whole = train_evaluator(slab_labels / "train", tmp_path / "whole", val=slab_labels / "val",
                            config=config, progress=False)
    stopped = EvaluatorTrainer(slab_labels / "train", tmp_path / "run", val=slab_labels / "val",
                               config=config)
    stopped.run(progress=False, until=3)
    stopped.close()  # as a killed run's log ends
    assert load_evaluator(tmp_path / "run" / "evaluator.pt")[1]["step"] == 3
    with pytest.raises(ValueError, match="holds a training run"):
        EvaluatorTrainer(slab_labels / "train", tmp_path / "run", config=config)
    assert main(["evaluator", "train", "--out", str(tmp_path / "run"), "--resume", "--lr",
                 "0.01", "--no-progress"]) == 2
    assert "drop --lr" in capsys.readouterr().err
    assert main(["evaluator", "train", "--out", str(tmp_path / "run"), "--resume",
                 "--no-progress"]) == 0
    a, meta_a = load_evaluator(whole)
    b, meta_b = load_evaluator(tmp_path / "run" / "evaluator.pt")
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(x, y), name
    steps = lambda meta: [h["step"] for h in meta["history"]]  # noqa: E731
    assert steps(meta_a) == steps(meta_b) == [2, 4, 6]
    assert meta_a["history"][-1]["success_auc"] == meta_b["history"][-1]["success_auc"]
    assert (tmp_path / "run" / "train.mcap").is_file()
    assert len(list((tmp_path / "run").glob("train-*.mcap"))) == 1  # the resumed part's log


def test_resuming_needs_a_run(slab_labels, tmp_path):
    from cgdf.train.evaluator import train_evaluator
    from cgdf.train.evaluator_config import EvaluatorTrainConfig

    with pytest.raises(CheckpointError, match="no such checkpoint"):
        train_evaluator(None, tmp_path / "empty", resume=True, progress=False)
    plain = tmp_path / "plain"
    plain.mkdir()
    save_evaluator(plain / "last.pt", GraspEvaluator(EvaluatorConfig()))
    with pytest.raises(CheckpointError, match="not a run to resume"):
        train_evaluator(None, plain, resume=True, progress=False)
    with pytest.raises(ValueError, match="no label directories"):
        train_evaluator(None, tmp_path / "new", progress=False,
                        config=EvaluatorTrainConfig(steps=1))


def test_the_time_limit_stops_with_a_validated_checkpoint(slab_labels, tmp_path):
    from cgdf.train.evaluator import train_evaluator
    from cgdf.train.evaluator_config import EvaluatorTrainConfig

    config = EvaluatorTrainConfig(steps=50, batch_objects=1, grasps_per_object=8,
                                  pairs_per_object=2, eval_every=25, max_minutes=1e-9)
    path = train_evaluator(slab_labels / "train", tmp_path, val=slab_labels / "val",
                           config=config, progress=False)
    meta = load_evaluator(path)[1]
    assert meta["step"] == 1 and [h["step"] for h in meta["history"]] == [1]
    assert "success_auc" in meta["history"][0] and meta["history"][0]["seconds"] >= 0


def test_a_diverging_step_stops_training_and_keeps_nothing(slab_labels, tmp_path, capsys):
    from cgdf.cli import main
    from cgdf.train.evaluator import EvaluatorTrainer
    from cgdf.train.evaluator_config import EvaluatorTrainConfig
    from cgdf.train.trainer import NonFiniteTraining

    config = EvaluatorTrainConfig(steps=4, batch_objects=1, grasps_per_object=8,
                                  pairs_per_object=2, eval_every=2)
    trainer = EvaluatorTrainer(slab_labels / "train", tmp_path / "run", config=config)
    with torch.no_grad():
        next(trainer.evaluator.parameters()).fill_(float("nan"))  # as a diverged step leaves it
    with pytest.raises(NonFiniteTraining, match="training step 0: the loss or its gradient"):
        trainer.run(progress=False)
    assert trainer.step == 0 and not (tmp_path / "run" / "evaluator.pt").exists()
    assert main(["evaluator", "train", "--out", str(tmp_path / "new"), "--no-progress"]) == 2
    assert "--labels: required (or --resume" in capsys.readouterr().err
