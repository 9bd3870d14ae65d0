"""The ``cgdf`` command line. Subcommands are added as their components land."""

from __future__ import annotations

import argparse
import os
import sys

import cgdf


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cgdf",
        description="Constrained dual-arm grasp generation with SE(3) grasp diffusion fields.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"cgdf {cgdf.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    geo = sub.add_parser(
        "geometry-demo",
        help="run the geometry core on a mesh: collision, contacts, dual-arm force closure",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    geo.add_argument("--mesh", help="mesh file (OBJ/STL/PLY/GLB); default: a built-in ring")
    geo.add_argument("--gripper", default="da2", help="gripper model (da2 or franka_long)")
    geo.add_argument("--n-poses", type=int, default=2000, help="candidate grasps to sample")
    geo.add_argument("--seed", type=int, default=0, help="random seed")
    geo.set_defaults(func=_geometry_demo)
    _add_dataset(sub)
    _add_train(sub)
    _add_sample(sub)
    _add_eval(sub)
    return parser


def _add_eval(sub) -> None:
    ev = sub.add_parser("eval", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                        help="the paper's metrics (TG, FC, GSR, SE) of a sampling run; "
                             "`cgdf eval table` runs the paper's whole protocol")
    ev.add_argument("run", help="run log (.mcap) or samples file (.h5) from `cgdf sample`")
    ev.add_argument("--metrics", default=None,
                    help="comma-separated: tg, fc, gsr, se (default: all the run supports)")
    ev.add_argument("--mu", type=float, default=0.4, help="friction coefficient of the FC test")
    _lift_arguments(ev)
    ev.add_argument("--trace", metavar="FILE.rrd",
                    help="also save a rerun trace of one lift episode (see --trace-pair)")
    ev.add_argument("--trace-pair", type=int, default=0, help="which sampled pair to trace")
    ev.add_argument("--json", action="store_true", help="print JSON")
    ev.set_defaults(func=_eval)


def _schedule_arguments(p) -> None:
    """The Langevin schedule's flags, shared by every command that samples."""
    p.add_argument("--steps", type=int, default=None, help="annealed Langevin steps (default 70)")
    p.add_argument("--fit-steps", type=int, default=None, help="noiseless final steps (default 50)")
    p.add_argument("--fit-step", type=float, default=None,
                   help="step size of the fit steps (default 1e-2; ~3e-4 for σ-scaled models)")
    p.add_argument("--noise-scale", type=float, nargs="+", default=None, metavar="SCALE",
                   help="noise of the annealed steps: one value for a constant (SE3DiF: 0.5), "
                        "or START END for a linear ramp (default 0.5 0.2)")


def _lift_arguments(p) -> None:
    from cgdf.sim.scene import LiftSettings

    d = LiftSettings()
    g = p.add_argument_group("GSR simulation (MuJoCo)")
    g.add_argument("--sim-gripper", default=d.gripper, help="simulated gripper (franka_long, da2)")
    g.add_argument("--sim-friction", type=float, default=d.friction,
                   help="friction of object and fingers")
    g.add_argument("--sim-density", type=float, default=d.density, help="object density (kg/m³)")
    g.add_argument("--sim-force", type=float, default=d.finger_force,
                   help="closing force per finger (N)")
    g.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="parallel simulation processes")


def _lift_settings(args: argparse.Namespace):
    from cgdf.sim.scene import LiftSettings

    return LiftSettings(gripper=args.sim_gripper, friction=args.sim_friction,
                        density=args.sim_density, finger_force=args.sim_force)


def _eval(args: argparse.Namespace) -> int:
    import json

    from cgdf.eval.run_eval import default_metrics, evaluate, format_report, load_run_grasps

    run = load_run_grasps(args.run)
    metrics = (tuple(m.strip() for m in args.metrics.split(",") if m.strip()) if args.metrics
               else default_metrics(run))
    lift = _lift_settings(args)
    result = evaluate(run, metrics, mu=args.mu, lift=lift, workers=args.workers,
                      progress=not args.json)
    if args.trace:
        from cgdf.eval.run_eval import trace_pair

        held, _ = trace_pair(run, args.trace_pair, args.trace, lift)
        result["trace"] = {"file": args.trace, "pair": args.trace_pair, "held": held}
    print(json.dumps(result, indent=1) if args.json else format_report(args.run, result))
    if args.trace and not args.json:
        print(f"  lift trace of pair {args.trace_pair} ({'held' if held else 'dropped'}): "
              f"rerun {args.trace}")
    return 0


def _add_sample(sub) -> None:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    sample = sub.add_parser("sample", formatter_class=fmt,
                            help="sample grasps on target regions, logging every step to MCAP")
    sample.add_argument("input", metavar="MESH",
                        help="mesh (OBJ/STL/PLY/GLB), grasp file (.h5) or point cloud (.npy/.ply)")
    _sampling_arguments(sample, model_required=True)
    sample.add_argument("--out", required=True, help="run log (.mcap); grasps go beside it (.h5)")
    where = sample.add_mutually_exclusive_group()
    where.add_argument("--regions", type=int, default=2, metavar="K",
                       help="K random regions (farthest-point seeds, k nearest points)")
    where.add_argument("--region-file", help="regions as JSON: {\"regions\": [...]}")
    where.add_argument("--unconstrained", action="store_true", help="no regions: the whole object")
    sample.add_argument("--region-size", type=int, default=100,
                        help="points per random region (of the 1000-point cloud)")
    sample.add_argument("--rerun", metavar="FILE.rrd", help="also save a rerun recording")
    sample.add_argument("--spawn", action="store_true", help="also stream to a rerun viewer")
    sample.set_defaults(func=_sample)
    demo = sub.add_parser("demo", formatter_class=fmt,
                          help="the main job: two arms on a procedural chair with the shipped model")
    _sampling_arguments(demo, model_required=False)
    demo.add_argument("--out", default="cgdf-demo", help="directory for run.mcap and run.rrd")
    demo.set_defaults(func=_demo, n_grasps=150)  # 300 grasps over the two regions


def _sampling_arguments(p, *, model_required: bool) -> None:
    from cgdf.sampling.models import DEFAULT_MODEL

    p.add_argument("--model", required=model_required, default=None if model_required else
                   str(DEFAULT_MODEL), help="checkpoint (model.pt)")
    p.add_argument("--n-grasps", type=int, default=300, help="grasps per region")
    p.add_argument("--guidance", default="part", choices=("part", "naive"),
                   help="part-guided (max of both energies) or naive (region only, then filter)")
    p.add_argument("--threshold", type=float, default=None,
                   help="energy threshold delta (default: the checkpoint's calibrated value)")
    p.add_argument("--reject-collisions", action="store_true",
                   help="drop grasps the exact mesh says collide before assembling arm sets")
    p.add_argument("--rank", default="energy", choices=("energy", "force-closure"),
                   help="rank arm sets by summed energy or by force closure of their contacts")
    p.add_argument("--marker-every", type=int, default=1,
                   help="log gripper markers every N steps (exact state is logged every step)")
    _schedule_arguments(p)
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sample(args: argparse.Namespace) -> int:
    from cgdf.sampling.cli_run import run_from_args

    return run_from_args(args)


def _demo(args: argparse.Namespace) -> int:
    from cgdf.sampling.cli_run import demo_from_args

    return demo_from_args(args)


def _add_train(sub) -> None:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    train = sub.add_parser("train", formatter_class=fmt,
                           help="train a grasp energy model by SE(3) denoising score matching")
    train.add_argument("--data", required=True, help="dataset directory (from `cgdf dataset make`)")
    train.add_argument("--out", required=True,
                       help="run directory: model.pt and last.pt are rewritten at every "
                            "checkpoint, so a run is done when the command exits (its last "
                            "line names model.pt's step), not when model.pt appears")
    train.add_argument("--arch", default=None, choices=("cgdf", "se3diff"),
                       help="tri-plane features (cgdf, the default) or one global latent "
                            "(se3diff baseline)")
    train.add_argument("--config", default=None, choices=("small", "paper"),
                       help="model size: small (CPU, the default) or paper (the peers' sizes, "
                            "for a GPU)")
    train.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    train.add_argument("--init", metavar="CKPT",
                       help="start from this checkpoint's weights and model config (a fresh "
                            "optimiser and schedule: fine-tuning); not with --arch, --config "
                            "or --energy-scaling; --resume continues from OUT/last.pt instead")
    train.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1, ...)")
    train.add_argument("--steps", type=int, default=None, help="total optimiser steps")
    train.add_argument("--max-minutes", type=float, default=0.0,
                       help="stop with a checkpoint after this wall time (0: no limit)")
    train.add_argument("--lr", type=float, default=None, help="peak learning rate")
    train.add_argument("--batch-objects", type=int, default=None, help="objects per step")
    train.add_argument("--grasps-per-object", type=int, default=None, help="grasps per object")
    train.add_argument("--sdf-weight", type=float, default=None,
                       help="weight of the auxiliary SDF loss (default 1.0)")
    train.add_argument("--negative-weight", type=float, default=None,
                       help="weight of the hard-negative energy contrast (default 0.2; 0: off)")
    train.add_argument("--negatives", type=int, default=None,
                       help="hard negatives per object and step (default 16)")
    train.add_argument("--mined-negatives", type=int, default=None,
                       help="of each object's hard negatives, how many are the model's own "
                            "failed samples; the rest stay geometric near misses (default 0: "
                            "off)")
    train.add_argument("--mine-every", type=int, default=None,
                       help="steps between mining rounds (default 4)")
    train.add_argument("--mined-colliding", type=float, default=None,
                       help="share of the mined negatives drawn from failures that collide "
                            "(default 0: like any failure)")
    train.add_argument("--mined-guided", type=float, default=None,
                       help="share of each mining round's samples drawn part-guided onto a "
                            "random region (default 0: all unconstrained)")
    train.add_argument("--mine-noise-scale", type=float, default=None,
                       help="constant noise of the mining sampler's annealed steps (default 0.5, "
                            "the recipes'; sampling defaults to a ramp from 0.5 to 0.2)")
    train.add_argument("--random-negatives", type=int, default=None,
                       help="of each object's hard negatives, how many are random poses around "
                            "the cloud (default 0)")
    train.add_argument("--energy-scaling", default=None, choices=("none", "sigma"),
                       help="raw energy (default, SE3DiF) or divided by σ(k)")
    train.add_argument("--noise-draw", default=None, choices=("uniform_k", "log_sigma"),
                       help="diffusion times: k uniform (default, SE3DiF) or log σ uniform")
    train.add_argument("--score-weighting", default=None, choices=("none", "sigma"),
                       help="score loss |∇E − z/σ| (default, SE3DiF) or |σ∇E − z|")
    train.add_argument("--seed", type=int, default=None, help="random seed")
    train.add_argument("--rerun", metavar="FILE.rrd", help="also log the loss curves to rerun")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(func=_train)
    quality = sub.add_parser("model-quality", formatter_class=fmt,
                             help="sample grasps on a dataset split and check them on the meshes")
    quality.add_argument("model", help="checkpoint (model.pt)")
    quality.add_argument("--data", required=True, help="dataset directory")
    quality.add_argument("--split", default="test", help="train, val, test or test_category")
    quality.add_argument("--n-grasps", type=int, default=300, help="grasps sampled per object")
    quality.add_argument("--max-objects", type=int, default=None, help="first N objects only")
    quality.add_argument("--seed", type=int, default=0, help="random seed")
    _schedule_arguments(quality)
    quality.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    quality.set_defaults(func=_model_quality)


def _train(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace

    from cgdf.model import preset
    from cgdf.train import TrainConfig, Trainer

    overrides = {k: v for k, v in {
        "steps": args.steps, "lr": args.lr, "batch_objects": args.batch_objects,
        "grasps_per_object": args.grasps_per_object, "seed": args.seed,
        "sdf_weight": args.sdf_weight, "negative_weight": args.negative_weight,
        "noise_draw": args.noise_draw, "score_weighting": args.score_weighting,
        "negatives_per_object": args.negatives, "mined_negatives": args.mined_negatives,
        "mine_every": args.mine_every, "mined_colliding": args.mined_colliding,
        "mined_guided": args.mined_guided, "random_negatives": args.random_negatives,
        "mine_noise_scale": args.mine_noise_scale,
    }.items() if v is not None}
    config = replace(TrainConfig(), max_minutes=args.max_minutes, **overrides)
    model_flags = [f"--{n.replace('_', '-')}" for n in ("arch", "config", "energy_scaling")
                   if getattr(args, n) is not None]
    if args.init and model_flags:
        raise ValueError(f"--init takes the model config from {args.init}; drop "
                         f"{', '.join(model_flags)}")
    model_config = preset(args.config or "small", args.arch or "cgdf")
    if args.energy_scaling is not None:
        model_config = replace(model_config, energy_scaling=args.energy_scaling)
    trainer = Trainer(args.data, args.out, model_config, config,
                      device=args.device, resume=args.resume, init=args.init, rerun=args.rerun)
    result = trainer.run(progress=not args.no_progress)
    print(json.dumps(result))
    print(f"{args.out}/model.pt: step {result['step']}; next: "
          f"cgdf model-quality {args.out}/model.pt --data {args.data}")
    return 0


def _model_quality(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from cgdf.checkpoint import load_model
    from cgdf.eval.model_quality import evaluate_split
    from cgdf.sampling.cli_run import schedule_from_args

    model, _ = load_model(args.model)
    schedule = schedule_from_args(args)
    result = evaluate_split(model, args.data, args.split, n_grasps=args.n_grasps,
                            max_objects=args.max_objects, seed=args.seed, schedule=schedule,
                            progress=True)
    summary = result.summary()
    print(f"{args.split}: {summary['objects']} objects; success {summary['success']:.1%} "
          f"(lower-energy half {summary['success_low_energy']:.1%}), colliding "
          f"{summary['colliding']:.1%}, coverage {summary['coverage']:.1%}, energy AUC "
          f"{summary['auc']:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(result.to_dict(), indent=1))
    return 0


def _add_dataset(sub) -> None:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    dataset = sub.add_parser("dataset", help="generate and inspect DA²-style grasp datasets")
    dsub = dataset.add_subparsers(dest="dataset_command", metavar="COMMAND", required=True)
    make = dsub.add_parser("make", formatter_class=fmt,
                           help="label procedural objects and mesh files into one h5 per object")
    make.add_argument("--out", required=True, help="output directory (resumable)")
    make.add_argument("--procedural", type=int, default=0, help="procedural objects to generate")
    make.add_argument("--meshes", action="append", default=[], metavar="GLOB",
                      help="mesh files to label (OBJ/STL/PLY/GLB); repeatable")
    make.add_argument("--pybullet", type=int, default=None, metavar="N",
                      help="also label the pybullet_data corpus: curated meshes + N random_urdfs")
    make.add_argument("--scale-rule", default="da2", choices=("da2", "fit", "none"),
                      help="mesh-file scaling: da2 (rescale if over 1 unit), fit (always into "
                           "0.6-1.0 m), none")
    make.add_argument("--pairs", type=int, default=2000, help="dual-arm pairs per object")
    make.add_argument("--holdout", default="guitar",
                      help="comma-separated categories held out as the test_category split")
    make.add_argument("--workers", type=int, default=1, help="worker processes")
    make.add_argument("--shard", default="0/1", metavar="I/N",
                      help="label only objects I, I+N, I+2N, ... (one command per machine)")
    make.add_argument("--seed", type=int, default=0, help="random seed")
    make.add_argument("--no-progress", action="store_true", help="no progress bar")
    make.set_defaults(func=_dataset_make)
    split = dsub.add_parser("split", formatter_class=fmt,
                            help="rewrite split.json over every finished file (after shards)")
    split.add_argument("dir", help="dataset directory")
    split.add_argument("--holdout", default="guitar", help="comma-separated held-out categories")
    split.add_argument("--seed", type=int, default=0, help="random seed")
    split.set_defaults(func=_dataset_split)
    info = dsub.add_parser("info", formatter_class=fmt, help="counts and quality histograms of a file")
    info.add_argument("file", help="grasp file (.h5), ours or DA²'s")
    info.add_argument("--mesh-dir", help="where a DA² file's mesh lives")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=_dataset_info)


def _dataset_make(args: argparse.Namespace) -> int:
    import glob

    from cgdf.data.labelling import LabelConfig
    from cgdf.data.make import make_dataset, object_specs, shard

    if args.procedural < 0 or args.workers < 1 or args.pairs < 1:
        raise ValueError("--procedural must be >= 0, --workers and --pairs >= 1")
    meshes = []
    for pattern in args.meshes:
        found = sorted(glob.glob(pattern, recursive=True))
        if not found:
            raise FileNotFoundError(f"--meshes {pattern!r} matches no file")
        meshes += found
    if args.pybullet is not None:
        from cgdf.objects.external import pybullet_corpus

        meshes += [str(p) for p in pybullet_corpus(args.pybullet)]
    specs = object_specs(args.procedural, meshes, args.seed, args.scale_rule)
    if not specs:
        raise ValueError("nothing to do: give --procedural N, --meshes GLOB or --pybullet N")
    index, _, count = args.shard.partition("/")
    if not (index.isdigit() and count.isdigit()):
        raise ValueError(f"--shard: expected I/N, got {args.shard!r}")
    specs = shard(specs, int(index), int(count))
    holdout = tuple(c for c in args.holdout.split(",") if c)
    results = make_dataset(args.out, specs, workers=args.workers,
                           config=LabelConfig(target_pairs=args.pairs), holdout=holdout,
                           seed=args.seed, progress=not args.no_progress)
    _print_make_summary(args.out, results)
    return 0


def _print_make_summary(out: str, results) -> None:
    done = [r for r in results if r.status == "done"]
    skipped = sum(r.status == "skipped" for r in results)
    rejected = [r for r in results if r.status == "rejected"]
    seconds = sum(r.seconds for r in done)
    print(f"{out}: {len(done)} labelled, {skipped} already done, {len(rejected)} rejected; "
          f"{sum(r.pairs for r in done)} pairs in {seconds:.1f} s of labelling")
    for r in rejected[:10]:
        print(f"  rejected {r.name}: {r.reason}")
    if len(rejected) > 10:
        print(f"  ... {len(rejected) - 10} more in {out}/rejected.jsonl")


def _dataset_split(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cgdf.data.make import write_split

    root = Path(args.dir)
    if not (root / "grasps").is_dir():
        raise FileNotFoundError(f"{root}: not a dataset directory (no grasps/)")
    doc = write_split(root, holdout=tuple(c for c in args.holdout.split(",") if c), seed=args.seed)
    counts = ", ".join(f"{k} {len(v)}" for k, v in doc.items() if isinstance(v, list)
                       and k != "holdout_categories")
    print(f"{root / 'split.json'}: {counts}")
    return 0


def _dataset_info(args: argparse.Namespace) -> int:
    import json

    from cgdf.data.grasp_file import read_grasp_file
    from cgdf.data.info import format_summary, summarize

    summary = summarize(read_grasp_file(args.file, args.mesh_dir))
    print(json.dumps(summary, indent=1) if args.json else format_summary(summary))
    return 0


def _geometry_demo(args: argparse.Namespace) -> int:
    from cgdf import geometry_demo, kin

    if args.n_poses <= 0:
        raise ValueError(f"--n-poses must be positive, got {args.n_poses}")
    if args.mesh:
        import trimesh

        loaded = trimesh.load(args.mesh, force="mesh")
        mesh = kin.Mesh.from_trimesh(loaded)
        label = args.mesh
    else:
        mesh = geometry_demo.default_mesh()
        label = "built-in ring"
    print(f"mesh: {label}: {mesh.n_faces} faces, watertight={mesh.is_watertight}, "
          f"dropped {mesh.dropped_faces} degenerate faces")
    r = geometry_demo.run(mesh, gripper_name=args.gripper, n_poses=args.n_poses, seed=args.seed)
    print(f"{r.n_poses} candidate grasps ({args.gripper}): {r.collision_free} collision-free, "
          f"{r.contacts_ok} with two jaw contacts")
    print(f"{r.pairs} random dual-arm pairs of usable grasps: DA² estimator accepts "
          f"{r.da2_accepted}, friction-cone force closure (mu=0.4) holds for {r.friction_closed}")
    print("time: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in r.seconds.items()))
    return 0


def table_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = argparse.ArgumentParser(prog="cgdf eval table", formatter_class=fmt,
                                description="the paper's protocol (Tables I and II) on held-out "
                                            "splits: unconstrained and constrained sampling, "
                                            "TG, FC, GSR, SE and CD per model, resumable")
    p.add_argument("--models", nargs="+", required=True, metavar="CKPT", help="checkpoints")
    p.add_argument("--data", required=True, help="dataset directory (from `cgdf dataset make`)")
    p.add_argument("--split", action="append", dest="splits", metavar="SPLIT",
                   help="split to evaluate; repeatable (default: test and test_category)")
    p.add_argument("--out", default="eval-table", help="directory for results (resumable)")
    p.add_argument("--n-grasps", type=int, default=100, help="grasps per region")
    p.add_argument("--max-objects", type=int, default=None, help="first N objects per split")
    _schedule_arguments(p)
    p.add_argument("--mu", type=float, default=0.4, help="friction coefficient of the FC test")
    _lift_arguments(p)
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _table(argv: list[str]) -> int:
    from cgdf.eval.table import TableConfig, run_table
    from cgdf.sampling.cli_run import schedule_from_args

    args = table_parser().parse_args(argv)
    schedule = schedule_from_args(args)
    if args.n_grasps < 1:
        raise ValueError("--n-grasps must be >= 1")
    config = TableConfig(n_grasps=args.n_grasps, schedule=schedule, mu=args.mu,
                         lift=_lift_settings(args), workers=args.workers, seed=args.seed)
    table = run_table(args.models, args.data, args.out,
                      splits=tuple(args.splits or ("test", "test_category")), config=config,
                      max_objects=args.max_objects, progress=not args.no_progress)
    print(table.markdown())
    print(f"{args.out}/table.md, table.json, distributions.png")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:2] == ["eval", "table"]:
        try:
            return _table(argv[2:])
        except (ValueError, FileNotFoundError) as exc:
            print(f"cgdf eval table: error: {exc}", file=sys.stderr)
            return 2
    parser = make_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:  # includes our region/checkpoint errors
        command = " ".join(filter(None, [args.command, getattr(args, "dataset_command", None)]))
        print(f"cgdf {command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
