"""Explorer benchmark: ``cgdf-explore A.mcap B.mcap --save OUT.rrd`` on two 200-step runs of
300 grasps (two regions of 150), timed end to end in a child process with its peak memory and
the recording's size per grasp-step; ``--baseline DIR`` runs another checkout's explorer (e.g.
a ``git worktree`` of an older commit, with its extension built) on the same runs, side by side.

Run by hand (never part of the tests): ``python bench/bench_explore.py [--baseline DIR]``.
Goals: <= 5 s and <= 1 GB. The runs are synthetic (random poses and energies through the real
MCAP sink on a procedural chair), so the numbers measure the explorer, not a model.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cgdf import kin
from cgdf.objects import make_procedural
from cgdf.runlog.mcap_log import McapRunLog
from cgdf.runlog.records import RunEnd, RunInfo, RunSummary, StepRecord
from cgdf.sampling.inputs import from_object
from cgdf.sampling.regions import random_regions

ROOT = Path(__file__).resolve().parents[1]


def write_run(path: Path, steps: int, grasps: int, guidance: str, seed: int) -> float:
    rng = np.random.default_rng(seed)
    inp = from_object(make_procedural("chair", 0))
    regions = random_regions(inp.cloud, 2, 100, rng)
    meta = {"bench": True, "guidance": guidance, "gripper": "da2", "threshold": 0.0,
            "seed": seed}
    t = time.perf_counter()
    log = McapRunLog(path)
    log.start(RunInfo(meta, inp.cloud, regions, ["a", "b"], inp.vertices, inp.faces,
                      kin.Gripper.named("da2").marker_segments()))
    poses = np.tile(np.eye(4), (2, grasps, 1, 1))
    for s in range(steps):
        poses[..., :3, 3] = rng.normal(scale=0.2, size=(2, grasps, 3))
        e = rng.normal(size=(2, grasps))
        log.step(StepRecord(s, 1 - s / steps, 0.5, 0.01, poses.copy(), e, e + 0.1, e < 0,
                            np.abs(e)))
    summary = RunSummary(grasps=e.size, threshold=0.0, kept=0.5, steps=steps, sets=0)
    log.finish(RunEnd(poses, e, e, e < 0, None, np.zeros((0, 2), int), np.zeros(0), summary))
    log.close()
    return time.perf_counter() - t


def time_save(checkout: Path, runs: list[Path], out: Path) -> tuple[float, float]:
    """Seconds and peak resident memory (GB) of the checkout's ``--save`` in a child."""
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    t = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "explorer.cli", *map(str, runs), "--save",
                             str(out)], env=env, cwd=checkout, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t
    if status != 0:
        raise SystemExit(f"{checkout}: the explorer failed (status {status})")
    return seconds, usage.ru_maxrss / 2**20  # kB on Linux


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--grasps", type=int, default=150, help="per region (two regions)")
    parser.add_argument("--baseline", type=Path, help="another checkout to time the same way")
    args, _ = parser.parse_known_args()  # tools/dev.sh bench passes one set of flags to all
    with tempfile.TemporaryDirectory() as tmp:
        runs = [Path(tmp) / "part.mcap", Path(tmp) / "naive.mcap"]
        written = [write_run(p, args.steps, args.grasps, g, i)
                   for i, (p, g) in enumerate(zip(runs, ("part", "naive")))]
        mcap_mb = sum(p.stat().st_size for p in runs) / 2**20
        grasp_steps = 2 * args.steps * 2 * args.grasps
        print(f"2 runs x {args.steps} steps x {2 * args.grasps} grasps: MCAP {mcap_mb:.1f} MB, "
              f"written in {sum(written):.2f} s")
        rows = [("this checkout", ROOT)] + ([("baseline", args.baseline)] if args.baseline else [])
        results = []
        for name, checkout in rows:
            out = Path(tmp) / f"{name.replace(' ', '_')}.rrd"
            seconds, gb = time_save(checkout, runs, out)
            results.append((name, seconds, gb, out.stat().st_size / grasp_steps))
        base = results[-1] if args.baseline else None
        for name, seconds, gb, per in results:
            ratio = f"   x{base[1] / seconds:4.2f} speed, x{per / base[3]:4.2f} size vs baseline" \
                if base and name != "baseline" else ""
            print(f"  {name:>13}: --save {seconds:5.2f} s (goal 5), peak {gb:4.2f} GB (goal 1), "
                  f"{per:5.0f} B per grasp-step{ratio}")


if __name__ == "__main__":
    main()
