"""Grasp sampling on one object: unconstrained, part-guided (the paper's contribution) and naive
constrained (the "w/o PD" ablation), for any number of target regions.

All three run the same annealed Langevin schedule (:mod:`cgdf.diffusion.langevin`) from uniform
rotations and grasp centers uniform in a box grown by a margin: by default, with regions, each
region's own box (``start="region"``); the paper's sampler starts in the whole object's box
(``start="object"``), as unconstrained sampling always does. They differ only in the energy that
steers them:

- ``none``  (unconstrained): ``E(H, k | P)``.
- ``part``  (part-guided): ``max(E(H, k | P), E(H, k | P_t))``, the gradient flowing through the
  larger branch; both contexts are read in one forward that computes everything but the
  latent features once (the query points, their embeddings), and the encoder runs once per run
  for P and once per region.
- ``naive``: ``E(H, k | P_t)`` alone, then only grasps with ``e′ < δ`` and ``e″ < δ`` are kept.

With a grasp evaluator (:mod:`cgdf.evaluator`) and ``evaluator_weight`` λ > 0, the fit steps
steer by ``E + λ·(−log P(success | H, P))`` instead: the evaluator's judgement of the grasp from
the cloud pulls it off colliding and slipping poses while the energy keeps it on its region.

Between steps (:mod:`cgdf.sampling.reseed`), grasps whose centers have left the cloud's
neighbourhood are recalled as copies of their region's other grasps (by default after steps 49,
59, 69, 89 and 109), and, when asked, each region's worst grasps are re-seeded from its best.

The energy and its gradient come from :func:`cgdf.model.first_order.energy_and_gradient` (by
hand, in cache-sized blocks, differentiating the steering branch only) unless
``gradient="autograd"`` asks for autograd through the model; both give the same values up to
float rounding. ``precision`` (:mod:`cgdf.precision`) runs the energy in bf16 autocast where
the hardware computes bf16 natively, in fp32 elsewhere.

Every step is handed to a :class:`~cgdf.runlog.sink.StepSink`, so the sampler knows nothing about
file formats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cgdf.diffusion.langevin import (START_MARGIN, StepState, initial_grasps_around,
                                     initial_grasps_in_boxes, langevin)
from cgdf.diffusion.schedule import STARTS, LangevinSchedule
from cgdf.diffusion.score import tangent_gradient
from cgdf.evaluator import GraspEvaluator
from cgdf.evaluator.network import success_log_prob
from cgdf.model import GraspEnergyModel, ShapeLatent, center_rotation_to_pose
from cgdf import precision as precisions
from cgdf.model.first_order import energy_and_gradient
from cgdf.model.noise import K_MIN, sigma
from cgdf.runlog.records import StepRecord
from cgdf.sampling.reseed import (STRAY_MARGIN, Reseeding, cloud_spacing, recall_strays,
                                  reseed, stray_grasps)
from cgdf.sampling.job import GRADIENTS

GUIDANCES = ("none", "part", "naive")


@dataclass(frozen=True)
class SamplerConfig:
    n_grasps: int = 300
    """Grasps per region (or in all, when unconstrained)."""
    guidance: str = "part"
    schedule: LangevinSchedule = LangevinSchedule()
    seed: int = 0
    margin: float = START_MARGIN
    """Start centers in a box grown by this much (m)."""
    start: str = "region"
    """Where constrained sampling draws its starting centers: in the box of the grasp's own
    region (``region``) or of the whole object (``object``, the paper's sampler)."""
    evaluator_weight: float = 0.0
    """λ of the evaluator's −log P(success) in the fit steps' energy (0: no evaluator guidance;
    above 0 the sampler needs an evaluator)."""
    precision: str = "auto"
    """The energy's arithmetic (:mod:`cgdf.model.precision`): ``auto`` (bf16 autocast where the
    hardware computes bf16 natively, else fp32), ``fp32`` or ``bf16``."""
    gradient: str = "direct"
    """How the energy is differentiated (:data:`GRADIENTS`)."""
    reseed: Reseeding = Reseeding()
    """Re-seeding between steps: each region's worst grasps from its best (default: never),
    and its strays (default: after steps 49, 59, 69, 89 and 109 of the default schedule)."""

    def __post_init__(self) -> None:
        if self.guidance not in GUIDANCES:
            raise ValueError(f"guidance: expected one of {GUIDANCES}, got {self.guidance!r}")
        if self.start not in STARTS:
            raise ValueError(f"start: expected one of {STARTS}, got {self.start!r}")
        if self.n_grasps < 1:
            raise ValueError(f"n_grasps must be >= 1, got {self.n_grasps}")
        precisions.check(self.precision)
        if self.gradient not in GRADIENTS:
            raise ValueError(f"gradient: expected one of {GRADIENTS}, got {self.gradient!r}")
        last = self.schedule.steps + self.schedule.fit_steps - 1
        for what, steps in (("re-seeding", self.reseeding.at),
                            ("the recall of strays", self.reseeding.strays)):
            if any(t >= last for t in steps):  # the last step has none after it to settle
                raise ValueError(f"{what}: steps must lie before the schedule's last ({last}), "
                                 f"got {list(steps)}")
        if not (np.isfinite(self.evaluator_weight) and self.evaluator_weight >= 0):
            raise ValueError(f"evaluator_weight must be a finite number >= 0, got "
                             f"{self.evaluator_weight}")

    @property
    def reseeding(self) -> Reseeding:
        """``reseed`` with its default re-seeding and recall steps resolved for ``schedule``."""
        return self.reseed.for_schedule(self.schedule)


@dataclass
class SampleResult:
    object_from_grasp: np.ndarray  # (R, G, 4, 4)
    e_full: np.ndarray  # (R, G) at k_min
    e_part: np.ndarray  # (R, G) at k_min (NaN when unconstrained)
    kept: np.ndarray  # (R, G) bool: e′ < δ (and e″ < δ with a region)
    threshold: float
    steps: int


def sample(model: GraspEnergyModel, cloud: np.ndarray, regions: list[np.ndarray] | None,
           config: SamplerConfig, *, threshold: float, sink=None,
           evaluator: GraspEvaluator | None = None) -> SampleResult:
    """Samples ``config.n_grasps`` grasps per region on ``cloud (N, 3)`` (object frame, m).

    ``regions`` are index arrays into the cloud (``None`` or empty for unconstrained sampling,
    which then needs ``guidance="none"``). ``threshold`` is δ: the naive mode keeps grasps with
    ``e′ < δ`` and ``e″ < δ``, and every mode reports that kept share. ``evaluator`` steers the
    fit steps when ``config.evaluator_weight > 0``.
    """
    cloud_t = _as_cloud(cloud)
    constrained = bool(regions)
    if constrained == (config.guidance == "none"):
        raise ValueError("unconstrained sampling takes guidance 'none' and no regions; "
                         "'part' and 'naive' need at least one region")
    check_evaluator(model, evaluator, config)
    model.eval()
    full, parts = model.encode_with_regions(cloud_t, regions or [])
    r_count = max(1, len(parts))
    g = torch.Generator().manual_seed(config.seed)
    if constrained and config.start == "region":
        boxes = [cloud_t[0, torch.as_tensor(r)] for r in regions]
        lo = torch.stack([b.amin(dim=0) for b in boxes]) - config.margin
        hi = torch.stack([b.amax(dim=0) for b in boxes]) + config.margin
        c0, r0 = initial_grasps_in_boxes(lo, hi, config.n_grasps, g)
    else:
        c0, r0 = initial_grasps_around(cloud_t.expand(r_count, -1, -1), config.n_grasps, g,
                                       config.margin)
    device = model.query_offsets.device.type
    energy = _GuidedEnergy(model, full, parts, config.guidance, gradient=config.gradient,
                           precision=precisions.resolve(config.precision, device))
    if config.evaluator_weight > 0 or config.reseeding.needs_evaluator:
        energy.add_evaluator(evaluator, cloud_t, config.evaluator_weight)

    def on_step(state: StepState) -> None:
        if sink is not None:
            sink.step(energy.record(state))

    plan = config.reseeding
    stray_distance = STRAY_MARGIN + cloud_spacing(cloud_t[0]) if plan.strays else None

    def after_step(t: int, c: torch.Tensor, r: torch.Tensor):
        if t in plan.strays:
            c, r = recall_strays(c, r, stray_grasps(c, cloud_t[0], stray_distance), g)
        if t in plan.at:
            c, r = reseed(c, r, energy.score(c, r, plan.by), plan.keep, g)
        return c, r

    c, r = langevin(energy, c0, r0, model.config.translation_unit, config.schedule, g, on_step,
                    after_step)
    k = torch.full(c.shape[:2], K_MIN)
    e_full, e_part = energy.both(c, r, k)
    kept = e_full < threshold
    if constrained:
        kept &= e_part < threshold
    poses = center_rotation_to_pose(c, r, model.grasp_center)
    return SampleResult(poses.double().numpy(), e_full.numpy(), e_part.numpy(), kept.numpy(),
                        float(threshold), len(config.schedule.phases()))


class _GuidedEnergy:
    """The energy a guidance mode steers by, plus both branches for the log."""

    def __init__(self, model: GraspEnergyModel, full: ShapeLatent, parts: list[ShapeLatent],
                 guidance: str, *, gradient: str = "direct", precision: str = "fp32") -> None:
        self.model, self.guidance, self.gradient = model, guidance, gradient
        self.device = model.query_offsets.device.type
        self.precision = precision
        r = max(1, len(parts))
        self.full = ShapeLatent(full.features.expand(r, *full.features.shape[1:]),
                                full.center.expand(r, 3))
        self.parts = None
        self.latent = self.full
        if parts:
            self.parts = ShapeLatent(torch.cat([p.features for p in parts]),
                                     torch.cat([p.center for p in parts]))
            self.latent = ShapeLatent(torch.cat([self.full.features, self.parts.features]),
                                      torch.cat([self.full.center, self.parts.center]))
        # The context that steers: the larger energy (part), P_t (naive) or P (unconstrained).
        self.steer = {"part": None, "naive": 1}.get(guidance, 0) if parts else 0
        self._last: tuple[torch.Tensor, torch.Tensor] | None = None
        self.evaluator, self.eval_cloud, self.eval_weight = None, None, 0.0
        self.eval_normals = None

    def add_evaluator(self, evaluator: GraspEvaluator, cloud: torch.Tensor,
                      weight: float) -> None:
        """Adds ``weight · (−log P(success))`` to the steering energy in the fit steps (none at
        weight 0, where the evaluator only scores grasps for re-seeding)."""
        self.evaluator, self.eval_weight = evaluator, weight
        self.eval_cloud = cloud.expand(self.full.center.shape[0], -1, -1)
        normals = evaluator.normals_of(cloud)
        self.eval_normals = None if normals is None else normals.expand_as(self.eval_cloud)

    def _evaluator_cost(self, c: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        poses = center_rotation_to_pose(c, r, self.model.grasp_center)
        emb = self.evaluator.embed(self.eval_cloud, poses, normals=self.eval_normals)
        return -success_log_prob(self.evaluator.grasp_logits(emb))

    def score(self, c: torch.Tensor, r: torch.Tensor, by: str) -> torch.Tensor:
        """``(R, G)`` grasp scores for re-seeding, lower is better: the evaluator's
        −log P(success) or the steering energy at ``k_min``."""
        if by == "evaluator":
            with torch.no_grad():
                return self._evaluator_cost(c, r)
        e_full, e_part = self.both(c, r, torch.full(c.shape[:2], K_MIN))
        if self.guidance == "part":
            return torch.maximum(e_full, e_part)
        return e_part if self.guidance == "naive" else e_full

    def _split(self, e: torch.Tensor):
        """``(e′, e″)`` from the energies of all contexts (``e″`` NaN without regions)."""
        e = e.float()
        if self.parts is None:
            return e, torch.full_like(e, float("nan"))
        b = self.full.center.shape[0]
        return e[:b], e[b:]

    def both(self, c: torch.Tensor, r: torch.Tensor, k: torch.Tensor):
        """``(e′, e″)`` without gradients."""
        with torch.no_grad(), precisions.autocast(self.precision, self.device):
            return self._split(self.model.energy_at(self.latent, c, r, k))

    def __call__(self, c: torch.Tensor, r: torch.Tensor, k: torch.Tensor):
        """Steering energy ``(R, G)`` and its tangent gradient ``(R, G, 6)``: part-guided steers
        by the larger branch, naive by e″ alone, unconstrained by e′; in the fit steps the
        evaluator's cost is added when there is one."""
        unit = self.model.config.translation_unit
        if self.gradient == "direct":
            with precisions.autocast(self.precision, self.device):
                e_all, pick, g_c, g_w = energy_and_gradient(self.model, self.latent, c, r, k,
                                                            self.steer)
            e_full, e_part = self._split(e_all)
            e = e_full if self.parts is None else torch.stack([e_full, e_part]).gather(
                0, pick.unsqueeze(0))[0]
            grad = torch.cat([unit * g_c, g_w], dim=-1)
        else:
            e, grad, (e_full, e_part) = self._autograd(c, r, k)
        # The fit steps run at k_min (in float32); the last annealed step is far above.
        if self.eval_weight > 0 and float(k.max()) < 2 * K_MIN:
            cost, g_cost = tangent_gradient(
                lambda cv, rv: self.eval_weight * self._evaluator_cost(cv, rv), c, r, unit)
            e, grad = e + cost.detach(), grad + g_cost
        self._last = (e_full, e_part)
        return e.detach(), grad

    def _autograd(self, c: torch.Tensor, r: torch.Tensor, k: torch.Tensor):
        branches = {}

        def steer(cv: torch.Tensor, rv: torch.Tensor) -> torch.Tensor:
            with precisions.autocast(self.precision, self.device):
                e = self.model.energy_at(self.latent, cv, rv, k)
            e_full, e_part = self._split(e)
            branches["both"] = (e_full.detach(), e_part.detach())
            if self.guidance == "part":
                return torch.maximum(e_full, e_part)
            return e_part if self.guidance == "naive" else e_full

        e, grad = tangent_gradient(steer, c, r, self.model.config.translation_unit)
        return e.float(), grad.float(), branches["both"]

    def record(self, state: StepState) -> StepRecord:
        e_full, e_part = self._last  # from the evaluation at exactly these poses
        poses = center_rotation_to_pose(state.centers, state.rotations, self.model.grasp_center)
        return StepRecord(
            step=state.step, k=state.k, sigma=float(sigma(torch.tensor(state.k))),
            step_size=state.step_size, object_from_grasp=poses.double().numpy(),
            e_full=e_full.numpy(),
            e_part=e_part.numpy(), active_part=(e_part > e_full).numpy(),
            grad_norm=state.grad_norm.numpy())


def check_evaluator(model: GraspEnergyModel, evaluator: GraspEvaluator | None,
                    config: SamplerConfig) -> None:
    """Refuses an evaluator (or its absence) that cannot serve ``config`` with ``model``."""
    if config.evaluator_weight > 0 and evaluator is None:
        raise ValueError("evaluator guidance (evaluator_weight > 0) needs an evaluator")
    if config.reseeding.needs_evaluator and evaluator is None:
        raise ValueError("re-seeding by the evaluator needs an evaluator")
    if evaluator is not None and evaluator.config.gripper != model.config.gripper:
        raise ValueError(f"the evaluator judges the {evaluator.config.gripper!r} gripper, the "
                         f"model samples for {model.config.gripper!r}")
    if (config.evaluator_weight > 0 or config.reseeding.needs_evaluator) \
            and evaluator.config.region_bit:
        raise ValueError("this evaluator reads target regions (a VCGS evaluator); guidance and "
                         "re-seeding take one that judges grasps from the cloud alone (to rank "
                         "by it alone, sample with --reseed none)")


def _as_cloud(cloud) -> torch.Tensor:
    a = np.asarray(cloud, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
        raise ValueError(f"cloud: expected shape (N, 3) with N > 0, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("cloud: non-finite coordinates")
    return torch.as_tensor(a, dtype=torch.float32).unsqueeze(0)
