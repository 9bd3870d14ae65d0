"""Runs in the terminal: a table per run over step ranges, and what differs between two runs —
settings first, then what they hold (objects, regions, grasp and step counts), then the steps:
the first step at which matched grasps part ways, or, when grasps cannot be matched one to one,
both runs' distributions side by side at the same points of progress."""

from __future__ import annotations

import json

import numpy as np

from cgdf.runlog.settings import differing, setting_text
from explorer.runs import Run
from explorer.stats import RunStats

_RANGE_SERIES = ("e_full_mean", "e_part_mean", "active_part", "step_size", "on_target", "kept",
                 "colliding")
_PROGRESS = (0.0, 0.25, 0.5, 0.75, 1.0)


def summary(run: Run, st: RunStats, ranges: int = 4) -> dict:
    """The run's settings, final summary and per-range means of its step series (series a run
    lacks are left out: a naive run has no part-branch share, an unconstrained one no TG)."""
    n = len(st.steps)
    per_range = []
    for idx in np.array_split(np.arange(n), min(ranges, max(n, 1))):
        if len(idx) == 0:
            continue
        row: dict = {"steps": [int(st.steps[idx[0]]), int(st.steps[idx[-1]])]}
        for name in _RANGE_SERIES:
            values = st.series[name][idx]
            if np.isfinite(values).any():
                row[name] = float(np.nanmean(values))
        per_range.append(row)
    log = run.log
    return {"label": run.label, "file": str(log.path), "complete": log.complete,
            "problems": log.problems, "steps": n, "settings": run.settings,
            "metadata": log.metadata,
            "final": None if log.summary is None else log.summary.to_dict(), "ranges": per_range}


def format_summary(s: dict) -> str:
    lines = [f"{s['label']}: {s['file']} - {s['steps']} steps"
             + ("" if s["complete"] else " (incomplete)")]
    keys = ("guidance", "start", "noise", "seed", "n_grasps", "model", "arch")
    lines.append("  " + ", ".join(f"{k} {setting_text(s['settings'][k])}" for k in keys
                                  if s["settings"].get(k) is not None))
    lines += [f"  ! {p}" for p in s["problems"]]
    lines.append(f"  {'steps':>11}  {'mean e′':>9}  {'mean e″':>9}  {'part active':>11}  "
                 f"{'step size':>9}  {'on target':>9}  {'kept':>6}  {'colliding':>9}")
    for r in s["ranges"]:
        lines.append(f"  {r['steps'][0]:>5}-{r['steps'][1]:<5}  {_num(r, 'e_full_mean', 9)}  "
                     f"{_num(r, 'e_part_mean', 9)}  {_share(r, 'active_part', 11)}  "
                     f"{_num(r, 'step_size', 9, '.4f')}  {_share(r, 'on_target', 9)}  "
                     f"{_share(r, 'kept', 6)}  {_share(r, 'colliding', 9)}")
    f = s["final"]
    if f:
        tg = f" on target {f['on_target']:.1%}," if f.get("on_target") is not None else ""
        lines.append(f"  final: kept {f['kept']:.1%},{tg} {f['sets']} arm sets")
    return "\n".join(lines)


def compare(a: Run, b: Run, sa: RunStats, sb: RunStats) -> dict:
    """What differs between two runs, in order: ``settings`` (name → both values), ``content``
    (what the logs hold), then ``steps`` (first divergence, or distributions)."""
    diff = differing([a.settings, b.settings])
    out: dict = {"runs": [a.label, b.label], "files": [str(a.log.path), str(b.log.path)],
                 "settings": diff,
                 "content": _content(a, b)}
    if _matched(a, b):
        out["steps"] = _first_divergence(a, b, sa, sb)
    else:
        out["steps"] = {"matched": False, "distributions": _distributions(sa, sb)}
    return out


def format_compare(c: dict) -> str:
    a, b = c["runs"]
    lines = [f"A = {a} ({c['files'][0]})", f"B = {b} ({c['files'][1]})"]
    if c["settings"]:
        lines.append("settings: " + "; ".join(f"{k} {setting_text(va)} vs {setting_text(vb)}"
                                              for k, (va, vb) in c["settings"].items()))
    else:
        lines.append("settings: the same")
    lines += [f"content: {d}" for d in c["content"]] or ["content: the same shapes"]
    steps = c["steps"]
    if steps.get("matched"):
        lines.append("steps: " + steps["text"])
        return "\n".join(lines)
    lines.append("steps: grasps cannot be matched one to one; per-step distributions at the "
                 "same progress (A | B):")
    lines.append(f"  {'progress':>8}  {'step':>9}  {'mean e′':>17}  {'on target':>13}  "
                 f"{'kept':>13}  {'colliding':>13}")
    for row in steps["distributions"]:
        lines.append(f"  {row['progress']:>8.0%}  {row['step'][0]:>4}|{row['step'][1]:<4}  "
                     f"{_pair(row, 'e_full_mean', '8.3f')}  {_pair(row, 'on_target', '6.1%')}  "
                     f"{_pair(row, 'kept', '6.1%')}  {_pair(row, 'colliding', '6.1%')}")
    return "\n".join(lines)


def _content(a: Run, b: Run) -> list[str]:
    la, lb = a.log, b.log
    out = []
    if a.settings.get("input") != b.settings.get("input"):
        out.append(f"different objects ({a.settings.get('input')} vs {b.settings.get('input')})")
    elif la.cloud.shape != lb.cloud.shape or not np.array_equal(la.cloud, lb.cloud):
        out.append(f"different point clouds of the object ({len(la.cloud)} vs {len(lb.cloud)} "
                   "points)")
    ra, rb = [len(r) for r in la.regions], [len(r) for r in lb.regions]
    if ra != rb or not all(np.array_equal(x, y) for x, y in zip(la.regions, lb.regions)):
        out.append(f"different regions ({len(ra)} of {ra} points vs {len(rb)} of {rb} points)")
    (na, ga), (nb, gb) = _grasps(a), _grasps(b)
    if na != nb:
        out.append(f"{na} vs {nb} regions (1 grasp batch when unconstrained)")
    if ga != gb:
        out.append(f"{ga} vs {gb} grasps per region")
    if len(la.steps) != len(lb.steps):
        out.append(f"{len(la.steps)} vs {len(lb.steps)} steps")
    return out


def _grasps(run: Run) -> tuple[int, int]:
    return run.log.steps[0].e_full.shape if run.log.steps else (0, 0)


def _matched(a: Run, b: Run) -> bool:
    """Grasp ``g`` of region ``r`` can be set against its namesake: both runs have steps and
    the same number of regions and grasps (with one seed, the same starting grasps)."""
    return bool(a.log.steps) and bool(b.log.steps) and _grasps(a) == _grasps(b)


def _first_divergence(a: Run, b: Run, sa: RunStats, sb: RunStats) -> dict:
    n = min(len(a.log.steps), len(b.log.steps))
    for i in range(n):
        x, y = a.log.steps[i], b.log.steps[i]
        same = x.k == y.k and all(np.array_equal(getattr(x, f), getattr(y, f), equal_nan=True)
                                  for f in ("object_from_grasp", "e_full", "e_part"))
        if not same:
            change = float(np.abs(x.object_from_grasp - y.object_from_grasp).max())
            ea, eb = sa.series["e_full_mean"][i], sb.series["e_full_mean"][i]
            return {"matched": True, "first_step": i, "k": [x.k, y.k], "e_full_mean": [ea, eb],
                    "max_pose_change": change,
                    "text": f"first differ at step {i} (k {x.k:.4f} vs {y.k:.4f}): mean e′ "
                            f"{ea:.3f} vs {eb:.3f}, largest pose change {change:.4g}"}
    if len(a.log.steps) != len(b.log.steps):
        return {"matched": True, "first_step": n,
                "text": f"identical for {n} steps, then one run ends"}
    return {"matched": True, "first_step": None, "text": f"identical over all {n} steps"}


def _distributions(sa: RunStats, sb: RunStats) -> list[dict]:
    rows = []
    for p in _PROGRESS:
        ia, ib = _at(sa, p), _at(sb, p)
        row: dict = {"progress": p, "step": [_step(sa, ia), _step(sb, ib)]}
        for name in ("e_full_mean", "on_target", "kept", "colliding"):
            row[name] = [_value(sa, name, ia), _value(sb, name, ib)]
        rows.append(row)
    return rows


def _at(st: RunStats, progress: float) -> int | None:
    return None if len(st.steps) == 0 else int(round(progress * (len(st.steps) - 1)))


def _step(st: RunStats, i: int | None) -> int | str:
    return "-" if i is None else int(st.steps[i])


def _value(st: RunStats, name: str, i: int | None) -> float | None:
    if i is None or not np.isfinite(st.series[name][i]):
        return None
    return float(st.series[name][i])


def _pair(row: dict, name: str, spec: str) -> str:
    width = int(spec.split(".")[0])
    return "|".join(f"{'-':>{width}}" if v is None else format(v, spec) for v in row[name])


def _num(row: dict, key: str, width: int, spec: str = ".3f") -> str:
    return f"{row[key]:{width}{spec}}" if key in row else f"{'-':>{width}}"


def _share(row: dict, key: str, width: int) -> str:
    return f"{row[key]:{width}.1%}" if key in row else f"{'-':>{width}}"


def to_json(obj) -> str:
    """Strict JSON: arrays as lists, NaN and infinities as ``null``."""
    return json.dumps(_finite(obj), indent=1, allow_nan=False)


def _finite(obj):
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _finite(obj.tolist())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)
