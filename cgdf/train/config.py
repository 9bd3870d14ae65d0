"""What a training run is told: the optimisation, the losses, and (nested) the mining of the
model's own failed samples. Every default of ``cgdf train`` lives here."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from cgdf.config_checks import check_choices, check_numbers
from cgdf.diffusion.schedule import NOISE_DRAWS, SCORE_WEIGHTINGS, STARTS

MINING_NOISES = ("constant", "ramp")
MINING_CHOICES = {"noise": MINING_NOISES, "start": STARTS}
"""The fields of :class:`MiningConfig` that name one of a few choices, with them."""
TRAIN_CHOICES = {"noise_draw": NOISE_DRAWS, "score_weighting": SCORE_WEIGHTINGS}
"""The fields of :class:`TrainConfig` that name one of a few choices, with them."""


@dataclass(frozen=True)
class MiningConfig:
    """Negatives mined from the model's own samples (:class:`cgdf.train.mining.NegativeMiner`)."""

    per_object: int = 0
    """Of each object's hard negatives, how many are the model's own failed samples; 0 = off."""
    every: int = 4
    """Steps between mining rounds; a round samples on that step's objects."""
    grasps: int = 32
    """Grasps sampled per object and round."""
    steps: int = 35
    fit_steps: int = 25
    """The mining sampler's schedule: a shorter one than sampling's 70 + 50."""
    colliding_share: float = 0.0
    """Of the ``per_object`` draws, this share comes from the pool's colliding failures (when
    it has any; the rest are drawn from the whole pool): a dual-arm pair fails when either arm
    collides, so collisions may deserve more weight than their share among the failures."""
    guided_share: float = 0.0
    """Of each round's ``grasps``, this share is sampled part-guided onto one random region of
    the item's cloud (the rest unconstrained)."""
    noise_scale: float = 0.5
    """The mining sampler's noise at its first annealed step (SE3DiF's 0.5)."""
    noise: str = "constant"
    """``constant``: ``noise_scale`` at every annealed step, as every shipped recipe mined;
    ``ramp``: falling to the sampler's default last noise (0.2), as ``cgdf sample`` does."""
    start: str = "object"
    """Where the part-guided mining grasps start: in the whole object's box (``object``, as every
    shipped recipe mined) or in their region's (``region``, as ``cgdf sample`` does)."""

    def __post_init__(self) -> None:
        check_numbers(self, "MiningConfig.", skip=tuple(MINING_CHOICES), may_be_zero=(
            "per_object", "colliding_share", "guided_share", "noise_scale"))
        check_choices(self, "MiningConfig.", MINING_CHOICES)
        for name in ("colliding_share", "guided_share"):
            if getattr(self, name) > 1:
                raise ValueError(f"MiningConfig.{name} is a share in [0, 1], got "
                                 f"{getattr(self, name)}")
            if getattr(self, name) and not self.per_object:
                raise ValueError(f"MiningConfig.{name} needs per_object > 0 (without mining it "
                                 "would do nothing)")


_FLAT_MINING = {"mined_negatives": "per_object", "mine_every": "every", "mine_grasps": "grasps",
                "mine_steps": "steps", "mine_fit_steps": "fit_steps",
                "mined_colliding": "colliding_share", "mined_guided": "guided_share",
                "mine_noise_scale": "noise_scale"}
"""How checkpoints written before :class:`MiningConfig` existed spelled its fields."""


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 4000
    batch_objects: int = 4
    grasps_per_object: int = 32
    cloud_points: int = 1000
    sdf_points: int = 500
    lr: float = 1e-3
    warmup_steps: int = 100
    min_lr_ratio: float = 0.05
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    sdf_weight: float = 1.0
    negatives_per_object: int = 16
    """Hard negatives per object (near misses that collide or are not antipodal; 0 = off)."""
    negative_weight: float = 0.2
    """Weight of ``softplus(E(good) − E(near miss))`` at the smallest noise level."""
    random_negatives: int = 0
    """Of each object's ``negatives_per_object``, how many are random poses (centers uniform in
    the cloud's box grown by 5 cm, uniform rotations: the sampler's starts and the energy AUC's
    negatives); they take the last places, after the near misses, and mined ones the first."""
    noise_draw: str = "uniform_k"
    """Diffusion times: ``uniform_k`` (SE3DiF) or ``log_sigma``; see ``NOISE_DRAWS``."""
    score_weighting: str = "none"
    """``none`` (``|∇E − z/σ|``, SE3DiF) or ``sigma`` (``|σ∇E − z|``)."""
    mining: MiningConfig = field(default_factory=MiningConfig)
    val_every: int = 250
    val_batches: int = 4
    checkpoint_every: int = 250
    max_minutes: float = 0.0
    """Stop (with a checkpoint) after this wall time; 0 = no limit."""
    seed: int = 0

    def __post_init__(self) -> None:
        check_choices(self, "TrainConfig.", TRAIN_CHOICES)
        check_numbers(self, "TrainConfig.", skip=(*TRAIN_CHOICES, "mining"),
                      may_be_zero=("weight_decay", "max_minutes", "seed", "warmup_steps",
                                   "negatives_per_object", "negative_weight",
                                   "random_negatives"))
        mined = self.mining.per_object
        if mined + self.random_negatives > self.negatives_per_object:
            raise ValueError(f"mined negatives + TrainConfig.random_negatives ({mined} + "
                             f"{self.random_negatives}) cannot exceed negatives_per_object "
                             f"({self.negatives_per_object})")
        for name, value in (("mining.per_object", mined),
                            ("random_negatives", self.random_negatives)):
            if value and not self.negative_weight:
                raise ValueError(f"TrainConfig.{name} needs negative_weight > 0 (they enter the "
                                 "energy contrast)")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """The config of :meth:`to_dict`, or of a checkpoint written before mining was nested
        (its flat ``mined_*`` / ``mine_*`` keys); unknown keys are ignored."""
        mining = dict(d.get("mining") or {})
        mining.update({new: d[old] for old, new in _FLAT_MINING.items() if old in d})
        known = {f.name for f in fields(MiningConfig)}
        top = {f.name for f in fields(cls)} - {"mining"}
        return cls(**{k: v for k, v in d.items() if k in top},
                   mining=MiningConfig(**{k: v for k, v in mining.items() if k in known}))
