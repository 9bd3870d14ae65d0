"""Sampling benchmarks: 300 part-guided grasps on a procedural chair with the shipped small model,
with and without the full per-step log, with the grasp evaluator guiding the fit steps and
ranking the arm sets, the VCGS baseline's sampler (four draws per kept grasp, kept and ranked by
VCGS's own evaluator) on the same regions, and the same workload on the paper-size architecture
(random weights, our code) as the reference.

Run by hand (never part of the tests): ``python bench/bench_sample.py [--model CKPT] [--no-paper]``.
Goals on the 2-core machine: <= 15 s for 300 grasps with logging, logging overhead <= 10 %.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from cgdf.model.checkpoint import load_model
from cgdf.model import GraspEnergyModel, preset
from cgdf.objects import make_procedural
from cgdf.runlog.mcap_log import McapRunLog
from cgdf.sampling.inputs import from_object
from cgdf.checkpoints import DEFAULT_EVALUATOR, DEFAULT_MODEL, VCGS_EVALUATOR, VCGS_MODEL
from cgdf.evaluator import load_evaluator
from cgdf.model.vcgs import load_vcgs
from cgdf.sampling.vcgs_run import run_vcgs
from cgdf.sampling.regions import random_regions
from cgdf.sampling.run import run
from cgdf.sampling.sampler import SamplerConfig


def timed(model, inp, regions, n, log_path: Path | None, evaluator=None,
          weight: float = 0.0) -> tuple[float, int]:
    sink = McapRunLog(log_path, overwrite=True) if log_path else None
    t = time.perf_counter()
    config = SamplerConfig(n_grasps=n, guidance="part", evaluator_weight=weight)
    run(model, inp.cloud, regions, config, threshold=0.0, sink=sink, mesh=inp.mesh(),
        mesh_arrays=(inp.vertices, inp.faces) if log_path else None, evaluator=evaluator,
        rank_by="evaluator" if evaluator is not None else "energy")
    if sink is not None:
        sink.close()
    seconds = time.perf_counter() - t
    return seconds, (log_path.stat().st_size if log_path else 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL))
    parser.add_argument("--n-grasps", type=int, default=300, help="grasps in all (two regions)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved runs per variant")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    parser.add_argument("--vcgs", default=str(VCGS_MODEL), help="VCGS checkpoint")
    parser.add_argument("--vcgs-evaluator", default=str(VCGS_EVALUATOR),
                        help="the evaluator that keeps VCGS's draws")
    parser.add_argument("--evaluator-guidance", type=float, default=1.0,
                        help="λ of the evaluator variant")
    parser.add_argument("--no-paper", action="store_true",
                        help="skip the paper-size reference (about 6 minutes)")
    args, _ = parser.parse_known_args()  # tools/dev.sh bench passes one set of flags to all
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    model, _ = load_model(args.model)
    inp = from_object(make_procedural("chair", 0))
    regions = random_regions(inp.cloud, 2, 100, np.random.default_rng(0))
    per_region = args.n_grasps // 2
    with tempfile.TemporaryDirectory() as tmp:
        timed(model, inp, regions, 8, None)  # warm-up
        evaluator, _ = load_evaluator(args.evaluator)
        log = Path(tmp) / "run.mcap"
        # Interleaved repeats, medians: single runs on this machine vary by up to 20 %.
        runs = [(timed(model, inp, regions, per_region, None)[0],
                 timed(model, inp, regions, per_region, log),
                 timed(model, inp, regions, per_region, log, evaluator,
                       args.evaluator_guidance)[0])
                for _ in range(args.repeats)]
        bare = float(np.median([b for b, _, _ in runs]))
        logged = float(np.median([t for _, (t, _), _ in runs]))
        judged = float(np.median([t for _, _, t in runs]))
        size = runs[-1][1][1]
        print(f"1. {args.n_grasps} part-guided grasps, 2 regions, 120 steps x 2 updates "
              f"(small model, {Path(args.model).name}; median of {args.repeats})")
        print(f"  without log {bare:6.2f} s   with MCAP log {logged:6.2f} s "
              f"({size / 2**20:.1f} MB)   "
              f"overhead {100 * (logged / bare - 1):+5.1f} %   goal 15 s -> {15 / logged:.1f}x")
        print(f"  with the log, evaluator guidance (λ {args.evaluator_guidance}) and ranking "
              f"{judged:6.2f} s   {judged / logged:.2f}x the logged run   "
              f"goal 15 s -> {15 / judged:.1f}x")
        vcgs, _ = load_vcgs(args.vcgs)
        vcgs_evaluator, _ = load_evaluator(args.vcgs_evaluator)
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            run_vcgs(vcgs, inp.cloud, regions, n_grasps=per_region, evaluator=vcgs_evaluator,
                     mesh=inp.mesh())
            times.append(time.perf_counter() - t)
        v = float(np.median(times))
        print(f"  VCGS ({Path(args.vcgs).name}, 4 draws per grasp, evaluator ranking) "
              f"{v:6.2f} s   CGDF logged / VCGS {logged / v:5.1f}x")
        if args.no_paper:
            return
        torch.manual_seed(0)
        paper = GraspEnergyModel.from_config(preset("paper")).eval()
        reference, _ = timed(paper, inp, regions, per_region, None)
        print("2. the same workload on the paper-size architecture (random weights)")
        print(f"  paper {reference:6.2f} s   small {bare:6.2f} s   ratio {reference / bare:5.1f}x")


if __name__ == "__main__":
    main()
