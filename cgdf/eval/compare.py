"""``cgdf eval A.mcap B.mcap ...``: the metrics of several runs side by side, one row per run,
each row named by the settings in which the runs differ.

Runs are named as the explorer names them (:mod:`cgdf.runlog.settings`): a row's label is its
run's differing settings (``guidance=part, seed=1``), or its path's tail when nothing differs.
A metric a run cannot support (TG without target regions, FC and GSR without a
mesh, the ranked sets' FC with one-arm sets) is ``-`` in the table and absent from the run's
metrics, never a default.

``--json`` prints::

    {"metrics": ["tg", "fc", ...],          # what was asked of the runs
     "differing": {"guidance": ["part", "none"], ...},  # per differing setting, a value per run
     "runs": [{"file": "runs/a.mcap", "label": "guidance=part", "settings": {...},
               "metrics": {...}},           # as `cgdf eval RUN --json` prints it
              ...]}
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

from cgdf import kin
from cgdf.runlog.settings import differing, run_labels, run_settings
from cgdf.eval.run_eval import METRICS, RunGrasps, default_metrics, evaluate, load_run_grasps

if TYPE_CHECKING:
    from cgdf.sim import LiftConfig

COLUMNS = (("TG", "tg", "tg"), ("TG kept", "tg", "tg_kept"), ("FC DA²", "fc", "fc_da2"),
           ("FC cone", "fc", "fc_cone"), ("colliding", "fc", "fc_collision"),
           ("sets cone", "fc", "sets_fc_cone"), ("GSR", "gsr", "gsr"),
           ("GSR free", "gsr", "gsr_collision_free"), ("SE", "se", "se"))
"""The table's share columns: header, the metric that yields it, its key in the metrics."""


def settings_of(run: RunGrasps) -> dict:
    """The run's settings (:func:`cgdf.runlog.settings.run_settings`)."""
    return run_settings(run.metadata, regions=len(run.regions),
                        n_grasps=int(run.object_from_grasp.shape[1]))


def _supported(run: RunGrasps, asked: tuple[str, ...]) -> tuple[str, ...]:
    """``asked`` less the known metrics the run cannot support (unknown names stay, for
    :func:`evaluate` to refuse)."""
    unsupported = set(METRICS) - set(default_metrics(run))
    return tuple(m for m in asked if m not in unsupported)


def compare_runs(files: Sequence[str | os.PathLike], metrics: tuple[str, ...] | None = None, *,
                 mu: float = kin.FRICTION_MU, lift: "LiftConfig | None" = None,
                 workers: int = 1, progress: bool = False) -> dict:
    """Evaluates each run (``metrics``: what to ask of every run, default all each supports)
    and returns the comparison as a JSON-ready dict (the module docstring shows it)."""
    runs = [load_run_grasps(f) for f in files]  # every file read before the long part
    asked = [metrics if metrics is not None else default_metrics(r) for r in runs]
    results = [evaluate(r, _supported(r, a), mu=mu, lift=lift, workers=workers,
                        progress=progress) for r, a in zip(runs, asked)]
    settings = [settings_of(r) for r in runs]
    diff = differing(settings)
    names = [str(f) for f in files]
    return {"metrics": [m for m in METRICS if any(m in a for a in asked)],
            "differing": diff,
            "runs": [{"file": f, "label": label, "settings": s, "metrics": r}
                     for f, label, s, r in zip(names, run_labels(names, diff), settings, results)]}


def _cell(metrics: dict, key: str) -> str:
    v = metrics.get(key)
    return "-" if v is None else f"{v:.1%}"


def format_comparison(comparison: dict) -> str:
    """The comparison as an aligned text table, then which file each row is and any warning."""
    columns = [(head, key) for head, metric, key in COLUMNS if metric in comparison["metrics"]]
    header = ["run", "grasps", *(head for head, _ in columns)]
    rows = [[run["label"], str(run["metrics"]["grasps"]),
             *(_cell(run["metrics"], key) for _, key in columns)] for run in comparison["runs"]]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                       for i, (c, w) in enumerate(zip(r, widths))).rstrip()
             for r in [header, *rows]]
    if any("-" in r[2:] for r in rows):
        lines.append("-: the run cannot support the metric (TG needs target regions, FC and GSR "
                     "a mesh, the ranked sets' FC two-arm sets)")
    lines += [f"{run['label']}: {run['file']}" for run in comparison["runs"]
              if run["file"] != run["label"]]
    lines += [f"! {run['label']}: run log: {p}" for run in comparison["runs"]
              for p in run["metrics"].get("log_problems", [])]
    lines += [f"! {run['label']}: the mesh failed the inside/outside audit; its FC and GSR are "
              "not to be trusted" for run in comparison["runs"]
              if not run["metrics"].get("mesh_sign", {"trusted": True})["trusted"]]
    return "\n".join(lines)
