"""Nothing is written over what the user did not name as output: outputs that are inputs or each
other are refused, existing ones need --overwrite, a second run on the same output is refused
while the first writes it, and an interrupted run leaves only its .partial (and one line)."""

from __future__ import annotations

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
    while time.monotonic() < deadline and (not partial.exists()
                                           or partial.stat().st_size < 20_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "cgdf sample: interrupted" in stderr
    assert f"its log so far: {partial}" in stderr
    assert not out.exists() and not out.with_suffix(".h5").exists()
    log = read_run(partial)
    assert 0 < len(log.steps) < 401 and not log.complete
