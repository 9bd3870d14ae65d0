"""The training dataset: per object, a surface cloud, signed-distance samples and good single-arm
grasps, all in the centered metric object frame, with one random rotation applied to all three.

Geometry is computed once per object and cached (``<root>/cache/<name>-<key>.npz``, keyed by
the file's size and mtime and the sampling parameters), so an epoch only draws subsets.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from cgdf import kin
from cgdf.data.grasp_file import GraspFile, read_grasp_file
from cgdf.data.make import split_names
from cgdf.grasp import check_grasps, grasp_centers, place_centers, random_rotations
from cgdf.objects.surface import sample_surface


CACHE_VERSION = 2
"""Bumped when the pools' contents change, so old caches are not reused."""


@dataclass(frozen=True)
class ItemConfig:
    """What one training item holds, and the per-object pools it is drawn from."""

    n_points: int = 1000
    """Surface points per item (the encoder's input)."""
    n_sdf: int = 1000
    """Signed-distance samples per item."""
    n_grasps: int = 64
    """Grasps per item (drawn with replacement when an object has fewer)."""
    min_quality: float = 0.5
    """Keep grasps of pairs with ``0.5 FC + 0.4 Dex + 0.1 Tor`` at least this (the paper's rule)."""
    pool_points: int = 20000
    pool_sdf: int = 40000
    sdf_sigmas: tuple[float, ...] = (0.003, 0.01, 0.03)
    """Std of the Gaussian offsets of near-surface SDF samples (m); a tenth of the pool is uniform
    in the box grown by 10 %."""
    n_negatives: int = 0
    """Hard negatives per item, drawn from a pool of ``pool_negatives`` per object: dataset grasps
    moved by ``negative_shift`` (m, plus a push of up to twice that along the approach) and
    turned by ``negative_turn`` (rad) about the grasp center, kept only where they collide or
    stop being antipodal (checked on the mesh)."""
    pool_negatives: int = 2000
    negative_shift: float = 0.015
    negative_turn: float = 0.2


@dataclass
class GraspItem:
    """One object's training item, float32 tensors in the item's frame (the object frame turned
    by ``rotation``: ``x' = R x`` for points, ``H' = [R 0; 0 1] H`` for grasps)."""

    points: torch.Tensor  # (n_points, 3) surface cloud
    sdf_points: torch.Tensor  # (n_sdf, 3)
    sdf: torch.Tensor  # (n_sdf,) signed distances (m), negative inside
    grasps: torch.Tensor  # (n_grasps, 4, 4) good single-arm object_from_grasp
    rotation: torch.Tensor  # (3, 3) the augmentation (identity without)
    index: int
    """The object's index in the dataset."""
    negatives: torch.Tensor | None = None  # (n_negatives, 4, 4) grasps that fail


@dataclass
class GraspBatch:
    """Items stacked along a leading object axis, on one device."""

    points: torch.Tensor  # (B, n_points, 3)
    sdf_points: torch.Tensor  # (B, n_sdf, 3)
    sdf: torch.Tensor  # (B, n_sdf)
    grasps: torch.Tensor  # (B, n_grasps, 4, 4)
    negatives: torch.Tensor | None  # (B, n_negatives, 4, 4)

    @classmethod
    def stack(cls, items: list[GraspItem], device: torch.device | str = "cpu") -> "GraspBatch":
        def stacked(name: str) -> torch.Tensor:
            return torch.stack([getattr(it, name) for it in items]).to(device)

        negatives = stacked("negatives") if items[0].negatives is not None else None
        return cls(stacked("points"), stacked("sdf_points"), stacked("sdf"), stacked("grasps"),
                   negatives)


@dataclass
class ObjectPools:
    """Everything one object contributes, before subsampling."""

    name: str
    surface: np.ndarray  # (P, 3)
    sdf_points: np.ndarray  # (S, 3)
    sdf: np.ndarray  # (S,)
    grasps: np.ndarray  # (G, 4, 4)
    negatives: np.ndarray  # (M, 4, 4) near misses of the grasps


def good_single_grasps(f: GraspFile, min_quality: float) -> np.ndarray:
    """Unique single-arm poses ``(G, 4, 4)`` of the pairs scoring at least ``min_quality``."""
    good = f.cgdf_quality() >= min_quality
    poses = f.transforms[good].reshape(-1, 4, 4)
    if len(poses) == 0:
        return poses
    _, first = np.unique(np.round(poses.reshape(len(poses), -1), 9), axis=0, return_index=True)
    return poses[np.sort(first)]


def compute_pools(f: GraspFile, config: ItemConfig, seed: int) -> ObjectPools:
    """Samples the object's surface and signed distances (Rust core) and collects its grasps."""
    if f.mesh is None:
        raise ValueError(f"{f.path}: no mesh to sample (a DA² file needs its mesh directory)")
    rng = np.random.default_rng(seed)
    obj = f.mesh
    surface, _ = sample_surface(obj.vertices, obj.faces, config.pool_points, rng)
    near, _ = sample_surface(obj.vertices, obj.faces, config.pool_sdf, rng)
    n_uniform = config.pool_sdf // 10
    sigma = rng.choice(np.asarray(config.sdf_sigmas), size=(config.pool_sdf, 1))
    sdf_points = near + rng.normal(size=near.shape) * sigma
    lo, hi = obj.vertices.min(axis=0), obj.vertices.max(axis=0)
    pad = 0.1 * (hi - lo)
    sdf_points[:n_uniform] = rng.uniform(lo - pad, hi + pad, size=(n_uniform, 3))
    sdf = obj.to_kin().signed_distance(sdf_points)
    grasps = good_single_grasps(f, config.min_quality)
    negatives = grasps[:0]
    if len(grasps):
        gripper = (f.attrs or {}).get("gripper", "da2")
        negatives = hard_negatives(obj.to_kin(), grasps, config.pool_negatives, rng,
                                   shift=config.negative_shift, turn=config.negative_turn,
                                   gripper=gripper)
    return ObjectPools(obj.name, surface, sdf_points, sdf, grasps, negatives)


def hard_negatives(mesh, grasps: np.ndarray, n: int, rng: np.random.Generator, *,
                   shift: float, turn: float, gripper: str = "da2") -> np.ndarray:
    """``n`` near misses ``(n, 4, 4)`` of the good ``grasps``: small random moves (pushed toward
    the object along the approach) that collide or lose the antipodal contacts. If few moves
    fail (a very forgiving object), the failures found are repeated; if none do, the moves are
    returned as they are."""
    found: list[np.ndarray] = []
    moved = grasps[:0]
    for _ in range(3):
        base = grasps[rng.integers(len(grasps), size=2 * n)]
        rot = base[:, :3, :3]
        push = rot[:, :, 1] * rng.uniform(0, 2 * shift, size=(len(base), 1))
        center = grasp_centers(base, gripper) + rng.normal(scale=shift, size=(len(base), 3)) + push
        turned = base.copy()
        turned[:, :3, :3] = kin.so3_exp(rng.normal(scale=turn, size=(len(base), 3))) @ rot
        moved = place_centers(turned, center, gripper)
        found.extend(moved[~check_grasps(mesh, moved, gripper=gripper).success])
        if len(found) >= n:
            break
    pool = np.asarray(found) if found else moved
    return pool[np.arange(n) % len(pool)]


def rotation_lift(rotation) -> np.ndarray:
    """The ``(4, 4)`` transform of an item's augmentation ``rotation (3, 3)``: grasps in the
    object frame map to the item's frame as ``lift @ H`` (and back as ``lift.T @ H``)."""
    lift = np.eye(4)
    lift[:3, :3] = np.asarray(rotation, dtype=np.float64)
    return lift


class GraspDataset(Dataset):
    """Items for training, one object each.

    Each item is a :class:`GraspItem`; item ``i`` of epoch ``e`` is the same on every run with
    the same ``seed`` (call :meth:`set_epoch`). ``augment=False`` leaves the object frame as it is.

    Raises:
        FileNotFoundError: ``root`` has no split file or a listed object has no h5 file.
        ValueError: an object has no good grasps or no mesh.
    """

    def __init__(self, root: str | os.PathLike, split: str = "train", *,
                 config: ItemConfig = ItemConfig(), augment: bool = True, seed: int = 0,
                 cache: bool = True) -> None:
        self.root = Path(root)
        self.names = split_names(self.root, split)
        if not self.names:
            raise ValueError(f"{self.root}: split {split!r} has no objects")
        self.config = config
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        self.cache = cache
        self._pools: dict[int, ObjectPools] = {}

    def __len__(self) -> int:
        return len(self.names)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def pools(self, index: int) -> ObjectPools:
        """The object's cached pools (computed on first use)."""
        if index not in self._pools:
            self._pools[index] = self._load_pools(self.names[index])
        return self._pools[index]

    def __getitem__(self, index: int) -> GraspItem:
        pools = self.pools(index)
        rng = np.random.default_rng([self.seed, self.epoch, index])
        c = self.config
        points = pools.surface[rng.choice(len(pools.surface), c.n_points, replace=False)]
        pick = rng.choice(len(pools.sdf), c.n_sdf, replace=False)
        sdf_points, sdf = pools.sdf_points[pick], pools.sdf[pick]
        grasps = pools.grasps[rng.choice(len(pools.grasps), c.n_grasps,
                                         replace=len(pools.grasps) < c.n_grasps)]
        negatives = (pools.negatives[rng.choice(len(pools.negatives), c.n_negatives)]
                     if c.n_negatives else None)
        rotation = random_rotations(1, rng)[0] if self.augment else np.eye(3)
        lift = rotation_lift(rotation)
        return GraspItem(
            points=_float32(points @ rotation.T), sdf_points=_float32(sdf_points @ rotation.T),
            sdf=_float32(sdf), grasps=_float32(lift @ grasps), rotation=_float32(rotation),
            index=index, negatives=None if negatives is None else _float32(lift @ negatives))

    def _load_pools(self, name: str) -> ObjectPools:
        path = self.root / "grasps" / f"{name}.h5"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: listed in the split but missing")
        cache_path = self._cache_path(path)
        if self.cache and cache_path.is_file():
            try:
                with open(cache_path, "rb") as fh, np.load(fh) as z:  # fh: closed on failure
                    return ObjectPools(name, z["surface"], z["sdf_points"], z["sdf"],
                                       z["grasps"], z["negatives"])
            except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile, zlib.error):
                pass  # a damaged cache entry is recomputed and replaced below
        f = read_grasp_file(path)
        pools = compute_pools(f, self.config, seed=self.seed)
        if len(pools.grasps) == 0:
            raise ValueError(f"{path}: no grasp pair reaches quality {self.config.min_quality}")
        if self.cache:
            cache_path.parent.mkdir(exist_ok=True)
            # One temporary name per process: under torchrun every rank fills the same cache
            # at once, and the last complete file to be renamed into place wins.
            tmp = cache_path.with_name(f"{cache_path.stem}.{os.getpid()}.part.npz")
            np.savez(tmp, surface=pools.surface, sdf_points=pools.sdf_points, sdf=pools.sdf,
                     grasps=pools.grasps, negatives=pools.negatives)
            os.replace(tmp, cache_path)
        return pools

    def _cache_path(self, path: Path) -> Path:
        st = path.stat()
        pool_fields = {k: v for k, v in asdict(self.config).items()
                       if k not in ("n_points", "n_sdf", "n_grasps", "n_negatives")}
        key = json.dumps([st.st_size, st.st_mtime_ns, pool_fields, self.seed, CACHE_VERSION])
        digest = hashlib.sha256(key.encode()).hexdigest()[:12]
        return self.root / "cache" / f"{path.stem}-{digest}.npz"


def _float32(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)
