"""``cgdf eval RUN.mcap|GRASPS.h5``: the paper's metrics of one sampling run (TG, FC, GSR, SE).

FC and GSR are computed over the run's sampled arm sets (what the sampler produced, before any
ranking): grasp ``i`` of every region together (K regions: K-arm sets; FC tests the 2K jaw
contacts in one test, GSR lifts with K grippers together), or, for an unconstrained run, grasp
``i`` with grasp ``i + G/2``. FC is also computed over the ranked arm sets.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cgdf import kin
from cgdf.eval.metrics import sample_efficiency
from cgdf.grasp import arm_set_force_closure, sign_record, target_grasps

if TYPE_CHECKING:
    from cgdf.sim import LiftConfig

METRICS = ("tg", "fc", "gsr", "se")


@dataclass
class RunGrasps:
    """What the metrics need from a run, whichever file it came from."""

    object_from_grasp: np.ndarray  # (R, G, 4, 4)
    kept: np.ndarray  # (R, G)
    cloud: np.ndarray
    regions: list[np.ndarray]
    set_grasps: np.ndarray  # (S, R)
    mesh: kin.Mesh | None
    gripper: str
    """The gripper the grasps were sampled for (the model's), from the run's metadata."""
    metadata: dict = field(default_factory=dict)
    """The run's metadata as written by ``cgdf sample`` (a samples file's lacks the sampler's)."""
    problems: list[str] = field(default_factory=list)
    """What the run log's reader found wrong (damaged chunks, missing steps); the final grasps
    themselves were read whole, or the run would have been refused."""


def load_run_grasps(path: str | os.PathLike) -> RunGrasps:
    """Reads a run log (.mcap) or a samples file (.h5 from ``cgdf sample``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a run log or samples file, or a run without final grasps.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such run")
    if path.suffix.lower() == ".h5":
        return _from_h5(path)
    from cgdf.runlog.mcap_log import read_run

    log = read_run(path)
    if log.final is None:
        raise ValueError(f"{path}: the run has no final grasps ({'; '.join(log.problems)})")
    mesh = None
    if log.mesh_vertices is not None:
        mesh = kin.Mesh(log.mesh_vertices, log.mesh_faces)
    return RunGrasps(log.final.object_from_grasp, log.final.kept, log.cloud, log.regions,
                     log.final.set_grasps, mesh, _gripper(log.metadata, path), log.metadata,
                     list(log.problems))


def _gripper(metadata: dict, path: Path) -> str:
    if "gripper" not in metadata:
        raise ValueError(f"{path}: the run's metadata names no gripper (written before cgdf "
                         "recorded it); sample it again")
    return str(metadata["gripper"])


def _from_h5(path: Path) -> RunGrasps:
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path}: not a readable h5 file ({exc})") from exc
    with f:
        if "cgdf/samples/poses" not in f:
            raise ValueError(f"{path}: not a samples file from `cgdf sample` (no cgdf/samples)")
        regions = []
        if "cgdf/regions/indices" in f:
            sizes = f["cgdf/regions/sizes"][()]
            regions = np.split(f["cgdf/regions/indices"][()], np.cumsum(sizes)[:-1])
        mesh = None
        if "cgdf/mesh/vertices" in f:
            mesh = kin.Mesh(f["cgdf/mesh/vertices"][()], f["cgdf/mesh/faces"][()])
        metadata = json.loads(f["cgdf"].attrs.get("metadata", "{}"))
        return RunGrasps(f["cgdf/samples/poses"][()], f["cgdf/samples/kept"][()],
                         f["cgdf/cloud"][()], list(regions), f["cgdf/set_grasps"][()], mesh,
                         _gripper(metadata, path), metadata)


def sampled_sets(run: RunGrasps) -> np.ndarray:
    """The run's sampled arm sets ``(G, K, 4, 4)``: grasp ``g`` of every region (K = the
    number of regions, two or more), or, with one grasp set, the pairs of
    :func:`sampled_pairs`."""
    if run.object_from_grasp.shape[0] >= 2:
        return np.swapaxes(run.object_from_grasp, 0, 1)
    return sampled_pairs(run)


def sampled_pairs(run: RunGrasps) -> np.ndarray:
    """The run's arm pairs ``(N, 2, 4, 4)`` in sampling order (see the module docstring): regions
    0 and 1 when there are two or more (a run with more regions is scored as the K-arm sets of
    :func:`sampled_sets`), or the halves of the one grasp set (unconstrained, or a single
    region)."""
    if run.object_from_grasp.shape[0] >= 2:
        return np.stack([run.object_from_grasp[0], run.object_from_grasp[1]], axis=1)
    half = run.object_from_grasp.shape[1] // 2
    if half == 0:
        raise ValueError("the run has fewer than two grasps: no arm pairs")
    return np.stack([run.object_from_grasp[0, :half], run.object_from_grasp[0, half:2 * half]],
                    axis=1)


def default_metrics(run: RunGrasps) -> tuple[str, ...]:
    """Every metric the run supports: TG needs regions, FC and GSR a mesh."""
    return tuple(m for m in METRICS if not (m == "tg" and not run.regions)
                 and not (m in ("fc", "gsr") and run.mesh is None))


def evaluate(run: RunGrasps, metrics: tuple[str, ...] = METRICS, *, mu: float = kin.FRICTION_MU,
             lift: "LiftConfig | None" = None, workers: int = 1,
             progress: bool = False) -> dict:
    """The requested metrics as a JSON-ready dict (``lift``: the GSR simulation's settings)."""
    unknown = set(metrics) - set(METRICS)
    if unknown:
        raise ValueError(f"metrics: unknown {sorted(unknown)}; known: {list(METRICS)}")
    out: dict = {"grasps": int(run.kept.size), "regions": len(run.regions)}
    if run.problems:
        out["log_problems"] = list(run.problems)
    if run.mesh is not None and {"fc", "gsr"} & set(metrics):
        out["mesh_sign"] = sign_record(run.mesh)
    if "tg" in metrics:
        if not run.regions:
            raise ValueError("TG needs target regions; this run was unconstrained")
        per = [target_grasps(run.object_from_grasp[i], run.cloud[r], gripper=run.gripper)
               for i, r in enumerate(run.regions)]
        out["tg"] = float(np.mean(np.concatenate(per)))
        out["tg_per_region"] = [float(p.mean()) for p in per]
        kept = np.concatenate([p[run.kept[i]] for i, p in enumerate(per)])
        out["tg_kept"] = float(kept.mean()) if len(kept) else 0.0
    if "fc" in metrics:
        out.update(_fc(run, mu))
    if "gsr" in metrics:
        out.update(_gsr(run, lift, workers, progress))
    if "se" in metrics:
        out["se"] = sample_efficiency(run.kept)
    return out


def _sim_parts(run: RunGrasps, what: str) -> list[np.ndarray]:
    """The convex parts of the run's mesh (cached), for the simulator."""
    from cgdf.sim import convex_parts

    if run.mesh is None:
        raise ValueError(f"{what} needs the object's mesh; this run was sampled on a point cloud")
    return convex_parts(run.mesh.vertices, run.mesh.faces)


def _gsr(run: RunGrasps, lift: "LiftConfig | None", workers: int, progress: bool) -> dict:
    """The lift test over the run's sampled arm sets, K grippers per set (``gsr_arms``)."""
    from cgdf.sim import LiftConfig, simulate_sets

    parts = _sim_parts(run, "GSR")
    lift = lift or LiftConfig()
    result = simulate_sets(parts, run.mesh, sampled_sets(run), source_gripper=run.gripper,
                           settings=lift, workers=workers, progress=progress)
    return {**result.shares(), "gsr_gripper": lift.gripper, "gsr_friction": lift.friction,
            "gsr_density": lift.density}


def trace_pair(run: RunGrasps, index: int, path: str | os.PathLike,
               lift: "LiftConfig | None" = None) -> tuple[bool, float]:
    """Simulates sampled arm set ``index`` (of :func:`sampled_sets`, as GSR lifts it) and saves
    the episode as a rerun trace at ``path``."""
    from cgdf.sim.trace import trace_episode

    parts = _sim_parts(run, "a lift trace")
    sets = sampled_sets(run)
    if not 0 <= index < len(sets):
        raise ValueError(f"trace pair: expected 0..{len(sets) - 1}, got {index}")
    return trace_episode(parts, sets[index], path, source_gripper=run.gripper, settings=lift)


def _fc(run: RunGrasps, mu: float) -> dict:
    if run.mesh is None:
        raise ValueError("FC needs the object's mesh; this run was sampled on a point cloud")
    sampled = sampled_sets(run)
    result = arm_set_force_closure(run.mesh, sampled, gripper=run.gripper, mu=mu).shares()
    out = {"fc_pairs": result["pairs"], "fc_arms": int(sampled.shape[1]),
           "fc_collision": result["collision"], "fc_da2": result["fc_da2"],
           "fc_cone": result["fc_cone"], "fc_mu": mu}
    if len(run.set_grasps) and run.set_grasps.shape[1] >= 2:  # one-arm sets close no pair
        sets = np.stack([np.stack([run.object_from_grasp[r, g] for r, g in enumerate(s)])
                         for s in run.set_grasps])
        ranked = arm_set_force_closure(run.mesh, sets, gripper=run.gripper, mu=mu).shares()
        out.update(sets_fc_da2=ranked["fc_da2"], sets_fc_cone=ranked["fc_cone"],
                   sets=ranked["pairs"])
    return out


def format_report(path: str, r: dict) -> str:
    lines = [f"{path}: {r['grasps']} grasps over {r['regions']} region(s)"]
    if "tg" in r:
        per = ", ".join(f"{v:.1%}" for v in r["tg_per_region"])
        lines.append(f"  TG  {r['tg']:.1%} on target (per region {per}; kept {r['tg_kept']:.1%})")
    if "fc_pairs" in r:
        what = "pairs" if r.get("fc_arms", 2) == 2 else f"{r['fc_arms']}-arm sets"
        lines.append(f"  FC  {r['fc_pairs']} sampled {what}: DA² {r['fc_da2']:.1%}, friction cone "
                     f"(mu {r['fc_mu']}) {r['fc_cone']:.1%}, colliding {r['fc_collision']:.1%}")
        if "sets" in r:
            lines.append(f"      {r['sets']} ranked sets: DA² {r['sets_fc_da2']:.1%}, "
                         f"friction cone {r['sets_fc_cone']:.1%}")
    if "gsr" in r:
        drift = r["gsr_median_drift"]
        what = "pairs" if r["gsr_arms"] == 2 else f"{r['gsr_arms']}-arm sets"
        lines.append(f"  GSR {r['gsr']:.1%} of {r['gsr_pairs']} {what} lifted in MuJoCo "
                     f"({r['gsr_collision_free']:.1%} from a collision-free start) "
                     f"({r['gsr_gripper']}, friction {r['gsr_friction']}, density "
                     f"{r['gsr_density']} kg/m³; {r['gsr_start_collision']:.1%} started in "
                     f"collision" + (f"; median drift {100 * drift:.1f} cm)" if drift is not None
                                     else ")"))
    if "se" in r:
        lines.append(f"  SE  {r['se']:.1%} kept by the energy threshold")
    lines += [f"  ! run log: {p}" for p in r.get("log_problems", [])]
    sign = r.get("mesh_sign")
    if sign is not None:
        lines.append(f"  mesh inside/outside: {sign['method']} ({sign['certified_faces']} of "
                     f"{sign['faces']} faces certified)")
        if not sign["trusted"]:
            lines.append(f"  ! {sign['disagreements']} of {sign['probes']} audit probes away "
                         "from the surface disagree with the exact winding number: collisions "
                         "and contacts on this mesh, so FC and GSR, are not to be trusted")
    return "\n".join(lines)
