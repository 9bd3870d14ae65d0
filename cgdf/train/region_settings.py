"""How ``cgdf dataset regions`` draws regions (no numpy or torch: the command line reads the
defaults). :mod:`cgdf.train.region_data` draws them."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from cgdf.config_checks import check_numbers

ON_REGION_DISTANCE = 0.03
"""How near (m) a grasp centre must be to a region point for the grasp to be one of the region's
positives (:mod:`cgdf.train.region_data` says why not TG's 6 cm or CONG's 2 mm)."""


@dataclass(frozen=True)
class RegionSettings:
    """How regions are drawn; every field decides the files' contents."""

    points: int = 1000
    """Surface points of the cloud the regions are drawn on (the sampler's cloud size)."""
    per_object: int = 32
    """Regions drawn per object, before those without a grasp are dropped."""
    knn: int = 100
    """Points of a kNN region (the paper's random regions: 100 of a 1000-point cloud)."""
    radius_share: float = 0.5
    """Share of the regions grown as a ball instead, of radius ``U(0, R)`` with ``R`` half the
    cloud's box diagonal (CONG's rule)."""
    distance: float = ON_REGION_DISTANCE
    """On-region test: grasp centre within this (m) of a region point."""
    min_quality: float = 0.5
    """Only arms of pairs with ``0.5 FC + 0.4 Dex + 0.1 Tor`` at least this are positives (the
    paper's rule, as :class:`cgdf.data.torch_dataset.GraspDataset` uses it)."""
    seed: int = 0

    def __post_init__(self) -> None:
        check_numbers(self, "regions: ", may_be_zero=("radius_share", "min_quality", "seed"))
        for name in ("points", "per_object", "knn", "seed"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"regions: {name} must be an integer, got {getattr(self, name)}")
        if self.knn > self.points:
            raise ValueError(f"regions: knn ({self.knn}) exceeds the cloud's points "
                             f"({self.points})")
        if self.radius_share > 1:
            raise ValueError(f"regions: radius_share is a share in [0, 1], got "
                             f"{self.radius_share}")

    def to_dict(self) -> dict:
        return asdict(self)
