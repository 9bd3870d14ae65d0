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

A device call returns at most 8 files of 16 MiB, and a paper-size ``model.pt`` is about 131 MiB,
so the model comes back in parts of 15 MiB: ``OUT`` gets ``manifest.json``, ``train.log``,
``history.json`` and the first 4 parts, and the log's last lines give the commands that copy the
others out while the machine is still warm. Here, the parts (from every call's folder) become
the checkpoint again, checked against the manifest:

    python tools/device_train.py --join runs/device/model.pt FOLDER [FOLDER ...]

A miniature of the whole run on this CPU, to check the plumbing:

    python tools/device_train.py --out /tmp/device_out --device cpu --config small \\
        --minutes 5 --calibration-steps 4
"""

from __future__ import annotations

import argparse
import hashlib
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
PART_BYTES = 15 * 2**20
PARTS_PER_CALL = 4
"""Parts of 15 MiB that fit one call's return (8 files, 64 MiB) beside the manifest and logs."""
DATA = Path("/tmp/cgdf_device_data")
CALIBRATION = Path("/tmp/cgdf_device_calibration")
RUN = Path("/tmp/cgdf_device_run")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", help="where the model comes back ($OUT)")
    parser.add_argument("--join", nargs="+", metavar=("MODEL", "FOLDER"),
                        help="here: rebuild MODEL from the parts in the FOLDERs, and stop")
    parser.add_argument("--stage", default=str(ROOT / ".device"),
                        help="the staged wheels and data (tools/device_stage.sh)")
    parser.add_argument("--minutes", type=float, default=7.0, help="the budget, all in")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--config", default="paper", choices=("small", "paper"))
    parser.add_argument("--calibration-steps", type=int, default=30)
    parser.add_argument("extra", nargs="*", help="more `cgdf train` options, after --")
    args = parser.parse_args()
    if args.join:
        if len(args.join) < 2:
            parser.error("--join takes the model's path and at least one folder of parts")
        join(Path(args.join[0]), [Path(p) for p in args.join[1:]])
        return
    if not args.out:
        parser.error("--out is required (or --join)")
    deadline = time.monotonic() + args.minutes * 60
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "train.log", "w") as log:
        train(args, out, Path(args.stage), deadline, log)


def train(args, out: Path, stage: Path, deadline: float, log) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=_python_path(stage, log))
    data = _unpack(stage / "data.tgz", DATA)
    _run([sys.executable, "-c", WARM, str(data)], env, log, deadline)
    base = [sys.executable, "-m", "cgdf.cli", "train", "--data", str(data), "--device",
            args.device, "--config", args.config, "--no-progress", *RECIPE, *args.extra]
    shutil.rmtree(CALIBRATION, ignore_errors=True)
    _run(base + ["--out", str(CALIBRATION), "--steps", str(args.calibration_steps)], env, log,
         deadline)
    step_seconds = _seconds_per_step(CALIBRATION / "train.mcap", env)
    left = deadline - time.monotonic()
    steps = max(1, int(0.9 * (left - 60) / step_seconds))  # 60 s: start, validation, saving
    _say(log, f"calibration: {step_seconds:.3f} s per step; {left:.0f} s left: {steps} steps")
    shutil.rmtree(RUN, ignore_errors=True)
    _run(base + ["--out", str(RUN), "--steps", str(steps),
                 "--max-minutes", f"{max((left - 60) / 60, 0.1):.2f}"], env, log, deadline)
    shutil.copy2(RUN / "history.json", out / "history.json")
    parts = split(RUN / "model.pt", RUN / "parts", out / "manifest.json")
    for part in parts[:PARTS_PER_CALL]:
        shutil.copy2(part, out / part.name)
    for start in range(PARTS_PER_CALL, len(parts), PARTS_PER_CALL):
        names = " ".join(str(p) for p in parts[start:start + PARTS_PER_CALL])
        _say(log, f"next call, while the machine is warm: cp {names} $OUT")
    _say(log, f"done: {len(parts)} part(s) of {RUN / 'model.pt'}")


WARM = """
import multiprocessing, sys
from cgdf.data.torch_dataset import GraspDataset
data = sys.argv[1]
def warm(job):
    split, seed, i = job
    GraspDataset(data, split, seed=seed).pools(i)
jobs = []
for split, seed in (("train", 0), ("val", 1)):
    try:
        jobs += [(split, seed, i) for i in range(len(GraspDataset(data, split).names))]
    except ValueError:  # an empty split: the trainer goes without it too
        pass
with multiprocessing.get_context("fork").Pool() as pool:
    pool.map(warm, jobs, chunksize=1)
print(f"pools of {len(jobs)} objects cached", flush=True)
"""
"""Fills the pool cache the trainer reads: default pools, the trainer's seeds (0 for train, 1 for
val, as `cgdf train --seed 0` draws them; another --seed only finds the cache cold)."""

STEP_TIMES = """
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    times = [m.publish_time for _, c, m in make_reader(f).iter_messages() if c.topic == "/train"]
print(json.dumps(times))
"""
"""The wall clock (ns) of every logged training step of a run's ``train.mcap``."""


def _seconds_per_step(log_path: Path, env: dict) -> float:
    """The mean gap between logged steps after the first five (warm-up), so the run's start,
    final validation and saving do not count as steps while its mining rounds (every few
    steps, and slow) do."""
    done = subprocess.run([sys.executable, "-c", STEP_TIMES, str(log_path)], env=env,
                          capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        sys.exit(f"device_train: reading {log_path} failed:\n{done.stderr[-2000:]}")
    times = json.loads(done.stdout)
    times = times[5:] if len(times) > 6 else times
    if len(times) < 2:
        sys.exit(f"device_train: {log_path}: fewer than two logged steps to time")
    return (times[-1] - times[0]) / 1e9 / (len(times) - 1)


def split(path: Path, into: Path, manifest: Path) -> list[Path]:
    """``path`` in parts of :data:`PART_BYTES` under ``into``, and a manifest of them."""
    into.mkdir(parents=True, exist_ok=True)
    data = path.read_bytes()
    parts = []
    for i in range(0, len(data), PART_BYTES):
        part = into / f"{path.name}.part{i // PART_BYTES:02d}"
        part.write_bytes(data[i:i + PART_BYTES])
        parts.append(part)
    manifest.write_text(json.dumps({"file": path.name, "bytes": len(data),
                                    "sha256": hashlib.sha256(data).hexdigest(),
                                    "parts": [p.name for p in parts]}, indent=1))
    return parts


def join(model: Path, folders: list[Path]) -> None:
    """Rebuilds ``model`` from parts found in ``folders`` (the manifest in any of them)."""
    found = {p.name: p for folder in folders for p in folder.iterdir()}
    if "manifest.json" not in found:
        sys.exit("device_train: no manifest.json in the folders given")
    manifest = json.loads(found["manifest.json"].read_text())
    missing = [name for name in manifest["parts"] if name not in found]
    if missing:
        sys.exit(f"device_train: parts missing: {', '.join(missing)} (fetch them first)")
    data = b"".join(found[name].read_bytes() for name in manifest["parts"])
    if len(data) != manifest["bytes"] or hashlib.sha256(data).hexdigest() != manifest["sha256"]:
        sys.exit("device_train: the joined parts do not match the manifest (a damaged part)")
    if model.exists():
        sys.exit(f"device_train: {model} exists; choose another path")
    model.parent.mkdir(parents=True, exist_ok=True)
    tmp = model.with_name(model.name + ".part")
    tmp.write_bytes(data)
    os.replace(tmp, model)
    print(f"{model}: {len(data)} bytes, sha256 {manifest['sha256'][:12]}")


def _python_path(stage: Path, log) -> str:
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
                        *wheels], check=True, stdout=log, stderr=subprocess.STDOUT, timeout=300)
        paths.insert(0, "/tmp/site")
    return os.pathsep.join(p for p in [*paths, os.environ.get("PYTHONPATH", "")] if p)


def _unpack(archive: Path, into: Path) -> Path:
    if not archive.is_file():
        sys.exit(f"device_train: {archive}: no staged dataset (run tools/device_stage.sh)")
    shutil.rmtree(into, ignore_errors=True)  # never an older staging's data
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")
    return into


def _run(command: list[str], env: dict, log, deadline: float) -> None:
    """Runs ``command`` with its output streamed into ``log`` (so a killed call keeps it),
    stopped at the deadline."""
    shown = [("<script>" if command[i - 1] == "-c" else a) for i, a in enumerate(command)]
    _say(log, "$ " + " ".join(shown))
    try:
        done = subprocess.run(command, env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                              timeout=max(deadline - time.monotonic(), 1.0))
    except subprocess.TimeoutExpired:
        sys.exit(f"device_train: out of time in: {' '.join(command[:4])} …")
    if done.returncode != 0:
        sys.exit(f"device_train: failed ({done.returncode}): {' '.join(command[:4])} … "
                 f"(its output: {log.name})")


def _say(log, line: str) -> None:
    print(line, file=log, flush=True)
    print(line, flush=True)


if __name__ == "__main__":
    main()
