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

from cgdf.diffusion.lie import random_rotations, so3_exp
from cgdf.diffusion.schedule import LangevinSchedule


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


AfterStep = Callable[[int, torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


class NonFiniteSampling(ValueError):
    """The sampler's update went NaN or infinite (a diverging energy or schedule)."""


START_MARGIN = 0.05
"""How far (m) the starting centers may lie outside the cloud's bounding box, by default."""


def initial_grasps_in_boxes(lo: torch.Tensor, hi: torch.Tensor, n: int,
                            generator: torch.Generator):
    """``n`` starting poses per box ``lo, hi (B, 3)`` (metres): grasp centers uniform in the box
    and uniform rotations, ``(B, n, 3)`` and ``(B, n, 3, 3)``."""
    u = torch.rand(lo.shape[0], n, 3, generator=generator, device=lo.device)
    centers = lo.unsqueeze(1) + u * (hi - lo).unsqueeze(1)
    return centers, random_rotations((lo.shape[0], n), generator, device=lo.device)


def initial_grasps_around(cloud: torch.Tensor, n: int, generator: torch.Generator,
                          margin: float):
    """The sampler's starting poses for clouds ``(B, N, 3)``: ``n`` grasp centers uniform in each
    cloud's bounding box grown by ``margin`` (metres), and uniform rotations."""
    return initial_grasps_in_boxes(cloud.amin(dim=1) - margin, cloud.amax(dim=1) + margin, n,
                                   generator)


def langevin(energy_fn: EnergyFn, centers: torch.Tensor, rotations: torch.Tensor, unit: float,
             schedule: LangevinSchedule = LangevinSchedule(),
             generator: torch.Generator | None = None,
             on_step: Callable[[StepState], None] | None = None,
             after_step: AfterStep | None = None):
    """Runs the schedule from the given grasps; returns the final centers and rotations (the
    caller evaluates what it needs there). ``on_step`` sees each outer step's starting state;
    ``after_step(t, c, r)`` may replace the grasps once outer step ``t`` is done (re-seeding)."""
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
            if not torch.isfinite(delta).all():  # a NaN pose would crash the next energy
                raise NonFiniteSampling(
                    f"sampling step {t} (k {k:.4f}, step size {step:.3g}, noise {noise:.3g}): the "
                    "energy's gradient is not finite; the run stops here (its log keeps the "
                    "steps before)")
            c = (c + unit * delta[..., :3]).detach()
            r = (so3_exp(delta[..., 3:]) @ r).detach()
        if after_step is not None:
            c, r = after_step(t, c, r)
    return c, r

