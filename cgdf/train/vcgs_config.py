"""What a VCGS training run is told (no torch: the command line reads the defaults). The
options it shares with :class:`cgdf.train.TrainConfig` have the same defaults, so
``cgdf train --arch vcgs`` without them trains with these."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from cgdf.config_checks import check_numbers


@dataclass(frozen=True)
class VcgsTrainConfig:
    steps: int = 4000
    batch_objects: int = 4
    regions_per_object: int = 4
    """Regions drawn per object and step (each a cloud with its own region bits)."""
    grasps_per_region: int = 32
    """Positives per region and step (drawn with replacement when a region has fewer)."""
    cloud_points: int = 1000
    """Points of each training cloud, drawn from the region file's cloud (all of them when it
    has no more)."""
    lr: float = 1e-3
    warmup_steps: int = 100
    min_lr_ratio: float = 0.05
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    beta: float = 0.01
    """Weight of the KL term against the reconstruction (mean L1 of the control points, m)."""
    augment: bool = True
    """Turn each step's cloud and grasps by one random rotation about the object's origin."""
    val_every: int = 250
    val_batches: int = 4
    checkpoint_every: int = 250
    max_minutes: float = 0.0
    """Stop (with a checkpoint) after this wall time; 0 = no limit."""
    seed: int = 0

    def __post_init__(self) -> None:
        check_numbers(self, "VcgsTrainConfig.", skip=("augment",),
                      may_be_zero=("weight_decay", "max_minutes", "seed", "warmup_steps",
                                   "beta"))
        if not isinstance(self.augment, bool):
            raise ValueError(f"VcgsTrainConfig.augment must be true or false, got "
                             f"{self.augment!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "VcgsTrainConfig":
        """The config of :meth:`to_dict`; unknown keys are ignored."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})
