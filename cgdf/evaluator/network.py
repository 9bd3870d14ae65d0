"""The evaluator network.

A grasp is judged by what the cloud looks like from its gripper: the ``local_points`` cloud
points nearest the gripper's axis (the approach line from its stem to its fingertips, so palm
and fingers are covered as well as the space between the jaws), in the gripper frame relative to
the grasp center and scaled by the gripper's size, each with its distance to the center and,
when the config asks for it, whether it lies in the target region and the cloud's surface
normal there (``surface_normals``, see :func:`cloud_normals`). A PointNet (a shared point
MLP, max- and mean-pooled) turns them into the grasp's embedding; a head reads three logits from
it: the gripper collides, both jaws make contact, and both contacts are antipodal within the
friction cone. An arm set's logit (force closure of all its contacts) comes from its arms'
embeddings with their poses in the object's frame, pooled over the arms, so one head serves any
number of arms.

Everything is differentiable in the poses (the choice of the nearest points is not, and need
not be), so the success log-probability can steer the sampler.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from torch.nn.functional import logsigmoid

from cgdf import kin
from cgdf.config_checks import check_counts

LOGITS = ("collision", "contacts", "antipodal")
"""The per-grasp logits, in order."""


@dataclass(frozen=True)
class EvaluatorConfig:
    gripper: str = "da2"
    local_points: int = 48
    """Cloud points each grasp reads (nearest to the gripper's axis)."""
    point_hidden: int = 64
    """Width of the shared point MLP (and of the pooled embedding's halves)."""
    head_hidden: int = 64
    set_hidden: int = 64
    region_bit: bool = False
    """Points carry whether they are in the target region (the VCGS evaluator's input)."""
    surface_normals: bool = False
    """Points carry the surface's normal line there, estimated from the cloud itself
    (:func:`cloud_normals`): the surface between samples as tangent planes, so a gripper that
    crosses it between two samples is seen crossing it."""
    normal_neighbours: int = 10
    """Cloud points (itself included) that estimate each point's normal."""

    def __post_init__(self) -> None:
        if self.gripper not in kin.GRIPPERS:
            raise ValueError(f"evaluator: unknown gripper {self.gripper!r}; known: "
                             f"{list(kin.GRIPPERS)}")
        check_counts(self, "evaluator: ", ("local_points", "point_hidden", "head_hidden",
                                           "set_hidden"))
        if self.normal_neighbours < 3:
            raise ValueError(f"evaluator: normal_neighbours must be >= 3 (a plane), got "
                             f"{self.normal_neighbours}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "EvaluatorConfig":
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"evaluator config: unknown keys {sorted(unknown)}")
        return cls(**d)


def _mlp(*widths: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


class GraspEvaluator(nn.Module):
    def __init__(self, config: EvaluatorConfig = EvaluatorConfig()) -> None:
        super().__init__()
        self.config = c = config
        hand = kin.Gripper.named(c.gripper)
        self.register_buffer("grasp_center", torch.tensor(hand.grasp_center, dtype=torch.float32))
        self.scale = float(hand.max_opening)
        lows = [p.center[1] - p.half_extents[1] for p in hand.parts]
        highs = [p.center[1] + p.half_extents[1] for p in hand.parts]
        self.axis = (min(lows), max(highs))  # the gripper's extent along its approach (m)
        point_in = 4 + int(c.region_bit) + 4 * int(c.surface_normals)
        self.points = _mlp(point_in, c.point_hidden // 2, c.point_hidden, c.point_hidden)
        self.embed_dim = 2 * c.point_hidden
        self.grasp_head = _mlp(self.embed_dim, c.head_hidden, len(LOGITS))
        self.arm = _mlp(self.embed_dim + 9, c.set_hidden, c.set_hidden)
        self.set_head = _mlp(2 * c.set_hidden, c.set_hidden, 1)

    def local_features(self, cloud: torch.Tensor, poses: torch.Tensor,
                       region: torch.Tensor | None = None,
                       normals: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, G, local_points, F)`` point features of grasps ``poses (B, G, 4, 4)`` on
        ``cloud (B, N, 3)``. ``region``: in-region flags of the cloud's points when the config
        reads them, ``(B, N)`` for all grasps or ``(B, G, N)`` for each grasp its own.
        ``normals``: the cloud's :func:`cloud_normals` when the config reads them (computed
        here when not given)."""
        if self.config.region_bit and region is None:
            raise ValueError("this evaluator reads target regions: pass the region mask")
        rot, trans = poses[..., :3, :3], poses[..., :3, 3]
        b, g, n = poses.shape[0], poses.shape[1], cloud.shape[1]
        nearest = self._nearest_to_axis(cloud, rot, trans, min(self.config.local_points, n))
        points = torch.gather(cloud[:, None].expand(b, g, n, 3), 2,
                              nearest.unsqueeze(-1).expand(-1, -1, -1, 3))
        # In each gripper's frame: q = Rᵀ (p − t), as rows (p − t) R.
        offset = torch.einsum("bgkj,bgjl->bgkl", points - trans[:, :, None], rot) \
            - self.grasp_center
        feats = [offset / self.scale, offset.norm(dim=-1, keepdim=True) / self.scale]
        if self.config.region_bit:
            flags = region.to(cloud.dtype)
            flags = flags[:, None].expand(-1, g, -1) if flags.ndim == 2 else flags
            if flags.shape != (b, g, n):
                raise ValueError(f"region: expected shape ({b}, {n}) or ({b}, {g}, {n}), got "
                                 f"{tuple(region.shape)}")
            feats.append(torch.gather(flags, 2, nearest).unsqueeze(-1))
        if self.config.surface_normals:
            feats += self._normal_features(cloud, normals, nearest, rot, offset)
        return torch.cat(feats, dim=-1)

    def _nearest_to_axis(self, cloud: torch.Tensor, rot: torch.Tensor, trans: torch.Tensor,
                         k: int) -> torch.Tensor:
        """``(B, G, k)`` indices of the cloud points nearest each gripper's axis segment (palm
        to tips). The squared distance to the segment is ``|p − t|² − a² + (a − clamp(a))²``
        with ``a`` the point's height along the approach, all from matmuls of the cloud with the
        grippers' centers and approach axes, in coordinates about the cloud's mean so the
        expanded square keeps float32 precision."""
        with torch.no_grad():
            mean = cloud.mean(dim=1, keepdim=True)
            p, t = cloud - mean, trans - mean  # (B, N, 3), (B, G, 3)
            approach = rot[..., :, 1]  # the gripper's y axis in the object frame, (B, G, 3)
            height = p @ approach.transpose(1, 2) - (t * approach).sum(-1).unsqueeze(1)
            square = (p * p).sum(-1, keepdim=True) - 2 * p @ t.transpose(1, 2) \
                + (t * t).sum(-1).unsqueeze(1)  # (B, N, G)
            beyond = height - height.clamp(float(self.axis[0]), float(self.axis[1]))
            off_axis = square - height * height + beyond * beyond
            return off_axis.transpose(1, 2).topk(k, dim=-1, largest=False).indices

    def _normal_features(self, cloud, normals, nearest, rot, offset) -> list[torch.Tensor]:
        """Each local point's normal line in the gripper's frame, turned to face the grasp
        center (an estimated normal has no sign), and the center's distance to its plane."""
        if normals is None:
            normals = cloud_normals(cloud, self.config.normal_neighbours)
        if normals.shape != cloud.shape:
            raise ValueError(f"normals: expected the cloud's shape {tuple(cloud.shape)}, got "
                             f"{tuple(normals.shape)}")
        b, g, k = nearest.shape
        n = torch.gather(normals[:, None].expand(b, g, -1, 3), 2,
                         nearest.unsqueeze(-1).expand(-1, -1, -1, 3))
        n = torch.einsum("bgkj,bgjl->bgkl", n, rot)
        along = (offset * n).sum(dim=-1, keepdim=True)  # the point's height above the center
        n = torch.where(along > 0, -n, n)
        return [n, along.abs() / self.scale]

    def normals_of(self, cloud: torch.Tensor) -> torch.Tensor | None:
        """The cloud's normals when this evaluator reads them (``None`` otherwise), to compute
        once for many calls of :meth:`embed` on the same cloud."""
        if not self.config.surface_normals:
            return None
        return cloud_normals(cloud, self.config.normal_neighbours)

    def embed(self, cloud: torch.Tensor, poses: torch.Tensor,
              region: torch.Tensor | None = None,
              normals: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, G, embed_dim)`` embeddings of the grasps (``normals``: see
        :meth:`local_features`)."""
        h = self.points(self.local_features(cloud, poses, region, normals))
        return torch.cat([h.amax(dim=2), h.mean(dim=2)], dim=-1)

    def grasp_logits(self, embedding: torch.Tensor) -> torch.Tensor:
        """``(…, 3)`` logits in the order of :data:`LOGITS`."""
        return self.grasp_head(embedding)

    def set_logit(self, embedding: torch.Tensor, poses: torch.Tensor,
                  cloud: torch.Tensor) -> torch.Tensor:
        """``(B, S)`` force-closure logits of arm sets: ``embedding (B, S, K, E)`` and ``poses
        (B, S, K, 4, 4)`` of their arms, on ``cloud (B, N, 3)``."""
        lo, hi = cloud.amin(dim=1), cloud.amax(dim=1)
        center = (0.5 * (lo + hi))[:, None, None]
        size = (0.5 * (hi - lo)).amax(dim=-1).clamp_min(1e-3)[:, None, None, None]
        rot = poses[..., :3, :3]
        grasp_center = rot @ self.grasp_center + poses[..., :3, 3]
        where = torch.cat([(grasp_center - center) / size, rot[..., 0], rot[..., 1]], dim=-1)
        arms = self.arm(torch.cat([embedding, where], dim=-1))
        return self.set_head(torch.cat([arms.mean(dim=2), arms.amax(dim=2)], dim=-1))[..., 0]


def cloud_normals(cloud: torch.Tensor, neighbours: int = 10) -> torch.Tensor:
    """Unit normal lines ``(B, N, 3)`` of ``cloud (B, N, 3)``: per point, the direction of
    least spread of its ``neighbours`` nearest cloud points (itself included); the sign is
    arbitrary. Needs only the cloud, so it holds wherever the evaluator runs."""
    with torch.no_grad():
        k = min(neighbours, cloud.shape[1])
        near = torch.cdist(cloud, cloud).topk(k, dim=-1, largest=False).indices  # (B, N, k)
        b, n = near.shape[:2]
        pts = cloud[torch.arange(b)[:, None, None], near]  # (B, N, k, 3)
        centred = pts - pts.mean(dim=2, keepdim=True)
        cov = centred.transpose(-1, -2) @ centred  # (B, N, 3, 3)
        cov = cov + 1e-12 * torch.eye(3, dtype=cloud.dtype)
        return torch.linalg.eigh(cov.double()).eigenvectors[..., 0].to(cloud.dtype)


def success_log_prob(logits: torch.Tensor) -> torch.Tensor:
    """log P(success) of grasps from their logits: collision-free and antipodal (which implies
    contact), taken as independent."""
    return logsigmoid(-logits[..., 0]) + logsigmoid(logits[..., 2])


def _cloud_tensor(evaluator: GraspEvaluator, cloud, region_mask, arms: int | None = None
                  ) -> tuple:
    """The cloud ``(1, N, 3)`` and, for a region-bit evaluator, its flags: ``(1, N)`` from a
    mask ``(N,)``, or with ``arms`` also ``(arms, N)`` (one mask per arm)."""
    c = torch.as_tensor(np.asarray(cloud, dtype=np.float32))
    if c.ndim != 2 or c.shape[1] != 3 or len(c) == 0:
        raise ValueError(f"cloud: expected shape (N, 3) with N > 0, got {tuple(c.shape)}")
    if not evaluator.config.region_bit:
        return c[None], None
    if region_mask is None:
        raise ValueError("this evaluator reads target regions: pass region_mask")
    mask = np.ascontiguousarray(region_mask, dtype=bool)
    n = len(c)
    shapes = [(n,)] + ([(arms, n)] if arms is not None else [])
    if mask.shape not in shapes:
        raise ValueError(f"region_mask: expected shape {' or '.join(map(str, shapes))} (the "
                         f"cloud's points), got {mask.shape}")
    region = torch.as_tensor(mask)
    return c[None], region[None] if region.ndim == 1 else region


def grasp_log_success(evaluator: GraspEvaluator, cloud, poses, region_mask=None, *,
                      batch: int = 1024) -> np.ndarray:
    """log P(success) of every grasp ``poses (…, 4, 4)`` on ``cloud (N, 3)``, shape ``(…)``
    (``region_mask (N,)``: the target region, for an evaluator that reads it)."""
    p = np.asarray(poses, dtype=np.float32)
    shape = p.shape[:-2]
    flat = torch.as_tensor(p.reshape(-1, 4, 4))
    c, region = _cloud_tensor(evaluator, cloud, region_mask)
    out = []
    with torch.no_grad():
        normals = evaluator.normals_of(c)
        for start in range(0, len(flat), batch):
            emb = evaluator.embed(c, flat[None, start:start + batch], region, normals)
            out.append(success_log_prob(evaluator.grasp_logits(emb))[0])
    values = torch.cat(out) if out else torch.zeros(0)
    return values.double().numpy().reshape(shape)


def region_masks(n_points: int, regions) -> np.ndarray:
    """``(R, n_points)`` in-region flags of regions given as point indices."""
    from cgdf.model.vcgs import region_mask

    return np.stack([region_mask(n_points, np.asarray(r)) for r in regions]) if len(regions) \
        else np.zeros((0, n_points), bool)


def regions_log_success(evaluator: GraspEvaluator, cloud, poses, regions) -> np.ndarray:
    """log P(success) ``(R, G)`` of grasps ``poses (R, G, 4, 4)`` whose row ``r`` was sampled
    for region ``regions[r]`` (point indices into ``cloud``); an evaluator that reads regions
    reads each row with its own region's flags."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 4 or p.shape[2:] != (4, 4):
        raise ValueError(f"poses: expected shape (R, G, 4, 4), got {p.shape}")
    if not evaluator.config.region_bit:
        return grasp_log_success(evaluator, cloud, p)
    if len(regions) != len(p):
        raise ValueError(f"regions: expected one per row of poses ({len(p)}), got "
                         f"{len(regions)}")
    masks = region_masks(len(cloud), regions)
    return np.stack([grasp_log_success(evaluator, cloud, p[r], masks[r]) for r in range(len(p))])


def set_log_success(evaluator: GraspEvaluator, cloud, sets, region_mask=None, *,
                    batch: int = 256) -> np.ndarray:
    """log P(success) of arm sets ``sets (S, K, 4, 4)``: every arm's grasp succeeds and the set
    is in force closure, shape ``(S,)``. ``region_mask``, for an evaluator that reads regions:
    ``(N,)`` for every arm, or ``(K, N)``, arm ``k``'s region in row ``k``."""
    s = np.asarray(sets, dtype=np.float32)
    if s.ndim != 4 or s.shape[2:] != (4, 4):
        raise ValueError(f"sets: expected shape (S, K, 4, 4), got {s.shape}")
    k = s.shape[1]
    c, region = _cloud_tensor(evaluator, cloud, region_mask, arms=k)
    out = []
    with torch.no_grad():
        normals = evaluator.normals_of(c)
        for start in range(0, len(s), batch):
            block = torch.as_tensor(s[start:start + batch])
            n = block.shape[0]
            flags = None
            if region is not None:  # each arm its own region's flags
                flags = region.expand(k, -1)[None, None].expand(1, n, k, -1).reshape(
                    1, n * k, -1)
            emb = evaluator.embed(c, block.reshape(1, n * k, 4, 4), flags, normals).view(
                1, n, k, -1)
            arms = success_log_prob(evaluator.grasp_logits(emb)).sum(dim=-1)
            closure = logsigmoid(evaluator.set_logit(emb, block[None], c))
            out.append((arms + closure)[0])
    values = torch.cat(out) if out else torch.zeros(0)
    return values.double().numpy()
