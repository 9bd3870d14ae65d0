"""The VCGS trainer's data: per object of a split, the region file's cloud and regions (from
``cgdf dataset regions``) and the dataset file's arms, held in memory; batches of clouds with
their region bits and each region's on-region grasps.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import split_names
from cgdf.grasp import random_rotations
from cgdf.train.region_data import regions_dir, source_fingerprint
from cgdf.train.region_file import ObjectRegions, read_region_file


class EmptySplit(ValueError):
    """A split with no object, or none holding a region."""


@dataclass
class RegionObject:
    """One object: its region file's contents and the dataset file's arms ``(2N, 4, 4)``."""

    regions: ObjectRegions
    arms: np.ndarray


@dataclass
class RegionBatch:
    """Float32 tensors: clouds ``(B, P, 3)``, their region bits ``(B, P)`` and each region's
    grasps ``(B, G, 4, 4)``, all in each cloud's (turned) object frame."""

    points: torch.Tensor
    in_region: torch.Tensor
    grasps: torch.Tensor

    def to(self, device: torch.device | str) -> "RegionBatch":
        return RegionBatch(self.points.to(device), self.in_region.to(device),
                           self.grasps.to(device))


class RegionDataset:
    """The objects of one split that hold at least one region.

    Raises:
        FileNotFoundError: the dataset has no split file, or an object has no region file.
        EmptySplit: the split is empty or no object of it holds a region.
        ValueError: region files made with differing settings, or from dataset files that have
            changed since.
    """

    def __init__(self, root: str | os.PathLike, split: str = "train", *,
                 regions: str | os.PathLike | None = None) -> None:
        self.root = Path(root)
        self.regions_root = regions_dir(self.root, regions)
        names = split_names(self.root, split)
        if not names:
            raise EmptySplit(f"{self.root}: split {split!r} has no objects")
        self.objects = [self._load(name) for name in names]
        self.settings = _one_settings(self.regions_root, self.objects)
        self.objects = [o for o in self.objects if len(o.regions)]
        if not self.objects:
            raise EmptySplit(f"{self.regions_root}: no object of split {split!r} holds a region "
                             "with a grasp on it")
        self.names = [o.regions.name for o in self.objects]

    def __len__(self) -> int:
        return len(self.objects)

    def _load(self, name: str) -> RegionObject:
        path = self.regions_root / f"{name}.h5"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no region file for {name} (run `cgdf dataset "
                                    f"regions {self.root}`)")
        regions = read_region_file(path)
        f = read_grasp_file(self.root / "grasps" / f"{name}.h5")
        if source_fingerprint(f) != regions.source_fingerprint:
            raise ValueError(f"{path}: made from another version of {name}'s dataset file; "
                             "rerun `cgdf dataset regions` with --overwrite")
        arms = f.transforms.reshape(-1, 4, 4)
        worst = max((int(g.max()) for g in regions.grasps), default=-1)
        if worst >= len(arms):
            raise ValueError(f"{path}: grasp index {worst} is off the dataset file's "
                             f"{len(arms)} arms")
        return RegionObject(regions, arms)

    def fingerprint(self) -> str:
        """A hash of the objects' clouds, regions and grasps and the region settings."""
        h = hashlib.sha256(json.dumps(self.settings, sort_keys=True).encode())
        for o in self.objects:
            h.update(o.regions.name.encode())
            for a in (o.regions.cloud, *o.regions.points, *o.regions.grasps, o.arms):
                h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    def batch(self, rng: np.random.Generator, *, objects: int, regions_per_object: int,
              grasps_per_region: int, cloud_points: int, augment: bool) -> RegionBatch:
        """``objects × regions_per_object`` clouds, each of one region of a random object
        (turned by one random rotation per object when ``augment``) and
        ``grasps_per_region`` of that region's grasps."""
        picks = rng.choice(len(self.objects), objects, replace=len(self.objects) < objects)
        points, bits, grasps = [], [], []
        for i in picks:
            o = self.objects[i]
            rotation = random_rotations(1, rng)[0] if augment else np.eye(3)
            lift = np.eye(4)
            lift[:3, :3] = rotation
            count = len(o.regions)
            for r in rng.choice(count, regions_per_object, replace=count < regions_per_object):
                keep, mask = _subsample(rng, len(o.regions.cloud), o.regions.points[r],
                                        cloud_points)
                points.append(o.regions.cloud[keep] @ rotation.T)
                bits.append(mask)
                own = o.regions.grasps[r]
                chosen = own[rng.choice(len(own), grasps_per_region,
                                        replace=len(own) < grasps_per_region)]
                grasps.append(lift @ o.arms[chosen])
        return RegionBatch(_float32(np.stack(points)), torch.as_tensor(np.stack(bits)),
                           _float32(np.stack(grasps)))


def _subsample(rng: np.random.Generator, n: int, region: np.ndarray,
               size: int) -> tuple[np.ndarray, np.ndarray]:
    """``size`` of ``n`` cloud indices (all when ``size >= n``) and their region bits, with at
    least one region point kept."""
    keep = np.arange(n) if size >= n else rng.choice(n, size, replace=False)
    mask = np.isin(keep, region)
    if not mask.any():
        keep[0], mask[0] = rng.choice(region), True
    return keep, mask


def _one_settings(root: Path, objects: list[RegionObject]) -> dict:
    """The settings all region files share.

    Raises:
        ValueError: files made with differing settings.
    """
    settings = objects[0].regions.settings
    for o in objects[1:]:
        if o.regions.settings != settings:
            raise ValueError(f"{root}: {objects[0].regions.name} and {o.regions.name} were made "
                             f"with different settings ({settings} vs {o.regions.settings})")
    return settings


def _float32(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)
