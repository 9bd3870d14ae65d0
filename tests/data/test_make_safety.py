"""``dataset make`` in a directory that already holds a dataset, and when it is killed: no
workers outliving the command, no stale files kept as done, one rejection line per object."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
import trimesh

from cgdf.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _group(pgid: int) -> dict[int, tuple[int, str, float, str]]:
    """Live processes of process group ``pgid``: pid -> (ppid, state, CPU seconds, cmdline)."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[2]) == pgid and fields[0] != "Z":  # a zombie is dead, just not reaped
            cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
            found[int(entry)] = (int(fields[1]), fields[0], cpu, cmdline)
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_make_leaves_no_worker_labelling(tmp_path):
    out = tmp_path / "ds"
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "OMP_NUM_THREADS": "1"}
    # DA²'s full budget per object: each takes far longer than this test waits.
    cli = subprocess.Popen(
        [sys.executable, "-m", "cgdf.cli", "dataset", "make", "--out", str(out),
         "--procedural", "6", "--workers", "2", "--no-progress"],
        start_new_session=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while True:  # until both workers are past their imports, into labelling
            group = _group(cli.pid)
            workers = [p for p, (ppid, _, cpu, cmd) in group.items()
                       if ppid == cli.pid and "spawn_main" in cmd and cpu >= 1.0]
            if len(workers) == 2:
                break
            assert cli.poll() is None, "dataset make ended before its workers labelled"
            assert time.monotonic() < deadline, f"no two labelling workers: {group}"
            time.sleep(0.2)
        os.kill(cli.pid, signal.SIGKILL)
        cli.wait()
        deadline = time.monotonic() + 5
        while _group(cli.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _group(cli.pid) == {}
        files = sorted((out / "grasps").iterdir())
        time.sleep(1.0)
        assert sorted((out / "grasps").iterdir()) == files
        assert not list((out / "grasps").glob("*.h5"))
    finally:
        for pid in _group(cli.pid):  # this test's own process group only
            os.kill(pid, signal.SIGKILL)
        if cli.poll() is None:
            cli.kill()
            cli.wait()


@pytest.fixture
def meshes(tmp_path):
    trimesh.creation.box(extents=(0.5, 0.06, 0.05)).export(tmp_path / "bar.stl")
    (tmp_path / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    return ["--meshes", str(tmp_path / "*.stl"), "--meshes", str(tmp_path / "*.obj")]


def _make(out: Path, meshes: list[str], *extra: str) -> int:
    return main(["dataset", "make", "--out", str(out), *meshes, "--no-progress", *extra])


def _pairs(path: Path) -> int:
    with h5py.File(path) as f:
        return f["grasps/transforms"].shape[0]


def _target(path: Path) -> int:
    """The pairs per object the file was made for."""
    with h5py.File(path) as f:
        return json.loads(f["cgdf"].attrs["config"])["target_pairs"]


def _rejected(out: Path) -> list[str]:
    return [json.loads(line)["name"] for line in (out / "rejected.jsonl").read_text().splitlines()]


def test_rerun_with_other_pairs_is_refused_until_overwrite(tmp_path, meshes, capsys):
    out = tmp_path / "ds"
    bar = out / "grasps" / "bar.h5"
    assert _make(out, meshes, "--pairs", "30") == 0
    assert _pairs(bar) == 30
    before = bar.stat().st_mtime_ns
    capsys.readouterr()

    assert _make(out, meshes, "--pairs", "15") == 2
    err = capsys.readouterr().err
    assert "pairs 30 -> 15" in err and "--overwrite" in err and "new --out" in err
    assert len(err.strip().splitlines()) == 1
    assert json.loads((out / "make.json").read_text())["settings"]["config"]["target_pairs"] == 30
    # Without make.json (a run of an older version killed before writing it) the files say it.
    (out / "make.json").unlink()
    assert _make(out, meshes, "--pairs", "15", "--seed", "1") == 2
    err = capsys.readouterr().err
    assert "1 grasp files made with other settings" in err
    assert "pairs 30 -> 15" in err and "seed" in err
    assert bar.stat().st_mtime_ns == before and _pairs(bar) == 30

    assert _make(out, meshes, "--pairs", "15", "--overwrite") == 0
    assert "1 labelled, 0 already done, 1 rejected" in capsys.readouterr().out
    assert _pairs(bar) == 15 and bar.stat().st_mtime_ns != before
    assert _target(bar) == 15
    with h5py.File(bar) as f:
        assert f["cgdf"].attrs["scale_rule"] == "da2"
    assert not list(out.rglob("*.part"))
    assert _rejected(out) == ["broken"]


def test_same_settings_resume_and_keep_one_rejection_per_object(tmp_path, meshes, capsys):
    out = tmp_path / "ds"
    assert _make(out, meshes, "--pairs", "15") == 0
    bar = out / "grasps" / "bar.h5"
    before = bar.stat().st_mtime_ns
    assert _rejected(out) == ["broken"]
    capsys.readouterr()
    assert _make(out, meshes, "--pairs", "15") == 0
    assert "0 labelled, 1 already done, 1 rejected" in capsys.readouterr().out
    assert bar.stat().st_mtime_ns == before
    assert _rejected(out) == ["broken"]
    # A run over the bar alone skips it and keeps the rejection of the object it was not given.
    assert _make(out, meshes[:2], "--pairs", "15") == 0
    assert _rejected(out) == ["broken"]
    # Another scale rule for the mesh files is another dataset too.
    assert _make(out, meshes, "--pairs", "15", "--scale-rule", "fit") == 2
    assert "scale-rule da2 -> fit" in capsys.readouterr().err


def test_overwrite_interrupted_between_shards_is_finished_by_a_plain_rerun(tmp_path, capsys):
    for k in range(2):
        trimesh.creation.box(extents=(0.4 + 0.05 * k, 0.06, 0.05)).export(tmp_path / f"b{k}.stl")
    meshes = ["--meshes", str(tmp_path / "*.stl")]
    out = tmp_path / "ds"
    assert _make(out, meshes, "--pairs", "12") == 0
    # Only shard 0 is recomputed, as if the --overwrite run was killed before b1.
    assert _make(out, meshes, "--pairs", "10", "--overwrite", "--shard", "0/2") == 0
    files = [out / "grasps" / f"b{k}.h5" for k in range(2)]
    assert [_target(f) for f in files] == [10, 12]
    before = [f.stat().st_mtime_ns for f in files]
    capsys.readouterr()
    # The directory now declares pairs 10: the rerun redoes b1 instead of keeping or refusing it.
    assert _make(out, meshes, "--pairs", "10") == 0
    assert "1 labelled, 1 already done" in capsys.readouterr().out
    assert [_target(f) for f in files] == [10, 10] and all(_pairs(f) <= 10 for f in files)
    assert files[0].stat().st_mtime_ns == before[0] != files[1].stat().st_mtime_ns


def test_overwrite_drops_the_file_of_an_object_now_rejected(tmp_path, capsys):
    mesh = tmp_path / "bar.obj"
    trimesh.creation.box(extents=(0.5, 0.06, 0.05)).export(mesh)
    out = tmp_path / "ds"
    assert _make(out, ["--meshes", str(mesh)], "--pairs", "10") == 0
    assert (out / "grasps" / "bar.h5").is_file() and (out / "meshes" / "bar.obj").is_file()
    mesh.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    assert _make(out, ["--meshes", str(mesh)], "--pairs", "12", "--overwrite") == 0
    assert "0 labelled, 0 already done, 1 rejected" in capsys.readouterr().out
    # The old labels must not stay in the split as if made with the new settings.
    assert not (out / "grasps" / "bar.h5").exists() and not (out / "meshes" / "bar.obj").exists()
    split = json.loads((out / "split.json").read_text())
    assert not any(split[k] for k in ("train", "val", "test", "test_category"))
    assert _rejected(out) == ["bar"]
