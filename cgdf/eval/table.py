"""``cgdf eval table``: the paper's protocol (Tables I and II) on a dataset's held-out splits.

For every model and held-out object: a 1000-point cloud of the mesh and K random target regions
(``--arms``, two as in the paper's experiments; farthest-point seeds, 100 nearest points each);
unconstrained sampling (FC, GSR over K-arm sets: grasp ``i`` of each of K blocks, with two arms
the pairs ``i, i + G/2``); part-guided sampling (TG, FC, GSR, SE, over K-arm sets: grasp ``i`` of
every region); naive sampling on the region cloud alone (SE, the "w/o PD" ablation); and the SDF
reconstruction's CD.

Beside the paper's protocol (raw samples, every sampled set) the pipeline's: the part-guided run's
grasps assembled into the ten best arm sets (grippers apart, not intersecting), ranked by summed
energy or by the grasp evaluator from the cloud alone (both from the kept grasps), or by exact
checks on the mesh (from every grasp), and the share of those sets in force closure (mean over
objects, and the worst object).

A VCGS checkpoint among the models gets the constrained rows and the pipeline rows only: its
sampler draws four times the grasps per region and its own evaluator (trained the VCGS way, with
the region bit; ``vcgs_evaluator``) keeps the best and ranks them.
Per-object results are written as JSON as they finish, so an interrupted table resumes where it
stopped (results of other settings or of another ``RESULTS_VERSION`` are computed again).
Means over objects go to ``table.md`` and ``table.json``, per-object distributions to
``distributions.png``.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from cgdf import kin
from cgdf.checkpoints import DEFAULT_EVALUATOR, VCGS_EVALUATOR
from cgdf.data.grasp_file import good_arm_indices, read_grasp_file
from cgdf.data.make import split_names
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.eval.metrics import sample_efficiency
from cgdf.eval.run_eval import RunGrasps, evaluate
from cgdf.grasp import arm_set_force_closure, assemble, target_grasps
from cgdf.objects.surface import sample_surface
from cgdf.outputs import write_json, write_text
from cgdf.progress import track
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import Reseeding
from cgdf.sim.scene import LiftConfig

# The paper's Tables I and II (%, CD ×10⁴), printed beside ours for reference.
PAPER_METHODS = ("cgdf", "se3diff", "vcgs")
PAPER = {
    ("unconstrained", "fc"): {"cgdf": 43.51, "se3diff": 14.22},
    ("unconstrained", "gsr"): {"cgdf": 60.3, "se3diff": 46.2},
    ("constrained", "fc"): {"cgdf": 44.8, "vcgs": 3.96},
    ("constrained", "gsr"): {"cgdf": 60.88, "vcgs": 43.36},
    ("constrained", "tg"): {"cgdf": 91.86, "vcgs": 76.2},
    ("constrained", "se"): {"cgdf": 93.6},
    ("naive", "se"): {"cgdf": 37.4},
    ("reconstruction", "cd"): {"cgdf": 14.04, "se3diff": 60.21},
}
ROWS = [  # (setting, metric, what it is)
    ("unconstrained", "fc", f"FC % (friction cone, μ {kin.FRICTION_MU}; colliding pairs fail)"),
    ("unconstrained", "fc_da2", "FC % (DA² estimator)"),
    ("unconstrained", "gsr", "GSR % (MuJoCo lift)"),
    ("unconstrained", "gsr_collision_free", "GSR % held from a collision-free start"),
    ("constrained", "fc", f"FC % (friction cone, μ {kin.FRICTION_MU}; colliding pairs fail)"),
    ("constrained", "fc_graspable", "… on objects whose every region holds a good dataset arm"
                                    " (objects)"),
    ("constrained", "fc_da2", "FC % (DA² estimator)"),
    ("constrained", "gsr", "GSR % (MuJoCo lift)"),
    ("constrained", "gsr_collision_free", "GSR % held from a collision-free start"),
    ("constrained", "tg", "TG % (center within 6 cm of the region)"),
    ("pipeline_energy", "fc", "FC % of the top 10 arm sets by energy"),
    ("pipeline_evaluator", "fc", "FC % of the top 10 arm sets by the evaluator (cloud only)"),
    ("pipeline_evaluator", "fc_worst", "… on the worst object"),
    ("pipeline_exact", "fc", "FC % of the top 10 arm sets by exact checks (mesh)"),
    ("pipeline_exact", "fc_worst", "… on the worst object"),
    ("constrained", "se", "SE % part-guided (kept by δ)"),
    ("naive", "se", "SE % naive, w/o PD (kept by δ)"),
    ("reconstruction", "cd", "CD ×10⁴ (m², mean squared; lower is better)¹"),
]


@dataclass(frozen=True)
class TableConfig:
    n_grasps: int = 100
    """Grasps per region (unconstrained runs sample ``regions`` times as many, for as many
    arm sets)."""
    regions: int = 2
    """Arms: target regions per object (``--arms``); FC and GSR score K-arm sets."""
    region_size: int = 100
    cloud_points: int = 1000
    schedule: LangevinSchedule = LangevinSchedule()
    start: str = "region"
    """Where constrained sampling starts (:attr:`cgdf.sampling.sampler.SamplerConfig.start`)."""
    mu: float = kin.FRICTION_MU
    lift: LiftConfig = field(default_factory=LiftConfig)
    workers: int = 1
    seed: int = 0
    evaluator_weight: float = 0.0
    """λ of the evaluator's guidance in the constrained runs' fit steps (0: none)."""
    reseed: Reseeding = Reseeding()
    """Re-seeding between steps, in every run (unconstrained, part-guided and naive alike)."""
    top_sets: int = 10
    """Arm sets per object the pipeline rows score."""
    gradient: str = "direct"
    """How the sampler differentiates the energy (:attr:`cgdf.sampling.sampler.SamplerConfig.
    gradient`)."""

    @property
    def reseeding(self) -> Reseeding:
        """``reseed`` with its default re-seeding and recall steps resolved for ``schedule``."""
        return self.reseed.for_schedule(self.schedule)


def table_object(path: str | os.PathLike, config: TableConfig, seed: int):
    """An object's grasp file, exact mesh, cloud and random regions, as the table draws them for
    every model (``seed``: the table's seed plus the object's index in its split)."""
    f = read_grasp_file(path)
    if f.mesh is None:
        raise ValueError(f"{path}: no mesh to evaluate against")
    rng = np.random.default_rng(seed)
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, config.cloud_points, rng)
    return f, f.mesh.to_kin(), cloud, random_regions(cloud, config.regions, config.region_size,
                                                     rng)


def vcgs_object_metrics(model, path: str | os.PathLike, config: TableConfig, seed: int,
                        evaluator) -> dict:
    """One object's numbers for a VCGS model: its constrained run (draws kept and ranked by the
    evaluator; TG, FC, GSR, SE) and the pipeline rows; it has no unconstrained or naive mode
    and no SDF."""
    from cgdf.sampling.vcgs_run import run_vcgs

    f, mesh, cloud, regions = table_object(path, config, seed)
    gripper = model.config.gripper
    result = run_vcgs(model, cloud, regions, n_grasps=config.n_grasps, evaluator=evaluator,
                      seed=seed).result
    run = RunGrasps(result.object_from_grasp, result.kept, cloud, regions,
                    np.zeros((0, config.regions), int), mesh, gripper)
    out = {"object": f.mesh.name, "dataset_arms": dataset_arms_on_regions(f, cloud, regions),
           "constrained": evaluate(run, ("tg", "fc", "gsr", "se"), mu=config.mu,
                                   lift=config.lift, workers=config.workers)}
    out.update(pipeline_metrics(result, cloud, regions, mesh, gripper, evaluator, config))
    return out


def object_metrics(model, threshold: float, path: str | os.PathLike, config: TableConfig,
                   seed: int, evaluator=None) -> dict:
    """One object's numbers for one model (the protocol in the module docstring); the
    evaluator's pipeline row needs ``evaluator``, as does ``config.evaluator_weight``."""
    from cgdf.eval.reconstruction import NoSurfaceError, reconstruction_cd
    from cgdf.sampling.sampler import SamplerConfig, sample

    f, mesh, cloud, regions = table_object(path, config, seed)
    v, faces = f.mesh.vertices, f.mesh.faces
    gripper = model.config.gripper

    samples = {}

    def run(guidance: str, n: int):
        weight = config.evaluator_weight if guidance == "part" else 0.0
        cfg = SamplerConfig(n_grasps=n, guidance=guidance, schedule=config.schedule, seed=seed,
                            start=config.start, evaluator_weight=weight, reseed=config.reseed,
                            gradient=config.gradient)
        result = samples[guidance] = sample(
            model, cloud, None if guidance == "none" else regions, cfg, threshold=threshold,
            evaluator=evaluator)
        poses, kept = result.object_from_grasp, result.kept
        if guidance == "none":  # K rows of n: grasp i of every row is a K-arm set
            poses = poses.reshape(config.regions, -1, 4, 4)
            kept = kept.reshape(config.regions, -1)
        run_regions = [] if guidance == "none" else regions
        return RunGrasps(poses, kept, cloud, run_regions, np.zeros((0, config.regions), int),
                         mesh, gripper)

    kw = dict(mu=config.mu, lift=config.lift, workers=config.workers)
    out = {"object": f.mesh.name, "dataset_arms": dataset_arms_on_regions(f, cloud, regions),
           "unconstrained": evaluate(run("none", config.regions * config.n_grasps),
                                     ("fc", "gsr", "se"), **kw),
           "constrained": evaluate(run("part", config.n_grasps), ("tg", "fc", "gsr", "se"), **kw),
           "naive": {"se": sample_efficiency(run("naive", config.n_grasps).kept)}}
    out.update(pipeline_metrics(samples["part"], cloud, regions, mesh, gripper, evaluator,
                                config))
    try:
        out["reconstruction"] = {"cd": reconstruction_cd(model, v, faces, seed=seed)}
    except NoSurfaceError:  # the SDF never crosses zero: no surface to compare
        out["reconstruction"] = {"cd": None}
    return out


def pipeline_metrics(result, cloud: np.ndarray, regions: list[np.ndarray], mesh: kin.Mesh,
                     gripper: str, evaluator, config: TableConfig) -> dict:
    """The pipeline rows of one object: the top arm sets of a part-guided run by each ranking
    (from its kept grasps; by exact checks from all of them, which the checks judge), and the
    share of them in force closure (no valid set: 0, a failure)."""
    from cgdf.sampling.run import evaluator_ranking, ranking_candidates

    rankings = {"pipeline_energy": ("energy", {}),
                "pipeline_exact": ("force_closure", {"mesh": mesh})}
    if evaluator is not None:
        rankings["pipeline_evaluator"] = ("evaluator", evaluator_ranking(
            evaluator, cloud, result.object_from_grasp, regions))
    out = {}
    for name, (rank_by, how) in rankings.items():
        usable = ranking_candidates(result.kept, rank_by)
        sets = assemble(result.object_from_grasp, result.e_full, usable, gripper=gripper,
                        max_sets=config.top_sets, mu=config.mu, **how)
        fc = 0.0
        if sets:
            poses = np.stack([s.object_from_grasp for s in sets])
            fc = arm_set_force_closure(mesh, poses, gripper=gripper, mu=config.mu).shares()[
                "fc_cone"]
        out[name] = {"fc_cone": float(fc), "sets": len(sets)}
    return out


def dataset_arms_on_regions(f, cloud: np.ndarray, regions: list[np.ndarray]) -> list[int]:
    """How many of the dataset's good arms (of pairs with quality ≥ 0.5) aim at each region
    (the TG test): a region with none is one the dataset's generator found no good grasp on
    (an arm there that touches without being antipodal may still close a set with the others)."""
    arms = f.transforms.reshape(-1, 4, 4)[good_arm_indices(f)]
    gripper = (f.attrs or {}).get("gripper", "da2")
    return [int(target_grasps(arms, cloud[r], gripper=gripper).sum()) for r in regions]


def graspable(result: dict) -> bool:
    """Whether every region of the object holds a good dataset arm (unknown: not counted)."""
    arms = result.get("dataset_arms")
    return bool(arms) and all(a > 0 for a in arms)


RESULTS_VERSION = 4
"""Keys cached per-object results beside the settings. Bump it with any change that alters what
an object's result holds under the same settings; results cached under another version (or none)
are computed again, so a resumed table never mixes two versions of the code's numbers.
2: exact-check arm sets from every grasp, touching ones next. 3: no arm set twice. 4: re-seeded
copies jittered by 10 mm and 0.1 rad (was 5 mm and 0.05 rad)."""


def _settings_key(config: TableConfig, plan: Reseeding) -> dict:
    """The settings that key cached results, with the re-seeding ``plan`` (resolved)."""
    settings = {k: v for k, v in asdict(config).items() if k != "workers"}
    settings["reseed"] = plan.key()
    settings["results_version"] = RESULTS_VERSION
    return settings


def _value(result: dict, setting: str, metric: str) -> float | None:
    r = result.get(setting, {})
    if metric in ("fc", "fc_worst"):
        return r.get("fc_cone")
    if metric == "fc_graspable":
        return r.get("fc_cone") if graspable(result) else None
    return r.get(metric)


def trusted(result: dict) -> bool:
    """Whether an object's mesh passed the inside/outside audit (results from before the audit
    count as passed)."""
    return all(result.get(s, {}).get("mesh_sign", {}).get("trusted", True)
               for s in ("unconstrained", "constrained"))


def aggregate(per_object: list[dict]) -> dict:
    """Means over objects per (setting, metric); CD also counts objects without a surface.
    Objects whose mesh failed the inside/outside audit are counted, not averaged in."""
    untrusted = [r for r in per_object if not trusted(r)]
    per_object = [r for r in per_object if trusted(r)]
    out: dict = {"objects": len(per_object), "untrusted_meshes": len(untrusted)}
    for setting, metric, _ in ROWS:
        values = [_value(r, setting, metric) for r in per_object]
        present = [v for v in values if v is not None]
        reduce = np.min if metric.endswith("_worst") else np.mean
        out[f"{setting}/{metric}"] = float(reduce(present)) if present else None
    out["graspable_objects"] = sum(graspable(r) for r in per_object)
    out["reconstruction/no_surface"] = sum(  # a VCGS result has no reconstruction at all
        "reconstruction" in r and _value(r, "reconstruction", "cd") is None for r in per_object)
    return out


@dataclass
class Table:
    """Aggregates per (model label, split) and the per-object results behind them."""

    models: dict[str, str]  # label -> arch
    splits: list[str]
    per_object: dict[tuple[str, str], list[dict]]

    def means(self) -> dict[tuple[str, str], dict]:
        return {key: aggregate(v) for key, v in self.per_object.items()}

    def markdown(self) -> str:
        means = self.means()
        lines = []
        for split in self.splits:
            labels = list(self.models)
            n = means[(labels[0], split)]["objects"] if labels else 0
            lines += [f"### {split} ({n} objects)", "",
                      "| metric | setting | " + " | ".join(labels)
                      + " | paper CGDF | paper SE3Diff | paper VCGS |",
                      "|---|---|" + "---|" * (len(labels) + len(PAPER_METHODS))]
            for setting, metric, what in ROWS:
                cells = []
                for label in labels:
                    v = means[(label, split)][f"{setting}/{metric}"]
                    scale = 1.0 if metric == "cd" else 100.0
                    cells.append("–" if v is None else f"{scale * v:.1f}")
                    missing = means[(label, split)]["reconstruction/no_surface"]
                    if metric == "cd" and missing:
                        cells[-1] += f" ({missing} without a surface)"
                    if metric == "fc_graspable" and v is not None:
                        cells[-1] += f" ({means[(label, split)]['graspable_objects']})"
                paper = PAPER.get((setting, metric), {})
                refs = [str(paper.get(a, "–")) for a in PAPER_METHODS]
                lines.append(f"| {what} | {setting} | " + " | ".join(cells + refs) + " |")
            untrusted = [means[(label, split)]["untrusted_meshes"] for label in labels]
            if any(untrusted):
                lines.append(f"Left out: {max(untrusted)} object(s) whose mesh failed the "
                             "inside/outside audit (their per-object results say why).")
            lines.append("")
        lines.append("¹ Ours averages squared nearest-neighbour distances over the points; the "
                     "paper's PDAL chamfer sums them, so the two CD columns are not on one scale.")
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {"models": self.models, "splits": self.splits,
                "means": {f"{m}/{s}": v for (m, s), v in self.means().items()},
                "objects": {f"{m}/{s}": v for (m, s), v in self.per_object.items()},
                "paper": {f"{s}/{m}": v for (s, m), v in PAPER.items()}}


def run_table(models: list[str | os.PathLike], data: str | os.PathLike, out: str | os.PathLike,
              *, splits: tuple[str, ...] = ("test", "test_category"),
              config: TableConfig = TableConfig(),
              max_objects: int | None = None, progress: bool = True,
              evaluator: str | os.PathLike | None = DEFAULT_EVALUATOR,
              vcgs_evaluator: str | os.PathLike | None = VCGS_EVALUATOR) -> Table:
    """Runs (or resumes) the protocol and writes ``table.md``, ``table.json`` and
    ``distributions.png`` under ``out``. ``evaluator`` (a checkpoint; ``None``: no evaluator
    row, and no guidance) ranks the CGDF and SE3Diff models' pipeline arm sets and guides if the
    config says so; ``vcgs_evaluator`` keeps, ranks and scores the pipeline row of the VCGS
    models' draws (VCGS's own evaluator by default)."""
    from cgdf.model.checkpoint import model_hash

    if evaluator is None and config.evaluator_weight > 0:
        raise ValueError("evaluator guidance needs an evaluator")
    if evaluator is None and config.reseeding.needs_evaluator:
        raise ValueError("re-seeding by the evaluator needs an evaluator")
    judges = {}  # checkpoint -> (evaluator, hash), each loaded once

    def judge_of(path):
        from cgdf.evaluator import load_evaluator

        if path is None:
            return None, None
        if path not in judges:
            judges[path] = (load_evaluator(path)[0], model_hash(path))
        return judges[path]

    if max_objects is not None and max_objects < 1:
        raise ValueError(f"max_objects: expected at least 1, got {max_objects}")
    out = Path(out)
    loaded = {}
    for path in models:
        label = Path(path).stem
        if label in loaded:
            raise ValueError(f"models: two checkpoints are both named {label!r}")
        model, threshold = _load_model(path, vcgs_evaluator)
        loaded[label] = (model, threshold, model_hash(path),
                         judge_of(evaluator if threshold is not None else vcgs_evaluator))
    names = {s: split_names(data, s)[:max_objects] for s in splits}
    for s, n in names.items():
        if not n:
            raise ValueError(f"{data}: split {s!r} has no objects")
    tasks = [(label, s, i, name)
             for label in loaded for s in splits for i, name in enumerate(names[s])]
    per_object: dict[tuple[str, str], list[dict]] = {
        (label, s): [] for label in loaded for s in splits}
    # Results do not depend on the number of worker processes; the settings, RESULTS_VERSION,
    # the model (its bytes and δ), the evaluator and the object's file all invalidate them.
    settings = _settings_key(config, config.reseeding)
    # VCGS draws in one step: no re-seeding or recall touches its runs, so none keys its results.
    vcgs_settings = _settings_key(config, replace(config.reseed, at=(), strays=()))
    for label, split, i, name in track(tasks, "eval table", enabled=progress):
        cache = out / "objects" / label / split / f"{name}.json"
        model, threshold, digest, (judge, judge_hash) = loaded[label]
        source = Path(data) / "grasps" / f"{name}.h5"
        stat = source.stat()
        identity = [str(source.resolve()), stat.st_size, stat.st_mtime_ns]
        settings_key = json.dumps({**(settings if threshold is not None else vcgs_settings),
                                   "model": digest, "threshold": threshold,
                                   "object": identity, "evaluator": judge_hash},
                                  sort_keys=True, default=str)
        result = _cached(cache, settings_key)
        if result is None:
            if threshold is None:  # VCGS
                result = vcgs_object_metrics(model, source, config, config.seed + i, judge)
            else:
                result = object_metrics(model, threshold, source, config, seed=config.seed + i,
                                        evaluator=judge)
            cache.parent.mkdir(parents=True, exist_ok=True)
            write_json(cache, {"settings": settings_key, "result": result})
        per_object[(label, split)].append(result)
    table = Table({label: m.config.arch for label, (m, *_) in loaded.items()}, list(splits),
                  per_object)
    write_text(out / "table.md", table.markdown())
    write_json(out / "table.json", table.to_json())
    plot_distributions(table, out / "distributions.png")
    return table


def _load_model(path: str | os.PathLike, vcgs_evaluator) -> tuple:
    """``(model, δ)`` of a CGDF or SE3Diff checkpoint, ``(model, None)`` of a VCGS one (which
    needs an evaluator of its own, ``vcgs_evaluator``)."""
    from cgdf.model.checkpoint import checkpoint_arch, load_model, read_checkpoint

    if checkpoint_arch(read_checkpoint(path)) == "vcgs":
        from cgdf.model.vcgs import load_vcgs

        if vcgs_evaluator is None:
            raise ValueError(f"{path}: a VCGS model keeps and ranks its grasps by the grasp "
                             "evaluator; run the table with one (vcgs_evaluator)")
        return load_vcgs(path)[0], None
    model, meta = load_model(path)
    threshold = meta.get("energy_threshold")
    if threshold is None:
        raise ValueError(f"{path}: the checkpoint has no energy threshold δ")
    return model, float(threshold)


def _cached(path: Path, settings_key: str) -> dict | None:
    """A finished object's result, if it was computed under the same settings key."""
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # unreadable: recomputed and overwritten
    if not isinstance(doc, dict) or doc.get("settings") != settings_key:
        return None
    result = doc.get("result")
    return result if isinstance(result, dict) else None


def plot_distributions(table: Table, path: Path) -> None:
    """Box plots over objects of each row's metric, per model and split."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 4
    rows = -(-len(ROWS) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.2 * rows), squeeze=False)
    for ax, (setting, metric, what) in zip(axes.ravel(), ROWS):
        data, labels = [], []
        for (label, split), results in table.per_object.items():
            scale = 1.0 if metric == "cd" else 100.0  # percentages, as in table.md
            values = [_value(r, setting, metric) for r in results]
            data.append([scale * v for v in values if v is not None] or [np.nan])
            labels.append(f"{label}\n{split}")
        ax.boxplot(data)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
        ax.set_title(f"{setting}: {what}", fontsize=8)
    for ax in axes.ravel()[len(ROWS):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
