"""Annealed Langevin dynamics on R³ × SO(3) (the SE3DiF / CGDF sampler), in the convention of
:mod:`cgdf.diffusion.score`: the gradient is taken w.r.t. the tangent ``v`` and the update is
applied through the same ``c ← c + L v_t``, ``R ← Exp(v_ω) R``.

``energy_fn`` makes the energy pluggable (part-guided sampling takes the max of two contexts);
``on_step`` sees every step (the run log).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from cgdf.diffusion.score import K_MIN, random_rotations, sigma, so3_exp


@dataclass(frozen=True)
class LangevinSchedule:
    """SE3DiF's schedule (70 annealed steps then 50 noiseless fit steps, 2 updates each) with
    a fit step and a falling noise scale chosen for our models."""

    steps: int = 70
    fit_steps: int = 50
    inner_steps: int = 2
    base_step: float = 1e-3
    """Step size at the smallest noise; it grows with ``σ(k)² / σ(k_min)²``."""
    noise_start: float = 0.5
    """Noise scale of the first annealed step (SE3DiF's constant 0.5); it falls linearly to
    ``noise_end`` at the last (the Langevin temperature is its square)."""
    noise_end: float = 0.2
    """Noise scale of the last annealed step. The ramp was chosen on the validation objects and
    six training objects (never the test splits) with two mined within-an-hour models, against
    SE3DiF's constant 0.5 and a constant 0.2 (unconstrained success / coverage of the dataset's
    grasps / part-guided TG, means of the two): 20.8 / 6.7 / 73.0 % at 0.5, 31.7 / 6.7 / 63.1 %
    at 0.2, 29.6 / 8.1 / 70.4 % with the ramp: low noise at the end raises success, SE3DiF's
    noise at the start keeps most of part guidance's TG."""
    fit_step: float = 1e-2
    """Step size of the noiseless fit steps. SE3DiF uses 3e-3; our shipped small model's energy
    is flatter at ``k_min``, and 1e-2 lifts its held-out success from 10.9 % to 14.2 % (2e-3 to
    3e-2 measured). A model trained with ``energy_scaling="sigma"`` is far steeper there
    (gradient norms of 200–800) and wants about 3e-4."""

    def noise_at(self, t: int) -> float:
        """The noise scale of annealed step ``t``."""
        if self.steps == 1:
            return self.noise_end
        return self.noise_start + (self.noise_end - self.noise_start) * t / (self.steps - 1)

    def phases(self) -> list[tuple[float, float, float]]:
        """``(k, step size, noise)`` for every outer step."""
        out = []
        s_min = float(sigma(torch.tensor(K_MIN))) ** 2
        for t in range(self.steps):
            k = min(1.0, (self.steps - t) / self.steps + K_MIN)
            ratio = float(sigma(torch.tensor(k))) ** 2 / s_min
            out.append((k, self.base_step * ratio, self.noise_at(t)))
        out += [(K_MIN, self.fit_step, 0.0)] * self.fit_steps
        return out


@dataclass
class StepState:
    """The grasps entering one outer step, with the energy and gradient norm there and the
    step's noise level and step size (passed to ``on_step`` before the step moves them)."""

    step: int
    k: float
    step_size: float
    centers: torch.Tensor  # (B, G, 3)
    rotations: torch.Tensor  # (B, G, 3, 3)
    energy: torch.Tensor  # (B, G)
    grad_norm: torch.Tensor  # (B, G)


EnergyFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


START_MARGIN = 0.05
"""How far (m) the starting centres may lie outside the cloud's bounding box, by default."""


def initial_grasps_around(cloud: torch.Tensor, n: int, generator: torch.Generator,
                          margin: float):
    """The sampler's starting poses for clouds ``(B, N, 3)``: ``n`` grasp centres uniform in each
    cloud's bounding box grown by ``margin`` (metres), and uniform rotations."""
    lo = cloud.amin(dim=1) - margin
    hi = cloud.amax(dim=1) + margin
    u = torch.rand(cloud.shape[0], n, 3, generator=generator, device=cloud.device)
    centers = lo.unsqueeze(1) + u * (hi - lo).unsqueeze(1)
    return centers, random_rotations((cloud.shape[0], n), generator, device=cloud.device)


def langevin(energy_fn: EnergyFn, centers: torch.Tensor, rotations: torch.Tensor, unit: float,
             schedule: LangevinSchedule = LangevinSchedule(),
             generator: torch.Generator | None = None,
             on_step: Callable[[StepState], None] | None = None):
    """Runs the schedule from the given grasps; returns the final centres and rotations (the
    caller evaluates what it needs there). ``on_step`` sees each outer step's starting state."""
    c, r = centers.detach(), rotations.detach()
    for t, (k, step, noise) in enumerate(schedule.phases()):
        kk = torch.full(c.shape[:2], k, device=c.device)
        for inner in range(schedule.inner_steps):
            e, grad = energy_fn(c, r, kk)
            if inner == 0 and on_step is not None:  # the state entering step t, exactly
                on_step(StepState(t, k, step, c, r, e.detach(), grad.detach().norm(dim=-1)))
            delta = -0.5 * step * grad
            if noise > 0:
                delta = delta + (step**0.5) * noise * torch.randn(grad.shape, generator=generator,
                                                                 device=c.device)
            c = (c + unit * delta[..., :3]).detach()
            r = (so3_exp(delta[..., 3:]) @ r).detach()
    return c, r

