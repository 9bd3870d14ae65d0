"""The settings of the evaluator's labelling (the generator's samples, :class:`LabelSettings`, or
the dataset's grasps on target regions, :class:`DatasetLabelSettings`) and training (plain
dataclasses: the command line reads their defaults without loading torch)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from cgdf.config_checks import check_counts
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.sampling.reseed import NEVER, Reseeding


@dataclass(frozen=True)
class LabelSettings:
    """How the generator is run on each object and which grasps are labelled."""

    part_grasps: int = 32
    """Part-guided grasps per region."""
    free_grasps: int = 64
    """Unconstrained grasps."""
    regions: int = 2
    region_size: int = 100
    cloud_points: int = 1000
    snapshot_steps: tuple[int, ...] = (70, 80, 90)
    """Steps of the schedule whose grasps are labelled too (the first fit steps by default)."""
    perturb_translation: float = 0.01
    """Standard deviation (m) of the perturbation of each final grasp."""
    perturb_rotation: float = 0.15
    """Standard deviation (rad) of its rotation angle."""
    random_pairs: int = 256
    """Random pairs among all grasps, and as many again among the good ones."""
    start: str = "region"
    evaluator_weight: float = 0.0
    """Evaluator guidance λ of the part-guided runs (0: none). Above 0, or with ``reseed``, the
    generator samples as the guided sampler does, with an evaluator (the labeller's
    ``evaluator``): its labels then hold the poses that evaluator steers grasps to, its own
    false positives among them."""
    reseed: Reseeding = NEVER
    """Re-seeding of every run (the unconstrained ones unguided, as the eval table does); no
    recall of strays unless asked, as the shipped evaluator's labels were made."""

    @property
    def needs_evaluator(self) -> bool:
        return self.evaluator_weight > 0 or self.reseed.needs_evaluator

    def key(self) -> dict:
        """The settings as the labels record them; the sampler's guidance and re-seeding only
        when used, so labels made before they existed keep their key."""
        d = asdict(self)
        if self.evaluator_weight == 0:
            del d["evaluator_weight"]
        d["reseed"] = self.reseed.for_schedule(LangevinSchedule()).key()
        if d["reseed"] is None:
            del d["reseed"]
        return d

    def __post_init__(self) -> None:
        check_counts(self, "label settings: ", ("part_grasps", "free_grasps", "regions",
                                                "region_size", "cloud_points"))
        if not (math.isfinite(self.evaluator_weight) and self.evaluator_weight >= 0):
            raise ValueError(f"label settings: evaluator_weight must be a finite number >= 0, "
                             f"got {self.evaluator_weight}")


@dataclass(frozen=True)
class DatasetLabelSettings:
    """How the dataset's own grasps on each object's target regions are labelled (VCGS's way of
    training its evaluator; ``cgdf evaluator label --source dataset``)."""

    regions_per_object: int = 16
    """Regions per object, drawn from its region file (all of them when it has fewer)."""
    positives: int = 32
    """Dataset grasps per region (its good arms; all of them when it has fewer)."""
    perturbations: int = 2
    """Perturbed copies of each positive; those the exact checks fail are the hard negatives."""
    perturb_translation: float = 0.03
    """Half-width (m) of the uniform shift along each axis (VCGS's ±3 cm)."""
    perturb_rotation: tuple[float, float, float] = (0.6, 0.6, 0.2)
    """Half-widths (rad) of the uniform turns about the gripper's closing, approach and normal
    axes (VCGS's ±0.6, ±0.6 and ±0.2 rad about the Panda's same axes)."""
    random_grasps: int = 32
    """Random poses per region: uniform rotations, centres near a cloud point."""
    random_on_region: float = 0.5
    """Share of the random poses centred near a point of their region (the rest: near any
    point of the object)."""
    random_spread: float = 0.03
    """Standard deviation (m) of a random pose's centre about its cloud point."""
    random_pairs: int = 256
    """Random pairs among all grasps, and as many again among the good ones."""

    def __post_init__(self) -> None:
        check_counts(self, "label settings: ", ("regions_per_object", "positives"))
        for name in ("perturbations", "random_grasps", "random_pairs"):
            if getattr(self, name) < 0:
                raise ValueError(f"label settings: {name} must be >= 0, got {getattr(self, name)}")
        numbers = (self.perturb_translation, self.random_spread, *self.perturb_rotation)
        if len(self.perturb_rotation) != 3 or not all(math.isfinite(x) and x >= 0
                                                      for x in numbers):
            raise ValueError("label settings: perturb_translation, random_spread and the three "
                             "perturb_rotation half-widths must be finite and >= 0")
        if not 0 <= self.random_on_region <= 1:
            raise ValueError(f"label settings: random_on_region is a share in [0, 1], got "
                             f"{self.random_on_region}")


@dataclass(frozen=True)
class EvaluatorTrainConfig:
    steps: int = 3000
    batch_objects: int = 8
    grasps_per_object: int = 96
    pairs_per_object: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    set_weight: float = 1.0
    """Weight of the pairs' force-closure loss beside the grasps'."""
    cloud_points: int = 1000
    cloud_spread: float = 2.0
    """Each step's clouds have between ``cloud_points / cloud_spread`` and ``cloud_points ·
    cloud_spread`` points (log-uniform), so the scores hold for sparser and denser clouds than
    the sampler's."""
    adversarial_grasps: int = 0
    """Per object and step, drawn grasps that first climb the evaluator on the step's cloud
    and join the batch with the exact checks' labels of where they end
    (:mod:`cgdf.train.adversarial`); 0: none."""
    adversarial_steps: int = 5
    adversarial_step: tuple[float, float] = (0.004, 0.04)
    """Each climbing step's move of the grasp center (m) and turn about it (rad)."""
    eval_every: int = 250
    """Steps between validations and checkpoints."""
    max_minutes: float = 0.0
    """Stop (with a checkpoint) after this wall time; 0: no limit."""
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("steps", "batch_objects", "grasps_per_object", "cloud_points",
                     "eval_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"evaluator training: {name} must be >= 1, "
                                 f"got {getattr(self, name)}")
        if not (math.isfinite(self.cloud_spread) and self.cloud_spread >= 1):
            raise ValueError(f"evaluator training: cloud_spread must be >= 1, got "
                             f"{self.cloud_spread}")
        if not 0 <= self.adversarial_grasps <= self.grasps_per_object \
                or self.adversarial_steps < 1:
            raise ValueError(f"evaluator training: adversarial_grasps must lie in [0, "
                             f"grasps_per_object = {self.grasps_per_object}] and "
                             f"adversarial_steps be >= 1, got {self.adversarial_grasps} and "
                             f"{self.adversarial_steps}")
        if len(self.adversarial_step) != 2 or not all(
                math.isfinite(x) and x > 0 for x in self.adversarial_step):
            raise ValueError(f"evaluator training: adversarial_step is (metres, radians) > 0, "
                             f"got {self.adversarial_step}")
        if self.pairs_per_object < 0 or not math.isfinite(self.lr) or self.lr <= 0:
            raise ValueError("evaluator training: pairs_per_object must be >= 0 and lr > 0")

    @property
    def val_every(self) -> int:  # the step loop's names (cgdf.train.loop)
        return self.eval_every

    @property
    def checkpoint_every(self) -> int:
        return self.eval_every

    @classmethod
    def from_dict(cls, d: dict) -> "EvaluatorTrainConfig":
        """The settings as a checkpoint records them (``asdict``)."""
        return cls(**{**d, "adversarial_step": tuple(d["adversarial_step"])})
