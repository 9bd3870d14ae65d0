"""Re-seeding between Langevin steps: the pure replacement rule, and its effect inside the
sampler (the steps before it untouched, the energy of the final grasps lowered)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from cgdf.diffusion.lie import random_rotations
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.model.checkpoint import load_model
from cgdf.objects import make_procedural
from cgdf.sampling.inputs import from_object
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import JITTER_M, Reseeding, reseed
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
    config = SamplerConfig(n_grasps=40, schedule=schedule, seed=3)
    plain = sample(model, chair.cloud, regions, config, threshold=1e9)
    seeded = sample(model, chair.cloud, regions,
                    replace(config, reseed=Reseeding(at=(11,), by="energy")), threshold=1e9)
    worst = lambda e: np.sort(e, axis=1)[:, -10:].mean()  # noqa: E731
    assert worst(np.maximum(seeded.e_full, seeded.e_part)) < worst(
        np.maximum(plain.e_full, plain.e_part))
    # Up to the re-seeding, the two runs are the same; the step after it starts elsewhere.
    logs = [Steps(), Steps()]
    sample(model, chair.cloud, regions, config, threshold=1e9, sink=logs[0])
    sample(model, chair.cloud, regions, replace(config, reseed=Reseeding(at=(7,), by="energy")),
           threshold=1e9, sink=logs[1])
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
