"""``cgdf sample`` and ``cgdf demo``: inputs and regions from the command line, the run with its
sinks (MCAP, rerun, progress bar), the grasps h5 and the closing summary."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

import cgdf
from cgdf.diffusion.langevin import LangevinSchedule
from cgdf.runlog.sink import FanOut, RunEnd, RunInfo
from cgdf.sampling.inputs import SampleInput, from_object, load_input
from cgdf.sampling.regions import RegionSpec, random_regions, read_region_file, select
from cgdf.sampling.sampler import SamplerConfig


def schedule_from_args(args: argparse.Namespace) -> LangevinSchedule:
    """The default schedule with ``--steps`` / ``--fit-steps`` / ``--fit-step`` /
    ``--noise-scale`` (one value: constant; two: a ramp) applied and checked."""
    s = LangevinSchedule()
    for name in ("steps", "fit_steps", "fit_step"):
        if getattr(args, name, None) is not None:
            s = replace(s, **{name: getattr(args, name)})
    if s.steps < 1 or s.fit_steps < 0 or not s.fit_step > 0:
        raise ValueError("--steps must be >= 1, --fit-steps >= 0 and --fit-step > 0")
    noise = getattr(args, "noise_scale", None)
    if noise is not None:
        if len(noise) not in (1, 2) or not all(0 <= x < float("inf") for x in noise):
            raise ValueError(f"--noise-scale takes one or two finite values >= 0 (a constant, "
                             f"or START END), got {' '.join(map(str, noise))}")
        s = replace(s, noise_start=noise[0], noise_end=noise[-1])
    return s


def _regions(args, inp: SampleInput) -> tuple[list[np.ndarray], list[str], list[dict]]:
    rng = np.random.default_rng(args.seed)
    if getattr(args, "unconstrained", False):
        return [], [], []
    if getattr(args, "region_file", None):
        specs = read_region_file(args.region_file)
        regions = [select(s, inp.cloud, point_parts=inp.point_parts, part_names=inp.part_names,
                          rng=rng) for s in specs]
        names = [s.name or f"region_{i}" for i, s in enumerate(specs)]
        return regions, names, [s.to_dict() for s in specs]
    k = args.regions
    if k < 1:
        raise ValueError(f"--regions must be >= 1, got {k}")
    regions = random_regions(inp.cloud, k, args.region_size, rng)
    specs = [RegionSpec("indices", name=f"region_{i}", indices=tuple(int(j) for j in r)).to_dict()
             for i, r in enumerate(regions)]
    return regions, [f"region_{i}" for i in range(k)], specs


class _ProgressSink:
    def __init__(self, total: int, enabled: bool) -> None:
        self.enabled = enabled
        if enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

            self._p = Progress("[bold]sampling", BarColumn(), MofNCompleteColumn(),
                               TimeElapsedColumn(), "{task.description}")
            self._p.start()
            self._task = self._p.add_task("", total=total)

    def start(self, info: RunInfo) -> None:
        pass

    def step(self, record) -> None:
        if self.enabled:
            e = record.e_full[np.isfinite(record.e_full)]
            self._p.update(self._task, advance=1,
                           description=f"k {record.k:.3f}  mean e' {e.mean():.2f}" if len(e) else "")

    def finish(self, end: RunEnd) -> None:
        pass

    def close(self) -> None:
        if self.enabled:
            self._p.stop()


def execute(args, inp: SampleInput, out: Path, rrd: str | None, spawn: bool) -> dict:
    """Runs one sampling job and writes ``out`` (.mcap) and the grasps beside it (.h5)."""
    from cgdf.checkpoint import load_model, model_hash
    from cgdf.runlog.mcap_log import McapRunLog
    from cgdf.runlog.rerun_log import RerunRunLog
    from cgdf.sampling.output import write_samples
    from cgdf.sampling.run import run

    model, meta = load_model(args.model)
    threshold = args.threshold if args.threshold is not None else meta.get("energy_threshold")
    if threshold is None:
        raise ValueError(f"{args.model}: no calibrated energy threshold; pass --threshold")
    regions, names, specs = _regions(args, inp)
    guidance = "none" if not regions else args.guidance
    schedule = schedule_from_args(args)
    config = SamplerConfig(n_grasps=args.n_grasps, guidance=guidance, schedule=schedule,
                           seed=args.seed)
    reject = args.reject_collisions
    if reject and not inp.has_mesh:
        raise ValueError(f"--reject-collisions needs a mesh; {inp.name} is a point cloud")
    metadata = {"input": inp.name, "model": str(args.model), "model_hash": model_hash(args.model),
                "gripper": model.config.gripper,
                "arch": model.config.arch, "seed": args.seed, "guidance": guidance,
                "regions": specs, "cgdf_version": cgdf.__version__,
                "reject_collisions": reject, "has_mesh": inp.has_mesh}
    out.parent.mkdir(parents=True, exist_ok=True)
    sinks = [McapRunLog(out, marker_every=args.marker_every),
             RerunRunLog(rrd, spawn=spawn, marker_every=args.marker_every) if (rrd or spawn) else None,
             _ProgressSink(len(schedule.phases()), not args.no_progress)]
    sink = FanOut(*sinks)
    try:
        result = run(model, inp.cloud, regions, config, threshold=threshold, sink=sink,
                     mesh=inp.mesh(), reject_collisions=reject, region_names=names,
                     metadata=metadata, rank_by=args.rank.replace("-", "_"),
                     mesh_arrays=(inp.vertices, inp.faces) if inp.has_mesh else None)
    finally:
        sink.close()
    h5 = write_samples(out.with_suffix(".h5"), result, object_file=inp.name, regions=regions,
                       cloud=inp.cloud, metadata=metadata,
                       mesh=(inp.vertices, inp.faces) if inp.has_mesh else None)
    _print_summary(out, h5, rrd, result.summary, inp.has_mesh)
    return result.summary


def _print_summary(out: Path, h5: Path, rrd: str | None, s: dict, has_mesh: bool) -> None:
    print(f"{out}: {s['grasps']} grasps in {s['steps']} steps; kept (e < {s['threshold']:.3g}) "
          f"{s['kept']:.1%}")
    if "on_target" in s:
        per = ", ".join(f"{k} {v:.1%}" for k, v in s["on_target_per_region"].items())
        print(f"  on target (centre within 6 cm): {s['on_target']:.1%} ({per}); "
              f"among kept {s['on_target_kept']:.1%}")
    if has_mesh:
        print(f"  collision-free {s['collision_free']:.1%}; kept and collision-free "
              f"{s['kept_and_collision_free']:.1%}"
              + (" (colliding grasps rejected)" if s["collisions_rejected"] else ""))
    else:
        print("  collision and force-closure metrics need a mesh (the input is a point cloud)")
    if s["sets"]:
        closed = (f"; {s['sets_force_closed']:.0%} force-closed" if "sets_force_closed" in s else "")
        print(f"  {s['sets']} arm sets{closed}; best: grasps {s['best_set']} "
              f"energy {s['best_set_energy']:.2f}")
    else:
        print("  no valid arm set (no kept grasps that keep the grippers apart)")
    print(f"  grasps and sets: {h5}" + (f"; rerun: {rrd}" if rrd else ""))


def run_from_args(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix != ".mcap":
        raise ValueError(f"--out: expected a .mcap path, got {out}")
    execute(args, load_input(args.input, seed=args.seed), out, args.rerun, args.spawn)
    print(f"next: cgdf-explore {out}")
    return 0


def demo_from_args(args: argparse.Namespace) -> int:
    from cgdf.objects import make_procedural

    if not Path(args.model).is_file():
        raise FileNotFoundError(f"{args.model}: the demo's model is missing (see models/ in the "
                                "README for the command that trains it)")
    chair = make_procedural("chair", 0)
    inp = from_object(chair, seed=args.seed)
    args.regions, args.region_size, args.unconstrained, args.region_file = 2, 100, False, None
    args.reject_collisions = True
    out = Path(args.out) / "run.mcap"
    rrd = str(Path(args.out) / "run.rrd")
    print(f"cgdf demo: {chair.name} ({len(chair.faces)} faces, parts {', '.join(chair.part_names)}), "
          f"two regions, {args.guidance}-guided, model {args.model}")
    execute(args, inp, out, rrd, False)
    print(f"next: cgdf-explore {out}")
    return 0
