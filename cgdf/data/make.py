"""``cgdf dataset make``: objects → labelled h5 files, in parallel worker processes, resumable.

Layout of the output directory::

    grasps/<name>.h5     one file per object (DA² layout + our extras)
    meshes/<name>.obj    the centered metric mesh (``object/file`` of procedural objects)
    rejected.jsonl       one line per object that could not be used, with the reason
    split.json           train / val / test by object, and a held-out-category test split
    make.json            the run's settings (written first), arguments and a summary

An object whose h5 file already exists (and opens) and was made with this run's settings
(:func:`run_settings`) is skipped, so an interrupted run picks up where it stopped. A rerun with
other settings is refused unless ``overwrite``, which recomputes every object. Files are written
atomically (see :func:`write_grasp_file`); worker processes die with the process that started
them.
"""

from __future__ import annotations

import json
import os
import sys
import time
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cgdf.data.labelling import LabelConfig, config_dict
from cgdf.outputs import write_json
from cgdf.progress import ProgressBar

SPLIT_FRACTIONS = {"train": 0.8, "val": 0.1, "test": 0.1}
DEFAULT_HOLDOUT = ("guitar",)


@dataclass(frozen=True)
class ObjectSpec:
    """What to build: a procedural object or a mesh file, and the seed to label it with."""

    name: str
    category: str
    seed: int
    mesh_path: str | None = None
    scale_rule: str = "da2"


@dataclass
class ObjectResult:
    name: str
    category: str
    status: str  # "done", "skipped" or "rejected"
    pairs: int = 0
    seconds: float = 0.0
    reason: str = ""
    sign_method: str = ""
    """How the mesh's inside/outside was decided (:func:`cgdf.grasp.sign_record`)."""


def derive_seed(seed: int, key: str) -> int:
    """A stable per-object seed from the run seed and the object's name."""
    return int(np.random.SeedSequence([seed, zlib.crc32(key.encode())]).generate_state(1)[0])


def object_specs(procedural: int, meshes: list[str], seed: int,
                 scale_rule: str = "da2") -> list[ObjectSpec]:
    """Procedural objects cycle through the categories; mesh files keep their (deduplicated)
    stems as names."""
    from cgdf.objects import CATEGORIES, procedural_name
    from cgdf.objects.external import safe_name

    specs = []
    for i in range(procedural):
        category = CATEGORIES[i % len(CATEGORIES)]
        obj_seed = derive_seed(seed, f"procedural/{i}")
        specs.append(ObjectSpec(procedural_name(category, i), category, obj_seed))
    used: set[str] = {s.name for s in specs}
    for path in meshes:
        name = safe_name(Path(path).stem)
        parent = safe_name(Path(path).parent.name)
        if name in used:
            name = f"{parent}_{name}"
        k = 1
        base = name
        while name in used:
            name, k = f"{base}_{k}", k + 1
        used.add(name)
        specs.append(ObjectSpec(name, "external", derive_seed(seed, f"mesh/{name}"),
                                str(path), scale_rule))
    return specs


def build_object(spec: ObjectSpec):
    """The object for a spec (procedural or loaded from its file)."""
    if spec.mesh_path is None:
        from dataclasses import replace

        from cgdf.objects import make_procedural

        return replace(make_procedural(spec.category, spec.seed), name=spec.name)
    from cgdf.objects.external import load_mesh_file

    return load_mesh_file(spec.mesh_path, scale_rule=spec.scale_rule, seed=spec.seed,
                          name=spec.name, category=spec.category)


def run_settings(config: LabelConfig, seed: int, specs: list[ObjectSpec]) -> dict:
    """What decides the content of the files: the labelling config, the run seed and, where
    mesh files are labelled, their scale rule (``None``: no mesh file in this run). The holdout,
    shard and worker count do not (``split.json`` is rewritten by every run)."""
    rules = sorted({s.scale_rule for s in specs if s.mesh_path is not None})
    return {"config": config_dict(config), "seed": int(seed), "scale_rule": ",".join(rules) or None}


_SETTING_NAMES = {"target_pairs": "pairs", "scale_rule": "scale-rule"}
"""Settings named as the ``dataset make`` option that sets them."""


def _flat(settings: dict) -> dict:
    return {**settings.get("config", {}), **{k: v for k, v in settings.items() if k != "config"}}


def _differences(old: dict, new: dict) -> list[str]:
    """``"name old -> new"`` for each setting known in both that differs."""
    before, after = _flat(old), _flat(new)
    return [f"{_SETTING_NAMES.get(key, key)} {before[key]} -> {value}"
            for key, value in after.items()
            if value is not None and before.get(key) is not None and before[key] != value]


def _refusal(root: Path, what: str, differences: list[str]) -> str:
    return (f"{root}: {what}made with other settings ({', '.join(differences)}); write to a new "
            "--out directory, or pass --overwrite to recompute every object")


def _file_differences(path: Path, spec: ObjectSpec, config: LabelConfig) -> list[str] | None:
    """``None`` where no finished, readable file exists (corrupt ones are redone), else how the
    file's recorded settings differ from this run's (``[]``: made with them)."""
    if not path.is_file():
        return None
    import h5py

    try:
        with h5py.File(path, "r") as f:
            if not ("grasps/transforms" in f and "cgdf" in f):
                return None
            attrs = dict(f["cgdf"].attrs)
    except OSError:
        return None
    recorded = json.loads(attrs.get("config", "{}"))
    old = {"config": recorded}
    new = {"config": config_dict(config)}
    if spec.mesh_path is not None and "scale_rule" in attrs:
        old["scale_rule"], new["scale_rule"] = str(attrs["scale_rule"]), spec.scale_rule
    out = _differences(old, new)
    if "seed" in attrs and int(attrs["seed"]) != spec.seed:
        out.append("seed")  # the object's seed, derived from the run seed
    return out


def make_one(spec: ObjectSpec, out: str, config: LabelConfig) -> ObjectResult:
    """Builds, labels and writes one object. Never raises for a bad object: the reason is
    returned (a batch run must not die on one mesh)."""
    from cgdf.data.grasp_file import write_grasp_file
    from cgdf.data.labelling import label_object
    from cgdf.grasp import sign_record

    start = time.perf_counter()
    root = Path(out)
    try:
        obj = build_object(spec)
        sign = sign_record(obj.to_kin(), seed=spec.seed % 2**31)
        if not sign["trusted"]:
            return ObjectResult(
                spec.name, spec.category, "rejected", seconds=time.perf_counter() - start,
                sign_method=sign["method"],
                reason=f"inside/outside is not trustworthy: {sign['disagreements']} of "
                       f"{sign['probes']} probes away from the surface disagree with the exact "
                       f"winding number (up to {100 * sign['worst_distance']:.1f} cm from it)")
        labels = label_object(obj, config, seed=spec.seed)
        if len(labels) == 0:
            return ObjectResult(spec.name, spec.category, "rejected",
                                seconds=time.perf_counter() - start,
                                reason="no force-closure pair found (no graspable part?)")
        mesh_file = f"{spec.name}.obj"
        mesh_tmp = root / "meshes" / f"{mesh_file}.part"
        obj.to_trimesh().export(mesh_tmp, file_type="obj")
        object_file = mesh_file if spec.mesh_path is None else str(spec.mesh_path)
        extra = {} if spec.mesh_path is None else {"scale_rule": spec.scale_rule}
        write_grasp_file(root / "grasps" / f"{spec.name}.h5", obj, labels, config=config,
                         seed=spec.seed, object_file=object_file, sign=sign, attrs=extra)
        os.replace(mesh_tmp, root / "meshes" / mesh_file)
        return ObjectResult(spec.name, spec.category, "done", len(labels),
                            time.perf_counter() - start, sign_method=sign["method"])
    except Exception as exc:  # noqa: BLE001 - any failure of one object is reported, not fatal
        return ObjectResult(spec.name, spec.category, "rejected",
                            seconds=time.perf_counter() - start,
                            reason=f"{type(exc).__name__}: {exc}")


_parent: int | None = None
"""In a worker process: the pid of the process that started the pool."""


def init_worker(threads: int, parent: int) -> None:
    # Set before the Rust core's thread pool starts, so W workers share the cores.
    os.environ["RAYON_NUM_THREADS"] = str(threads)
    global _parent
    _parent = parent
    die_with_parent()
    if _parent_gone():  # it died before the line above: no signal will come
        os._exit(1)


def die_with_parent() -> None:
    """Asks Linux to SIGKILL this process when its parent dies (``PR_SET_PDEATHSIG``), so that
    ``kill -9`` of ``cgdf dataset make`` leaves no worker labelling on. The parent is the process
    that spawned this one: the CLI itself under the ``spawn`` context of :func:`_run` (under
    ``forkserver`` it would be the fork server). Elsewhere :func:`_parent_gone` is checked
    between objects instead."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _parent_gone() -> bool:
    if _parent is None or os.getppid() == _parent:
        return False
    try:
        os.kill(_parent, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _make_one_in_worker(spec: ObjectSpec, out: str, config: LabelConfig) -> ObjectResult:
    if _parent_gone():  # nobody would read the result: stop before labelling another object
        os._exit(1)
    return make_one(spec, out, config)


def is_done(path: Path) -> bool:
    """Whether a finished, readable grasp file exists (corrupt ones are redone)."""
    if not path.is_file():
        return False
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "grasps/transforms" in f and "cgdf" in f
    except OSError:
        return False


def make_dataset(
    out: str | os.PathLike,
    specs: list[ObjectSpec],
    *,
    workers: int = 1,
    config: LabelConfig = LabelConfig(),
    holdout: tuple[str, ...] = DEFAULT_HOLDOUT,
    seed: int = 0,
    progress: bool = True,
    overwrite: bool = False,
) -> list[ObjectResult]:
    """Labels every spec not yet done, then rewrites ``split.json`` over all finished files.

    Raises:
        ValueError: ``out`` was made with other settings (:func:`run_settings`; recorded in
            ``make.json`` and in each file) and ``overwrite`` is false. With ``overwrite`` every
            object is recomputed, each file replaced once its new one is complete. Files made
            with other settings in a directory whose ``make.json`` records this run's settings
            (an interrupted ``overwrite`` run) are redone.
    """
    root = Path(out)
    settings = run_settings(config, seed, specs)
    recorded, declared = _recorded_settings(root)
    if recorded is not None and not overwrite:
        differences = _differences(recorded, settings)
        if differences:
            raise ValueError(_refusal(root, "", differences))
    results: list[ObjectResult] = []
    todo = []
    stale: set[str] = set()
    stale_files = 0
    for spec in specs:
        path = root / "grasps" / f"{spec.name}.h5"
        differences = None if overwrite else _file_differences(path, spec, config)
        if differences == []:
            results.append(ObjectResult(spec.name, spec.category, "skipped"))
            continue
        todo.append(spec)
        if differences:
            stale.update(differences)
            stale_files += 1
    if stale and not declared:
        raise ValueError(_refusal(root, f"{stale_files} grasp files ", sorted(stale)))
    for sub in ("grasps", "meshes"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    if recorded is not None:  # keep what this run does not set (the scale rule without meshes)
        settings = {**recorded, **{k: v for k, v in settings.items() if v is not None}}
    doc = {"settings": settings, "objects": len(specs), "config": config_dict(config),
           "seed": seed, "workers": workers, "overwrite": overwrite, "finished": False}
    write_json(root / "make.json", doc)
    with ProgressBar("labelling", len(specs), completed=len(results), enabled=progress) as bar:
        for result in _run(todo, str(root), config, workers):
            results.append(result)
            if result.status == "rejected":
                _log(root, result)
                # A file left from other settings (or a corrupt one) must not stay in the split.
                (root / "grasps" / f"{result.name}.h5").unlink(missing_ok=True)
                (root / "meshes" / f"{result.name}.obj").unlink(missing_ok=True)
                (root / "meshes" / f"{result.name}.obj.part").unlink(missing_ok=True)
            bar.update(advance=1, status=f"{result.name}: {result.status}")
    _rewrite_rejections(root, results)
    write_split(root, holdout=holdout, seed=seed)
    write_json(root / "make.json", {**doc, "finished": True,
                                     "results": [asdict(r) for r in results]})
    return results


def _recorded_settings(root: Path) -> tuple[dict | None, bool]:
    """The settings ``make.json`` records (the config and seed that older versions wrote at the
    end of a run, else ``None``) and whether a run of this version declared them at its start."""
    try:
        doc = json.loads((root / "make.json").read_text())
    except (OSError, ValueError):
        return None, False
    if isinstance(doc.get("settings"), dict):
        return doc["settings"], True
    if "config" not in doc:
        return None, False
    return {"config": doc["config"], "seed": doc.get("seed")}, False



def shard(specs: list[ObjectSpec], index: int, count: int) -> list[ObjectSpec]:
    """Every ``count``-th spec starting at ``index``: the share of one of ``count`` machines."""
    if not (count >= 1 and 0 <= index < count):
        raise ValueError(f"shard: expected I/N with 0 <= I < N, got {index}/{count}")
    return specs[index::count]


def _run(todo: list[ObjectSpec], out: str, config: LabelConfig, workers: int):
    if workers <= 1:
        for spec in todo:
            yield make_one(spec, out, config)
        return
    import multiprocessing

    threads = max(1, (os.cpu_count() or 1) // workers)
    # No fork of a process holding thread pools; and under spawn the workers are children of
    # this process (and of this thread: submit starts them), which die_with_parent relies on.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=init_worker,
                             initargs=(threads, os.getpid())) as pool:
        futures = {pool.submit(_make_one_in_worker, spec, out, config): spec for spec in todo}
        for future in as_completed(futures):
            try:
                yield future.result()
            except Exception as exc:  # noqa: BLE001 - a worker died (killed, out of memory)
                spec = futures[future]
                yield ObjectResult(spec.name, spec.category, "rejected",
                                   reason=f"worker process failed: {type(exc).__name__}: {exc}")


def _rejection(result: ObjectResult) -> dict:
    return {"name": result.name, "category": result.category, "reason": result.reason}


def _log(root: Path, result: ObjectResult) -> None:
    """Appends as the run goes (a killed run keeps what it found); the end of the run rewrites
    the file with one line per object (:func:`_rewrite_rejections`)."""
    with open(root / "rejected.jsonl", "a") as f:
        f.write(json.dumps(_rejection(result)) + "\n")


def read_rejections(root: str | os.PathLike) -> dict[str, dict]:
    """``rejected.jsonl`` by object name, the last line of a name winning."""
    path = Path(root) / "rejected.jsonl"
    out: dict[str, dict] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                entry = json.loads(line)
            except ValueError:  # a line cut short by a kill
                continue
            if isinstance(entry, dict) and "name" in entry:
                out[entry["name"]] = entry
    return out


def _rewrite_rejections(root: Path, results: list[ObjectResult]) -> None:
    """One line per object: this run's rejections replace earlier ones of the same object,
    objects labelled now lose theirs, and the rest (skipped objects, other shards) are kept."""
    entries = read_rejections(root)
    for result in results:
        if result.status == "done":
            entries.pop(result.name, None)
        elif result.status == "rejected":
            entries[result.name] = _rejection(result)
    if not entries and not (root / "rejected.jsonl").exists():
        return
    tmp = root / f"rejected.jsonl.{os.getpid()}.part"
    tmp.write_text("".join(json.dumps(e) + "\n" for e in entries.values()))
    os.replace(tmp, root / "rejected.jsonl")


def split_names(root: str | os.PathLike, split: str) -> list[str]:
    """Object names of ``split`` in ``root/split.json`` (``train``, ``val``, ``test``,
    ``test_category``) or every file for ``"all"``."""
    root = Path(root)
    if split == "all":
        return sorted(p.stem for p in (root / "grasps").glob("*.h5"))
    path = root / "split.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no split file (run `cgdf dataset make` first)")
    doc = json.loads(path.read_text())
    if split not in doc:
        known = [k for k, v in doc.items() if isinstance(v, list) and k != "holdout_categories"]
        raise ValueError(f"split: unknown split {split!r}; known: {known}")
    return list(doc[split])


def write_split(root: Path, *, holdout: tuple[str, ...] = DEFAULT_HOLDOUT, seed: int = 0) -> dict:
    """Splits the finished objects by name: every object of a held-out category goes to
    ``test_category``; the rest to train/val/test by a stable hash, so adding objects never
    moves existing ones."""
    split: dict[str, list[str]] = {"train": [], "val": [], "test": [], "test_category": []}
    categories = _categories(root)
    for name in sorted(categories):
        if categories[name] in holdout:
            split["test_category"].append(name)
            continue
        u = derive_seed(seed, f"split/{name}") / 2**32
        key = "train" if u < SPLIT_FRACTIONS["train"] else (
            "val" if u < SPLIT_FRACTIONS["train"] + SPLIT_FRACTIONS["val"] else "test")
        split[key].append(name)
    doc = {"holdout_categories": list(holdout), "seed": seed, **split}
    (root / "split.json").write_text(json.dumps(doc, indent=1))
    return doc


def _categories(root: Path) -> dict[str, str]:
    import h5py

    out = {}
    for path in sorted((root / "grasps").glob("*.h5")):
        try:
            with h5py.File(path, "r") as f:
                category = f["cgdf"].attrs.get("category", "external")
        except (OSError, KeyError):
            continue
        out[path.stem] = category.decode() if isinstance(category, bytes) else str(category)
    return out
