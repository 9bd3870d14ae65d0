"""The hand-written energy gradient of sampling against autograd through ``energy_at``: the
shipped model in the sampler's three modes (part-guided max, naive, unconstrained), block
boundaries, the SE3Diff baseline and the σ-scaled energy, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cgdf.checkpoints import BASELINE_MODEL, DEFAULT_MODEL
from cgdf.diffusion.lie import random_rotations
from cgdf.diffusion.score import tangent_gradient
from cgdf.model import GraspEnergyModel, ShapeLatent
from cgdf.model.checkpoint import load_model
from cgdf.model.first_order import energy_and_gradient
from cgdf.objects import make_procedural
from cgdf.sampling.inputs import from_object
from tests.model.conftest import TINY


@pytest.fixture(scope="module")
def chair_cloud():
    inp = from_object(make_procedural("chair", 0), seed=0)
    return torch.as_tensor(inp.cloud, dtype=torch.float32).unsqueeze(0)


def _contexts(model, cloud, regions):
    """Full cloud and region latents in the sampler's context-major layout (C = 2)."""
    with torch.no_grad():
        full = model.encode(cloud)
        parts = [model.encode(cloud[:, r], full.center) for r in regions]
    b = len(parts)
    feats = torch.cat([full.features.expand(b, *full.features.shape[1:]),
                       *[p.features for p in parts]])
    return ShapeLatent(feats, full.center.expand(2 * b, 3).contiguous())


def _grasps(cloud, b, g, seed):
    gen = torch.Generator().manual_seed(seed)
    lo, hi = cloud[0].amin(0) - 0.05, cloud[0].amax(0) + 0.05
    c = lo + torch.rand(b, g, 3, generator=gen) * (hi - lo)
    return c, random_rotations((b, g), gen), torch.rand(b, g, generator=gen) * 0.999 + 1e-3


def _reference(model, latent, c, r, k, steer):
    """Autograd's energies of every context and the steering energy's tangent gradient."""
    b = c.shape[0]
    contexts = latent.features.shape[0] // b
    with torch.no_grad():
        every = model.energy_at(latent, c, r, k)

    def steering(cv, rv):
        e = model.energy_at(latent, cv, rv, k).view(contexts, b, -1)
        return e.max(dim=0).values if steer is None else e[steer]

    _, grad = tangent_gradient(steering, c, r, model.config.translation_unit)
    return every, grad


def _check(model, latent, c, r, k, steer, chunk_rows=2048):
    e, pick, g_c, g_w = energy_and_gradient(model, latent, c, r, k, steer, chunk_rows=chunk_rows)
    ref_e, ref_g = _reference(model, latent, c, r, k, steer)
    grad = torch.cat([model.config.translation_unit * g_c, g_w], dim=-1)
    scale = ref_g.abs().max()
    assert scale > 0
    torch.testing.assert_close(e, ref_e, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grad, ref_g, rtol=1e-4, atol=1e-5 * float(scale))
    b = c.shape[0]
    every = ref_e.view(-1, b, c.shape[1])
    expected = every.argmax(dim=0) if steer is None else torch.full_like(pick, steer)
    assert torch.equal(pick, expected)
    return pick


@pytest.mark.parametrize("steer", [None, 1, 0])
def test_shipped_model_matches_autograd_in_every_mode(chair_cloud, steer):
    model, _ = load_model(DEFAULT_MODEL)
    rng = np.random.default_rng(0)
    regions = [torch.as_tensor(rng.choice(1000, 100, replace=False)) for _ in range(2)]
    latent = _contexts(model, chair_cloud, regions)
    c, r, k = _grasps(chair_cloud, 2, 23, seed=1)
    if steer == 0:  # unconstrained: one context, the whole cloud
        latent = ShapeLatent(latent.features[:2], latent.center[:2])
    pick = _check(model, latent, c, r, k, steer)
    if steer is None:  # both contexts steer some grasps, so both backward paths are checked
        assert 0 < pick.float().mean() < 1


def test_blocks_of_any_size_give_the_same_result(chair_cloud):
    model, _ = load_model(DEFAULT_MODEL)
    latent = _contexts(model, chair_cloud, [torch.arange(0, 300), torch.arange(500, 620)])
    c, r, k = _grasps(chair_cloud, 2, 17, seed=2)
    whole = energy_and_gradient(model, latent, c, r, k, None, chunk_rows=10**6)
    for rows in (1, 100, 2 * 21 * 5 + 1):  # one grasp per block, a few, a ragged last block
        split = energy_and_gradient(model, latent, c, r, k, None, chunk_rows=rows)
        for a, b in zip(whole, split):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_baseline_and_sigma_scaled_models_match_autograd(chair_cloud):
    baseline, _ = load_model(BASELINE_MODEL)  # one global VN code per cloud
    latent = _contexts(baseline, chair_cloud, [torch.arange(0, 200), torch.arange(400, 700)])
    c, r, k = _grasps(chair_cloud, 2, 9, seed=3)
    _check(baseline, latent, c, r, k, None)
    torch.manual_seed(0)
    scaled = GraspEnergyModel.from_config(
        TINY.__class__(**{**TINY.to_dict(), "energy_scaling": "sigma", "mlp_layers": 4})).eval()
    latent = _contexts(scaled, chair_cloud, [torch.arange(0, 250), torch.arange(600, 800)])
    _check(scaled, latent, c, r, k, None, chunk_rows=50)


def test_refuses_inputs_that_do_not_fit(chair_cloud):
    model, _ = load_model(DEFAULT_MODEL)
    latent = _contexts(model, chair_cloud, [torch.arange(0, 100), torch.arange(100, 200)])
    c, r, k = _grasps(chair_cloud, 2, 3, seed=4)
    with pytest.raises(ValueError, match="do not match"):
        energy_and_gradient(model, latent, c, r, k[:, :2])
    with pytest.raises(ValueError, match="steer: context 2 of 2"):
        energy_and_gradient(model, latent, c, r, k, 2)
    with pytest.raises(ValueError, match="chunk_rows must be >= 1"):
        energy_and_gradient(model, latent, c, r, k, chunk_rows=0)
    shifted = ShapeLatent(latent.features, latent.center + torch.tensor([[0.0], [0], [0], [1]]))
    with pytest.raises(ValueError, match="share one frame center"):
        energy_and_gradient(model, shifted, c, r, k)
