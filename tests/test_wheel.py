"""The package as users install it: a wheel built by maturin, installed into a fresh virtual
environment, finds its shipped model and samples with it."""

from __future__ import annotations

import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import trimesh

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, **kwargs) -> subprocess.CompletedProcess:
    out = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kwargs)
    assert out.returncode == 0, f"{cmd}\n{out.stdout[-2000:]}\n{out.stderr[-4000:]}"
    return out


def test_an_installed_wheel_finds_its_model_and_samples(tmp_path):
    maturin = Path(sys.executable).with_name("maturin")
    _run([maturin, "build", "--release", "--quiet", "--out", tmp_path / "dist"], cwd=ROOT)
    (wheel,) = (tmp_path / "dist").glob("cgdf-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"cgdf/checkpoints/{name}.pt" for name in (
        "cgdf_small", "cgdf_small_fast", "se3diff_small", "evaluator_small", "vcgs_small",
        "vcgs_evaluator_small")}
    assert shipped | {"cgdf/py.typed", "explorer/cli.py"} <= names
    assert any(n.startswith("cgdf/_kin") and n.endswith(".so") for n in names)
    # A fresh environment that borrows only the dependencies (torch, numpy, ...) of this one:
    # a path in a .pth file is not a site directory, so this checkout's editable install stays out.
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    (packages,) = venv.glob("lib/python*/site-packages")
    (packages / "dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    _run([sys.executable, "-m", "pip", "--python", venv / "bin" / "python", "install",
          "--no-deps", "--quiet", wheel])
    cgdf = venv / "bin" / "cgdf"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    assert "--n-grasps" in _run([cgdf, "sample", "--help"], cwd=tmp_path, env=env).stdout
    trimesh.creation.box(extents=(0.5, 0.06, 0.06)).export(tmp_path / "bar.obj")
    _run([cgdf, "sample", "bar.obj", "--out", "run.mcap", "--n-grasps", "6", "--steps", "5",
          "--fit-steps", "0", "--no-progress", "--rank", "evaluator"], cwd=tmp_path, env=env)
    where = _run([venv / "bin" / "python", "-c",
                  "import cgdf, cgdf.checkpoints as c; print(cgdf.__file__); "
                  "print(c.DEFAULT_MODEL)"], cwd=tmp_path, env=env).stdout.split()
    assert all(Path(p).is_relative_to(packages) for p in where), where
    from cgdf.runlog.mcap_log import read_run

    run = read_run(tmp_path / "run.mcap")
    assert run.complete and len(run.steps) == 5
    assert Path(run.metadata["model"]) == Path(where[1]) and run.metadata["arch"] == "cgdf"
    assert Path(run.metadata["evaluator"]).is_relative_to(packages)  # the shipped evaluator
