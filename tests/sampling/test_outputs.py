"""Nothing is written over what the user did not name as output: outputs that are inputs or each
other are refused, existing ones need --overwrite, a second run on the same output is refused
while the first writes it, and an interrupted run leaves only its .partial (and one line)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from cgdf.cli import main
from cgdf.outputs import OutputError, StagedFile, check_outputs
from cgdf.runlog.mcap_log import read_run


def _sample(fitted_chair, inp, out, *extra):
    return main(["sample", str(inp), "--model", str(fitted_chair), "--out", str(out),
                 "--n-grasps", "4", "--steps", "3", "--fit-steps", "1", "--no-progress",
                 *map(str, extra)])


@pytest.fixture
def grasp_file(chair_only, tmp_path):
    """A copy of a grasp file to sample from (and to see left untouched)."""
    path = tmp_path / "d" / "chair.h5"
    path.parent.mkdir()
    shutil.copy(chair_only / "grasps" / "chair_000000.h5", path)
    return path


def test_outputs_that_are_inputs_or_each_other_are_refused(fitted_chair, grasp_file, capsys):
    before = grasp_file.read_bytes()
    # The run's .h5 would land on the input grasp file.
    assert _sample(fitted_chair, grasp_file, grasp_file.with_suffix(".mcap")) == 2
    err = capsys.readouterr().err
    assert f"the grasps file {grasp_file} is an input (the sampled file)" in err
    assert grasp_file.read_bytes() == before
    out = grasp_file.parent / "run.mcap"
    assert _sample(fitted_chair, grasp_file, out, "--rerun", out) == 2
    assert "--rerun: expected a .rrd path" in capsys.readouterr().err
    assert _sample(fitted_chair, grasp_file, out, "--rerun", out.with_suffix(".txt")) == 2
    assert _sample(fitted_chair, grasp_file, out, "--model", fitted_chair) == 0  # sound
    assert not list(grasp_file.parent.glob("*.partial"))
    with pytest.raises(OutputError, match="is also --out"):
        check_outputs({"--out": out, "--rerun": grasp_file.parent / "x/../run.mcap"}, {},
                      overwrite=True)


def test_existing_outputs_need_overwrite(fitted_chair, grasp_file, capsys):
    out = grasp_file.parent / "run.mcap"
    assert _sample(fitted_chair, grasp_file, out, "--seed", "1") == 0
    first = out.read_bytes()
    capsys.readouterr()
    assert _sample(fitted_chair, grasp_file, out, "--seed", "2") == 2
    assert "run.mcap exists; pass --overwrite" in capsys.readouterr().err
    assert out.read_bytes() == first
    assert _sample(fitted_chair, grasp_file, out, "--seed", "2", "--overwrite") == 0
    assert read_run(out).metadata["seed"] == 2


def test_a_second_run_on_the_same_output_is_refused_while_the_first_writes(
        fitted_chair, grasp_file, capsys):
    out = grasp_file.parent / "run.mcap"
    first = StagedFile(out)  # another run, holding the output's lock
    try:
        assert _sample(fitted_chair, grasp_file, out, "--overwrite") == 2
        assert "another run is writing it now" in capsys.readouterr().err
    finally:
        first.abandon()
    # What a killed run leaves (an unlocked, non-empty .partial) is kept unless --overwrite.
    first.partial.write_bytes(b"steps of a killed run")
    assert _sample(fitted_chair, grasp_file, out) == 2
    assert "left from a run that stopped" in capsys.readouterr().err
    assert first.partial.read_bytes() == b"steps of a killed run"
    assert _sample(fitted_chair, grasp_file, out, "--overwrite") == 0
    assert read_run(out).complete and not first.partial.exists()


def _steps_written(partial) -> int:
    """Steps readable so far from a log being written."""
    try:
        return len(read_run(partial).steps)
    except (OSError, ValueError):
        return 0


def test_ctrl_c_leaves_the_partial_log_and_one_line(fitted_chair, grasp_file):
    out = grasp_file.parent / "run.mcap"
    partial = out.with_name("run.mcap.partial")
    proc = subprocess.Popen(
        [sys.executable, "-m", "cgdf.cli", "sample", str(grasp_file), "--model",
         str(fitted_chair), "--out", str(out), "--n-grasps", "4", "--steps", "400",
         "--fit-steps", "1", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and _steps_written(partial) < 2:
        time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "cgdf sample: interrupted" in stderr
    assert f"its log so far: {partial}" in stderr
    assert not out.exists() and not out.with_suffix(".h5").exists()
    log = read_run(partial)
    assert 0 < len(log.steps) < 401 and not log.complete


def test_sizes_thresholds_and_indices_are_checked_before_sampling(fitted_chair, grasp_file,
                                                                 capsys):
    out = grasp_file.parent / "run.mcap"
    assert _sample(fitted_chair, grasp_file, out, "--n-grasps", "1000000000") == 2
    err = capsys.readouterr().err
    assert "--n-grasps 1000000000 would take about" in err and "GB available" in err
    assert _sample(fitted_chair, grasp_file, out, "--threshold", "nan") == 2
    assert "--threshold must be a finite energy" in capsys.readouterr().err
    regions = grasp_file.parent / "regions.json"
    for bad in ([1.5, 2], [True, 3]):
        regions.write_text(json.dumps({"regions": [{"kind": "indices", "indices": bad}]}))
        assert _sample(fitted_chair, grasp_file, out, "--region-file", regions) == 2
        assert "region indices: expected integers" in capsys.readouterr().err
    assert not out.exists() and not list(grasp_file.parent.glob("*.partial"))


def test_a_checkpoint_asking_for_a_huge_model_is_refused(fitted_chair, tmp_path):
    import torch

    from cgdf.model.checkpoint import HASH_KEY, CheckpointError, content_hash, load_model

    payload = torch.load(fitted_chair, weights_only=True)
    payload["model_config"] = {**payload["model_config"], "plane_resolution": 100_000}
    payload[HASH_KEY] = content_hash(payload)
    torch.save(payload, tmp_path / "huge.pt")
    with pytest.raises(CheckpointError, match="plane_resolution must be <= 256"):
        load_model(tmp_path / "huge.pt")


def test_a_mesh_in_millimetres_gets_a_hint_and_scale_fixes_it(fitted_chair, tmp_path, capsys):
    import h5py
    import trimesh

    bar = trimesh.creation.box((0.5, 0.06, 0.06))
    bar.apply_scale(1000.0)  # the same bar, in millimetres
    mesh = tmp_path / "bar_mm.obj"
    bar.export(mesh)
    assert _sample(fitted_chair, mesh, tmp_path / "mm.mcap") == 0
    err = capsys.readouterr().err
    assert "bar_mm is 500 m across" in err and "is this mesh in millimetres? pass --scale 0.001" \
        in err
    assert _sample(fitted_chair, mesh, tmp_path / "m.mcap", "--scale", "0.001") == 0
    assert "warning" not in capsys.readouterr().err
    assert read_run(tmp_path / "m.mcap").metadata["scale"] == 0.001
    with h5py.File(tmp_path / "m.h5") as f:
        assert f["object/scale"][()] == 0.001
        assert abs(f["cgdf/samples/poses"][0, :, :3, 3]).max() < 1.0  # metres, not millimetres
    assert _sample(fitted_chair, mesh, tmp_path / "x.mcap", "--scale", "-1") == 2
