"""Region files: target regions on one object's surface cloud, each with the dataset grasps whose
centre lies on it (what ``cgdf dataset regions`` writes and the VCGS trainer reads).

One h5 file per object, by default ``DIR/regions/<name>.h5`` beside ``DIR/grasps/<name>.h5``::

    cloud                   (P, 3) float64  surface points in the object frame (m)
    regions/points          (S,) int32      cloud indices of every region, one after another:
                                            region r is points[point_offsets[r]:point_offsets[r+1]]
    regions/point_offsets   (R + 1,) int64
    regions/grasps          (T,) int32      indices of each region's grasps into the dataset
                                            file's arms, ``transforms.reshape(-1, 4, 4)`` (pair i,
                                            arm a is 2 i + a), laid out like the points
    regions/grasp_offsets   (R + 1,) int64
    regions/seed            (R,) int32      the farthest-point seed each region grew from
    regions/radius          (R,) float64    the radius (m) of a radius region, NaN for a kNN one
    attrs: format, name, settings (JSON), source_fingerprint, candidates, dropped

Every stored region holds at least one point and one grasp.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT = "cgdf-regions-1"


class RegionFileError(ValueError):
    """A region file that is missing, unreadable or not in the layout above."""


@dataclass
class ObjectRegions:
    """One object's regions. Index arrays are int64; ``cloud`` is float64 (m)."""

    name: str
    cloud: np.ndarray
    """(P, 3) surface points, object frame."""
    points: list[np.ndarray]
    """Per region: sorted indices into ``cloud``."""
    grasps: list[np.ndarray]
    """Per region: sorted indices into the dataset file's arms (``2 · pair + arm``)."""
    seeds: np.ndarray
    """(R,) the cloud index each region grew from."""
    radii: np.ndarray
    """(R,) radius (m) of radius regions, NaN for kNN regions."""
    settings: dict = field(default_factory=dict)
    """The settings the regions were drawn with (:class:`cgdf.train.region_data.RegionSettings`)."""
    source_fingerprint: str = ""
    """Hash of the dataset file's grasps, qualities and mesh the regions were made from."""
    candidates: int = 0
    """Good arms of the dataset file (those any region could take)."""
    dropped: int = 0
    """Regions drawn but not kept: no good grasp's centre lies on them."""

    def __len__(self) -> int:
        return len(self.points)


def write_region_file(path: str | os.PathLike, regions: ObjectRegions) -> Path:
    """Writes atomically (a temporary name renamed into place)."""
    import h5py

    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.part")
    with h5py.File(tmp, "w") as f:
        f["cloud"] = np.asarray(regions.cloud, dtype=np.float64)
        g = f.create_group("regions")
        for key, parts in (("points", regions.points), ("grasps", regions.grasps)):
            g[key] = np.concatenate([np.zeros(0, np.int32), *parts]).astype(np.int32)
            g[f"{key[:-1]}_offsets"] = _offsets(parts)
        g["seed"] = np.asarray(regions.seeds, dtype=np.int32).reshape(-1)
        g["radius"] = np.asarray(regions.radii, dtype=np.float64).reshape(-1)
        f.attrs.update(format=FORMAT, name=regions.name, settings=json.dumps(regions.settings),
                       source_fingerprint=regions.source_fingerprint,
                       candidates=int(regions.candidates), dropped=int(regions.dropped))
    os.replace(tmp, path)
    return path


def read_region_file(path: str | os.PathLike) -> ObjectRegions:
    """Reads and checks a region file.

    Raises:
        RegionFileError: naming the file and what is wrong (missing, not h5, not a region file,
            a missing key, offsets that do not fit, an index off the cloud, an empty region).
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise RegionFileError(f"{path}: no such region file (make it with `cgdf dataset regions`)")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise RegionFileError(f"{path}: not a readable h5 file ({exc})") from exc
    with f:
        if f.attrs.get("format") != FORMAT:
            raise RegionFileError(f"{path}: not a region file (format {FORMAT!r} expected)")
        try:
            return _read(path, f)
        except KeyError as exc:
            raise RegionFileError(f"{path}: missing {exc}") from exc


def read_region_attrs(path: Path) -> dict | None:
    """A finished region file's ``settings`` and ``source_fingerprint``, or ``None`` where no
    readable region file is there (a corrupt one is redone)."""
    import h5py

    if not path.is_file():
        return None
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT or "regions" not in f:
                return None
            return {"settings": json.loads(f.attrs["settings"]),
                    "source_fingerprint": str(f.attrs["source_fingerprint"])}
    except (OSError, KeyError, ValueError):
        return None


def _read(path: Path, f) -> ObjectRegions:
    cloud = np.asarray(f["cloud"][()], dtype=np.float64)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or not np.all(np.isfinite(cloud)):
        raise RegionFileError(f"{path}: cloud must be finite (P, 3), got shape {cloud.shape}")
    g = f["regions"]
    points = _split(path, g, "points", "point_offsets")
    grasps = _split(path, g, "grasps", "grasp_offsets")
    seeds = np.asarray(g["seed"][()], dtype=np.int64)
    radii = np.asarray(g["radius"][()], dtype=np.float64)
    if not (len(points) == len(grasps) == len(seeds) == len(radii)):
        raise RegionFileError(f"{path}: {len(points)} point lists, {len(grasps)} grasp lists, "
                              f"{len(seeds)} seeds and {len(radii)} radii: counts differ")
    for r, (p, q) in enumerate(zip(points, grasps)):
        if len(p) == 0 or len(q) == 0:
            raise RegionFileError(f"{path}: region {r} is empty ({len(p)} points, {len(q)} "
                                  "grasps)")
        if p.min() < 0 or p.max() >= len(cloud) or q.min() < 0:
            raise RegionFileError(f"{path}: region {r} has an index off the cloud's "
                                  f"{len(cloud)} points or a negative grasp index")
    a = f.attrs
    return ObjectRegions(str(a["name"]), cloud, points, grasps, seeds, radii,
                         settings=json.loads(a["settings"]),
                         source_fingerprint=str(a["source_fingerprint"]),
                         candidates=int(a["candidates"]), dropped=int(a["dropped"]))


def _offsets(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum([len(p) for p in parts], dtype=np.int64)])


def _split(path: Path, group, key: str, offsets_key: str) -> list[np.ndarray]:
    flat = np.asarray(group[key][()], dtype=np.int64).reshape(-1)
    offsets = np.asarray(group[offsets_key][()], dtype=np.int64).reshape(-1)
    if (len(offsets) == 0 or offsets[0] != 0 or offsets[-1] != len(flat)
            or np.any(np.diff(offsets) < 0)):
        raise RegionFileError(f"{path}: regions/{offsets_key} does not lay out the "
                              f"{len(flat)} entries of regions/{key}")
    return [flat[a:b] for a, b in zip(offsets[:-1], offsets[1:])]
