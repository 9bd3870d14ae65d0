"""The evaluator's training data, labelled by the exact checks of the Rust core, made one of two
ways: the generator's own samples (CGDF's evaluator) or the dataset's grasps on target regions
with perturbed and random negatives (VCGS's, ``--source dataset``).

**The generator's samples.** Per object (``cgdf evaluator label``): a surface cloud and random
target regions as the sampler sees them, part-guided and unconstrained runs of the generator
(plain, or guided and re-seeded by an evaluator as the settings ask, for labels of the poses the
guided sampler reaches), and of each run its final grasps plus snapshots at some fit steps (near
misses the ranking and the guidance will meet) and one random perturbation of every final
grasp. Each grasp is labelled collision / contacts / antipodal
(:func:`cgdf.grasp.check_grasps`); arm pairs (the sampled ones, random ones, and random ones among
the good single grasps, so that closed pairs are not rare) by the friction-cone force closure of
their four contacts.

**The dataset's grasps, VCGS's way** (:func:`make_dataset_labels`). Per object, some of the
regions of its region file (``cgdf dataset regions``): positives are the region's dataset grasps
(its good arms) that pass the exact checks; hard negatives are perturbations of them (a uniform
shift of up to 3 cm and turns of up to 0.6 rad, VCGS's) that the checks fail: they collide, lose
contact or slip; random negatives are uniformly turned poses centred near a point of the region
or of the object, labelled as the checks say. Every grasp keeps the region it was made for, and
the labels keep the regions' points, so training can set the evaluator's in-region bit. Pairs as
above: random ones, and random ones among the good grasps.

Either way, one h5 per object under ``OUT/labels``, written whole or not at all; a rerun skips the
objects whose file holds the same settings, so an interrupted run resumes.

The labels depend on the mesh only, not on the cloud, so training draws a fresh cloud of the
object's mesh (stored with the labels) every time it visits it; a region is carried over to that
cloud by its nearest stored region points (:func:`region_flags`).
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import derive_seed, init_worker, split_names
from cgdf.grasp import (arm_set_force_closure, check_grasps, place_centers, quaternion_matrices,
                        random_rotations)
from cgdf.objects.surface import sample_surface
from cgdf.outputs import write_json
from cgdf.progress import track
from cgdf.sampling.regions import random_regions
from cgdf.train.evaluator_config import DatasetLabelSettings, LabelSettings
from cgdf.train.region_data import regions_dir, source_fingerprint
from cgdf.train.region_file import read_region_attrs, read_region_file

SOURCES = ("part_final", "free_final", "snapshot", "perturbed", "dataset", "hard_negative",
           "random")
"""Where a labelled grasp comes from (the ``source`` column): the generator's final grasps,
snapshots and perturbations of them; or the dataset's grasps on a region, their perturbations
that fail, and random poses."""
LABEL_SOURCES = ("generator", "dataset")
"""The two ways of making labels (``cgdf evaluator label --source``)."""


@dataclass
class ObjectLabels:
    """One object's labelled grasps and pairs (object frame, m)."""

    object_from_grasp: np.ndarray  # (M, 4, 4)
    collision: np.ndarray  # (M,) bool
    contacts: np.ndarray
    antipodal: np.ndarray
    source: np.ndarray  # (M,) index into SOURCES
    pairs: np.ndarray  # (P, 2) indices into the grasps
    pair_closed: np.ndarray  # (P,) friction-cone force closure (colliding pairs fail)
    vertices: np.ndarray
    faces: np.ndarray
    attrs: dict = field(default_factory=dict)
    region: np.ndarray | None = None
    """(M,) index into ``region_points`` of the region each grasp was made for, -1 for none
    (``None``: labels without regions, e.g. the generator's)."""
    region_cloud: np.ndarray | None = None
    """(P, 3) the cloud the regions were drawn on (object frame, m)."""
    region_points: list[np.ndarray] | None = None
    """Per region: its indices into ``region_cloud``."""

    @property
    def has_regions(self) -> bool:
        return self.region is not None


def region_flags(labels: ObjectLabels, cloud: np.ndarray) -> np.ndarray:
    """``(R, N)`` in-region flags of the points of another cloud ``(N, 3)`` of the same object:
    a point is in a region when its nearest point of ``labels.region_cloud`` is."""
    from scipy.spatial import cKDTree

    if not labels.has_regions:
        raise ValueError("these labels hold no regions (label with --source dataset)")
    _, nearest = cKDTree(labels.region_cloud).query(np.asarray(cloud, dtype=np.float64))
    member = np.zeros((len(labels.region_points), len(labels.region_cloud)), bool)
    for r, idx in enumerate(labels.region_points):
        member[r, idx] = True
    return member[:, nearest]


def label_object(model, threshold: float, path: str | os.PathLike, settings: LabelSettings,
                 seed: int, evaluator=None) -> ObjectLabels:
    """Runs the generator on the object of grasp file ``path`` and labels what it produced;
    ``evaluator`` guides and re-seeds the runs as ``settings`` ask."""
    from cgdf.sampling.sampler import SamplerConfig, sample

    f = read_grasp_file(path)
    if f.mesh is None:
        raise ValueError(f"{path}: no mesh to label against")
    mesh = f.mesh.to_kin()
    rng = np.random.default_rng(seed)
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, settings.cloud_points, rng)
    regions = random_regions(cloud, settings.regions, settings.region_size, rng)
    poses, sources, sampled_pairs = [], [], []

    def add(block: np.ndarray, source: str) -> np.ndarray:
        start = sum(len(p) for p in poses)
        poses.append(block.reshape(-1, 4, 4))
        sources.append(np.full(len(poses[-1]), SOURCES.index(source)))
        return start + np.arange(len(poses[-1])).reshape(block.shape[:-2])

    for guidance, n in (("part", settings.part_grasps), ("none", settings.free_grasps)):
        snaps = _Snapshots(settings.snapshot_steps)
        weight = settings.evaluator_weight if guidance == "part" else 0.0
        config = SamplerConfig(n_grasps=n, guidance=guidance, seed=seed, start=settings.start,
                               evaluator_weight=weight, reseed=settings.reseed)
        result = sample(model, cloud, regions if guidance == "part" else None, config,
                        threshold=threshold, sink=snaps, evaluator=evaluator)
        final = result.object_from_grasp
        if guidance == "none":  # two halves pair up, as the eval's unconstrained pairs
            final = final.reshape(2, -1, 4, 4)
        ids = add(final, "part_final" if guidance == "part" else "free_final")
        sampled_pairs.append(np.stack([ids[0], ids[1]], axis=1))
        for snap in snaps.poses:
            snap_ids = add(snap.reshape(final.shape), "snapshot")
            sampled_pairs.append(np.stack([snap_ids[0], snap_ids[1]], axis=1))
        add(perturb(final.reshape(-1, 4, 4), settings, rng), "perturbed")
    grasps = np.concatenate(poses)
    check = check_grasps(mesh, grasps, gripper=model.config.gripper)
    pairs = np.concatenate(sampled_pairs + [_random_pairs(len(grasps), settings.random_pairs,
                                                          rng),
                                            _random_pairs_among(np.flatnonzero(check.success),
                                                                settings.random_pairs, rng)])
    closed = arm_set_force_closure(mesh, grasps[pairs], gripper=model.config.gripper).cone_pass
    return ObjectLabels(grasps, check.collision, check.contacts, check.antipodal,
                        np.concatenate(sources), pairs, closed, f.mesh.vertices, f.mesh.faces,
                        {"object": f.mesh.name, "seed": seed})


class _Snapshots:
    """A step sink keeping the grasps of some steps."""

    def __init__(self, steps: tuple[int, ...]) -> None:
        self.steps, self.poses = set(steps), []

    def step(self, record) -> None:
        if record.step in self.steps:
            self.poses.append(np.asarray(record.object_from_grasp))


def perturb(poses: np.ndarray, settings: LabelSettings, rng: np.random.Generator) -> np.ndarray:
    """Each pose moved by a normal translation and turned about a random axis through its own
    origin by a normal angle."""
    out = poses.copy()
    axes = rng.normal(size=(len(poses), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    half = 0.5 * rng.normal(0, settings.perturb_rotation, len(poses))
    turn = quaternion_matrices(np.concatenate([np.cos(half)[:, None],
                                               np.sin(half)[:, None] * axes], axis=1))
    out[:, :3, :3] = turn @ poses[:, :3, :3]
    out[:, :3, 3] += rng.normal(0, settings.perturb_translation, (len(poses), 3))
    return out


def label_dataset_object(path: str | os.PathLike, regions_path: str | os.PathLike,
                         settings: DatasetLabelSettings, seed: int) -> ObjectLabels:
    """Labels the dataset's grasps on some of an object's regions, with hard and random
    negatives (the module docstring), from grasp file ``path`` and its region file.

    Raises:
        ValueError: no mesh, a region file made from another version of the grasp file, or one
            with no region.
    """
    f = read_grasp_file(path)
    if f.mesh is None:
        raise ValueError(f"{path}: no mesh to label against")
    stored = read_region_file(regions_path)
    if stored.source_fingerprint != source_fingerprint(f):
        raise ValueError(f"{regions_path}: made from another version of {path}; rerun "
                         "`cgdf dataset regions` with --overwrite")
    if not len(stored):
        raise ValueError(f"{regions_path}: no region holds a dataset grasp")
    gripper = (f.attrs or {}).get("gripper", "da2")
    mesh = f.mesh.to_kin()
    rng = np.random.default_rng(seed)
    count = min(settings.regions_per_object, len(stored))
    chosen = np.sort(rng.choice(len(stored), count, replace=False))
    arms = f.transforms.reshape(-1, 4, 4)
    cloud = stored.cloud
    blocks, sources, regions = [], [], []

    def add(poses: np.ndarray, source: str, region: int) -> None:
        blocks.append(poses.reshape(-1, 4, 4))
        sources.append(np.full(len(blocks[-1]), SOURCES.index(source)))
        regions.append(np.full(len(blocks[-1]), region))

    n_random = settings.random_grasps
    for r, s in enumerate(chosen):
        on = stored.grasps[s]
        positives = arms[np.sort(rng.choice(on, min(settings.positives, len(on)),
                                            replace=False))]
        add(positives, "dataset", r)
        add(perturb_uniform(np.repeat(positives, settings.perturbations, axis=0), settings, rng),
            "hard_negative", r)
        near_region = rng.random(n_random) < settings.random_on_region
        anchors = np.where(near_region, rng.choice(stored.points[s], n_random),
                           rng.integers(0, len(cloud), n_random))
        centers = cloud[anchors] + rng.normal(0, settings.random_spread, (n_random, 3))
        turned = np.tile(np.eye(4), (n_random, 1, 1))
        turned[:, :3, :3] = random_rotations(n_random, rng)
        add(place_centers(turned, centers, gripper), "random", r)
    grasps, source, region = (np.concatenate(x) for x in (blocks, sources, regions))
    check = check_grasps(mesh, grasps, gripper=gripper)
    # Positives are the dataset grasps that pass; hard negatives the perturbations that fail.
    positive, perturbed = source == SOURCES.index("dataset"), source == SOURCES.index(
        "hard_negative")
    keep = np.where(positive, check.success, np.where(perturbed, ~check.success, True))
    meta = {"object": f.mesh.name, "seed": seed, "source": "dataset",
            "positives": int((positive & keep).sum()),
            "positives_failing": int((positive & ~keep).sum()),
            "hard_negatives": int((perturbed & keep).sum()),
            "perturbations_passing": int((perturbed & ~keep).sum())}
    grasps, source, region = grasps[keep], source[keep], region[keep]
    pairs = np.concatenate([_random_pairs(len(grasps), settings.random_pairs, rng),
                            _random_pairs_among(np.flatnonzero(check.success[keep]),
                                                settings.random_pairs, rng)])
    closed = arm_set_force_closure(mesh, grasps[pairs], gripper=gripper).cone_pass
    return ObjectLabels(grasps, check.collision[keep], check.contacts[keep],
                        check.antipodal[keep], source, pairs, closed, f.mesh.vertices,
                        f.mesh.faces, meta, region=region, region_cloud=cloud,
                        region_points=[stored.points[s] for s in chosen])


def perturb_uniform(poses: np.ndarray, settings: DatasetLabelSettings,
                    rng: np.random.Generator) -> np.ndarray:
    """Each pose shifted uniformly within ``±perturb_translation`` along each axis and turned
    about its own closing, approach and normal axes (in that order) by uniform angles within
    ``±perturb_rotation``."""
    from scipy.spatial.transform import Rotation

    out = np.array(poses, dtype=np.float64)
    angles = rng.uniform(-1, 1, (len(out), 3)) * np.asarray(settings.perturb_rotation)
    out[:, :3, :3] = out[:, :3, :3] @ Rotation.from_euler("XYZ", angles).as_matrix()
    out[:, :3, 3] += rng.uniform(-1, 1, (len(out), 3)) * settings.perturb_translation
    return out


def _random_pairs(n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    a = rng.integers(0, n, count)
    b = (a + rng.integers(1, n, count)) % n  # never a grasp with itself
    return np.stack([a, b], axis=1)


def _random_pairs_among(ids: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    return ids[_random_pairs(len(ids), count, rng)] if len(ids) >= 2 else np.zeros((0, 2), int)


def write_labels(path: Path, labels: ObjectLabels, settings_key: str) -> None:
    """Writes one object's labels atomically (temporary name, then rename)."""
    import h5py

    tmp = path.with_name(path.name + ".partial")
    with h5py.File(tmp, "w") as f:
        f["object_from_grasp"] = labels.object_from_grasp.astype(np.float32)
        for name in ("collision", "contacts", "antipodal", "pair_closed"):
            f[name] = getattr(labels, name).astype(bool)
        f["source"] = labels.source.astype(np.int8)
        f["pairs"] = labels.pairs.astype(np.int32)
        f["mesh/vertices"] = labels.vertices
        f["mesh/faces"] = labels.faces.astype(np.int64)
        if labels.has_regions:
            f["region"] = labels.region.astype(np.int32)
            f["regions/cloud"] = np.asarray(labels.region_cloud, dtype=np.float64)
            f["regions/points"] = np.concatenate([np.zeros(0, np.int32), *labels.region_points]
                                                 ).astype(np.int32)
            f["regions/point_offsets"] = np.cumsum([0] + [len(p) for p in labels.region_points])
        f.attrs["settings"] = settings_key
        f.attrs["meta"] = json.dumps(labels.attrs)
    os.replace(tmp, path)


def read_labels(path: str | os.PathLike) -> ObjectLabels:
    """One object's labels.

    Raises:
        ValueError: not a labels file (missing arrays, unreadable).
    """
    import h5py

    try:
        with h5py.File(path, "r") as f:
            arrays = {k: f[k][()] for k in ("object_from_grasp", "collision", "contacts",
                                             "antipodal", "source", "pairs", "pair_closed")}
            vertices, faces = f["mesh/vertices"][()], f["mesh/faces"][()]
            meta = json.loads(f.attrs.get("meta", "{}"))
            regions = {}
            if "region" in f:
                offsets = f["regions/point_offsets"][()]
                points = f["regions/points"][()].astype(np.int64)
                regions = {"region": f["region"][()].astype(np.int64),
                           "region_cloud": f["regions/cloud"][()],
                           "region_points": [points[a:b] for a, b in zip(offsets[:-1],
                                                                         offsets[1:])]}
    except (OSError, KeyError) as exc:
        raise ValueError(f"{path}: not an evaluator labels file ({exc})") from exc
    return ObjectLabels(arrays["object_from_grasp"].astype(np.float64), arrays["collision"],
                        arrays["contacts"], arrays["antipodal"], arrays["source"],
                        arrays["pairs"].astype(np.int64), arrays["pair_closed"], vertices, faces,
                        meta, **regions)


def _settings_of(path: Path) -> str | None:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs["settings"])
    except (OSError, KeyError):
        return None


def make_labels(model_path: str | os.PathLike, data: str | os.PathLike, out: str | os.PathLike,
                *, split: str = "train", settings: LabelSettings = LabelSettings(), seed: int = 0,
                workers: int = 1, max_objects: int | None = None,
                progress: bool = True, overwrite: bool = False,
                evaluator_path: str | os.PathLike | None = None) -> list[Path]:
    """Labels the generator's samples on every object of ``split`` under ``out/labels``
    (resuming: objects whose file holds the same settings are skipped); returns the files.
    ``evaluator_path`` is the evaluator that guides and re-seeds the runs when ``settings``
    ask for it (its hash joins the settings).

    Raises:
        ValueError: ``out`` holds labels made with other settings (or another generator) and
            ``overwrite`` is false; the settings need an evaluator and none is given.
    """
    from cgdf.model.checkpoint import model_hash

    if settings.needs_evaluator and evaluator_path is None:
        raise ValueError("labelling with evaluator guidance or re-seeding by the evaluator "
                         "needs an evaluator")
    names = _split_objects(data, split, max_objects)
    used = str(evaluator_path) if settings.needs_evaluator else None
    made_by = {"model": model_hash(model_path)}
    if used is not None:
        made_by["evaluator"] = model_hash(used)
    key = json.dumps({**settings.key(), **made_by, "seed": seed}, sort_keys=True)
    doc = {"model": str(model_path), "evaluator": used, "data": str(data), "split": split,
           "settings": json.loads(key)}
    jobs = {n: ("generator", (str(model_path), str(Path(data) / "grasps" / f"{n}.h5"), settings,
                              derive_seed(seed, n), used)) for n in names}
    return _label_all(out, key, doc, jobs, workers=workers, progress=progress,
                      overwrite=overwrite)


def make_dataset_labels(data: str | os.PathLike, out: str | os.PathLike, *,
                        regions: str | os.PathLike | None = None, split: str = "train",
                        settings: DatasetLabelSettings = DatasetLabelSettings(), seed: int = 0,
                        workers: int = 1, max_objects: int | None = None, progress: bool = True,
                        overwrite: bool = False) -> list[Path]:
    """Labels the dataset's grasps on the regions of every object of ``split`` (VCGS's way, the
    module docstring) under ``out/labels``, resuming like :func:`make_labels`; ``regions`` is
    the region directory (default ``DATA/regions``). Returns the files.

    Raises:
        FileNotFoundError: an object has no region file.
        ValueError: region files made with differing settings; ``out`` holds labels made with
            other settings and ``overwrite`` is false.
    """
    names = _split_objects(data, split, max_objects)
    root = regions_dir(data, regions)
    made_with = {}
    for n in names:
        attrs = read_region_attrs(root / f"{n}.h5")
        if attrs is None:
            raise FileNotFoundError(f"{root / f'{n}.h5'}: no region file for {n} (run `cgdf "
                                    f"dataset regions {data}`, or pass --regions DIR)")
        made_with.setdefault(json.dumps(attrs["settings"], sort_keys=True), n)
    if len(made_with) > 1:
        raise ValueError(f"{root}: region files made with differing settings (e.g. "
                         f"{', '.join(list(made_with.values())[:2])}); redo them with one")
    region_settings = json.loads(next(iter(made_with)))
    key = json.dumps({"source": "dataset", **asdict(settings), "regions": region_settings,
                      "seed": seed}, sort_keys=True)
    doc = {"source": "dataset", "data": str(data), "regions": str(root), "split": split,
           "settings": json.loads(key)}
    jobs = {n: ("dataset", (str(Path(data) / "grasps" / f"{n}.h5"), str(root / f"{n}.h5"),
                            settings, derive_seed(seed, n))) for n in names}
    return _label_all(out, key, doc, jobs, workers=workers, progress=progress,
                      overwrite=overwrite)


def _split_objects(data: str | os.PathLike, split: str, max_objects: int | None) -> list[str]:
    names = split_names(data, split)[:max_objects]
    if not names:
        raise ValueError(f"{data}: split {split!r} has no objects")
    return names


def _label_all(out: str | os.PathLike, key: str, doc: dict, jobs: dict[str, tuple], *,
               workers: int, progress: bool, overwrite: bool) -> list[Path]:
    """Runs the labelling ``jobs`` (object name → (way, arguments)) not yet done with settings
    ``key``, writes ``out/labels.json`` (``doc``) and returns every object's file."""
    root = Path(out) / "labels"
    root.mkdir(parents=True, exist_ok=True)
    found = {n: _settings_of(root / f"{n}.h5") for n in jobs}
    other = [n for n, k in found.items() if k is not None and k != key]
    if other and not overwrite:
        raise ValueError(f"{out}: {len(other)} objects' labels were made with other settings or "
                         f"another generator (e.g. {other[0]}); pass --overwrite to redo them, "
                         "or label into another directory")
    write_json(Path(out) / "labels.json", doc)
    todo = [(*jobs[n], str(root / f"{n}.h5"), key) for n, k in found.items() if k != key]
    for _ in track(_run(todo, workers), "labelling", total=len(todo), enabled=progress):
        pass
    return [root / f"{n}.h5" for n in jobs]


_models: dict = {}


def _label_one(way: str, args: tuple, out: str, key: str) -> str:
    if way == "generator":
        labels = _label_generated(*args)
    elif way == "dataset":
        labels = label_dataset_object(*args)
    else:
        raise ValueError(f"labels: unknown way {way!r}; known: {LABEL_SOURCES}")
    write_labels(Path(out), labels, key)
    return out


def _label_generated(model_path: str, source: str, settings: LabelSettings, seed: int,
                     evaluator_path: str | None = None) -> ObjectLabels:
    import torch

    from cgdf.evaluator import load_evaluator
    from cgdf.model.checkpoint import load_model

    torch.set_num_threads(int(os.environ.get("RAYON_NUM_THREADS", "1")))
    if model_path not in _models:
        _models[model_path] = load_model(model_path)
    model, meta = _models[model_path]
    evaluator = None
    if evaluator_path is not None:
        if evaluator_path not in _models:
            _models[evaluator_path] = load_evaluator(evaluator_path)
        evaluator = _models[evaluator_path][0]
    return label_object(model, float(meta["energy_threshold"]), source, settings, seed,
                        evaluator)


def _run(jobs: list[tuple], workers: int):
    if workers <= 1:
        for job in jobs:
            yield _label_one(*job)
        return
    import multiprocessing

    threads = max(1, (os.cpu_count() or 1) // workers)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=init_worker,
                             initargs=(threads, os.getpid())) as pool:
        for future in as_completed([pool.submit(_label_one, *job) for job in jobs]):
            yield future.result()
