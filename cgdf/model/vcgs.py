"""VCGS, the constrained CVAE grasp sampler (the baseline of issue 25).

A PointNet reads the object's cloud, each point carrying an "in region" bit, and max-pools its
point features twice: over all points and over the region's points. The encoder
``q(z | cloud, region, grasp)`` maps the pooled features and one arm's grasp to a diagonal
Gaussian over ``z``; the decoder ``p(grasp | z, cloud, region)`` maps the features and ``z`` to
the arm's grasp centre and a 6-D rotation (the first two columns of the rotation, made
orthonormal by Gram–Schmidt). Sampling decodes ``z ~ N(0, I)`` (:func:`sample_vcgs`).

Frames: clouds and poses are ``object_from_grasp`` in metres in the caller's frame. The PointNet
sees the cloud relative to its box centre; grasp centres are read and written as offsets from
the region's mean point (``grasp_origin="region"``, our choice) or from the cloud's box centre
(``"cloud"``, VCGS's, which leaves the network to find the region from the bits alone); all in
units of ``position_unit`` (stored with the config in the checkpoint), and every output is
mapped back.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields

import numpy as np
import torch
from torch import nn

from cgdf import kin
from cgdf.config_checks import check_numbers

ARCH = "vcgs"
GRASP_ORIGINS = ("region", "cloud")
GRASP_FEATURES = 9
"""Grasp centre (3) and the rotation's first two columns (6), the encoder's grasp input and the
decoder's output."""


@dataclass(frozen=True)
class VcgsConfig:
    """The network's sizes. ``small`` trains on a CPU; ``paper`` is a GPU-sized PointNet (VCGS
    itself uses PointNet++)."""

    arch: str = ARCH
    gripper: str = "da2"
    """Whose grasp centre and control points the poses refer to."""
    point_widths: tuple[int, ...] = (64, 128, 256)
    """Widths of the PointNet's shared per-point layers (input: position and region bit)."""
    latent_dim: int = 4
    hidden: int = 256
    layers: int = 3
    """Hidden layers of the encoder's and of the decoder's MLP, each ``hidden`` wide."""
    n_control_points: int = 16
    """Points on the gripper (:meth:`cgdf.kin.Gripper.query_points`) the reconstruction loss
    compares."""
    position_unit: float = 0.5
    """Metres per unit of the network's positions."""
    grasp_origin: str = "region"
    """Where grasp centres are measured from: ``region`` (the region's mean point) or ``cloud``
    (the cloud's box centre, as VCGS: only the bits tell the network where the region is)."""

    def __post_init__(self) -> None:
        if self.arch != ARCH:
            raise ValueError(f"VcgsConfig.arch must be {ARCH!r}, got {self.arch!r}")
        if self.grasp_origin not in GRASP_ORIGINS:
            raise ValueError(f"VcgsConfig.grasp_origin: expected one of {GRASP_ORIGINS}, "
                             f"got {self.grasp_origin!r}")
        if self.gripper not in kin.GRIPPERS:
            raise ValueError(f"VcgsConfig.gripper: expected one of {kin.GRIPPERS}, "
                             f"got {self.gripper!r}")
        widths = self.point_widths
        if not widths or not all(isinstance(w, int) and 0 < w <= 4096 for w in widths):
            raise ValueError(f"VcgsConfig.point_widths must be integers in 1..4096, got {widths}")
        check_numbers(self, "VcgsConfig.", skip=("arch", "gripper", "point_widths",
                                                 "grasp_origin"))
        for name, limit in (("latent_dim", 256), ("hidden", 8192), ("layers", 32),
                            ("n_control_points", 256)):
            if getattr(self, name) > limit:
                raise ValueError(f"VcgsConfig.{name} must be <= {limit}, got "
                                 f"{getattr(self, name)}")

    def to_dict(self) -> dict:
        return {**asdict(self), "point_widths": list(self.point_widths)}

    @classmethod
    def from_dict(cls, d: dict) -> "VcgsConfig":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"VCGS config: unknown keys {sorted(unknown)}")
        d = dict(d)
        if "point_widths" in d:
            d["point_widths"] = tuple(d["point_widths"])
        return cls(**d)


PRESETS = {"small": VcgsConfig(),
           "paper": VcgsConfig(point_widths=(64, 128, 256, 512, 1024), hidden=512, layers=4)}


def vcgs_preset(name: str) -> VcgsConfig:
    if name not in PRESETS:
        raise ValueError(f"config: expected one of {sorted(PRESETS)}, got {name!r}")
    return PRESETS[name]


def _mlp(d_in: int, hidden: int, layers: int, d_out: int) -> nn.Sequential:
    parts: list[nn.Module] = []
    for _ in range(layers):
        parts += [nn.Linear(d_in, hidden), nn.ReLU()]
        d_in = hidden
    return nn.Sequential(*parts, nn.Linear(d_in, d_out))


class PointNet(nn.Module):
    """Shared per-point layers on ``(position, in-region bit)``, max-pooled over all points and
    over the region's points: ``(B, P, 3), (B, P) -> (B, 2 · widths[-1])``."""

    def __init__(self, widths: tuple[int, ...]) -> None:
        super().__init__()
        parts: list[nn.Module] = []
        d_in = 4
        for w in widths:
            parts += [nn.Linear(d_in, w), nn.ReLU()]
            d_in = w
        self.layers = nn.Sequential(*parts)
        self.out_dim = 2 * widths[-1]

    def forward(self, points: torch.Tensor, in_region: torch.Tensor) -> torch.Tensor:
        bit = in_region.to(points.dtype).unsqueeze(-1)
        h = self.layers(torch.cat([points, bit], dim=-1))
        on_region = h.masked_fill(~in_region.unsqueeze(-1), float("-inf"))
        return torch.cat([h.amax(dim=1), on_region.amax(dim=1)], dim=-1)


class VcgsModel(nn.Module):
    """The CVAE: :meth:`encode_cloud`, :meth:`posterior`, :meth:`decode`."""

    def __init__(self, config: VcgsConfig) -> None:
        super().__init__()
        self.config = config
        gripper = kin.Gripper.named(config.gripper)
        self.register_buffer("grasp_center", torch.as_tensor(gripper.grasp_center,
                                                             dtype=torch.float32))
        self.register_buffer("control_points", torch.as_tensor(
            gripper.query_points(config.n_control_points), dtype=torch.float32))
        self.pointnet = PointNet(config.point_widths)
        features = self.pointnet.out_dim + 3
        self.encoder = _mlp(features + GRASP_FEATURES, config.hidden, config.layers,
                            2 * config.latent_dim)
        self.decoder = _mlp(features + config.latent_dim, config.hidden, config.layers,
                            GRASP_FEATURES)

    @classmethod
    def from_config(cls, config: VcgsConfig) -> "VcgsModel":
        return cls(config)

    def encode_cloud(self, points: torch.Tensor,
                     in_region: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features ``(B, F)`` of clouds ``(B, P, 3)`` (m) with region masks ``(B, P)``, and
        the origin ``(B, 3)`` (m) of the grasp centres that :meth:`posterior` reads and
        :meth:`decode` writes (``config.grasp_origin``: the region's mean point or the cloud's
        box centre). The PointNet sees the cloud about its box centre; the features end with
        the origin in that frame.

        Raises:
            ValueError: a cloud whose region holds no point.
        """
        in_region = in_region.bool()
        if not bool(in_region.any(dim=1).all()):
            raise ValueError("in_region: every cloud's region must hold at least one point")
        unit = self.config.position_unit
        center = 0.5 * (points.amax(dim=1) + points.amin(dim=1))
        origin = center
        if self.config.grasp_origin == "region":
            weights = in_region.to(points.dtype).unsqueeze(-1)
            origin = (points * weights).sum(dim=1) / weights.sum(dim=1)
        local = (points - center.unsqueeze(1)) / unit
        pooled = self.pointnet(local, in_region)
        return torch.cat([pooled, (origin - center) / unit], dim=-1), origin

    def posterior(self, features: torch.Tensor, origin: torch.Tensor,
                  poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``q(z | cloud, region, grasp)``: mean and log-variance ``(B, G, L)`` for grasps
        ``(B, G, 4, 4)`` on the clouds and regions of :meth:`encode_cloud`'s outputs."""
        rotation = poses[..., :3, :3]
        grasp_center = rotation @ self.grasp_center + poses[..., :3, 3]
        local = (grasp_center - origin.unsqueeze(1)) / self.config.position_unit
        x = torch.cat([local, rotation[..., :, 0], rotation[..., :, 1]], dim=-1)
        mean, log_var = self.encoder(torch.cat([_expand(features, x), x], dim=-1)).chunk(2, -1)
        return mean, log_var.clamp(-10.0, 10.0)  # exp() stays finite

    def decode(self, features: torch.Tensor, origin: torch.Tensor,
               z: torch.Tensor) -> torch.Tensor:
        """``p(grasp | z, cloud, region)``: poses ``(B, G, 4, 4)`` (m, the clouds' frame) for
        latents ``z (B, G, L)``; the grasp centre is decoded as an offset from ``origin (B, 3)``
        (:meth:`encode_cloud`'s)."""
        out = self.decoder(torch.cat([_expand(features, z), z], dim=-1))
        rotation = rotation_from_6d(out[..., 3:])
        grasp_center = origin.unsqueeze(1) + self.config.position_unit * out[..., :3]
        poses = torch.zeros(*out.shape[:-1], 4, 4, dtype=out.dtype, device=out.device)
        poses[..., :3, :3] = rotation
        poses[..., :3, 3] = grasp_center - rotation @ self.grasp_center
        poses[..., 3, 3] = 1.0
        return poses


def _expand(features: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Per-cloud features ``(B, F)`` repeated for each of ``like``'s ``G`` grasps."""
    return features.unsqueeze(1).expand(-1, like.shape[1], -1)


def rotation_from_6d(x: torch.Tensor) -> torch.Tensor:
    """Rotations ``(…, 3, 3)`` from ``(…, 6)``: the first three numbers give the first column,
    the next three the second after removing its part along the first (Gram–Schmidt); the third
    column is their cross product."""
    a, b = x[..., :3], x[..., 3:6]
    first = nn.functional.normalize(a, dim=-1, eps=1e-8)
    second = nn.functional.normalize(b - (first * b).sum(-1, keepdim=True) * first, dim=-1,
                                     eps=1e-8)
    return torch.stack([first, second, torch.linalg.cross(first, second)], dim=-1)


def region_mask(n_points: int, region: np.ndarray | list[int]) -> np.ndarray:
    """The ``(n_points,)`` in-region bits of point indices ``region``.

    Raises:
        ValueError: no index, an index that is not an integer, or one off the cloud.
    """
    idx = np.asarray(region)
    if idx.size == 0:
        raise ValueError("region: no point indices given (an empty region)")
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"region: expected a 1-D array of integer point indices, got dtype "
                         f"{idx.dtype} and shape {idx.shape}")
    if idx.min() < 0 or idx.max() >= n_points:
        raise ValueError(f"region: indices must lie in [0, {n_points}), got "
                         f"{idx.min()}..{idx.max()}")
    mask = np.zeros(n_points, dtype=bool)
    mask[idx] = True
    return mask


@torch.no_grad()
def sample_vcgs(model: VcgsModel, cloud: np.ndarray, region: np.ndarray | list[int], n: int, *,
                seed: int = 0) -> np.ndarray:
    """``n`` grasps ``(n, 4, 4)`` (float64, ``object_from_grasp`` in ``cloud``'s frame, m) for
    the region ``region`` (indices into ``cloud (P, 3)``), decoded from ``z ~ N(0, I)``. The
    same seed gives the same grasps.

    Raises:
        ValueError: a cloud that is not finite ``(P, 3)``, an empty or out-of-range region, or
            ``n < 1``.
    """
    cloud = np.asarray(cloud, dtype=np.float64)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) == 0:
        raise ValueError(f"cloud: expected (P, 3) with P > 0, got shape {cloud.shape}")
    if not np.all(np.isfinite(cloud)):
        raise ValueError("cloud: holds non-finite values")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected a positive number of grasps, got {n!r}")
    mask = region_mask(len(cloud), region)
    model.eval()
    device = model.grasp_center.device
    points = torch.as_tensor(cloud, dtype=torch.float32, device=device).unsqueeze(0)
    in_region = torch.as_tensor(mask, device=device).unsqueeze(0)
    features, origin = model.encode_cloud(points, in_region)
    g = torch.Generator(device="cpu").manual_seed(int(seed))
    z = torch.randn(1, int(n), model.config.latent_dim, generator=g).to(device)
    return model.decode(features, origin, z)[0].double().cpu().numpy()


def load_vcgs(path: str | os.PathLike,
              device: str | torch.device = "cpu") -> tuple[VcgsModel, dict]:
    """A VCGS checkpoint's model in ``eval()`` mode, and the checkpoint's other entries.

    Raises:
        CheckpointError: not a readable checkpoint, not a VCGS one, or weights that do not fit.
    """
    from cgdf.model.checkpoint import (CheckpointError, checkpoint_arch, load_weights,
                                       read_checkpoint)

    payload = read_checkpoint(path, device)
    arch = checkpoint_arch(payload)
    if arch != ARCH:
        raise CheckpointError(f"{path}: a {arch!r} checkpoint, not a VCGS one (load it with "
                              "cgdf.model.checkpoint.load_model)")
    return load_weights(path, payload,
                        lambda d: VcgsModel.from_config(VcgsConfig.from_dict(d)), device)
