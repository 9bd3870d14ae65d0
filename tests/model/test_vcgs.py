"""The VCGS baseline: shapes and frames, the loss terms, training lowers them, checkpoints load
(and the energy models' loader refuses them), resuming is exact, and a short fit on one object
samples grasps on the region it is given."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from cgdf.checkpoints import DEFAULT_MODEL
from cgdf.cli import main
from cgdf.commandline import defaults
from cgdf.grasp import grasp_centers, target_grasps
from cgdf.model.checkpoint import CheckpointError, load_model, read_checkpoint
from cgdf.model.vcgs import GRASP_ORIGINS as MODEL_ORIGINS
from cgdf.model.vcgs import (VcgsModel, load_vcgs, region_mask, rotation_from_6d,
                             sample_vcgs, vcgs_preset)
from cgdf.train.config import TrainConfig
from cgdf.train.region_file import read_region_file
from cgdf.train.vcgs import (VcgsTrainer, control_point_error, control_points_at,
                             kl_divergence)
from cgdf.train.vcgs_config import VcgsTrainConfig
from cgdf.cli.train_vcgs import GRASP_ORIGINS, SHARED
from tests.model.conftest import VCGS_TINY

QUICK = VcgsTrainConfig(steps=4, batch_objects=2, regions_per_object=2, grasps_per_region=8,
                        cloud_points=200, lr=3e-3, warmup_steps=2, val_every=10**6,
                        val_batches=2, checkpoint_every=10**6, seed=3)


def _model(seed: int = 0) -> VcgsModel:
    torch.manual_seed(seed)
    return VcgsModel.from_config(VCGS_TINY).eval()


def _is_rotation(r: np.ndarray) -> bool:
    eye = np.broadcast_to(np.eye(3), r.shape)
    return np.allclose(r.swapaxes(-1, -2) @ r, eye, atol=1e-5) and np.allclose(
        np.linalg.det(r), 1, atol=1e-5)


def test_shapes_and_poses(tiny_regions):
    regions = read_region_file(tiny_regions / "chair_000000.h5")
    model = _model()
    points = torch.as_tensor(np.stack([regions.cloud] * 2), dtype=torch.float32)
    mask = torch.as_tensor(np.stack([region_mask(300, regions.points[i]) for i in (0, 1)]))
    features, origin = model.encode_cloud(points, mask)
    # Pooled over all points and over the region, then the grasp origin: the region's mean.
    assert features.shape == (2, 2 * VCGS_TINY.point_widths[-1] + 3)
    assert torch.allclose(origin, torch.stack([points[i][mask[i]].mean(0) for i in (0, 1)]))
    poses = torch.eye(4).expand(2, 5, 4, 4)
    mean, log_var = model.posterior(features, origin, poses)
    assert mean.shape == log_var.shape == (2, 5, VCGS_TINY.latent_dim)
    decoded = model.decode(features, origin, mean).detach().numpy()
    assert decoded.shape == (2, 5, 4, 4) and _is_rotation(decoded[..., :3, :3])
    assert np.allclose(decoded[..., 3, :], [0, 0, 0, 1])
    with pytest.raises(ValueError, match="region must hold at least one point"):
        model.encode_cloud(points, torch.zeros(2, 300, dtype=torch.bool))


def test_sampling_is_seeded_and_follows_the_cloud(tiny_regions):
    regions = read_region_file(tiny_regions / "chair_000000.h5")
    model = _model()
    region = regions.points[0]
    poses = sample_vcgs(model, regions.cloud, region, 50, seed=1)
    assert poses.shape == (50, 4, 4) and poses.dtype == np.float64
    assert _is_rotation(poses[:, :3, :3])
    assert np.array_equal(poses, sample_vcgs(model, regions.cloud, region, 50, seed=1))
    assert not np.allclose(poses, sample_vcgs(model, regions.cloud, region, 50, seed=2))
    # The network sees the cloud about its box centre: moving the cloud moves the grasps.
    shift = np.array([0.3, -1.2, 2.0])
    moved = sample_vcgs(model, regions.cloud + shift, region, 50, seed=1)
    assert np.allclose(moved[:, :3, :3], poses[:, :3, :3], atol=1e-5)
    assert np.allclose(grasp_centers(moved), grasp_centers(poses) + shift, atol=1e-4)


def test_sampling_refuses_bad_input(tiny_regions):
    regions = read_region_file(tiny_regions / "chair_000000.h5")
    model = _model()
    for cloud, region, n, message in (
            (regions.cloud, [], 5, "empty region"),
            (regions.cloud, [0, 300], 5, r"indices must lie in \[0, 300\)"),
            (regions.cloud, np.ones(300, dtype=bool), 5, "integer point indices"),
            (regions.cloud[:, :2], [0], 5, r"cloud: expected \(P, 3\)"),
            (np.full((10, 3), np.nan), [0], 5, "non-finite"),
            (regions.cloud, [0], 0, "positive number of grasps")):
        with pytest.raises(ValueError, match=message):
            sample_vcgs(model, cloud, region, n)


def test_6d_rotations_and_the_loss_terms():
    eye6 = torch.tensor([1.0, 0, 0, 0, 1, 0])
    assert torch.allclose(rotation_from_6d(eye6), torch.eye(3))
    turned = rotation_from_6d(torch.randn(100, 6, generator=torch.Generator().manual_seed(0)))
    assert _is_rotation(turned.numpy())
    model = _model()
    cp = model.control_points
    pose = torch.eye(4)
    pose[:3, :3] = turned[0]
    pose[:3, 3] = torch.tensor([0.1, 0.2, 0.3])
    assert control_point_error(pose, pose, cp) == 0
    twin = pose.clone()  # the same grasp, half a turn about the approach axis
    twin[:3, :3] = pose[:3, :3] @ torch.diag(torch.tensor([-1.0, 1.0, -1.0]))
    assert not torch.allclose(control_points_at(twin, cp), control_points_at(pose, cp))
    assert control_point_error(twin, pose, cp) < 1e-6
    moved = pose.clone()
    moved[:3, 3] += torch.tensor([0.01, -0.02, 0.0])
    assert control_point_error(moved, pose, cp).item() == pytest.approx(0.03, abs=1e-6)
    assert kl_divergence(torch.zeros(3, 2), torch.zeros(3, 2)).abs().max() == 0
    kl = kl_divergence(torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 1.0]]))
    assert kl.item() == pytest.approx(0.5 * (1 + (np.e - 2)))


def test_training_lowers_both_losses(tiny_data, tiny_regions, tmp_path):
    # The posterior starts at the prior (KL near 0) and the KL grows while the latent learns to
    # carry the grasp: so first without the KL term (the reconstruction must fall), then with
    # a strong one (the KL must fall).
    config = replace(QUICK, steps=40, beta=0.0, lr=1e-2, regions_per_object=4, cloud_points=300,
                     grasps_per_region=16)
    trainer = VcgsTrainer(tiny_data, tmp_path, VCGS_TINY, config, regions=tiny_regions)
    before = trainer.validate()
    trainer.run(progress=False)
    middle = trainer.validate()
    assert middle["val_reconstruction"] < 0.9 * before["val_reconstruction"], (before, middle)
    assert middle["val_kl"] > 0.5
    trainer.config = replace(config, steps=80, beta=1.0)  # the schedule goes on to step 80
    for _ in range(40):
        trainer.train_step()
    after = trainer.validate()
    assert after["val_kl"] < 0.5 * middle["val_kl"], (middle, after)


def test_checkpoints_load_resume_exactly_and_are_kept_apart(tiny_data, tiny_regions, tmp_path):
    VcgsTrainer(tiny_data, tmp_path / "straight", VCGS_TINY, QUICK,
                regions=tiny_regions).run(progress=False)
    stopped = VcgsTrainer(tiny_data, tmp_path / "stopped", VCGS_TINY, QUICK, regions=tiny_regions)
    stopped.run(progress=False, until=2)
    stopped.close()
    resumed = VcgsTrainer(tiny_data, tmp_path / "stopped", VCGS_TINY, QUICK,
                          regions=tiny_regions, resume=True)
    assert resumed.step == 2
    resumed.run(progress=False)
    a = read_checkpoint(tmp_path / "straight" / "model.pt")["model"]
    b = read_checkpoint(tmp_path / "stopped" / "model.pt")["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    model, meta = load_vcgs(tmp_path / "straight" / "model.pt")
    assert not model.training and model.config == VCGS_TINY and meta["step"] == 4
    assert meta["regions_settings"]["knn"] == 30
    with pytest.raises(CheckpointError, match="a 'vcgs' checkpoint, not a grasp energy model"):
        load_model(tmp_path / "straight" / "model.pt")
    with pytest.raises(CheckpointError, match="not a VCGS one"):
        load_vcgs(DEFAULT_MODEL)
    with pytest.raises(ValueError, match="holds a training run"):
        VcgsTrainer(tiny_data, tmp_path / "straight", VCGS_TINY, QUICK, regions=tiny_regions)
    with pytest.raises(FileNotFoundError, match="no region file for chair_000000"):
        VcgsTrainer(tiny_data, tmp_path / "other", VCGS_TINY, QUICK)  # DATA/regions is not there


def test_train_command_trains_vcgs_and_refuses_other_options(chair_only, chair_regions,
                                                             tmp_path, capsys):
    argv = ["train", "--arch", "vcgs", "--data", str(chair_only), "--regions",
            str(chair_regions), "--out", str(tmp_path / "run"), "--steps", "2", "--batch-objects",
            "1", "--grasps-per-object", "4", "--cloud-points", "200", "--grasp-origin", "cloud",
            "--no-progress"]
    assert main(argv) == 0
    assert "model.pt: step 2" in capsys.readouterr().out
    model, meta = load_vcgs(tmp_path / "run" / "model.pt")
    assert meta["train_config"]["grasps_per_region"] == 4
    assert model.config == replace(vcgs_preset("small"), grasp_origin="cloud")
    resume = ["train", "--data", str(chair_only), "--regions", str(chair_regions), "--out",
              str(tmp_path / "run"), "--resume", "--steps", "3", "--no-progress"]
    assert main(resume) == 0  # the run's arch comes from its last.pt
    assert read_checkpoint(tmp_path / "run" / "model.pt")["step"] == 3
    assert main([*argv, "--sdf-weight", "2", "--overwrite"]) == 2
    assert "--sdf-weight does not apply to --arch vcgs" in capsys.readouterr().err
    assert main([*argv, "--plane-resolution", "64", "--overwrite"]) == 2
    assert "--plane-resolution does not apply to --arch vcgs" in capsys.readouterr().err
    assert main(["train", "--data", str(chair_only), "--out", str(tmp_path / "e"), "--beta",
                 "1"]) == 2
    assert "--beta applies to --arch vcgs only" in capsys.readouterr().err


def test_shared_options_have_the_same_defaults():
    # `cgdf train --arch vcgs` reads these from the energy models' options.
    ours, theirs = defaults(VcgsTrainConfig), defaults(TrainConfig)
    assert all(ours[v] == theirs[k] for k, v in SHARED.items())
    assert GRASP_ORIGINS == MODEL_ORIGINS


def test_a_short_fit_samples_on_the_region_it_is_given(chair_regions, chair_only, tmp_path):
    # Grasps measured from the cloud's centre, as VCGS does: only the region bits can tell the
    # network where to grasp (measured from the region, the decoder starts there).
    config = VcgsTrainConfig(steps=300, batch_objects=2, regions_per_object=4,
                             grasps_per_region=16, cloud_points=256, lr=3e-3, warmup_steps=10,
                             val_every=10**6, checkpoint_every=10**6, seed=1)
    trainer = VcgsTrainer(chair_only, tmp_path, replace(VCGS_TINY, grasp_origin="cloud"), config,
                          regions=chair_regions)
    trainer.run(progress=False)
    regions = read_region_file(chair_regions / "chair_000000.h5")
    cloud = regions.cloud
    knn = [i for i in range(len(regions)) if np.isnan(regions.radii[i])]
    rng = np.random.default_rng(0)
    own, other = [], []
    for a in knn[:3]:
        # A random other region 15 cm or more away, so that no grasp is near both.
        far = [b for b in knn if np.linalg.norm(cloud[regions.points[a]][:, None]
                                                - cloud[regions.points[b]][None], axis=-1).min()
               > 0.15]
        b = int(rng.choice(far))
        for given, elsewhere in ((a, b), (b, a)):
            poses = sample_vcgs(trainer.model, cloud, regions.points[given], 200, seed=0)
            own.append(target_grasps(poses, cloud[regions.points[given]]).mean())
            other.append(target_grasps(poses, cloud[regions.points[elsewhere]]).mean())
    # Averaged over three pairs (a few regions are still unlearnt after 300 steps).
    assert np.mean(own) >= 0.2 and np.mean(own) > 5 * np.mean(other), (own, other)
