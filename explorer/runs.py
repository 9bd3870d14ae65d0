"""Runs as the explorer shows them: each run log read back, named by the settings that differ
between the runs given (:mod:`cgdf.runlog.settings`), with a fixed colour and an entity prefix
per run, and the table of those settings."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from cgdf.runlog.mcap_log import RunLog, read_run
from cgdf.runlog.settings import differing, run_labels, run_settings, setting_text

RUN_COLOURS = [(31, 119, 230), (240, 128, 20), (40, 170, 70), (200, 50, 60), (140, 80, 200),
               (120, 90, 60), (220, 90, 180), (110, 110, 110)]
"""One colour per run, in the order given: every plot line and track of run i uses it."""


@dataclass
class Run:
    """A run log with how the explorer shows it."""

    log: RunLog
    label: str
    """What tells this run from the others (``guidance=naive``), or its path's tail."""
    key: str
    """Entity prefix: the label in entity-path characters, unique among the runs."""
    colour: tuple[int, int, int]
    settings: dict[str, object]


def load_runs(paths: list[str | os.PathLike]) -> list[Run]:
    """Reads the run logs and names them."""
    logs = [read_run(p) for p in paths]
    settings = [log_settings(log) for log in logs]
    labels = run_labels([log.path for log in logs], differing(settings))
    keys = _unique([_entity_key(label) for label in labels])
    return [Run(log, label, key, RUN_COLOURS[i % len(RUN_COLOURS)], s)
            for i, (log, label, key, s) in enumerate(zip(logs, labels, keys, settings))]


def log_settings(log: RunLog) -> dict[str, object]:
    shape = log.steps[0].e_full.shape if log.steps else (len(log.regions), None)
    return run_settings(log.metadata, regions=len(log.regions), n_grasps=shape[1])


def settings_table(runs: list[Run]) -> str:
    """Markdown: the settings that differ (one column per run), the files, then the settings
    all runs share."""
    diff = differing([r.settings for r in runs])
    lines = ["## Settings that differ", ""]
    if diff:
        lines += ["| setting | " + " | ".join(r.label for r in runs) + " |",
                  "|---|" + "---|" * len(runs)]
        lines += [f"| {k} | " + " | ".join(map(setting_text, values)) + " |"
                  for k, values in diff.items()]
    else:
        lines.append("None: the runs share every setting." if len(runs) > 1 else "One run.")
    lines += ["", "## Files", ""]
    for r in runs:
        lines.append(f"- **{r.label}**: `{r.log.path}` ({len(r.log.steps)} steps"
                     f"{'' if r.log.complete else ', incomplete'})")
        lines += [f"  - ! {p}" for p in r.log.problems]
    shared = [k for k, v in runs[0].settings.items() if k not in diff and v is not None]
    if shared:
        lines += ["", "## Shared settings", ""]
        lines += [f"- {k}: {setting_text(runs[0].settings[k])}" for k in shared]
    return "\n".join(lines)


def _entity_key(label: str) -> str:
    key = re.sub(r"[^A-Za-z0-9_.-]+", "_", label.replace("→", "-")).strip("_.")
    return key or "run"


def _unique(names: list[str]) -> list[str]:
    out: list[str] = []
    for name in names:
        candidate, i = name, 2
        while candidate in out:
            candidate, i = f"{name}_{i}", i + 1
        out.append(candidate)
    return out
