"""What :mod:`cgdf.train.distill` needs to know: the student's points and the fit."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from cgdf.config_checks import check_counts, check_numbers


@dataclass(frozen=True)
class DistillConfig:
    query_points: int = 8
    """Student points on the gripper (the teacher's small config has 16)."""
    closing_points: int = 5
    """Student points between the jaws (0 to 6; the teacher's small config has 5)."""
    steps: int = 3000
    lr: float = 1e-3
    batch: int = 512
    """Poses per optimiser step."""
    poses_per_object: int = 1024
    """Recorded poses per training object the head is fitted at (each read in two contexts)."""
    gradient_weight: float = 0.1
    """Weight of the tangent-gradient match against the energy match (each divided by the
    teacher's own spread over the fitted poses: the energy's variance, the gradient's mean
    square)."""
    trajectory_grasps: int = 32
    """Grasps per region of each training object's recorded teacher run."""
    record_every: int = 4
    """Outer sampler steps between recorded ones."""
    regions: int = 2
    region_points: int = 100
    cloud_points: int = 1000
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.closing_points <= 6:
            raise ValueError(f"closing_points must be in 0..6, got {self.closing_points}")
        check_counts(self, "DistillConfig.", ("query_points", "steps", "batch",
                                              "poses_per_object", "trajectory_grasps",
                                              "record_every", "regions", "region_points",
                                              "cloud_points"))
        check_numbers(self, "DistillConfig.", skip=("seed",), may_be_zero=("closing_points",))

    def to_dict(self) -> dict:
        return asdict(self)
