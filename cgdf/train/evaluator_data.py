"""The evaluator's training data: the generator's own samples on the training objects, labelled
by the exact checks of the Rust core.

Per object (``cgdf evaluator label``): a surface cloud and random target regions as the sampler
sees them, part-guided and unconstrained runs of the generator, and of each run its final grasps
plus snapshots at some fit steps (near misses the ranking and the guidance will meet) and one
random perturbation of every final grasp. Each grasp is labelled collision / contacts / antipodal
(:func:`cgdf.grasp.check_grasps`); arm pairs (the sampled ones, random ones, and random ones among
the good single grasps, so that closed pairs are not rare) by the friction-cone force closure of
their four contacts. One h5 per object under ``OUT/labels``, written whole or not at all; a
rerun skips the objects whose file holds the same settings, so an interrupted run resumes.

The labels depend on the mesh only, not on the cloud, so training draws a fresh cloud of the
object's mesh (stored with the labels) every time it visits it.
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
from cgdf.grasp import arm_set_force_closure, check_grasps, quaternion_matrices
from cgdf.objects.surface import sample_surface
from cgdf.outputs import write_json
from cgdf.progress import track
from cgdf.sampling.regions import random_regions
from cgdf.train.evaluator_config import LabelSettings

SOURCES = ("part_final", "free_final", "snapshot", "perturbed")
"""Where a labelled grasp comes from (the ``source`` column)."""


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


def label_object(model, threshold: float, path: str | os.PathLike, settings: LabelSettings,
                 seed: int) -> ObjectLabels:
    """Runs the generator on the object of grasp file ``path`` and labels what it produced."""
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
        config = SamplerConfig(n_grasps=n, guidance=guidance, seed=seed, start=settings.start)
        result = sample(model, cloud, regions if guidance == "part" else None, config,
                        threshold=threshold, sink=snaps)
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
    except (OSError, KeyError) as exc:
        raise ValueError(f"{path}: not an evaluator labels file ({exc})") from exc
    return ObjectLabels(arrays["object_from_grasp"].astype(np.float64), arrays["collision"],
                        arrays["contacts"], arrays["antipodal"], arrays["source"],
                        arrays["pairs"].astype(np.int64), arrays["pair_closed"], vertices, faces,
                        meta)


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
                progress: bool = True, overwrite: bool = False) -> list[Path]:
    """Labels the generator's samples on every object of ``split`` under ``out/labels``
    (resuming: objects whose file holds the same settings are skipped); returns the files.

    Raises:
        ValueError: ``out`` holds labels made with other settings (or another generator) and
            ``overwrite`` is false.
    """
    from cgdf.model.checkpoint import model_hash

    names = split_names(data, split)[:max_objects]
    if not names:
        raise ValueError(f"{data}: split {split!r} has no objects")
    root = Path(out) / "labels"
    root.mkdir(parents=True, exist_ok=True)
    key = json.dumps({**asdict(settings), "model": model_hash(model_path), "seed": seed},
                     sort_keys=True)
    found = {n: _settings_of(root / f"{n}.h5") for n in names}
    other = [n for n, k in found.items() if k is not None and k != key]
    if other and not overwrite:
        raise ValueError(f"{out}: {len(other)} objects' labels were made with other settings or "
                         f"another generator (e.g. {other[0]}); pass --overwrite to redo them, "
                         "or label into another directory")
    todo = [(n, root / f"{n}.h5") for n, k in found.items() if k != key]
    write_json(Path(out) / "labels.json", {"model": str(model_path), "data": str(data),
                                            "split": split, "settings": json.loads(key)})
    jobs = [(str(model_path), str(Path(data) / "grasps" / f"{n}.h5"), str(p), settings,
             derive_seed(seed, n), key) for n, p in todo]
    for _ in track(_run(jobs, workers), "labelling", total=len(jobs), enabled=progress):
        pass
    return [root / f"{n}.h5" for n in names]


_models: dict = {}


def _label_one(model_path: str, source: str, out: str, settings: LabelSettings, seed: int,
               key: str) -> str:
    import torch

    from cgdf.model.checkpoint import load_model

    torch.set_num_threads(int(os.environ.get("RAYON_NUM_THREADS", "1")))
    if model_path not in _models:
        _models[model_path] = load_model(model_path)
    model, meta = _models[model_path]
    labels = label_object(model, float(meta["energy_threshold"]), source, settings, seed)
    write_labels(Path(out), labels, key)
    return out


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
