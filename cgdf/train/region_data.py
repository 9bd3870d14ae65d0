"""Region-augmented training data for the VCGS baseline: the CONG procedure on our dual-arm
files. Per object: a surface cloud, random target regions on it (farthest-point seeds, each grown
into its ``k`` nearest points or into a ball of random radius), and for each region the good
single arms whose grasp centre lies on it. Regions that hold no grasp are dropped.

CONG keeps a (point, grasp) pair when the centre is within 2 mm of a point of a 1024-point view;
on our full 1000-point clouds of 0.6-1 m objects the points are centimetres apart and a centre
lies up to half the jaw opening inside the surface, so that test would keep almost nothing. The
default :data:`ON_REGION_DISTANCE` (3 cm, half the TG test's 6 cm) keeps 94 % of the good grasp
centres of ``data/proc120`` within reach of some cloud point (median 1.5 cm, 99 % within 4.2 cm),
while a region's positives stay well inside the band that TG counts as on target.

``make_regions`` is resumable like ``cgdf dataset make``: an object whose region file exists,
was made with these settings and from the same dataset file is skipped; a file made with other
settings, or from a dataset file that has changed since, is refused unless ``overwrite``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cgdf.data.grasp_file import GraspFile, GraspFileError, good_arm_indices, read_grasp_file
from cgdf.data.make import derive_seed
from cgdf.grasp import grasp_centers
from cgdf.objects.surface import sample_surface
from cgdf.outputs import write_json
from cgdf.progress import ProgressBar
from cgdf.sampling.regions import random_regions
from cgdf.train.region_file import ObjectRegions, read_region_attrs, write_region_file
from cgdf.train.region_settings import ON_REGION_DISTANCE, RegionSettings

__all__ = ["ON_REGION_DISTANCE", "RegionResult", "RegionSettings", "draw_regions",
           "good_arm_indices", "make_regions", "object_regions", "on_region", "regions_dir"]


@dataclass
class RegionResult:
    name: str
    status: str  # "done", "skipped" or "rejected"
    regions: int = 0
    dropped: int = 0
    reason: str = ""


def draw_regions(cloud: np.ndarray, settings: RegionSettings,
                 rng: np.random.Generator) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """``per_object`` regions on ``cloud (P, 3)``: sorted point indices, the seeds and the radii
    (NaN for kNN regions). Seeds are spread by the sampler's farthest-point rule (its regions
    of one point are their seeds)."""
    from scipy.spatial import cKDTree

    seeds = np.array([r[0] for r in random_regions(cloud, settings.per_object, 1, rng)])
    tree = cKDTree(cloud)
    reach = 0.5 * float(np.linalg.norm(cloud.max(axis=0) - cloud.min(axis=0)))
    by_radius = rng.random(len(seeds)) < settings.radius_share
    radii = np.where(by_radius, rng.uniform(0, reach, size=len(seeds)), np.nan)
    regions = []
    for seed, radius in zip(seeds, radii):
        if np.isnan(radius):
            _, idx = tree.query(cloud[seed], k=settings.knn)
            idx = np.atleast_1d(idx)
        else:
            idx = np.asarray(tree.query_ball_point(cloud[seed], radius), dtype=np.int64)
        regions.append(np.unique(np.append(idx, seed)).astype(np.int64))
    return regions, seeds, radii


def on_region(centers: np.ndarray, region_points: np.ndarray, distance: float) -> np.ndarray:
    """Whether each grasp centre ``(G, 3)`` lies within ``distance`` of a point of
    ``region_points (M, 3)``."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(region_points).query(centers, distance_upper_bound=distance)
    return np.isfinite(d)


def object_regions(f: GraspFile, settings: RegionSettings, name: str) -> ObjectRegions:
    """Draws one object's regions and their positives.

    Raises:
        ValueError: the file has no mesh to sample a cloud from.
    """
    if f.mesh is None:
        raise ValueError(f"{f.path}: no mesh to sample a cloud from (a DA² file needs its mesh "
                         "beside it or in ../meshes)")
    rng = np.random.default_rng(derive_seed(settings.seed, f"regions/{name}"))
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, settings.points, rng)
    regions, seeds, radii = draw_regions(cloud, settings, rng)
    arms = good_arm_indices(f, settings.min_quality)
    gripper = (f.attrs or {}).get("gripper", "da2")
    centers = grasp_centers(f.transforms.reshape(-1, 4, 4)[arms], gripper)
    kept, grasps = [], []
    for r, idx in enumerate(regions):
        on = arms[on_region(centers, cloud[idx], settings.distance)] if len(arms) else arms
        if len(on):
            kept.append(r)
            grasps.append(on.astype(np.int64))
    return ObjectRegions(name, cloud, [regions[r] for r in kept], grasps, seeds[kept],
                         radii[kept], settings=settings.to_dict(),
                         source_fingerprint=source_fingerprint(f), candidates=len(arms),
                         dropped=len(regions) - len(kept))


def source_fingerprint(f: GraspFile) -> str:
    """A hash of what the regions are made from: grasps, qualities and mesh."""
    h = hashlib.sha256()
    arrays = [f.transforms, *(f.qualities[k] for k in sorted(f.qualities))]
    if f.mesh is not None:
        arrays += [f.mesh.vertices, f.mesh.faces]
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def regions_dir(dataset: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Where a dataset's region files go: ``out``, or ``DATASET/regions``."""
    return Path(out) if out is not None else Path(dataset) / "regions"


def make_regions(dataset: str | os.PathLike, out: str | os.PathLike | None = None, *,
                 settings: RegionSettings = RegionSettings(), progress: bool = True,
                 overwrite: bool = False) -> list[RegionResult]:
    """Writes a region file for every grasp file of ``dataset/grasps/`` not yet done, and
    ``regions.json`` (the settings, then a summary) in the output directory.

    Raises:
        FileNotFoundError: ``dataset`` has no ``grasps/`` directory.
        ValueError: no grasp file; or (without ``overwrite``) the output was made with other
            settings, or some of its files from dataset files that have changed since.
    """
    root = Path(dataset)
    if not (root / "grasps").is_dir():
        raise FileNotFoundError(f"{root}: not a dataset directory (no grasps/; make one with "
                                "`cgdf dataset make`)")
    names = sorted(p.stem for p in (root / "grasps").glob("*.h5"))
    if not names:
        raise ValueError(f"{root / 'grasps'}: no grasp files (*.h5)")
    target = regions_dir(root, out)
    doc = {"dataset": str(root), "settings": settings.to_dict(), "finished": False}
    recorded = _recorded_settings(target)
    if recorded is not None and recorded != doc["settings"] and not overwrite:
        raise ValueError(_refusal(target, "", _differences(recorded, doc["settings"])))
    results, todo, stale = _plan(root, target, names, settings, overwrite)
    if stale and not overwrite:
        raise ValueError(_refusal(target, f"{len(stale)} region files (e.g. {stale[0][0]}) ",
                                  sorted({d for _, ds in stale for d in ds})))
    target.mkdir(parents=True, exist_ok=True)
    write_json(target / "regions.json", doc)
    with ProgressBar("regions", len(names), completed=len(results), enabled=progress) as bar:
        for name in todo:
            results.append(_make_one(root, target, name, settings))
            bar.update(advance=1, status=f"{name}: {results[-1].status}")
    write_json(target / "regions.json", {**doc, "finished": True,
                                          "results": [asdict(r) for r in results]})
    return results


def _plan(root: Path, target: Path, names: list[str], settings: RegionSettings,
          overwrite: bool) -> tuple[list[RegionResult], list[str], list[tuple[str, list[str]]]]:
    """Finished objects (skipped), objects to do, and files made otherwise with how they
    differ."""
    done, todo, stale = [], [], []
    for name in names:
        attrs = None if overwrite else read_region_attrs(target / f"{name}.h5")
        if attrs is None:
            todo.append(name)
            continue
        differences = _differences(attrs["settings"], settings.to_dict())
        try:
            fingerprint = source_fingerprint(read_grasp_file(root / "grasps" / f"{name}.h5"))
        except GraspFileError:
            fingerprint = None  # an unreadable dataset file: redone (and rejected) below
        if fingerprint != attrs["source_fingerprint"]:
            differences.append("its dataset file changed")
        if differences:
            stale.append((name, differences))
            todo.append(name)
        else:
            done.append(RegionResult(name, "skipped"))
    return done, todo, stale


def _make_one(root: Path, target: Path, name: str, settings: RegionSettings) -> RegionResult:
    """One object's regions, written; a bad dataset file is reported, not raised (and a region
    file left from before is removed, so it cannot pass for this file's)."""
    try:
        regions = object_regions(read_grasp_file(root / "grasps" / f"{name}.h5"), settings, name)
    except (GraspFileError, ValueError) as exc:
        (target / f"{name}.h5").unlink(missing_ok=True)
        return RegionResult(name, "rejected", reason=str(exc))
    write_region_file(target / f"{name}.h5", regions)
    return RegionResult(name, "done", len(regions), regions.dropped)


def _recorded_settings(target: Path) -> dict | None:
    try:
        doc = json.loads((target / "regions.json").read_text())
    except (OSError, ValueError):
        return None
    return doc.get("settings") if isinstance(doc.get("settings"), dict) else None


_OPTION_NAMES = {"points": "--points", "per_object": "--per-object", "knn": "--knn",
                 "radius_share": "--radius-share", "distance": "--distance",
                 "min_quality": "--min-quality", "seed": "--seed"}


def _differences(old: dict, new: dict) -> list[str]:
    """``"--option old -> new"`` for each setting that differs (named as the option sets it)."""
    return [f"{_OPTION_NAMES.get(k, k)} {old.get(k)} -> {v}" for k, v in new.items()
            if old.get(k) != v]


def _refusal(target: Path, what: str, differences: list[str]) -> str:
    return (f"{target}: {what}made otherwise ({', '.join(differences)}); write to a new --out "
            "directory, or pass --overwrite to redo every object")

