"""Vector-neuron layers: features are lists of 3-vectors, ``(B, C, 3, N)``, mixed only across
channels so each layer commutes with rotations of the input."""

from __future__ import annotations

import torch
from torch import nn

EPS = 1e-6


class VNLinear(nn.Module):
    """``x' = W x`` over channels: ``(B, C_in, 3, ...) -> (B, C_out, 3, ...)``."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(c_out, c_in))
        nn.init.kaiming_uniform_(self.weight, a=5**0.5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("oc,bc...->bo...", self.weight, x)


class VNLeakyReLU(nn.Module):
    """Leaky ReLU on vectors: a learned direction ``d = U x`` per channel; the component of ``x``
    against ``d`` is removed (scaled by ``slope``) where ``x·d < 0``."""

    def __init__(self, channels: int, slope: float = 0.2) -> None:
        super().__init__()
        self.direction = VNLinear(channels, channels)
        self.slope = slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d = self.direction(x)
        dot = (x * d).sum(dim=2, keepdim=True)
        d_sq = (d * d).sum(dim=2, keepdim=True)
        projected = x - (dot / (d_sq + EPS)) * d
        rectified = torch.where(dot >= 0, x, projected)
        return self.slope * x + (1 - self.slope) * rectified


class VNResnetBlock(nn.Module):
    """Two VN linear layers with activations and a (linear when sizes differ) shortcut."""

    def __init__(self, c_in: int, c_out: int, hidden: int | None = None) -> None:
        super().__init__()
        hidden = hidden or min(c_in, c_out)
        self.act0 = VNLeakyReLU(c_in)
        self.fc0 = VNLinear(c_in, hidden)
        self.act1 = VNLeakyReLU(hidden)
        self.fc1 = VNLinear(hidden, c_out)
        self.shortcut = VNLinear(c_in, c_out) if c_in != c_out else nn.Identity()
        nn.init.zeros_(self.fc1.weight)  # start as the identity map

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.shortcut(x) + self.fc1(self.act1(self.fc0(self.act0(x))))


def knn(points: torch.Tensor, k: int) -> torch.Tensor:
    """Indices ``(B, N, k)`` of each point's ``k`` nearest neighbours (itself included)."""
    d = torch.cdist(points, points)
    return d.topk(min(k, points.shape[1]), dim=-1, largest=False).indices


def graph_feature(points: torch.Tensor, k: int) -> torch.Tensor:
    """Rotation-equivariant edge features ``(B, 3, 3, N, k)``: for each point ``x_i`` and
    neighbour ``x_j`` the vectors ``x_j - x_i``, ``x_i`` and ``x_j × x_i``."""
    b, n, _ = points.shape
    idx = knn(points, k) + (torch.arange(b, device=points.device) * n).view(b, 1, 1)
    neighbours = points.reshape(b * n, 3)[idx]  # (B, N, k, 3)
    centre = points.unsqueeze(2).expand_as(neighbours)
    edge = torch.stack([neighbours - centre, centre, torch.cross(neighbours, centre, dim=-1)], dim=1)
    return edge.permute(0, 1, 4, 2, 3)  # (B, 3 channels, 3, N, k)
