"""Re-seeding between Langevin steps: each region's worst grasps are replaced by jittered copies
of its best ones, so that the steps left spend their updates near good poses instead of on
grasps that float away, collide or slip (the failure taxonomy's classes, which set in by the
end of the annealed stage and do not leave it; docs/results.md).

A grasp's score is the grasp evaluator's −log P(success) from the cloud alone (``by="evaluator"``)
or the steering energy at the smallest noise (``by="energy"``); lower is better in both. The
command line re-seeds by the evaluator at :func:`default_reseed_steps` unless told otherwise; a
plan built in code re-seeds only when asked.

*Strays* are recalled the same way but by a rule, not a share: a grasp whose center lies farther
from every cloud point than :data:`STRAY_MARGIN` plus the cloud's own point spacing cannot be on
the surface the cloud samples (it floats in the air or never reached its region), so it becomes
a copy of one of its region's other grasps (:func:`stray_grasps`, :func:`recall_strays`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the settings are read by the command line, which does not load torch
    import torch

    from cgdf.diffusion.schedule import LangevinSchedule

SCORES = ("evaluator", "energy")
"""What ranks the grasps when re-seeding."""
RESEED_JITTER_M = 0.01
"""Standard deviation (m) of the offset given to a re-seeded copy's center (at 5 mm, a third
fewer grasps stay distinct for the same FC: docs/results.md, "wider copies")."""
RESEED_JITTER_RAD = 0.1
"""Standard deviation (rad) of the rotation given to a re-seeded copy, per tangent axis."""
JITTER_M = 0.005
"""Standard deviation (m) of the offset given to a recalled stray's copy."""
JITTER_RAD = 0.05
"""Standard deviation (rad) of the rotation given to a recalled stray's copy, per tangent
axis."""
STRAY_MARGIN = 0.02
"""How far (m) beyond the cloud's point spacing a grasp center may lie from every cloud point
before it counts as a stray (the failure taxonomy's floating test is 2 cm from the surface;
the nearest sample of the surface is up to a spacing farther)."""


@dataclass(frozen=True)
class Reseeding:
    """When and how a run re-seeds (the default: never; the command line's: ``at=None``)."""

    at: tuple[int, ...] | None = ()
    """Outer steps (0-based) after which each region's worst grasps are re-seeded; ``None``:
    the schedule's default (:func:`default_reseed_steps`, resolved by :meth:`for_schedule`;
    the command line's default); ``()``: never."""
    keep: float = 0.5
    """The share of each region's grasps a re-seeding keeps."""
    by: str = "evaluator"
    """What ranks the grasps (:data:`SCORES`)."""
    strays: tuple[int, ...] | None = None
    """Outer steps (0-based) after which each region's strays are recalled
    (:func:`recall_strays`), before any re-seeding at the same step; ``None``: the schedule's
    default (:func:`default_stray_steps`, resolved by :meth:`for_schedule`); ``()``: never."""

    def __post_init__(self) -> None:
        for name in ("at", "strays"):  # lists from JSON or the command line
            if getattr(self, name) is None:
                continue
            steps = tuple(getattr(self, name))
            if any(isinstance(t, bool) or not isinstance(t, int) or t < 0 for t in steps):
                raise ValueError(f"re-seeding: steps must be integers >= 0, got {list(steps)}")
            object.__setattr__(self, name, tuple(sorted(set(steps))))
        if self.by not in SCORES:
            raise ValueError(f"re-seeding: ranks by one of {SCORES}, got {self.by!r}")
        if not 0 < self.keep <= 1:
            raise ValueError(f"re-seeding keeps a share in (0, 1], got {self.keep}")

    @property
    def needs_evaluator(self) -> bool:
        """Whether the plan ranks by the evaluator (the default steps, unresolved, count)."""
        return self.at != () and self.by == "evaluator"

    def for_schedule(self, schedule: LangevinSchedule) -> Reseeding:
        """This plan with the default re-seeding and recall steps filled in for ``schedule``."""
        filled = {name: default(schedule) for name, default in (
            ("at", default_reseed_steps), ("strays", default_stray_steps))
            if getattr(self, name) is None}
        return replace(self, **filled) if filled else self

    @property
    def active(self) -> bool:
        """Whether the run replaces any grasps between steps (the plan resolved)."""
        at, strays = self._resolved("at"), self._resolved("strays")
        return bool(at or strays)

    def key(self) -> dict | None:
        """The plan (resolved) as cached results record it: ``None`` when inactive, and
        without ``strays`` when there are none, so results from before either existed keep
        their key."""
        if not self.active:
            return None
        d = {"at": self.at, "keep": self.keep, "by": self.by}
        return {**d, "strays": self.strays} if self.strays else d

    def _resolved(self, name: str) -> tuple[int, ...]:
        steps = getattr(self, name)
        if steps is None:
            what = "re-seeding" if name == "at" else "recall"
            raise ValueError(f"re-seeding: the {what} steps are not resolved for a schedule "
                             "(Reseeding.for_schedule)")
        return steps


NEVER = Reseeding(strays=())
"""No re-seeding and no recall of strays: the sampler as it ran before the recall existed, as
the shipped models' mining, the shipped student's teacher runs and the shipped evaluator's
labels were made."""


def default_stray_steps(schedule: LangevinSchedule) -> tuple[int, ...]:
    """The default recall: 20 and 10 steps before the annealed stage's last step, after it,
    and every 20 steps of the fit stage after that (49, 59, 69, 89 and 109 in the default
    schedule: grasps also drift off in the fit stage)."""
    end, last = _ends(schedule)
    return _in_reach(schedule, (end - 20, end - 10, *range(end, last, 20)))


def default_reseed_steps(schedule: LangevinSchedule) -> tuple[int, ...]:
    """The command line's default re-seeding: 20 and 10 steps before the annealed stage's last
    step, after it, and 20 fit steps later (49, 59, 69 and 89 in the default schedule)."""
    end, _ = _ends(schedule)
    return _in_reach(schedule, (end - 20, end - 10, end, end + 20))


def _ends(schedule: LangevinSchedule) -> tuple[int, int]:
    """The annealed stage's last outer step and the run's last."""
    return schedule.steps - 1, schedule.steps + schedule.fit_steps - 1


def _in_reach(schedule: LangevinSchedule, steps) -> tuple[int, ...]:
    """The ``steps`` in the annealed stage's second half or later, where the noise no longer
    spreads copies far, that have a step after them."""
    _, last = _ends(schedule)
    return tuple(t for t in steps if schedule.steps // 2 <= t < last)


def reseed(centers: torch.Tensor, rotations: torch.Tensor, score: torch.Tensor, keep: float,
           generator: torch.Generator, *, jitter_m: float = RESEED_JITTER_M,
           jitter_rad: float = RESEED_JITTER_RAD) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row of ``score (B, G)`` (lower is better), the ``G − ⌈keep·G⌉`` worst grasps become
    copies of grasps drawn uniformly from the ``⌈keep·G⌉`` best, each copy offset by
    ``N(0, jitter_m²)`` per axis and turned by ``Exp(N(0, jitter_rad²))``; the kept grasps are
    unchanged. ``centers (B, G, 3)``, ``rotations (B, G, 3, 3)``."""
    import torch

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
    c[rows, worst], r[rows, worst] = _jittered(centers[rows, donors], rotations[rows, donors],
                                               generator, jitter_m, jitter_rad)
    return c, r


def _jittered(centers: torch.Tensor, rotations: torch.Tensor, generator: torch.Generator,
              jitter_m: float, jitter_rad: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Copies of grasps ``centers (…, 3)``, ``rotations (…, 3, 3)``, each center offset by
    ``N(0, jitter_m²)`` per axis and each rotation turned by ``Exp(N(0, jitter_rad²))``."""
    import torch

    from cgdf.diffusion.lie import so3_exp

    shape = centers.shape[:-1]
    offset = jitter_m * torch.randn(*shape, 3, generator=generator)
    turn = so3_exp(jitter_rad * torch.randn(*shape, 3, generator=generator))
    return centers + offset.to(centers.dtype), turn.to(rotations.dtype) @ rotations


def cloud_spacing(cloud: torch.Tensor) -> float:
    """The median distance (m) from a point of ``cloud (N, 3)`` to its nearest other point."""
    import torch

    n = cloud.shape[0]
    if n < 2:
        return 0.0
    nearest = []
    for start in range(0, n, 1024):  # blocks of rows: a large cloud's N² would not fit
        d = torch.cdist(cloud[start:start + 1024], cloud)
        rows = torch.arange(d.shape[0])
        d[rows, rows + start] = float("inf")
        nearest.append(d.amin(dim=1))
    return float(torch.cat(nearest).median())


def stray_grasps(centers: torch.Tensor, cloud: torch.Tensor, distance: float) -> torch.Tensor:
    """``(B, G)`` whether each grasp center ``centers (B, G, 3)`` lies farther than
    ``distance`` (m) from every point of ``cloud (N, 3)``."""
    import torch

    nearest = torch.cdist(centers.reshape(-1, 3), cloud).amin(dim=1)
    return (nearest > distance).reshape(centers.shape[:2])


def recall_strays(centers: torch.Tensor, rotations: torch.Tensor, stray: torch.Tensor,
                  generator: torch.Generator, *, jitter_m: float = JITTER_M,
                  jitter_rad: float = JITTER_RAD) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row of ``stray (B, G)``, each stray grasp becomes a jittered copy (as in
    :func:`reseed`) of a grasp drawn uniformly from the row's others; a row whose grasps are all
    strays is left as it is. ``centers (B, G, 3)``, ``rotations (B, G, 3, 3)``."""
    import torch

    c, r = centers.clone(), rotations.clone()
    for row in range(stray.shape[0]):
        lost, home = torch.nonzero(stray[row])[:, 0], torch.nonzero(~stray[row])[:, 0]
        if len(lost) == 0 or len(home) == 0:
            continue
        donors = home[torch.randint(0, len(home), (len(lost),), generator=generator)]
        c[row, lost], r[row, lost] = _jittered(centers[row, donors], rotations[row, donors],
                                               generator, jitter_m, jitter_rad)
    return c, r
