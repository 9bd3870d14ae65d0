"""``cgdf eval RUN`` (the paper's metrics of one run; ``cgdf eval A B ...``: several runs in one
comparison table, see :mod:`cgdf.eval.compare`) and ``cgdf eval table`` (the paper's protocol)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cgdf import kin
from cgdf.cli.options import (add_command, defaults, lift_arguments, lift_from,
                              progress_argument, reseed_arguments, reseed_from,
                              schedule_arguments, schedule_from, seed_argument, start_argument,
                              subcommands)
from cgdf.eval.table import TableConfig
from cgdf.sampling.job import GRADIENTS
from cgdf.outputs import check_outputs, require_suffix


def register(sub) -> None:
    ev = add_command(sub, "eval", "the paper's metrics (TG, FC, GSR, SE) of a sampling run "
                                  "(or of several, side by side); "
                                  "`cgdf eval table` runs the paper's whole protocol")
    evsub = subcommands(ev, "eval_command", default="run")
    run = add_command(evsub, "run", "the metrics of one run (the default: `cgdf eval RUN.mcap`), "
                                    "or of several side by side (`cgdf eval A.mcap B.mcap`): one "
                                    "row per run, named by the settings in which the runs differ")
    run.add_argument("runs", nargs="+", metavar="RUN",
                     help="run log (.mcap) or samples file (.h5) from `cgdf sample`; several: "
                          "one comparison table, where a metric a run cannot support is -")
    run.add_argument("--metrics", default=None,
                     help="comma-separated: tg, fc, gsr, se (default: all the run supports; "
                          "with several runs, those a run cannot support are -)")
    _mu_argument(run)
    lift_arguments(run)
    run.add_argument("--trace", metavar="FILE.rrd",
                     help="also save a rerun trace of one lift episode (see --trace-pair)")
    run.add_argument("--trace-pair", type=int, default=0,
                     help="which sampled arm set (pair) to trace")
    run.add_argument("--overwrite", action="store_true", help="replace an existing --trace file")
    run.add_argument("--json", action="store_true",
                     help="print JSON; several runs: {\"metrics\", \"differing\": {setting: "
                          "[value per run]}, \"runs\": [{\"file\", \"label\", \"settings\", "
                          "\"metrics\"}]}")
    run.set_defaults(func=_eval_run)
    failures = add_command(evsub, "failures", "why a part-guided run's grasps fail (off target, "
                                              "floating, colliding, no contact, slipping) and "
                                              "the step at which each failure set in")
    failures.add_argument("runs", nargs="+", metavar="RUN.mcap",
                          help="constrained run logs with a mesh (from `cgdf sample`)")
    failures.add_argument("--json", action="store_true", help="print JSON")
    failures.set_defaults(func=_eval_failures)
    d = defaults(TableConfig)
    table = add_command(evsub, "table", "the paper's protocol (Tables I and II) on held-out "
                                        "splits: unconstrained and constrained sampling, TG, FC, "
                                        "GSR, SE and CD per model, resumable")
    table.add_argument("--models", nargs="+", required=True, metavar="CKPT", help="checkpoints")
    table.add_argument("--data", required=True, help="dataset directory (from `cgdf dataset make`)")
    table.add_argument("--split", action="append", dest="splits", metavar="SPLIT",
                       help="split to evaluate; repeatable (default: test and test_category)")
    table.add_argument("--out", default="eval-table", help="directory for results (resumable)")
    table.add_argument("--n-grasps", type=int, default=d["n_grasps"], help="grasps per region")
    table.add_argument("--max-objects", type=int, default=None, help="first N objects per split")
    table.add_argument("--arms", type=int, default=d["regions"],
                       help="target regions (arms) per object; FC and GSR score K-arm sets")
    table.add_argument("--evaluator", type=Path, default=None, metavar="CKPT",
                       help="grasp evaluator of the CGDF and SE3Diff models' pipeline rows "
                            "(default: the shipped evaluator_small.pt)")
    table.add_argument("--vcgs-evaluator", type=Path, default=None, metavar="CKPT",
                       help="grasp evaluator that keeps and ranks the VCGS models' draws "
                            "(default: VCGS's own, the shipped vcgs_evaluator_small.pt)")
    table.add_argument("--no-evaluator", action="store_true",
                       help="no evaluator for the CGDF and SE3Diff models: leave out their "
                            "evaluator pipeline row (a VCGS model keeps its own)")
    table.add_argument("--evaluator-guidance", type=float, default=d["evaluator_weight"],
                       metavar="LAMBDA",
                       help="guide the constrained runs' fit steps by the evaluator (0: off)")
    table.add_argument("--gradient", default=d["gradient"], choices=GRADIENTS,
                       help="how the sampler differentiates the energy: by hand in blocks "
                            "(direct) or by autograd (the reference)")
    start_argument(table)
    schedule_arguments(table)
    reseed_arguments(table)
    _mu_argument(table)
    lift_arguments(table)
    seed_argument(table)
    progress_argument(table)
    table.set_defaults(func=_eval_table)


def _mu_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mu", type=float, default=kin.FRICTION_MU,
                   help="friction coefficient of the FC test")


def _metric_names(text: str | None) -> tuple[str, ...] | None:
    return tuple(m.strip() for m in text.split(",") if m.strip()) if text else None


def _eval_run(args: argparse.Namespace) -> int:
    from cgdf.eval.run_eval import default_metrics, evaluate, format_report, load_run_grasps

    if len(args.runs) > 1:
        return _eval_compare(args)
    path = args.runs[0]
    require_suffix("--trace", args.trace, ".rrd")
    check_outputs({"--trace": args.trace}, {"the run": path}, overwrite=args.overwrite)
    run = load_run_grasps(path)
    metrics = _metric_names(args.metrics)
    if metrics is None:
        metrics = default_metrics(run)
    lift = lift_from(args)
    result = evaluate(run, metrics, mu=args.mu, lift=lift, workers=args.workers,
                      progress=not args.json)
    if args.trace:
        from cgdf.eval.run_eval import trace_pair

        held, _ = trace_pair(run, args.trace_pair, args.trace, lift)
        result["trace"] = {"file": args.trace, "pair": args.trace_pair, "held": held}
    print(json.dumps(result, indent=1) if args.json else format_report(path, result))
    if args.trace and not args.json:
        print(f"  lift trace of pair {args.trace_pair} ({'held' if held else 'dropped'}): "
              f"rerun {args.trace}")
    return 0


def _eval_compare(args: argparse.Namespace) -> int:
    from cgdf.eval.compare import compare_runs, format_comparison

    if args.trace:
        raise ValueError(f"--trace saves a lift episode of one run; {len(args.runs)} runs were "
                         "given (trace them one at a time)")
    comparison = compare_runs(args.runs, _metric_names(args.metrics), mu=args.mu,
                              lift=lift_from(args), workers=args.workers, progress=not args.json)
    print(json.dumps(comparison, indent=1) if args.json else format_comparison(comparison))
    return 0


def _eval_failures(args: argparse.Namespace) -> int:
    from cgdf.eval.failures import failure_table, format_failure_table

    table = failure_table(args.runs)
    print(json.dumps(table, indent=1) if args.json else format_failure_table(table))
    return 0


def _eval_table(args: argparse.Namespace) -> int:
    from cgdf.eval.table import run_table

    if args.n_grasps < 1:
        raise ValueError("--n-grasps must be >= 1")
    if args.arms < 2:
        raise ValueError(f"--arms must be >= 2 (arm sets), got {args.arms}")
    config = TableConfig(n_grasps=args.n_grasps, schedule=schedule_from(args), start=args.start,
                         mu=args.mu, regions=args.arms, evaluator_weight=args.evaluator_guidance,
                         reseed=reseed_from(args), gradient=args.gradient,
                         lift=lift_from(args), workers=args.workers, seed=args.seed)
    if args.no_evaluator and args.evaluator is not None:
        raise ValueError("--evaluator and --no-evaluator: choose one")
    if args.no_evaluator and config.reseeding.needs_evaluator:
        raise ValueError("--no-evaluator: re-seeding (--reseed, on by default) ranks by the "
                         "evaluator; add --reseed none, or --reseed-by energy")
    from cgdf.checkpoints import DEFAULT_EVALUATOR, VCGS_EVALUATOR

    evaluator = None if args.no_evaluator else args.evaluator or DEFAULT_EVALUATOR
    table = run_table(args.models, args.data, args.out,
                      splits=tuple(args.splits or ("test", "test_category")), config=config,
                      max_objects=args.max_objects, progress=not args.no_progress,
                      evaluator=evaluator, vcgs_evaluator=args.vcgs_evaluator or VCGS_EVALUATOR)
    print(table.markdown())
    print(f"{Path(args.out)}/table.md, table.json, distributions.png")
    return 0
