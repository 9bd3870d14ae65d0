"""``cgdf sample`` and ``cgdf demo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cgdf.cli.options import (add_command, defaults, progress_argument, reseed_arguments,
                              reseed_from, schedule_arguments, schedule_from, seed_argument,
                              start_argument)
from cgdf.precision import PRECISIONS
from cgdf.runlog.records import NO_GRASP_P, RunSummary
from cgdf.sampling.job import GRADIENTS, RANKINGS, RegionRequest, SampleJob


def register(sub) -> None:
    sample = add_command(sub, "sample", "sample grasps on target regions, logging every step "
                                        "to MCAP")
    sample.add_argument("input", metavar="MESH",
                        help="mesh (OBJ/STL/PLY/GLB), grasp file (.h5) or point cloud (.npy/.ply)")
    sample.add_argument("--out", required=True, help="run log (.mcap); grasps go beside it (.h5)")
    sample.add_argument("--scale", type=float, default=1.0,
                        help="multiply the input's coordinates by this first (0.001: a mesh in "
                             "millimetres); the grasps are then for the scaled object (metres)")
    _sampling_arguments(sample)
    r = defaults(RegionRequest)
    where = sample.add_argument_group("target regions").add_mutually_exclusive_group()
    where.add_argument("--regions", type=int, default=r["count"], metavar="K",
                       help="K random regions (farthest-point seeds, k nearest points)")
    where.add_argument("--region-file", type=Path, help="regions as JSON: {\"regions\": [...]}")
    where.add_argument("--unconstrained", action="store_true", help="no regions: the whole object")
    where.add_argument("--region", action="append", dest="region_names", metavar="PART",
                       help="a region by part name, one per arm (repeat: --region legs "
                            "--region back); `cgdf parts MESH` lists them")
    sample.add_argument("--region-size", type=int, default=r["size"],
                        help="points per random region (of the 1000-point cloud)")
    sample.add_argument("--rerun", metavar="FILE.rrd", type=Path,
                        help="also save a rerun recording")
    sample.add_argument("--spawn", action="store_true", help="also stream to a rerun viewer")
    sample.set_defaults(func=_sample)
    parts = add_command(sub, "parts", "the part names of an input, for `cgdf sample --region`")
    parts.add_argument("input", metavar="MESH",
                       help="dataset .h5 file, or a mesh file that names parts: OBJ g/o groups, "
                            "GLB/GLTF nodes, a PLY face property (part_id, part, label or "
                            "segment)")
    parts.set_defaults(func=_parts)
    demo = add_command(sub, "demo", "the main job: two arms on a procedural chair with the "
                                    "shipped model")
    demo.add_argument("--out", type=Path, default=Path("cgdf-demo"),
                      help="directory for run.mcap and run.rrd")
    _sampling_arguments(demo, n_grasps=150)  # 300 grasps over the two regions
    demo.set_defaults(func=_demo)


def _sampling_arguments(p: argparse.ArgumentParser, n_grasps: int | None = None) -> None:
    d = defaults(SampleJob)
    p.add_argument("--model", type=Path, default=d["model"], help="checkpoint (model.pt)")
    p.add_argument("--n-grasps", type=int, default=n_grasps or d["n_grasps"],
                   help="grasps per region")
    p.add_argument("--guidance", default=d["guidance"], choices=("part", "naive"),
                   help="part-guided (max of both energies) or naive (region only, then filter)")
    p.add_argument("--threshold", type=float, default=None,
                   help="energy threshold δ (default: the checkpoint's calibrated value)")
    p.add_argument("--reject-collisions", action="store_true",
                   help="drop grasps the exact mesh says collide before assembling arm sets")
    p.add_argument("--rank", default=d["rank"].replace("_", "-"),
                   choices=[r.replace("_", "-") for r in RANKINGS],
                   help="rank arm sets by summed energy, by the force closure of their contacts "
                        "(needs a mesh; from every grasp, kept or not) or by the grasp evaluator "
                        "(the cloud alone)")
    p.add_argument("--evaluator", type=Path, default=None, metavar="CKPT",
                   help="grasp evaluator for --rank evaluator and --evaluator-guidance, and what "
                        "keeps a VCGS model's draws (default: the shipped evaluator_small.pt; "
                        "for a VCGS model VCGS's own, vcgs_evaluator_small.pt)")
    p.add_argument("--evaluator-guidance", type=float, default=d["evaluator_weight"],
                   metavar="LAMBDA", help="add LAMBDA x the evaluator's -log P(success) to the "
                                          "energy in the fit steps (0: off)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing outputs (the run log, its .h5, --rerun); else refused")
    p.add_argument("--marker-every", type=int, default=d["marker_every"],
                   help="log gripper markers every N steps (exact state is logged every step)")
    p.add_argument("--precision", default=d["precision"], choices=PRECISIONS,
                   help="the energy's arithmetic: auto (bf16 where the CPU has AMX or AVX-512 "
                        "BF16, or on a CUDA GPU with bf16; fp32 elsewhere), fp32, or bf16 "
                        "(allowed anywhere, with a warning where it is emulated and slow); the "
                        "run log records the one used")
    p.add_argument("--gradient", default=d["gradient"], choices=GRADIENTS,
                   help="how the energy is differentiated: by hand, block by block, the "
                        "steering branch only (direct), or autograd through the model (the "
                        "reference; the same values up to rounding, slower)")
    start_argument(p)
    schedule_arguments(p)
    reseed_arguments(p)
    seed_argument(p)
    progress_argument(p)


def _job(args: argparse.Namespace, out: Path, regions: RegionRequest, *, rerun: Path | None,
         spawn: bool, reject_collisions: bool) -> SampleJob:
    return SampleJob(out=out, model=args.model, n_grasps=args.n_grasps, guidance=args.guidance,
                     regions=regions, threshold=args.threshold,
                     reject_collisions=reject_collisions, rank=args.rank.replace("-", "_"),
                     evaluator=args.evaluator, evaluator_weight=args.evaluator_guidance,
                     schedule=schedule_from(args), reseed=reseed_from(args), start=args.start,
                     marker_every=args.marker_every, precision=args.precision,
                     gradient=args.gradient,
                     rerun=rerun, spawn=spawn, seed=args.seed, progress=not args.no_progress,
                     input_path=Path(args.input) if getattr(args, "input", None) else None,
                     overwrite=args.overwrite, scale=getattr(args, "scale", 1.0))


def _sample(args: argparse.Namespace) -> int:
    from cgdf.sampling.inputs import load_input
    from cgdf.sampling.job import run_job

    regions = RegionRequest(count=args.regions, size=args.region_size, file=args.region_file,
                            unconstrained=args.unconstrained,
                            names=tuple(args.region_names or ()))
    job = _job(args, Path(args.out), regions, rerun=args.rerun, spawn=args.spawn,
               reject_collisions=args.reject_collisions)
    inp = load_input(args.input, seed=args.seed)
    if args.scale != 1.0:
        inp = inp.scaled(args.scale)
    hint = inp.unit_hint()
    if hint:
        print(f"cgdf sample: warning: {hint}", file=sys.stderr)
    summary = run_job(job, inp)
    print_summary(job, summary, inp.has_mesh)
    print(f"next: cgdf-explore {job.out} --serve   (or --summary, --save RUN.rrd)")
    return 0


def _parts(args: argparse.Namespace) -> int:
    import numpy as np

    from cgdf.sampling.inputs import load_input
    from cgdf.sampling.part_names import LABELLED_INPUTS

    inp = load_input(args.input)
    if not inp.part_names:
        print(f"{inp.name}: no part labels ({LABELLED_INPUTS}); regions by --regions, "
              "--region-file or --unconstrained")
        return 0
    counts = np.bincount(inp.point_parts, minlength=len(inp.part_names))
    print(f"{inp.name}: {len(inp.part_names)} parts (cloud points of {len(inp.cloud)})")
    for name, n in zip(inp.part_names, counts):
        print(f"  {name:<12} {n:5d}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from cgdf.objects import make_procedural
    from cgdf.sampling.inputs import from_object
    from cgdf.sampling.job import run_job

    if not Path(args.model).is_file():
        raise FileNotFoundError(f"{args.model}: the demo's model is missing (docs/training.md "
                                "gives the command that trains it)")
    job = _job(args, args.out / "run.mcap", RegionRequest(count=2, size=100),
               rerun=args.out / "run.rrd", spawn=False, reject_collisions=True)
    chair = make_procedural("chair", 0)
    print(f"cgdf demo: {chair.name} ({len(chair.faces)} faces, parts "
          f"{', '.join(chair.part_names)}), two regions, {job.guidance}-guided, model {job.model}")
    summary = run_job(job, from_object(chair, seed=job.seed))
    print_summary(job, summary, True)
    print(f"next: cgdf-explore {job.out} --serve   (or --summary, --save RUN.rrd)")
    return 0


def print_summary(job: SampleJob, s: RunSummary, has_mesh: bool) -> None:
    """The closing lines of ``cgdf sample`` and ``cgdf demo``."""
    rule = s.kept_rule or f"e < {s.threshold:.3g}"
    print(f"{job.out}: {s.grasps} grasps in {s.steps} step{'s' * (s.steps != 1)}; kept ({rule}) "
          f"{s.kept:.1%}")
    if s.on_target is not None:
        per = ", ".join(f"{k} {v:.1%}" for k, v in s.on_target_per_region.items())
        print(f"  on target (center within 6 cm): {s.on_target:.1%} ({per}); "
              f"among kept {s.on_target_kept:.1%}")
    for name, best in (s.best_success_per_region or {}).items():
        if best < NO_GRASP_P:
            print(f"  {name}: the evaluator expects few or no grasps here to hold (best "
                  f"P(success) {best:.2f} < {NO_GRASP_P}); another region may serve better")
    if has_mesh:
        print(f"  collision-free {s.collision_free:.1%}; kept and collision-free "
              f"{s.kept_and_collision_free:.1%}"
              + (" (colliding grasps rejected)" if s.collisions_rejected else ""))
    else:
        print("  collision and force-closure metrics need a mesh (the input is a point cloud)")
    if s.sets:
        closed = ("" if s.sets_force_closed is None
                  else f"; {s.sets_force_closed:.0%} force-closed")
        if s.best_set_success is not None:
            closed += f"; the evaluator gives the best {s.best_set_success:.0%} success"
        print(f"  {s.sets} arm sets{closed}; best: grasps {s.best_set} "
              f"energy {s.best_set_energy:.2f}")
    else:
        print("  no valid arm set (no kept grasps that keep the grippers apart)")
    print(f"  grasps and sets: {job.samples_path}" + (f"; rerun: {job.rerun}" if job.rerun else ""))
