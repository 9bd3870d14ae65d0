"""Re-seeding between Langevin steps: the pure replacement rules (the worst share, and the strays
far from the cloud), and their effect inside the sampler (the steps before untouched, the energy
of the final grasps lowered, no stray left after a recall)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from cgdf.diffusion.lie import random_rotations
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.model.checkpoint import load_model
from cgdf.objects import make_procedural
from cgdf.sampling.inputs import from_object
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import (JITTER_M, STRAY_MARGIN, Reseeding, cloud_spacing,
                                  default_reseed_steps, default_stray_steps, recall_strays, reseed,
                                  stray_grasps)
from cgdf.sampling.job import SampleJob
from cgdf.sampling.sampler import SamplerConfig, sample


def test_the_worst_grasps_become_jittered_copies_of_the_best():
    g = torch.Generator().manual_seed(0)
    centers = torch.rand(2, 10, 3, generator=g)
    rotations = random_rotations((2, 10), g)
    score = torch.stack([torch.arange(10.0), -torch.arange(10.0)])  # row 1: the last are best
    c, r = reseed(centers, rotations, score, 0.3, g)
    best = {0: [0, 1, 2], 1: [9, 8, 7]}
    for row, kept in best.items():
        assert torch.equal(c[row, kept], centers[row, kept])
        assert torch.equal(r[row, kept], rotations[row, kept])
        moved = [i for i in range(10) if i not in kept]
        # Each replaced grasp lies within a few jitters of one of the kept ones.
        gap = torch.cdist(c[row, moved], centers[row, kept]).amin(dim=1)
        assert (gap < 5 * JITTER_M * 3**0.5).all() and (gap > 0).all()
    eye = torch.eye(3).expand(2, 10, 3, 3)
    assert torch.allclose(r @ r.transpose(-1, -2), eye, atol=1e-5)
    same_c, same_r = reseed(centers, rotations, score, 1.0, g)
    assert same_c is centers and same_r is rotations
    with pytest.raises(ValueError, match=r"keeps a share in \(0, 1\]"):
        reseed(centers, rotations, score, 0.0, g)


def test_reseeding_by_energy_keeps_the_earlier_steps_and_lowers_the_final_energy(fitted_chair):
    model, _ = load_model(fitted_chair)
    chair = from_object(make_procedural("chair", 0), seed=0)
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(0))
    schedule = LangevinSchedule(steps=12, fit_steps=6)
    config = SamplerConfig(n_grasps=40, schedule=schedule, seed=3, reseed=Reseeding(strays=()))
    plain = sample(model, chair.cloud, regions, config, threshold=1e9)
    seeded = sample(model, chair.cloud, regions,
                    replace(config, reseed=Reseeding(at=(11,), by="energy", strays=())),
                    threshold=1e9)
    worst = lambda e: np.sort(e, axis=1)[:, -10:].mean()  # noqa: E731
    assert worst(np.maximum(seeded.e_full, seeded.e_part)) < worst(
        np.maximum(plain.e_full, plain.e_part))
    # Up to the re-seeding, the two runs are the same; the step after it starts elsewhere.
    logs = [Steps(), Steps()]
    sample(model, chair.cloud, regions, config, threshold=1e9, sink=logs[0])
    sample(model, chair.cloud, regions,
           replace(config, reseed=Reseeding(at=(7,), by="energy", strays=())), threshold=1e9,
           sink=logs[1])
    a, b = ([s.object_from_grasp for s in log.records] for log in logs)
    assert all(np.array_equal(x, y) for x, y in zip(a[:8], b[:8]))
    assert not np.array_equal(a[8], b[8])


class Steps:
    def __init__(self):
        self.records = []

    def step(self, record):
        self.records.append(record)


@pytest.mark.parametrize("kwargs, message", [
    ({"at": (-1,)}, r"steps must be integers >= 0"),
    ({"at": (2.5,)}, r"steps must be integers >= 0"),
    ({"keep": 1.5}, r"keeps a share in \(0, 1\]"),
    ({"by": "luck"}, r"ranks by one of"),
])
def test_bad_reseeding_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Reseeding(**kwargs)


def test_reseeding_must_leave_a_step_after_it():
    assert SamplerConfig(reseed=Reseeding(at=[118])).reseed.at == (118,)
    with pytest.raises(ValueError, match=r"before the schedule's last \(119\)"):
        SamplerConfig(reseed=Reseeding(at=(119,)))


def test_reseeding_by_the_evaluator_needs_one(fitted_chair):
    model, _ = load_model(fitted_chair)
    chair = from_object(make_procedural("chair", 0), seed=0)
    regions = random_regions(chair.cloud, 1, 100, np.random.default_rng(0))
    config = SamplerConfig(n_grasps=4, schedule=LangevinSchedule(steps=3, fit_steps=1),
                           reseed=Reseeding(at=(1,)))
    with pytest.raises(ValueError, match="re-seeding by the evaluator needs an evaluator"):
        sample(model, chair.cloud, regions, config, threshold=1e9)


def test_strays_are_the_centers_beyond_the_distance_from_every_cloud_point():
    cloud = torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [0.3, 0, 0]])
    assert cloud_spacing(cloud) == pytest.approx(0.1)  # nearest gaps 0.1, 0.1, 0.2
    big = torch.rand(2500, 3, generator=torch.Generator().manual_seed(0))  # read in blocks
    gaps = torch.cdist(big, big) + torch.diag(torch.full((2500,), float("inf")))
    assert cloud_spacing(big) == pytest.approx(float(gaps.amin(dim=1).median()))
    centers = torch.tensor([[[0.05, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.12]],
                            [[0.0, 0.09, 0.0], [0.5, 0.0, 0.0], [-0.2, 0.0, 0.0]]])
    stray = stray_grasps(centers, cloud, 0.1)
    assert stray.tolist() == [[False, False, True], [False, True, True]]


def test_recalled_strays_are_jittered_copies_of_their_rows_other_grasps():
    g = torch.Generator().manual_seed(0)
    centers = torch.rand(3, 8, 3, generator=g)
    rotations = random_rotations((3, 8), g)
    stray = torch.zeros(3, 8, dtype=torch.bool)
    stray[0, [1, 5]] = True
    stray[2] = True  # a row of strays only: nothing to copy, left as it is
    c, r = recall_strays(centers, rotations, stray, g)
    assert torch.equal(c[~stray[:, :, None].expand_as(c)], centers[~stray[:, :, None]
                                                                   .expand_as(c)])
    assert torch.equal(c[1:], centers[1:]) and torch.equal(r[1:], rotations[1:])
    home = [i for i in range(8) if i not in (1, 5)]
    gap = torch.cdist(c[0, [1, 5]], centers[0, home]).amin(dim=1)
    assert (gap < 5 * JITTER_M * 3**0.5).all() and (gap > 0).all()
    assert torch.allclose(r[0] @ r[0].transpose(-1, -2), torch.eye(3).expand(8, 3, 3),
                          atol=1e-5)
    # Each recalled rotation is a small turn (0.05 rad per axis) of some grasp it copied.
    turns = torch.einsum("aij,bkj->abik", r[0, [1, 5]], rotations[0, home])
    angles = torch.arccos(((turns.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))
    assert (angles.amin(dim=1) < 0.3).all() and (angles.amin(dim=1) > 0).all()


def test_a_recall_leaves_no_stray_and_changes_nothing_before_it(fitted_chair):
    model, _ = load_model(fitted_chair)
    chair = from_object(make_procedural("chair", 0), seed=0)
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(0))
    # A tiny model on a short schedule leaves many grasps off the chair: something to recall.
    config = SamplerConfig(n_grasps=40, schedule=LangevinSchedule(steps=8, fit_steps=0), seed=3)
    logs = [Steps(), Steps()]
    sample(model, chair.cloud, regions, config, threshold=1e9, sink=logs[0])
    sample(model, chair.cloud, regions, replace(config, reseed=Reseeding(strays=(6,))),
           threshold=1e9, sink=logs[1])
    a, b = ([s.object_from_grasp for s in log.records] for log in logs)
    assert all(np.array_equal(x, y) for x, y in zip(a[:7], b[:7]))
    cloud = torch.as_tensor(chair.cloud, dtype=torch.float32)
    distance = STRAY_MARGIN + cloud_spacing(cloud)
    grasp_center = model.grasp_center.double().numpy()

    def strays(poses):
        centers = poses[..., :3, :3] @ grasp_center + poses[..., :3, 3]
        return stray_grasps(torch.as_tensor(centers, dtype=torch.float32), cloud, distance)

    before, after = strays(a[7]).float().mean(), strays(b[7]).float().mean()
    assert before > 0.05  # without the recall, many grasps are away from the cloud
    assert after < 0.02  # the recall after step 6 brought them back (a jitter may not be)


def test_recall_steps_are_checked():
    plan = Reseeding(strays=[3, 69])
    assert plan.strays == (3, 69) and plan.active and not plan.needs_evaluator
    assert SamplerConfig(reseed=plan).reseed.strays == (3, 69)
    for bad in ([-1], [True], [0.5]):
        with pytest.raises(ValueError, match="integers >= 0"):
            Reseeding(strays=bad)
    with pytest.raises(ValueError, match=r"before the schedule's last \(119\)"):
        SamplerConfig(reseed=Reseeding(strays=(119,)))


def test_the_default_recall_follows_the_schedule():
    assert default_stray_steps(LangevinSchedule()) == (49, 59, 69, 89, 109)
    assert default_stray_steps(LangevinSchedule(steps=70, fit_steps=100)) == (
        49, 59, 69, 89, 109, 129, 149)
    # Never in the annealed stage's first half, and never at the last step.
    assert default_stray_steps(LangevinSchedule(steps=12, fit_steps=6)) == (11,)
    assert default_stray_steps(LangevinSchedule(steps=21, fit_steps=6)) == (10, 20)
    assert default_stray_steps(LangevinSchedule(steps=8, fit_steps=0)) == ()
    # A config keeps the default unresolved, so a new schedule gets its own steps.
    config = SamplerConfig()
    assert config.reseed.strays is None and config.reseeding.strays[-1] == 109
    short = replace(config, schedule=LangevinSchedule(steps=12, fit_steps=6))
    assert short.reseeding.strays == (11,)
    assert Reseeding(strays=()).for_schedule(LangevinSchedule()).strays == ()
    with pytest.raises(ValueError, match="recall steps are not resolved"):
        Reseeding().key()


def test_the_default_reseeding_follows_the_schedule():
    assert default_reseed_steps(LangevinSchedule()) == (49, 59, 69, 89)
    assert default_reseed_steps(LangevinSchedule(steps=12, fit_steps=6)) == (11,)
    assert default_reseed_steps(LangevinSchedule(steps=70, fit_steps=10)) == (49, 59, 69)
    assert default_reseed_steps(LangevinSchedule(steps=8, fit_steps=0)) == ()
    # The library's default never re-seeds; the command line's (None) takes the schedule's.
    assert SamplerConfig().reseeding.at == ()
    auto = SamplerConfig(reseed=Reseeding(at=None))
    assert auto.reseed.needs_evaluator and auto.reseeding.at == (49, 59, 69, 89)
    short = replace(auto, schedule=LangevinSchedule(steps=12, fit_steps=6))
    assert short.reseeding.at == (11,) and short.reseeding.strays == (11,)
    assert not Reseeding(at=None, by="energy").needs_evaluator
    # A schedule whose default has no step needs no evaluator once resolved.
    tiny = Reseeding(at=None).for_schedule(LangevinSchedule(steps=8, fit_steps=0))
    assert tiny.at == () and not tiny.needs_evaluator
    job = SampleJob(out=Path("run.mcap"), schedule=LangevinSchedule(steps=8, fit_steps=0),
                    reseed=Reseeding(at=None))
    assert not job.uses_evaluator and job.evaluator_path is None
    # Cached results key on the steps the default resolves to, as if they had been given.
    assert Reseeding(at=None).for_schedule(LangevinSchedule()).key() == Reseeding(
        at=(49, 59, 69, 89)).for_schedule(LangevinSchedule()).key()
    with pytest.raises(ValueError, match="recall steps are not resolved"):
        Reseeding(at=(49,)).key()  # the recall's steps unresolved, though re-seeding has some
    with pytest.raises(ValueError, match="re-seeding steps are not resolved"):
        Reseeding(at=None, strays=()).key()


def test_cache_keys_of_plans_without_a_recall_are_those_from_before_it():
    assert Reseeding(strays=()).key() is None
    assert Reseeding(at=(59, 49), strays=()).key() == {"at": (49, 59), "keep": 0.5,
                                                       "by": "evaluator"}
    assert Reseeding(strays=(69, 49, 49)).key() == {"at": (), "keep": 0.5, "by": "evaluator",
                                                    "strays": (49, 69)}
