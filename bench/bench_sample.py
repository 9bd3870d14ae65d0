"""Sampling benchmarks: 300 part-guided grasps on a procedural chair with the shipped small model,
with and without the full per-step log, re-seeded by the grasp evaluator (``cgdf sample``'s
defaults), with the evaluator guiding the fit steps and ranking the arm sets, the energy's
gradient by hand (the default) against autograd (the reference), the VCGS baseline's sampler
(four draws per kept grasp, kept and ranked by VCGS's own evaluator) on the same regions, and
the same workload on the paper-size architecture (random weights, our code) as the reference.

``--profile`` breaks one logged run down by stage (energy and gradient, the log, the rest) and
the energy's arithmetic by operator class; ``--evaluator-calls`` times one call of evaluator
guidance against the reference choice of its local points; ``--calls`` times single
evaluations at a run's poses (autograd, by hand with several block sizes, two threads);
``--compare-precision`` times fp32 against forced bf16 side by side; ``--precision`` sets the
precision of every CGDF run.

Every variant is run interleaved with the others (``--repeats`` rounds) and reported as the
median wall time and the median CPU time of this process: on a machine shared with other jobs
the wall time moves by tens of percent, the CPU time much less.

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
from cgdf.precision import PRECISIONS, detect, resolve
from cgdf.model import GraspEnergyModel, preset
from cgdf.objects import make_procedural
from cgdf.runlog.mcap_log import McapRunLog
from cgdf.sampling.inputs import from_object
from cgdf.checkpoints import DEFAULT_EVALUATOR, DEFAULT_MODEL, VCGS_EVALUATOR, VCGS_MODEL
from cgdf.evaluator import load_evaluator
from cgdf.model.vcgs import load_vcgs
from cgdf.sampling.vcgs_run import run_vcgs
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import Reseeding
from cgdf.sampling.run import run
from cgdf.sampling.sampler import SamplerConfig


def timed(model, inp, regions, n, log_path: Path | None, evaluator=None, weight: float = 0.0,
          rank_by: str | None = None, **config) -> tuple[float, float, int]:
    """Wall seconds, CPU seconds of this process and the log's size of one run (arm sets
    ranked by the evaluator when there is one, unless ``rank_by`` says otherwise)."""
    sink = McapRunLog(log_path, overwrite=True) if log_path else None
    t, cpu = time.perf_counter(), time.process_time()
    config = SamplerConfig(n_grasps=n, guidance="part", evaluator_weight=weight, **config)
    run(model, inp.cloud, regions, config, threshold=0.0, sink=sink, mesh=inp.mesh(),
        mesh_arrays=(inp.vertices, inp.faces) if log_path else None, evaluator=evaluator,
        rank_by=rank_by or ("evaluator" if evaluator is not None else "energy"))
    if sink is not None:
        sink.close()
    seconds, cpu = time.perf_counter() - t, time.process_time() - cpu
    return seconds, cpu, (log_path.stat().st_size if log_path else 0)


def interleaved(variants: dict, repeats: int) -> dict:
    """``{name: (median wall s, median CPU s, last log size)}`` of the variants (callables
    returning :func:`timed`'s triple), run in turn ``repeats`` times."""
    runs = {name: [] for name in variants}
    for _ in range(repeats):
        for name, f in variants.items():
            runs[name].append(f())
    return {name: (float(np.median([w for w, _, _ in r])), float(np.median([c for _, c, _ in r])),
                   r[-1][2]) for name, r in runs.items()}


def frame_by_frame_selection(self, cloud, rot, trans, k):
    """The reference for the evaluator's choice of local points: every cloud point moved into
    every gripper's frame, then its distance to the axis segment (the code before the matmul
    form)."""
    with torch.no_grad():
        local = torch.einsum("bgnj,bgjl->bgnl", cloud[:, None] - trans[:, :, None], rot)
        along = local[..., 1].clamp(float(self.axis[0]), float(self.axis[1]))
        off_axis = local - torch.stack([torch.zeros_like(along), along, torch.zeros_like(along)],
                                       dim=-1)
        return off_axis.norm(dim=-1).topk(k, dim=-1, largest=False).indices


def evaluator_calls(model, evaluator, inp, regions, n: int, rounds: int) -> None:
    """One call of evaluator guidance (−log P(success) and its tangent gradient, as in every
    fit update) at the last poses of a short run, the local points chosen by matmuls (today's)
    against the frame-by-frame reference, interleaved; both pick the same points here."""
    from cgdf.diffusion.schedule import LangevinSchedule
    from cgdf.diffusion.score import tangent_gradient
    from cgdf.evaluator import GraspEvaluator
    from cgdf.model import pose_to_center_rotation
    from cgdf.sampling import sampler

    short = LangevinSchedule(steps=14, fit_steps=10)
    result = sampler.sample(model, inp.cloud, regions, SamplerConfig(n_grasps=n, schedule=short),
                            threshold=0.0)
    poses = torch.as_tensor(result.object_from_grasp, dtype=torch.float32)
    c, r = pose_to_center_rotation(poses, model.grasp_center)
    energy = sampler._GuidedEnergy(model, *model.encode_with_regions(
        torch.as_tensor(inp.cloud, dtype=torch.float32)[None], regions), "part")
    energy.add_evaluator(evaluator, torch.as_tensor(inp.cloud, dtype=torch.float32)[None], 1.0)
    today = GraspEvaluator._nearest_to_axis
    picks = {}

    def call(select):
        def run():
            GraspEvaluator._nearest_to_axis = select
            t = time.perf_counter()
            tangent_gradient(energy._evaluator_cost, c, r, model.config.translation_unit)
            seconds = time.perf_counter() - t
            picks[select] = select(evaluator, energy.eval_cloud, r, c - torch.einsum(
                "bgij,j->bgi", r, evaluator.grasp_center), evaluator.config.local_points)
            return seconds
        return run

    variants = {"matmuls (today)": call(today), "frame by frame": call(frame_by_frame_selection)}
    times = {name: [] for name in variants}
    try:
        for _ in range(rounds * 10):
            for name, f in variants.items():
                times[name].append(f())
    finally:
        GraspEvaluator._nearest_to_axis = today
    ref = float(np.median(times["frame by frame"]))
    for name, t in times.items():
        print(f"  {name:18s} {1e3 * float(np.median(t)):7.2f} ms per guidance call "
              f"({ref / float(np.median(t)):.2f}x the reference)")
    same = (picks[today].sort(-1).values == picks[frame_by_frame_selection].sort(-1).values)
    print(f"  grasps whose local points agree: {100 * float(same.all(-1).float().mean()):.1f} %")


def profile(model, inp, regions, n: int, log: Path, **config) -> None:
    """One logged run broken down by stage, then the energy's operators by class."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    from cgdf.sampling import sampler

    spent: dict[str, float] = {}
    states = []

    def clocked(owner, name: str, label: str, keep: bool = False):
        original = getattr(owner, name)

        def wrapper(*args, **kwargs):
            if keep and len(states) < 8:
                states.append(args)
            t = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                spent[label] = spent.get(label, 0.0) + time.process_time() - t
        setattr(owner, name, wrapper)
        return original

    originals = [(sampler._GuidedEnergy, "__call__",
                  clocked(sampler._GuidedEnergy, "__call__", "energy and gradient", keep=True)),
                 (McapRunLog, "step", clocked(McapRunLog, "step", "MCAP log, per step")),
                 (sampler._GuidedEnergy, "record",
                  clocked(sampler._GuidedEnergy, "record", "step record (poses to numpy)"))]
    try:
        _, total, _ = timed(model, inp, regions, n, log, **config)
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)
    print(f"  one logged run ({config}): {total:.2f} s of CPU")
    spent["the rest (updates, encoder, checks)"] = total - sum(spent.values())
    for label, t in sorted(spent.items(), key=lambda x: -x[1]):
        print(f"    {label:36s} {t:7.2f} s  {100 * t / total:5.1f} %")
    classes = {"matmul": ("mm", "addmm", "addmm_", "bmm", "baddbmm", "linear"),
               "SiLU and its backward": ("silu", "silu_backward"),
               "tri-plane reads and their backward": ("grid_sampler_2d",
                                                      "grid_sampler_2d_backward"),
               "gathers and copies": ("index_select", "index", "copy_", "cat", "stack",
                                      "index_copy_", "gather", "clone", "contiguous")}
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for args in states:
            args[0](*args[1:])
    by_class: dict[str, float] = {}
    for event in prof.key_averages():
        op = event.key.removeprefix("aten::")
        if not event.key.startswith("aten::"):
            continue
        label = next((c for c, ops in classes.items() if op in ops), "other operators")
        by_class[label] = by_class.get(label, 0.0) + event.self_cpu_time_total
    whole = sum(by_class.values())
    print(f"  the energy's operators over {len(states)} evaluations (torch profiler, self CPU):")
    for label, t in sorted(by_class.items(), key=lambda x: -x[1]):
        print(f"    {label:36s} {100 * t / whole:5.1f} %")


def per_call(model, inp, regions, n: int, rounds: int) -> None:
    """One evaluation (energy and gradient of every grasp) at the poses of a real run, the
    variants interleaved: autograd, by hand with blocks of several sizes, and two threads."""
    from functools import partial

    from cgdf.diffusion.schedule import LangevinSchedule
    from cgdf.model import first_order
    from cgdf.sampling import sampler

    states, original = [], sampler._GuidedEnergy.__call__

    def keep(self, c, r, k):
        states.append((self, c, r, k))
        return original(self, c, r, k)

    sampler._GuidedEnergy.__call__ = keep
    try:
        short = LangevinSchedule(steps=14, fit_steps=10, inner_steps=1)
        sampler.sample(model, inp.cloud, regions, SamplerConfig(n_grasps=n, schedule=short),
                       threshold=0.0)
    finally:
        sampler._GuidedEnergy.__call__ = original
    states = states[::3]  # 8 evaluations from the first annealed step to the last fit step
    threads = torch.get_num_threads()

    def variant(gradient: str, rows: int = first_order.CHUNK_ROWS, n_threads: int = 1):
        def call(energy, c, r, k):
            torch.set_num_threads(n_threads)
            sampler.energy_and_gradient = partial(first_order.energy_and_gradient,
                                                  chunk_rows=rows)
            energy.gradient = gradient
            energy(c, r, k)
        return call

    variants = {"autograd": variant("autograd"), "by hand, 4096-row blocks": variant("direct"),
                **{f"by hand, {rows}-row blocks": variant("direct", rows)
                   for rows in (1024, 2048, 8192)},
                "autograd, 2 threads": variant("autograd", n_threads=2),
                "by hand, 2 threads": variant("direct", n_threads=2)}
    cpu = {name: [] for name in variants}
    wall = {name: [] for name in variants}
    try:
        for _ in range(rounds):
            for state in states:
                for name, f in variants.items():
                    t, c = time.perf_counter(), time.process_time()
                    f(*state)
                    cpu[name].append(time.process_time() - c)
                    wall[name].append(time.perf_counter() - t)
    finally:
        sampler.energy_and_gradient = first_order.energy_and_gradient
        torch.set_num_threads(threads)
    print(f"  one evaluation of {2 * n} grasps x 2 contexts at {len(states)} poses of a run, "
          f"{rounds} interleaved rounds (median ms; autograd / this, median of pairs)")
    for name in variants:
        r_cpu = np.median(np.array(cpu["autograd"]) / np.array(cpu[name]))
        r_wall = np.median(np.array(wall["autograd"]) / np.array(wall[name]))
        print(f"    {name:28s} CPU {1e3 * np.median(cpu[name]):7.1f}  wall "
              f"{1e3 * np.median(wall[name]):7.1f}   {r_cpu:5.2f}x CPU {r_wall:5.2f}x wall")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL))
    parser.add_argument("--n-grasps", type=int, default=300, help="grasps in all (two regions)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved runs per variant")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    parser.add_argument("--student", metavar="CKPT",
                        help="also time a student of --model (`cgdf distill`) beside it")
    parser.add_argument("--vcgs", default=str(VCGS_MODEL), help="VCGS checkpoint")
    parser.add_argument("--vcgs-evaluator", default=str(VCGS_EVALUATOR),
                        help="the evaluator that keeps VCGS's draws")
    parser.add_argument("--evaluator-guidance", type=float, default=1.0,
                        help="λ of the evaluator variant")
    parser.add_argument("--precision", default="auto", choices=PRECISIONS,
                        help="precision of the CGDF runs (auto: %(default)s resolves to "
                             f"{resolve('auto')} here)")
    parser.add_argument("--compare-precision", action="store_true",
                        help="also time logged runs in fp32 against forced bf16")
    parser.add_argument("--profile", action="store_true",
                        help="break one logged run down by stage and operator class, then stop")
    parser.add_argument("--calls", action="store_true",
                        help="time single evaluations (autograd, by hand with several block "
                             "sizes, two threads) at a run's poses, then stop")
    parser.add_argument("--evaluator-calls", action="store_true",
                        help="time one call of evaluator guidance, its local points chosen by "
                             "matmuls against the frame-by-frame reference, then stop")
    parser.add_argument("--no-paper", action="store_true",
                        help="skip the paper-size reference (about 6 minutes)")
    args, _ = parser.parse_known_args()  # tools/dev.sh bench passes one set of flags to all
    caps = detect("cpu")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU {caps}, "
          f"precision {args.precision} -> {resolve(args.precision)}")
    model, _ = load_model(args.model)
    inp = from_object(make_procedural("chair", 0))
    regions = random_regions(inp.cloud, 2, 100, np.random.default_rng(0))
    per_region = args.n_grasps // 2
    with tempfile.TemporaryDirectory() as tmp:
        timed(model, inp, regions, 8, None)  # warm-up
        log = Path(tmp) / "run.mcap"
        if args.calls:
            print(f"0. single evaluations, {args.n_grasps} part-guided grasps")
            per_call(model, inp, regions, per_region, args.repeats)
            return
        if args.evaluator_calls:
            print(f"0. evaluator guidance, {args.n_grasps} part-guided grasps")
            evaluator_calls(model, load_evaluator(args.evaluator)[0], inp, regions, per_region,
                            args.repeats)
            return
        if args.profile:
            print(f"0. profile of {args.n_grasps} part-guided grasps, logged")
            for gradient in ("autograd", "direct"):
                profile(model, inp, regions, per_region, log, precision=args.precision,
                        gradient=gradient)
            return
        evaluator, _ = load_evaluator(args.evaluator)
        p = args.precision
        # Interleaved repeats, medians: single runs on this machine vary by up to 20 %.
        student = load_model(args.student)[0] if args.student else None
        cli = dict(rank_by="energy", reseed=Reseeding(at=None))  # `cgdf sample`'s defaults
        res = interleaved({
            "bare": lambda: timed(model, inp, regions, per_region, None, precision=p),
            **({"student logged": lambda: timed(student, inp, regions, per_region, log,
                                                precision=p),
                "student judged": lambda: timed(student, inp, regions, per_region, log,
                                                evaluator, args.evaluator_guidance,
                                                precision=p),
                "student re-seeded": lambda: timed(student, inp, regions, per_region, log,
                                                   evaluator, precision=p, **cli)}
               if student else {}),
            "logged": lambda: timed(model, inp, regions, per_region, log, precision=p),
            "re-seeded": lambda: timed(model, inp, regions, per_region, log, evaluator,
                                       precision=p, **cli),
            "judged": lambda: timed(model, inp, regions, per_region, log, evaluator,
                                    args.evaluator_guidance, precision=p),
            "autograd": lambda: timed(model, inp, regions, per_region, log, precision=p,
                                      gradient="autograd"),
        }, args.repeats)
        (bare, bare_cpu, _), (logged, logged_cpu, size) = res["bare"], res["logged"]
        judged, judged_cpu, _ = res["judged"]
        auto, auto_cpu, _ = res["autograd"]
        print(f"1. {args.n_grasps} part-guided grasps, 2 regions, 120 steps x 2 updates "
              f"(small model, {Path(args.model).name}; median of {args.repeats}, wall / CPU)")
        print(f"  without log {bare:6.2f} / {bare_cpu:6.2f} s   with MCAP log {logged:6.2f} / "
              f"{logged_cpu:6.2f} s ({size / 2**20:.1f} MB)   "
              f"overhead {100 * (logged / bare - 1):+5.1f} % / "
              f"{100 * (logged_cpu / bare_cpu - 1):+5.1f} %   goal 15 s -> {15 / logged:.1f}x")
        print(f"  with the log, evaluator guidance (λ {args.evaluator_guidance}) and ranking "
              f"{judged:6.2f} / {judged_cpu:6.2f} s   {judged / logged:.2f}x the logged run   "
              f"goal 15 s -> {15 / judged:.1f}x")
        seeded, seeded_cpu, _ = res["re-seeded"]
        print(f"  with the log, `cgdf sample`'s defaults (re-seeded by the evaluator, ranked by "
              f"energy) {seeded:6.2f} / {seeded_cpu:6.2f} s   {seeded / logged:.2f}x the logged "
              f"run   goal 15 s -> {15 / seeded:.1f}x")
        print(f"  with the log, autograd's gradient (the reference) {auto:6.2f} / "
              f"{auto_cpu:6.2f} s   autograd / by hand: {auto / logged:.2f}x wall, "
              f"{auto_cpu / logged_cpu:.2f}x CPU")
        if student is not None:
            (s_log, s_log_cpu, _), (s_j, s_j_cpu, _) = res["student logged"], res["student judged"]
            print(f"  the student ({Path(args.student).name}, {student.config.n_points} query "
                  f"points against {model.config.n_points}): logged {s_log:6.2f} / "
                  f"{s_log_cpu:6.2f} s ({logged / s_log:.2f}x faster), with the evaluator "
                  f"{s_j:6.2f} / {s_j_cpu:6.2f} s ({judged / s_j:.2f}x), with `cgdf sample`'s "
                  f"defaults {res['student re-seeded'][0]:6.2f} / "
                  f"{res['student re-seeded'][1]:6.2f} s   goal 15 s")
        if args.compare_precision:
            res = interleaved({q: (lambda q=q: timed(model, inp, regions, per_region, log,
                                                     precision=q))
                               for q in ("fp32", "bf16")}, args.repeats)
            (f32, f32_cpu, _), (b16, b16_cpu, _) = res["fp32"], res["bf16"]
            print(f"  with the log, fp32 {f32:6.2f} / {f32_cpu:6.2f} s   bf16 {b16:6.2f} / "
                  f"{b16_cpu:6.2f} s   bf16 / fp32: {b16 / f32:.2f}x wall, "
                  f"{b16_cpu / f32_cpu:.2f}x CPU")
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
        reference, _, _ = timed(paper, inp, regions, per_region, None, precision=p)
        print("2. the same workload on the paper-size architecture (random weights)")
        print(f"  paper {reference:6.2f} s   small {bare:6.2f} s   ratio {reference / bare:5.1f}x")


if __name__ == "__main__":
    main()
