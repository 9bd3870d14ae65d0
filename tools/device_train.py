"""One prepared GPU training run for a lent device machine (the `device` tool), sized to the
session's few minutes: calibrate seconds per step on a short run, then train as many steps as the
budget holds, so the one-cycle schedule ends inside it. Stdlib only: it runs under the device's
own python3, which has torch but not every package of ours (`tools/device_stage.sh` packs the
missing wheels, the Rust extension's neighbours and the dataset beside the tree).

On the device (carry `.device` and `cgdf/_kin.abi3.so`):

    python3 tools/device_train.py --out $OUT --minutes 7

Here, a miniature of the same run on the CPU, to check the plumbing:

    python tools/device_train.py --out /tmp/device_out --device cpu --config small \\
        --minutes 0.5 --calibration-steps 4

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
    data = _unpack(stage / "data.tgz", Path("/tmp/cgdf_device_data"))
    start = time.perf_counter()
    log = open(out / "train.log", "w")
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
