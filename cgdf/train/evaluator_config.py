"""The settings of the evaluator's labelling and training (plain dataclasses: the command line
reads their defaults without loading torch)."""

from __future__ import annotations

import math
from dataclasses import dataclass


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

    def __post_init__(self) -> None:
        for name in ("part_grasps", "free_grasps", "regions", "region_size", "cloud_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"label settings: {name} must be >= 1, got {getattr(self, name)}")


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
    eval_every: int = 250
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
        if self.pairs_per_object < 0 or not math.isfinite(self.lr) or self.lr <= 0:
            raise ValueError("evaluator training: pairs_per_object must be >= 0 and lr > 0")
