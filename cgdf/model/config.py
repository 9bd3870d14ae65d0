"""Model sizes. ``small`` trains on a 2-core CPU within an hour; ``paper`` has the peers' sizes
(VN hidden 128, c_dim 44, 5 blocks, 32² planes, depth-5 U-Net, 8 × 512 feature MLP, 30 query
points) and is meant for a GPU."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from cgdf.config_checks import check_numbers

ARCHS = ("cgdf", "se3diff")
ENERGY_SCALINGS = ("none", "sigma")


SIZE_LIMITS = {"n_query_points": 256, "vn_hidden": 1024, "c_dim": 512, "n_blocks": 32,
               "knn": 64, "plane_resolution": 256, "unet_depth": 8, "unet_width": 512,
               "mlp_hidden": 4096, "mlp_layers": 32, "point_features": 64,
               "energy_hidden": 4096, "time_features": 1024}
"""Upper bounds on a model's sizes, far above the paper's (32³ planes at most 64 wide): a
checkpoint or command asking for more is refused before memory is allocated."""


@dataclass(frozen=True)
class ModelConfig:
    arch: str = "cgdf"
    """``cgdf`` (tri-plane features) or ``se3diff`` (one global latent, the baseline)."""
    gripper: str = "da2"
    n_query_points: int = 16
    """Points on the gripper (from the kinematics core's model) where features are read."""
    n_closing_points: int = 5
    """Further points between the open jaws (the grasp center first), where the object must be
    for a grasp to close on it (0 to 6)."""
    vn_hidden: int = 32
    c_dim: int = 16
    """VN channels of the per-point code; the plane features have ``3 · c_dim`` channels."""
    n_blocks: int = 3
    knn: int = 10
    plane_resolution: int = 32
    unet_depth: int = 3
    unet_width: int = 32
    mlp_hidden: int = 128
    mlp_layers: int = 4
    """Feature-MLP layers; the input is concatenated back in before layer ``mlp_layers // 2``."""
    point_features: int = 7
    """Outputs per query point (channel 0 is the SDF)."""
    energy_hidden: int = 256
    time_features: int = 32
    plane_half_extent: float = 0.6
    """Half side of the plane box (m) around the cloud's box center: a 1 m object fits with 10 cm
    to spare; query points beyond read the border features."""
    translation_unit: float = 0.125
    """Metres per unit of the diffusion's translation coordinate (the peers' ×8)."""
    sdf_clip: float = 0.1
    """SDF targets and predictions are compared clipped to ±this (m)."""
    energy_scaling: str = "none"
    """``none``: the energy is the head's raw output (SE3DiF). ``sigma``: the output divided by
    ``σ(k)``, so the network produces gradients of one size at every noise level while ``∇E``
    grows as ``1/σ`` (31× at ``k_min``), as the score must. ``sigma`` makes the energy far
    steeper at small noise and wants a sampler ``fit_step`` of about 3e-4 (how it compared:
    docs/training.md)."""

    def __post_init__(self) -> None:
        if self.arch not in ARCHS:
            raise ValueError(f"arch: expected one of {ARCHS}, got {self.arch!r}")
        if self.energy_scaling not in ENERGY_SCALINGS:
            raise ValueError(f"energy_scaling: expected one of {ENERGY_SCALINGS}, "
                             f"got {self.energy_scaling!r}")
        for name, limit in SIZE_LIMITS.items():
            value = getattr(self, name)
            if isinstance(value, int) and value > limit:
                raise ValueError(f"ModelConfig.{name} must be <= {limit}, got {value} (a model "
                                 f"this size would not fit in memory)")
        if not 0 <= self.n_closing_points <= 6:
            raise ValueError(f"ModelConfig.n_closing_points must be in 0..6, "
                             f"got {self.n_closing_points}")
        check_numbers(self, "ModelConfig.",
                      skip=("arch", "gripper", "energy_scaling", "n_closing_points"))
        halvings = 2 ** (self.unet_depth - 1)
        if self.arch == "cgdf" and self.plane_resolution % halvings:
            raise ValueError(f"ModelConfig.plane_resolution must be a multiple of {halvings} (the "
                             f"U-Net halves it {self.unet_depth - 1} times), "
                             f"got {self.plane_resolution}")

    @property
    def n_points(self) -> int:
        """All query points per grasp."""
        return self.n_query_points + self.n_closing_points

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"model config: unknown keys {sorted(unknown)}")
        return cls(**d)


SMALL = ModelConfig()
PAPER = ModelConfig(n_query_points=30, vn_hidden=128, c_dim=44, n_blocks=5, knn=20,
                    plane_resolution=32, unet_depth=5, unet_width=64, mlp_hidden=512,
                    mlp_layers=8, energy_hidden=512, time_features=132)
PRESETS = {"small": SMALL, "paper": PAPER}


def preset(name: str, arch: str = "cgdf") -> ModelConfig:
    if name not in PRESETS:
        raise ValueError(f"config: expected one of {sorted(PRESETS)}, got {name!r}")
    return replace(PRESETS[name], arch=arch)
