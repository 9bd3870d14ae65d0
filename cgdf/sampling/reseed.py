"""Re-seeding between Langevin steps: each region's worst grasps are replaced by jittered copies
of its best ones, so that the steps left spend their updates near good poses instead of on
grasps that float away, collide or slip (the failure taxonomy's classes, which set in by the
end of the annealed stage and do not leave it; docs/results.md).

A grasp's score is the grasp evaluator's −log P(success) from the cloud alone (``by="evaluator"``)
or the steering energy at the smallest noise (``by="energy"``); lower is better in both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the settings are read by the command line, which does not load torch
    import torch

SCORES = ("evaluator", "energy")
"""What ranks the grasps when re-seeding."""
JITTER_M = 0.005
"""Standard deviation (m) of the offset given to a copied grasp center."""
JITTER_RAD = 0.05
"""Standard deviation (rad) of the rotation given to a copied grasp, per tangent axis."""


@dataclass(frozen=True)
class Reseeding:
    """When and how a run re-seeds (the default: never)."""

    at: tuple[int, ...] = ()
    """Outer steps (0-based) after which each region's worst grasps are re-seeded."""
    keep: float = 0.5
    """The share of each region's grasps a re-seeding keeps."""
    by: str = "evaluator"
    """What ranks the grasps (:data:`SCORES`)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "at", tuple(self.at))  # a list from JSON or the command line
        if self.by not in SCORES:
            raise ValueError(f"re-seeding: ranks by one of {SCORES}, got {self.by!r}")
        if not 0 < self.keep <= 1:
            raise ValueError(f"re-seeding keeps a share in (0, 1], got {self.keep}")
        if any(isinstance(t, bool) or not isinstance(t, int) or t < 0 for t in self.at):
            raise ValueError(f"re-seeding: steps must be integers >= 0, got {list(self.at)}")

    @property
    def needs_evaluator(self) -> bool:
        return bool(self.at) and self.by == "evaluator"


def reseed(centers: torch.Tensor, rotations: torch.Tensor, score: torch.Tensor, keep: float,
           generator: torch.Generator, *, jitter_m: float = JITTER_M,
           jitter_rad: float = JITTER_RAD) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row of ``score (B, G)`` (lower is better), the ``G − ⌈keep·G⌉`` worst grasps become
    copies of grasps drawn uniformly from the ``⌈keep·G⌉`` best, each copy offset by
    ``N(0, jitter_m²)`` per axis and turned by ``Exp(N(0, jitter_rad²))``; the kept grasps are
    unchanged. ``centers (B, G, 3)``, ``rotations (B, G, 3, 3)``."""
    import torch

    from cgdf.diffusion.lie import so3_exp

    if not 0 < keep <= 1:
        raise ValueError(f"re-seeding keeps a share in (0, 1], got {keep}")
    b, g = score.shape
    n_keep = max(1, min(g, math.ceil(keep * g)))
    if n_keep == g:
        return centers, rotations
    order = torch.argsort(score, dim=1, stable=True)
    best, worst = order[:, :n_keep], order[:, n_keep:]
    pick = torch.randint(0, n_keep, worst.shape, generator=generator)
    donors = torch.gather(best, 1, pick)
    rows = torch.arange(b).unsqueeze(1)
    c, r = centers.clone(), rotations.clone()
    offset = jitter_m * torch.randn(*worst.shape, 3, generator=generator)
    turn = so3_exp(jitter_rad * torch.randn(*worst.shape, 3, generator=generator))
    c[rows, worst] = centers[rows, donors] + offset.to(centers.dtype)
    r[rows, worst] = turn.to(rotations.dtype) @ rotations[rows, donors]
    return c, r
