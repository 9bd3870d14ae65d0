"""Distilling the energy model into a student with fewer query points: a student of the
teacher's own size is the teacher, the head's chain rule gives the sampler's gradient, fitting
brings a smaller student closer to the teacher, and ``cgdf distill`` writes a checkpoint that
samples and keeps its lineage."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from cgdf.cli import main
from cgdf.data.grasp_file import read_grasp_file
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.model import GraspEnergyModel
from cgdf.model.checkpoint import load_model
from cgdf.model.energy import pose_to_center_rotation
from cgdf.objects.surface import sample_surface
from cgdf.sampling.regions import random_regions
from cgdf.sampling.sampler import SamplerConfig, sample
from cgdf.train.distill import _tangent as sampler_tangent
from cgdf.train.distill import (DistillConfig, _contexts, distill, fidelity,
                                head_energy_and_gradient, head_targets, record_trajectories,
                                student_from)
from tests.model.conftest import TINY

SMALL_RUN = DistillConfig(query_points=2, closing_points=1, steps=150, batch=64,
                          poses_per_object=128, trajectory_grasps=6, record_every=6, lr=3e-3,
                          gradient_weight=1.0)


@pytest.fixture(scope="module")
def chair_pool(chair_only, fitted_chair):
    teacher, _ = load_model(fitted_chair)
    f = read_grasp_file(chair_only / "grasps" / "chair_000000.h5")
    rng = np.random.default_rng(3)
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 256, rng)
    regions = random_regions(cloud, 2, 40, rng)
    return teacher, record_trajectories(teacher, cloud, regions, SMALL_RUN, seed=3)


def _tangent(model, latent, poses, k):
    """The sampler's energy and tangent gradient at ``poses (N, 4, 4)``."""
    centers, rotations = pose_to_center_rotation(poses[None], model.grasp_center)
    return sampler_tangent(model, latent, centers, rotations, k[None])


def test_the_recorded_run_holds_every_kept_step_of_both_regions(chair_pool):
    _, pool = chair_pool
    schedule = LangevinSchedule()  # the recording runs the default sampler
    steps = len(range(0, schedule.steps + schedule.fit_steps, SMALL_RUN.record_every))
    assert pool.poses.shape == (steps * 2 * SMALL_RUN.trajectory_grasps, 4, 4)
    assert torch.equal(pool.region.unique(), torch.tensor([0, 1]))
    assert pool.k.max() > 0.5 and pool.k.min() < 0.01  # from high noise down to the fit steps


def test_a_student_of_the_teachers_own_size_is_the_teacher(chair_pool):
    teacher, pool = chair_pool
    twin = student_from(teacher, TINY.n_query_points, TINY.n_closing_points)
    for latent in _contexts(teacher, pool):
        e_t, g_t = _tangent(teacher, latent, pool.poses[:50], pool.k[:50])
        e_s, g_s = _tangent(twin, latent, pool.poses[:50], pool.k[:50])
        assert torch.allclose(e_s, e_t, atol=1e-5) and torch.allclose(g_s, g_t, atol=1e-4)


@pytest.mark.parametrize("scaling", ["none", "sigma"])
def test_the_heads_chain_rule_gives_the_samplers_gradient(chair_pool, scaling):
    teacher, pool = chair_pool
    student = student_from(teacher, 4, 2)
    student.config = replace(student.config, energy_scaling=scaling)
    with torch.no_grad():  # a head unlike the teacher's, so the check is not of a copy
        student.head[0].weight.mul_(1.7).add_(0.05)
    latent = _contexts(teacher, pool)[1]
    targets = head_targets(teacher, student, latent, pool.poses[:40], pool.k[:40])
    energy, gradient = head_energy_and_gradient(student, targets)
    e_s, g_s = _tangent(student, latent, pool.poses[:40], pool.k[:40])
    assert torch.allclose(energy, e_s, atol=1e-5)
    assert torch.allclose(gradient, g_s, atol=1e-4, rtol=1e-4)


def test_fitting_brings_a_smaller_student_closer_to_the_teacher(chair_pool):
    teacher, pool = chair_pool
    before = fidelity(teacher, student_from(teacher, 2, 1), [pool])
    assert before["energy_correlation"] > 0.99  # the summed column blocks start it close
    student, history = distill(teacher, [pool], SMALL_RUN, log=lambda _: None)
    after = fidelity(teacher, student, [pool])
    assert after["gradient_error"] < 0.6 * before["gradient_error"]
    assert after["energy_error"] < 0.05  # the copied head starts close; it stays close
    assert (after["energy_error"] + after["gradient_error"]
            < before["energy_error"] + before["gradient_error"])
    assert history[-1]["step"] == SMALL_RUN.steps
    assert student.config.n_points == 3
    for name, p in student.encoder.state_dict().items():  # only the head was trained
        assert torch.equal(p, teacher.encoder.state_dict()[name])
    for name, p in student.mlp.state_dict().items():
        assert torch.equal(p, teacher.mlp.state_dict()[name])
    result = sample(student, pool.cloud[0].numpy(), pool.regions,
                    SamplerConfig(n_grasps=4, seed=1), threshold=0.0)
    assert np.isfinite(result.object_from_grasp).all()


def test_distill_command_writes_a_student_with_its_lineage(chair_only, fitted_chair, tmp_path,
                                                           capsys):
    out = tmp_path / "student"
    args = ["distill", str(fitted_chair), "--data", str(chair_only), "--out", str(out),
            "--query-points", "4", "--closing-points", "2", "--steps", "20", "--batch", "32",
            "--poses-per-object", "64", "--trajectory-grasps", "4", "--record-every", "10"]
    assert main(args) == 0
    assert '"energy_threshold"' in capsys.readouterr().out
    student, meta = load_model(out / "model.pt")
    assert (student.config.n_query_points, student.config.n_closing_points) == (4, 2)
    assert meta["initialised_from"]["path"] == str(fitted_chair)
    assert meta["initialised_from"]["distilled"] is True
    assert meta["distill_config"]["query_points"] == 4
    assert meta["fit_history"][-1]["step"] == 20
    assert np.isfinite(meta["energy_threshold"])
    assert set(meta["fidelity"]["val"]) == {"energy_error", "gradient_error",
                                            "energy_correlation", "gradient_cosine"}
    before = (out / "model.pt").read_bytes()
    assert main(args) == 2  # an existing model.pt is not replaced unasked
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "model.pt").read_bytes() == before


def test_bad_distillations_are_refused(tmp_path, capsys):
    with pytest.raises(ValueError, match="closing_points"):
        DistillConfig(closing_points=7)
    assert DistillConfig(closing_points=0).closing_points == 0  # the documented 0..6
    with pytest.raises(ValueError, match="steps"):
        DistillConfig(steps=0)
    with pytest.raises(ValueError, match="cgdf model"):
        student_from(GraspEnergyModel.from_config(replace(TINY, arch="se3diff")), 4, 2)
    with pytest.raises(ValueError, match="no recorded"):
        distill(GraspEnergyModel.from_config(TINY), [], SMALL_RUN)
    assert main(["distill", str(tmp_path / "missing.pt"), "--data", str(tmp_path),
                 "--out", str(tmp_path / "o")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err


def test_the_shipped_student_follows_the_shipped_model():
    from cgdf.checkpoints import DEFAULT_MODEL, FAST_MODEL
    from cgdf.objects import make_procedural
    from cgdf.sampling.inputs import from_object

    teacher, _ = load_model(DEFAULT_MODEL)
    student, meta = load_model(FAST_MODEL)
    assert (student.config.n_query_points, student.config.n_closing_points) == (8, 5)
    assert meta["initialised_from"]["path"].endswith("cgdf_small.pt")
    assert meta["initialised_from"]["distilled"] is True
    for part in ("encoder", "mlp"):
        theirs = getattr(teacher, part).state_dict()
        mine = getattr(student, part).state_dict()
        assert all(torch.equal(p, theirs[n]) for n, p in mine.items())
    inp = from_object(make_procedural("chair", 0))  # an object neither was fitted on
    regions = random_regions(inp.cloud, 2, 100, np.random.default_rng(0))
    pool = record_trajectories(teacher, inp.cloud, regions,
                               DistillConfig(trajectory_grasps=8, record_every=6), seed=0)
    quality = fidelity(teacher, student, [pool])
    assert quality["energy_correlation"] > 0.99
    assert quality["gradient_error"] < 0.3 and quality["gradient_cosine"] > 0.75
