"""Plain settings of the diffusion, importable without torch (configs and the command line read
them): the sampler's Langevin schedule and the named choices of the training loss."""

from __future__ import annotations

import math
from dataclasses import dataclass

MAX_STEP = 1.0
"""The largest base or fit step size a schedule takes: the annealed step at σ(1) is already
about 540 × ``base_step`` (0.54 by default); beyond 1 the updates leave any object."""
MAX_NOISE = 5.0
"""The largest noise scale a schedule takes (SE3DiF uses 0.5)."""
STARTS = ("region", "object")
"""Where constrained sampling draws its starting centers: in the box of the grasp's own region
or of the whole object (the paper's sampler)."""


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
    """Noise scale of the last annealed step. Low noise at the end lets grasps settle; SE3DiF's
    noise at the start keeps them travelling toward their region (the sweep that chose the ramp,
    on validation and training objects: docs/training.md)."""
    fit_step: float = 1e-2
    """Step size of the noiseless fit steps (SE3DiF uses 3e-3, for a steeper energy). A model
    trained with ``energy_scaling="sigma"`` has gradient norms of hundreds at ``k_min`` and
    wants about 3e-4."""

    def __post_init__(self) -> None:
        for name, low in (("steps", 1), ("fit_steps", 0), ("inner_steps", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"schedule: {name} must be an integer >= {low}, got {value!r}")
        for name, high in (("base_step", MAX_STEP), ("fit_step", MAX_STEP),
                           ("noise_start", MAX_NOISE), ("noise_end", MAX_NOISE)):
            value = getattr(self, name)
            low_ok = value >= 0 if name.startswith("noise") else value > 0
            if not (math.isfinite(value) and low_ok and value <= high):
                bound = "in [0, " if name.startswith("noise") else "in (0, "
                raise ValueError(f"schedule: {name} must be {bound}{high}], got {value}")

    def noise_at(self, t: int) -> float:
        """The noise scale of annealed step ``t``."""
        if self.steps == 1:
            return self.noise_end
        return self.noise_start + (self.noise_end - self.noise_start) * t / (self.steps - 1)

    def phases(self) -> list[tuple[float, float, float]]:
        """``(k, step size, noise)`` for every outer step."""
        import torch

        from cgdf.model.noise import K_MIN, sigma

        out = []
        s_min = float(sigma(torch.tensor(K_MIN))) ** 2
        for t in range(self.steps):
            k = min(1.0, (self.steps - t) / self.steps + K_MIN)
            ratio = float(sigma(torch.tensor(k))) ** 2 / s_min
            out.append((k, self.base_step * ratio, self.noise_at(t)))
        out += [(K_MIN, self.fit_step, 0.0)] * self.fit_steps
        return out


NOISE_DRAWS = ("uniform_k", "log_sigma")
"""How training draws diffusion times: ``k ~ U(k_min, 1)`` (SE3DiF), or ``log σ`` uniform between
``σ(k_min)`` and ``σ(1)``, which spends as many samples on every octave of noise, so the small
noise levels that set a grasp's final precision are not 4 % of the batch (σ < 0.2)."""

SCORE_WEIGHTINGS = ("none", "sigma")
"""How the denoising loss compares the score with the noise: ``|∇E − z/σ|`` (SE3DiF) or
``|σ∇E − z|`` (every noise level contributes terms of one size)."""
