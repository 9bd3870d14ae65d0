"""The grasp energy model ``E(H, k | P)``: shape encoder → per-point features at the gripper's
query points → energy, plus an SDF read from the same features.

All inputs and outputs are in the object frame, metres. Internally points are mapped to network
units by subtracting the center of the full cloud's box (:func:`frame_center`) and dividing by
``plane_half_extent``; a sub-cloud (a target region) is encoded with the full cloud's center, so
one object has one frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cgdf.model.config import ModelConfig
from cgdf.model.encoders import GlobalEncoder, TriPlaneEncoder
from cgdf.model.noise import sigma
from cgdf.model.planes import sample_planes


@dataclass
class ShapeLatent:
    """An encoded cloud: tri-planes ``(B, 3, F, R, R)`` or a global code ``(B, F)``, and the
    frame its coordinates were normalised with."""

    features: torch.Tensor
    center: torch.Tensor  # (B, 3) metres


def frame_center(cloud: torch.Tensor) -> torch.Tensor:
    """Center of the cloud's axis-aligned box ``(B, 3)``: keeps the object inside the planes
    however far its surface centroid is from the middle."""
    return 0.5 * (cloud.amax(dim=1) + cloud.amin(dim=1))


class FourierTime(nn.Module):
    """Fixed random Fourier features of the diffusion time ``k ∈ [0, 1]``."""

    def __init__(self, n: int, scale: float = 16.0) -> None:
        super().__init__()
        self.register_buffer("freq", torch.randn(n // 2, generator=torch.Generator().manual_seed(0))
                             * scale)

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        angle = 2 * math.pi * k.unsqueeze(-1) * self.freq
        return torch.cat([angle.sin(), angle.cos()], dim=-1)


class FeatureMLP(nn.Module):
    """DeepSDF-style MLP over ``[latent ‖ embed(position) + embed(time) ‖ position]`` with the
    input concatenated back in before layer ``mlp_layers // 2``; SiLU keeps the energy smooth for
    Langevin steps.

    The layers that read the input are applied column block by column block (latent, then the
    rest), which is the same linear map without the concatenations. That lets one call read
    ``C`` latent contexts at the same points (part-guided sampling reads P and P_t): the
    position and time columns are computed once and broadcast over the contexts.
    """

    def __init__(self, latent_dim: int, c: ModelConfig) -> None:
        super().__init__()
        e = c.mlp_hidden // 2
        self.time = nn.Sequential(FourierTime(c.time_features), nn.Linear(c.time_features, e),
                                  nn.SiLU())
        self.pos = nn.Sequential(nn.Linear(3, e), nn.SiLU())
        self.latent_dim = latent_dim
        d_in = latent_dim + e + 3
        self.skip_at = c.mlp_layers // 2
        layers = []
        for i in range(c.mlp_layers):
            width_in = d_in if i == 0 else c.mlp_hidden + (d_in if i == self.skip_at else 0)
            layers.append(nn.Linear(width_in, c.mlp_hidden))
        self.layers = nn.ModuleList(layers)
        self.out = nn.Linear(c.mlp_hidden, c.point_features)

    def forward(self, latent: torch.Tensor, coords: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """``latent (C·B, M, L)`` read at ``coords (B, M, 3)`` (network units), with one time
        ``k (B, G)`` per run of ``M / G`` consecutive points (a grasp's query points) →
        ``(C·B, M, point_features)``."""
        b, m, _ = coords.shape
        contexts = latent.shape[0] // b
        g = k.shape[1]
        embed = self.pos(coords).view(b, g, m // g, -1) + self.time(k).unsqueeze(2)
        rest = torch.cat([embed.view(b, m, -1), coords], dim=-1)  # the columns contexts share
        lat_cols = slice(0, self.latent_dim)
        rest_cols = slice(self.latent_dim, None)

        def read_input(layer: nn.Linear, offset: int) -> torch.Tensor:
            w = layer.weight[:, offset:]
            per_context = nn.functional.linear(latent, w[:, lat_cols])
            shared = nn.functional.linear(rest, w[:, rest_cols], layer.bias)
            return (per_context.view(contexts, b, m, -1) + shared).view(contexts * b, m, -1)

        x = nn.functional.silu(read_input(self.layers[0], 0))
        for i, layer in enumerate(self.layers[1:], start=1):
            if i == self.skip_at:
                h = layer.weight.shape[0]
                y = read_input(layer, h) + nn.functional.linear(x, layer.weight[:, :h])
            else:
                y = layer(x)
            x = nn.functional.silu(y)
        return self.out(x)


class GraspEnergyModel(nn.Module):
    """CGDF (``arch="cgdf"``) or the SE3Diff baseline (``arch="se3diff"``).

    ``query_points`` are the gripper model's own points (gripper frame, m), so the energy reads
    the shape where the fingers, palm and stem actually are, plus a few between the jaws where
    the object has to be.
    """

    def __init__(self, config: ModelConfig, query_points: torch.Tensor,
                 grasp_center: torch.Tensor) -> None:
        super().__init__()
        self.config = config
        c = config
        if c.arch == "cgdf":
            self.encoder = TriPlaneEncoder(hidden=c.vn_hidden, c_dim=c.c_dim, n_blocks=c.n_blocks,
                                           k=c.knn, resolution=c.plane_resolution,
                                           unet_depth=c.unet_depth, unet_width=c.unet_width)
        else:
            self.encoder = GlobalEncoder(hidden=c.vn_hidden, c_dim=c.c_dim, n_blocks=c.n_blocks,
                                         k=c.knn)
        latent_dim = self.encoder.out_dim if c.arch == "cgdf" else invariant_dim(c.c_dim)
        self.mlp = FeatureMLP(latent_dim, c)
        self.head = nn.Sequential(
            nn.Linear(c.n_points * c.point_features, c.energy_hidden),
            nn.LayerNorm(c.energy_hidden), nn.SiLU(), nn.Linear(c.energy_hidden, 1))
        q = torch.as_tensor(query_points, dtype=torch.float32)
        if q.shape != (c.n_points, 3):
            raise ValueError(f"query_points: expected ({c.n_points}, 3), got {tuple(q.shape)}")
        g = torch.as_tensor(grasp_center, dtype=torch.float32).reshape(3)
        self.register_buffer("query_offsets", q - g)  # query points relative to the grasp center
        self.register_buffer("grasp_center", g)

    @classmethod
    def from_config(cls, config: ModelConfig) -> "GraspEnergyModel":
        from cgdf import kin

        gripper = kin.Gripper.named(config.gripper)
        points = np.concatenate([gripper.query_points(config.n_query_points),
                                 closing_points(gripper, config.n_closing_points)])
        return cls(config, torch.as_tensor(points), torch.as_tensor(gripper.grasp_center))

    # --- coordinates --------------------------------------------------------------------

    def to_net(self, points: torch.Tensor, center: torch.Tensor) -> torch.Tensor:
        """Object-frame metres ``(B, M, 3)`` → network units (plane box = [-1, 1]³)."""
        return (points - center.unsqueeze(1)) / self.config.plane_half_extent

    # --- encoder ------------------------------------------------------------------------

    def encode(self, cloud: torch.Tensor, center: torch.Tensor | None = None) -> ShapeLatent:
        """Encodes clouds ``(B, N, 3)`` (m). Pass the full cloud's ``center`` when encoding a
        part of it, so both share one frame."""
        if cloud.ndim != 3 or cloud.shape[-1] != 3:
            raise ValueError(f"cloud: expected shape (B, N, 3), got {tuple(cloud.shape)}")
        if not torch.isfinite(cloud).all():
            raise ValueError("cloud: non-finite coordinates")
        center = frame_center(cloud) if center is None else center
        return ShapeLatent(self.encoder(self.to_net(cloud, center)), center)

    def encode_with_regions(self, cloud: torch.Tensor, regions) -> tuple[ShapeLatent,
                                                                         list[ShapeLatent]]:
        """The whole cloud ``(1, N, 3)``'s latent and each region's (index arrays into the
        cloud), all in the whole cloud's frame; no gradients."""
        with torch.no_grad():
            full = self.encode(cloud)
            parts = [self.encode(cloud[:, torch.as_tensor(r)], full.center) for r in regions]
        return full, parts

    # --- per-point features -----------------------------------------------------------

    def point_features(self, latent: ShapeLatent, points: torch.Tensor, k: torch.Tensor, *,
                       second_order: bool | None = None) -> torch.Tensor:
        """MLP outputs ``(C·B, M, point_features)`` at points ``(B, M, 3)`` (m), with one time
        ``k (B, G)`` per run of ``M / G`` consecutive points.

        ``second_order``: whether the outputs will be differentiated twice (the score loss
        differentiates the score); the planes are then read by the slower sampler that allows
        it. ``None`` means "in training mode"; losses on the values alone pass ``False``.

        ``latent`` may hold ``C`` contexts per batch row (its batch ``C·B``, context-major): each
        reads the same points, so they must share one frame center (encode parts with the full
        cloud's ``center``)."""
        b, m = points.shape[:2]
        rows = latent.features.shape[0]
        if rows % b or m % k.shape[1] or k.shape[0] != b:
            raise ValueError(f"point_features: latent batch {rows}, points {tuple(points.shape)} "
                             f"and times {tuple(k.shape)} do not match")
        contexts = rows // b
        center = latent.center[:b]
        if contexts > 1 and not torch.equal(latent.center, center.repeat(contexts, 1)):
            raise ValueError("point_features: contexts read at the same points must share one "
                             "frame center")
        coords = self.to_net(points, center)
        reads = coords.repeat(contexts, 1, 1) if contexts > 1 else coords
        if latent.features.ndim == 5:
            second_order = self.training if second_order is None else second_order
            lat = sample_planes(latent.features, reads, double_backward=second_order)
        else:
            lat = global_invariants(latent.features, reads)
        return self.mlp(lat, coords, k)

    def sdf(self, latent: ShapeLatent, points: torch.Tensor, *,
            second_order: bool | None = None) -> torch.Tensor:
        """Predicted signed distance ``(B, M)`` (m), read at the smallest noise level."""
        k = points.new_zeros(points.shape[:2])  # one time per point
        features = self.point_features(latent, points, k, second_order=second_order)
        return features[..., 0] * self.config.sdf_clip

    # --- energy -------------------------------------------------------------------------

    def energy_at(self, latent: ShapeLatent, centers: torch.Tensor, rotations: torch.Tensor,
                  k: torch.Tensor, *, second_order: bool | None = None) -> torch.Tensor:
        """Energy ``(C·B, G)`` of grasps given by their grasp centers ``(B, G, 3)`` (m) and
        rotations ``(B, G, 3, 3)`` at diffusion times ``k (B, G)``, in each of the ``C`` contexts
        of ``latent`` (batch ``C·B``; usually ``C = 1``, see :meth:`point_features`, also for
        ``second_order``)."""
        b, g = centers.shape[:2]
        q = self.config.n_points
        with torch.autocast(centers.device.type, enabled=False):  # geometry in float32
            dtype = self.query_offsets.dtype
            points = centers.to(dtype).unsqueeze(2) + torch.einsum(
                "bgij,qj->bgqi", rotations.to(dtype), self.query_offsets)
        feats = self.point_features(latent, points.reshape(b, g * q, 3), k,
                                    second_order=second_order)
        e = self.head(feats.reshape(feats.shape[0], g, -1)).squeeze(-1)
        if self.config.energy_scaling == "sigma":
            e = e / sigma(k).repeat(e.shape[0] // b, 1)
        return e

    def energy(self, latent: ShapeLatent, poses: torch.Tensor, k: torch.Tensor, *,
               second_order: bool | None = None) -> torch.Tensor:
        """Energy ``(B, G)`` of gripper poses ``(B, G, 4, 4)`` (object frame, m)."""
        centers, rotations = pose_to_center_rotation(poses, self.grasp_center)
        return self.energy_at(latent, centers, rotations, k, second_order=second_order)


def invariant_dim(c_dim: int) -> int:
    return c_dim + c_dim * (c_dim + 1) // 2


def global_invariants(code: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """Rotation-invariant features ``(B, M, c + c(c+1)/2)`` of a global VN code ``(B, 3c)`` at
    query points ``(B, M, 3)``: the code vectors' dot products with the point and with each
    other (as the vector-neuron occupancy decoder). Feeding the raw equivariant code to an MLP
    would leave it to learn rotation invariance from augmentation alone."""
    b, m, _ = coords.shape
    z = code.reshape(b, -1, 3)
    c = z.shape[1]
    dots = torch.einsum("bcj,bmj->bmc", z, coords)
    gram = z @ z.transpose(1, 2)
    iu = torch.triu_indices(c, c, device=code.device)
    pairs = gram[:, iu[0], iu[1]].unsqueeze(1).expand(b, m, -1)
    return torch.cat([dots, pairs], dim=-1)


def closing_points(gripper, n: int) -> np.ndarray:
    """``n`` (≤ 6) points between the open jaws, gripper frame: the grasp center, then a quarter
    opening to either side at the contact depth, then the same halfway down the fingers."""
    w, d = 0.25 * gripper.max_opening, gripper.contact_depth
    grid = np.array([[0, d, 0], [-w, d, 0], [w, d, 0],
                     [-w, d / 2, 0], [w, d / 2, 0], [0, d / 2, 0]])
    return grid[:n]


def pose_to_center_rotation(poses: torch.Tensor, grasp_center: torch.Tensor):
    """``(…, 4, 4)`` gripper poses → grasp centers ``(…, 3)`` and rotations ``(…, 3, 3)``."""
    r = poses[..., :3, :3]
    return poses[..., :3, 3] + r @ grasp_center, r


def center_rotation_to_pose(centers: torch.Tensor, rotations: torch.Tensor,
                            grasp_center: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`pose_to_center_rotation`."""
    h = torch.zeros(*centers.shape[:-1], 4, 4, dtype=centers.dtype, device=centers.device)
    h[..., :3, :3] = rotations
    h[..., :3, 3] = centers - rotations @ grasp_center
    h[..., 3, 3] = 1
    return h
