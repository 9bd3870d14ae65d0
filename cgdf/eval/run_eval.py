"""``cgdf eval RUN.mcap|GRASPS.h5``: the analytic metrics of one sampling run (TG, FC, SE).

FC is computed over the run's sampled pairs, grasp ``i`` of region 0 with grasp ``i`` of
region 1 (what the sampler produced, before any ranking), and separately over its ranked arm
sets. Simulation (GSR) and reconstruction (CD) come with the evaluation issue's later slices.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cgdf import kin
from cgdf.eval.metrics import dual_arm_force_closure, sample_efficiency, target_grasps

METRICS = ("tg", "fc", "se")


@dataclass
class RunGrasps:
    """What the metrics need from a run, whichever file it came from."""

    poses: np.ndarray  # (R, G, 4, 4)
    kept: np.ndarray  # (R, G)
    cloud: np.ndarray
    regions: list[np.ndarray]
    set_grasps: np.ndarray  # (S, R)
    mesh: kin.Mesh | None
    gripper: str = "da2"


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
    return RunGrasps(log.final["poses"], log.final["kept"], log.cloud, log.regions,
                     log.final["set_grasps"], mesh)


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
        return RunGrasps(f["cgdf/samples/poses"][()], f["cgdf/samples/kept"][()],
                         f["cgdf/cloud"][()], list(regions), f["cgdf/set_grasps"][()], mesh)


def evaluate(run: RunGrasps, metrics: tuple[str, ...] = METRICS, *, mu: float = 0.4) -> dict:
    """The requested metrics as a JSON-ready dict."""
    unknown = set(metrics) - set(METRICS)
    if unknown:
        raise ValueError(f"metrics: unknown {sorted(unknown)}; known: {list(METRICS)}")
    out: dict = {"grasps": int(run.kept.size), "regions": len(run.regions)}
    if "tg" in metrics:
        if not run.regions:
            raise ValueError("TG needs target regions; this run was unconstrained")
        per = [target_grasps(run.poses[i], run.cloud[r], gripper=run.gripper)
               for i, r in enumerate(run.regions)]
        out["tg"] = float(np.mean(np.concatenate(per)))
        out["tg_per_region"] = [float(p.mean()) for p in per]
        kept = np.concatenate([p[run.kept[i]] for i, p in enumerate(per)])
        out["tg_kept"] = float(kept.mean()) if len(kept) else 0.0
    if "fc" in metrics:
        out.update(_fc(run, mu))
    if "se" in metrics:
        out["se"] = sample_efficiency(run.kept)
    return out


def _fc(run: RunGrasps, mu: float) -> dict:
    if run.mesh is None:
        raise ValueError("FC needs the object's mesh; this run was sampled on a point cloud")
    if run.poses.shape[0] < 2:
        raise ValueError("FC needs arm pairs: the run has fewer than two regions")
    sampled = np.stack([run.poses[0], run.poses[1]], axis=1)  # grasp i of each region
    result = dual_arm_force_closure(run.mesh, sampled, gripper=run.gripper, mu=mu).shares()
    out = {"fc_pairs": result["pairs"], "fc_collision": result["collision"],
           "fc_da2": result["fc_da2"], "fc_cone": result["fc_cone"], "fc_mu": mu}
    if len(run.set_grasps):
        sets = np.stack([np.stack([run.poses[r, g] for r, g in enumerate(s[:2])])
                         for s in run.set_grasps])
        ranked = dual_arm_force_closure(run.mesh, sets, gripper=run.gripper, mu=mu).shares()
        out.update(sets_fc_da2=ranked["fc_da2"], sets_fc_cone=ranked["fc_cone"],
                   sets=ranked["pairs"])
    return out


def format_report(path: str, r: dict) -> str:
    lines = [f"{path}: {r['grasps']} grasps over {r['regions']} region(s)"]
    if "tg" in r:
        per = ", ".join(f"{v:.1%}" for v in r["tg_per_region"])
        lines.append(f"  TG  {r['tg']:.1%} on target (per region {per}; kept {r['tg_kept']:.1%})")
    if "fc_pairs" in r:
        lines.append(f"  FC  {r['fc_pairs']} sampled pairs: DA² {r['fc_da2']:.1%}, friction cone "
                     f"(mu {r['fc_mu']}) {r['fc_cone']:.1%}, colliding {r['fc_collision']:.1%}")
        if "sets" in r:
            lines.append(f"      {r['sets']} ranked sets: DA² {r['sets_fc_da2']:.1%}, "
                         f"friction cone {r['sets_fc_cone']:.1%}")
    if "se" in r:
        lines.append(f"  SE  {r['se']:.1%} kept by the energy threshold")
    return "\n".join(lines)
