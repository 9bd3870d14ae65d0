"""What a run was asked to do, read from its metadata: its settings by short name, which of them
differ among several runs, and a label per run that names those differences
(``guidance=part`` / ``guidance=naive``). The explorer and ``cgdf eval A B ...`` name runs this
way."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

SCHEDULE_KEYS = ("steps", "fit_steps", "inner_steps", "base_step", "fit_step")
"""Schedule fields reported as they are (the noise ramp is reported as one ``noise`` setting)."""

MAX_LABEL_KEYS = 3


def run_settings(metadata: dict, *, regions: int | None = None,
                 n_grasps: int | None = None) -> dict[str, object]:
    """The settings that tell runs apart (``None``: not recorded, as in a samples file, which
    keeps no sampler settings). ``regions`` and ``n_grasps`` come from the run's arrays."""
    sampler = metadata.get("sampler", {})
    schedule = sampler.get("schedule", {})
    model, digest = metadata.get("model"), metadata.get("model_hash")
    return {"guidance": metadata.get("guidance", sampler.get("guidance")),
            "start": sampler.get("start"), "noise": _noise(schedule),
            **{k: schedule.get(k) for k in SCHEDULE_KEYS},
            "seed": metadata.get("seed", sampler.get("seed")),
            "n_grasps": n_grasps if n_grasps is not None else sampler.get("n_grasps"),
            "regions": regions,
            "model": None if model is None else Path(str(model)).stem,
            "model_hash": None if digest is None else str(digest)[:8],
            "arch": metadata.get("arch"), "gripper": metadata.get("gripper"),
            "input": None if "input" not in metadata else Path(str(metadata["input"])).stem,
            "margin": sampler.get("margin"), "threshold": metadata.get("threshold"),
            "reject_collisions": metadata.get("reject_collisions"),
            "rank": metadata.get("rank"),
            "evaluator": None if metadata.get("evaluator") is None
            else Path(str(metadata["evaluator"])).stem,
            "evaluator_weight": sampler.get("evaluator_weight"),
            "reseed": _reseed(sampler.get("reseed"))}


def differing(settings: Sequence[dict]) -> dict[str, list]:
    """Each setting whose recorded values are not all equal, with its value per run (a run
    that does not record it does not make it differ); the model's hash only where its file
    stem does not already differ."""
    out = {}
    for key in dict.fromkeys(k for s in settings for k in s):
        values = [s.get(key) for s in settings]
        if len({repr(v) for v in values if v is not None}) > 1:
            out[key] = values
    if "model" in out:
        out.pop("model_hash", None)
    return out


def run_labels(paths: Sequence[str | os.PathLike], diff: dict[str, list]) -> list[str]:
    """Each run's first few differing ``key=value`` pairs (``guidance=part, seed=1``), or the
    shortest tail of its path that tells it apart when none differ; runs that would share a
    label get their path tails added."""
    keys = list(diff)[:MAX_LABEL_KEYS]
    labels = [", ".join(f"{k}={setting_text(diff[k][i])}" for k in keys)
              for i in range(len(paths))]
    tails = path_tails(paths)
    return [tail if not label else f"{label} ({tail})" if labels.count(label) > 1 else label
            for label, tail in zip(labels, tails)]


def setting_text(value: object) -> str:
    if value is None:
        return "?"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def path_tails(paths: Sequence[str | os.PathLike]) -> list[str]:
    """The fewest trailing parts of each path (``.mcap``/``.h5`` dropped) that tell the paths
    apart: ``a/run`` and ``b/run``; the whole path where even that does not."""
    parts = [Path(p).with_suffix("").parts for p in paths]
    for n in range(1, max(len(p) for p in parts) + 1):
        tails = ["/".join(p[-n:]) for p in parts]
        if len(set(tails)) == len(tails):
            return tails
    return [str(p) for p in paths]


def _reseed(plan: dict | None) -> str | None:
    """``none``, ``49,59,69 keep 0.5 by evaluator``, ``strays 49,59,69``, or both joined by
    ``;``."""
    if plan is None:
        return None
    parts = []
    if plan.get("at"):
        steps = ",".join(str(t) for t in plan["at"])
        parts.append(f"{steps} keep {plan.get('keep'):g} by {plan.get('by')}")
    if plan.get("strays"):
        parts.append("strays " + ",".join(str(t) for t in plan["strays"]))
    return "; ".join(parts) or "none"


def _noise(schedule: dict) -> str | None:
    """``0.5`` (constant) or ``0.5→0.2`` (a ramp)."""
    if "noise_start" not in schedule:
        return None
    start = schedule["noise_start"]
    end = schedule.get("noise_end", start)
    return f"{start:g}" if start == end else f"{start:g}→{end:g}"
