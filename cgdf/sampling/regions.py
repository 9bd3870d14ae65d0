"""Target regions: which points of the object's cloud an arm should grasp.

A region is given by point indices, an axis-aligned box, a sphere, a part label (procedural
objects), or drawn at random the way the paper's experiments do (a farthest-point seed and its
``k`` nearest neighbours, k = 100 of a 1000-point cloud). Coordinates are in the same frame as
the cloud. A region file is JSON: ``{"regions": [{"kind": "box", "lo": [...], "hi": [...]}, ...]}``.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cgdf.sampling.part_names import LABELLED_INPUTS

KINDS = ("indices", "box", "sphere", "part", "random")


class RegionError(ValueError):
    """A region that selects nothing, is malformed, or refers to something the object lacks."""


@dataclass(frozen=True)
class RegionSpec:
    kind: str
    name: str = ""
    indices: tuple[int, ...] = ()
    lo: tuple[float, float, float] | None = None
    hi: tuple[float, float, float] | None = None
    center: tuple[float, float, float] | None = None
    radius: float | None = None
    part: str | None = None
    k: int = 100
    """Size of a random region (nearest neighbours of its seed, seed included)."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise RegionError(f"region kind: expected one of {KINDS}, got {self.kind!r}")
        need = {"box": ("lo", "hi"), "sphere": ("center", "radius"), "part": ("part",)}
        missing = [f for f in need.get(self.kind, ()) if getattr(self, f) is None]
        if missing:
            raise RegionError(f"{self.label}: a {self.kind} region needs {', '.join(missing)}")
        if self.kind == "indices" and not self.indices:
            raise RegionError(f"{self.label}: no point indices given")
        if self.k < 1:
            raise RegionError(f"{self.label}: k must be >= 1, got {self.k}")

    @property
    def label(self) -> str:
        return f"region {self.name!r}" if self.name else f"{self.kind} region"

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v not in (None, (), "")}

    @classmethod
    def from_dict(cls, d: dict) -> "RegionSpec":
        if not isinstance(d, dict) or "kind" not in d:
            raise RegionError(f"region: expected an object with a 'kind', got {d!r}")
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise RegionError(f"region: unknown keys {sorted(unknown)}")
        d = dict(d)
        for key in ("lo", "hi", "center"):
            if key in d:
                d[key] = tuple(float(x) for x in d[key])
                if len(d[key]) != 3:
                    raise RegionError(f"region {key}: expected 3 numbers, got {len(d[key])}")
        if "indices" in d:
            bad = [i for i in d["indices"] if isinstance(i, bool) or not isinstance(i, int)]
            if bad:
                raise RegionError(f"region indices: expected integers, got {bad[:3]!r}")
            d["indices"] = tuple(d["indices"])
        return cls(**d)


def select(spec: RegionSpec, cloud: np.ndarray, *, point_parts: np.ndarray | None = None,
           part_names: tuple[str, ...] = (), rng: np.random.Generator | None = None) -> np.ndarray:
    """Sorted indices into ``cloud (N, 3)`` of the points in the region.

    Raises:
        RegionError: the region is empty, off the object, or names an unknown part.
    """
    cloud = np.asarray(cloud, dtype=np.float64)
    n = len(cloud)
    if spec.kind == "indices":
        idx = np.unique(np.asarray(spec.indices, dtype=np.int64))
        if idx.min() < 0 or idx.max() >= n:
            raise RegionError(f"{spec.label}: indices must lie in [0, {n}), got "
                              f"{idx.min()}..{idx.max()}")
        return idx
    if spec.kind == "box":
        lo, hi = np.asarray(spec.lo), np.asarray(spec.hi)
        if np.any(lo > hi):
            raise RegionError(f"{spec.label}: lo must not exceed hi ({spec.lo} vs {spec.hi})")
        idx = np.flatnonzero(np.all((cloud >= lo) & (cloud <= hi), axis=1))
        return _nonempty(spec, idx, cloud, f"box {spec.lo}..{spec.hi}")
    if spec.kind == "sphere":
        if not spec.radius > 0:
            raise RegionError(f"{spec.label}: radius must be positive, got {spec.radius}")
        idx = np.flatnonzero(np.linalg.norm(cloud - np.asarray(spec.center), axis=1) <= spec.radius)
        return _nonempty(spec, idx, cloud, f"sphere at {spec.center} radius {spec.radius}")
    if spec.kind == "part":
        if point_parts is None or not part_names:
            raise RegionError(f"{spec.label}: the object has no part labels "
                              f"({LABELLED_INPUTS})")
        if spec.part not in part_names:
            raise RegionError(f"{spec.label}: no part {spec.part!r}; the object has "
                              f"{list(part_names)}")
        idx = np.flatnonzero(np.asarray(point_parts) == part_names.index(spec.part))
        return _nonempty(spec, idx, cloud, f"part {spec.part!r}")
    rng = rng if rng is not None else np.random.default_rng(0)
    return random_regions(cloud, 1, spec.k, rng)[0]


def random_regions(cloud: np.ndarray, count: int, k: int = 100,
                   rng: np.random.Generator | None = None) -> list[np.ndarray]:
    """``count`` regions of ``k`` points: seeds spread by farthest-point sampling from a random
    first point, each with its ``k`` nearest neighbours (itself included)."""
    cloud = np.asarray(cloud, dtype=np.float64)
    if count < 1:
        raise RegionError(f"regions: need at least one, got {count}")
    if len(cloud) < k:
        raise RegionError(f"regions: k = {k} exceeds the cloud's {len(cloud)} points")
    rng = rng if rng is not None else np.random.default_rng(0)
    seeds = [int(rng.integers(len(cloud)))]
    dist = np.linalg.norm(cloud - cloud[seeds[0]], axis=1)
    for _ in range(count - 1):
        seeds.append(int(dist.argmax()))
        dist = np.minimum(dist, np.linalg.norm(cloud - cloud[seeds[-1]], axis=1))
    out = []
    for s in seeds:
        d = np.linalg.norm(cloud - cloud[s], axis=1)
        out.append(np.sort(np.argpartition(d, k - 1)[:k]))
    return out


def read_region_file(path: str | os.PathLike) -> list[RegionSpec]:
    """Regions from a JSON file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such region file")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise RegionError(f"{path}: not valid JSON ({exc})") from exc
    regions = doc.get("regions") if isinstance(doc, dict) else None
    if not isinstance(regions, list) or not regions:
        raise RegionError(f"{path}: expected {{\"regions\": [...]}} with at least one region")
    return [RegionSpec.from_dict(r) for r in regions]


def _nonempty(spec: RegionSpec, idx: np.ndarray, cloud: np.ndarray, what: str) -> np.ndarray:
    if len(idx) == 0:
        lo, hi = cloud.min(axis=0).round(3).tolist(), cloud.max(axis=0).round(3).tolist()
        raise RegionError(f"{spec.label}: the {what} holds no point of the object "
                          f"(the cloud spans {lo}..{hi})")
    return idx
