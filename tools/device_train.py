"""One prepared GPU training run for a lent device machine (the `device` tool), sized to the
session's few minutes: calibrate seconds per step on a short run, then train as many steps as the
budget holds, so the one-cycle schedule ends inside it. Stdlib only: it runs under the device's
own python3, which has torch but not every package of ours (`tools/device_stage.sh` packs the
missing wheels and the dataset; the Rust extension is carried as built here).

The training pools of every object (surface and SDF samples, hard negatives) are computed first,
in parallel on the machine's cores: the trainer computes them one object at a time as batches
first visit it, which on 2 cores here takes about 2.5 s an object, so a cold cache would take
minutes of the budget and make the calibration count them as training.

On the device (carry `.device` and `cgdf/_kin.abi3.so`):

    python3 tools/device_train.py --out $OUT --minutes 7

Here, a miniature of the same run on the CPU, to check the plumbing:

    python tools/device_train.py --out /tmp/device_out --device cpu --config small \\
        --minutes 5 --calibration-steps 4

It writes ``OUT/model.pt``, ``OUT/history.json`` and ``OUT/train.log`` (the calibration's and
the run's output); ``last.pt`` stays behind (optimiser state: three times the model's size).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tarfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NEEDED = ("mcap", "manifold3d", "lz4", "zstandard", "h5py", "scipy", "torch")
RECIPE = ["--negatives", "36", "--mined-negatives", "32", "--mined-colliding", "0.75",
          "--random-negatives", "4", "--negative-weight", "0.5", "--mine-every", "8"]
"""The from-scratch recipe of docs/training.md ("Within an hour, from scratch")."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="where the model comes back ($OUT)")
    parser.add_argument("--stage", default=str(ROOT / ".device"),
                        help="the staged wheels and data (tools/device_stage.sh)")
    parser.add_argument("--minutes", type=float, default=7.0, help="training budget, all in")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--config", default="paper", choices=("small", "paper"))
    parser.add_argument("--calibration-steps", type=int, default=30)
    parser.add_argument("extra", nargs="*", help="more `cgdf train` options, after --")
    args = parser.parse_args()
    out, stage = Path(args.out), Path(args.stage)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=_python_path(stage))
    start = time.perf_counter()
    data = _unpack(stage / "data.tgz", Path("/tmp/cgdf_device_data"))
    log = open(out / "train.log", "w")
    _warm_pools(data, env, log)
    base = [sys.executable, "-m", "cgdf.cli", "train", "--data", str(data), "--device",
            args.device, "--config", args.config, "--no-progress", *RECIPE, *args.extra]
    calib = Path("/tmp/cgdf_device_calibration")
    shutil.rmtree(calib, ignore_errors=True)
    result = _train(base + ["--out", str(calib), "--steps", str(args.calibration_steps)],
                    env, log)
    seconds_per_step = result["minutes"] * 60 / result["step"]
    left = args.minutes * 60 - (time.perf_counter() - start)
    steps = max(1, int(0.85 * left / seconds_per_step))
    print(f"calibration: {seconds_per_step:.3f} s per step; {left:.0f} s left: {steps} steps",
          file=log, flush=True)
    run = Path("/tmp/cgdf_device_run")
    shutil.rmtree(run, ignore_errors=True)
    _train(base + ["--out", str(run), "--steps", str(steps),
                   "--max-minutes", f"{max(left / 60 - 0.5, 0.1):.2f}"], env, log)
    for name in ("model.pt", "history.json"):
        shutil.copy2(run / name, out / name)
    print(f"done in {(time.perf_counter() - start) / 60:.1f} min: {out / 'model.pt'}", flush=True)


def _python_path(stage: Path) -> str:
    """The tree, and the staged wheels installed under /tmp/site where a package is missing."""
    missing = subprocess.run([sys.executable, "-c", f"import {', '.join(NEEDED)}"],
                             capture_output=True).returncode != 0
    paths = [str(ROOT)]
    if missing:
        wheels = sorted(str(p) for p in (stage / "wheels").glob("*.whl"))
        if not wheels:
            sys.exit(f"device_train: packages missing and no wheels under {stage}/wheels "
                     "(run tools/device_stage.sh here first)")
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps",
                        "--no-compile", "--no-cache-dir", "--upgrade", "--target", "/tmp/site",
                        *wheels], check=True)
        paths.insert(0, "/tmp/site")
    return os.pathsep.join(paths + [os.environ.get("PYTHONPATH", "")])


WARM = """
import multiprocessing, sys
from cgdf.data.torch_dataset import GraspDataset
data = sys.argv[1]
def warm(job):
    split, seed, i = job
    GraspDataset(data, split, seed=seed).pools(i)
jobs = [(split, seed, i) for split, seed in (("train", 0), ("val", 1))
        for i in range(len(GraspDataset(data, split).names))]
with multiprocessing.get_context("fork").Pool() as pool:
    pool.map(warm, jobs, chunksize=1)
print(f"pools of {len(jobs)} objects cached", flush=True)
"""
"""Fills the pool cache the trainer reads: default pools, the trainer's seeds (0 for train, 1 for
val, as `cgdf train --seed 0` draws them)."""


def _warm_pools(data: Path, env: dict, log) -> None:
    done = subprocess.run([sys.executable, "-c", WARM, str(data)], env=env, cwd=ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log.write(done.stdout)
    log.flush()
    if done.returncode != 0:
        sys.exit(f"device_train: computing the pools failed:\n{done.stdout[-3000:]}")


def _unpack(archive: Path, into: Path) -> Path:
    if not archive.is_file():
        sys.exit(f"device_train: {archive}: no staged dataset (run tools/device_stage.sh)")
    if not (into / "split.json").is_file():
        shutil.rmtree(into, ignore_errors=True)
        with tarfile.open(archive) as tar:
            tar.extractall(into, filter="data")
    return into


def _train(command: list[str], env: dict, log) -> dict:
    """Runs one `cgdf train`, its output into ``log``; returns its last JSON line."""
    print("$", " ".join(command), file=log, flush=True)
    done = subprocess.run(command, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    log.write(done.stdout)
    log.flush()
    if done.returncode != 0:
        sys.exit(f"device_train: `cgdf train` failed ({done.returncode}):\n{done.stdout[-3000:]}")
    lines = [line for line in done.stdout.splitlines() if line.startswith('{"step"')]
    return json.loads(lines[-1])


if __name__ == "__main__":
    main()
