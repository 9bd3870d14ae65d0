"""Damaged run logs are read as far as they are sound and never silently different: every chunk's
checksum is checked, a damaged chunk is named with its byte offset and steps and skipped, and
``complete`` means every step from 0 to the final record is there once."""

from __future__ import annotations

import random

import numpy as np
import pytest

from cgdf.runlog.mcap_log import RunLogError, read_run


def _same(a, b) -> bool:
    """Whether two reads of a run hold the same steps, final record, metadata and object."""
    if len(a.steps) != len(b.steps) or (a.final is None) != (b.final is None):
        return False
    for x, y in zip(a.steps, b.steps):
        if (x.step, x.k, x.sigma, x.step_size) != (y.step, y.k, y.sigma, y.step_size):
            return False
        if not all(np.array_equal(getattr(x, f), getattr(y, f), equal_nan=True) for f in
                   ("object_from_grasp", "e_full", "e_part", "active_part", "grad_norm")):
            return False
    if a.final is not None and not (
            np.array_equal(a.final.object_from_grasp, b.final.object_from_grasp)
            and np.array_equal(a.final.kept, b.final.kept)
            and a.final.summary == b.final.summary):
        return False
    return (a.metadata == b.metadata and np.array_equal(a.cloud, b.cloud)
            and all(np.array_equal(p, q) for p, q in zip(a.regions, b.regions)))


def _chunks(path) -> list[tuple[int, int]]:
    """``(offset, length)`` of every chunk record in the file."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    out = []
    with open(path, "rb") as f:
        offset = f.tell()
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Chunk):
                out.append((offset, f.tell() - offset))
            offset = f.tell()
    return out


def test_every_flipped_byte_is_read_identically_or_reported(runs, tmp_path):
    original = read_run(runs["a"])
    assert original.complete and not original.problems
    data = runs["a"].read_bytes()
    rng = random.Random(0)
    outcomes = {"identical": 0, "reported": 0, "refused": 0}
    for i in range(200):
        flipped = bytearray(data)
        at = rng.randrange(len(flipped))
        flipped[at] ^= 1 << rng.randrange(8)
        path = tmp_path / "flipped.mcap"
        path.write_bytes(bytes(flipped))
        try:
            log = read_run(path)
        except RunLogError:
            outcomes["refused"] += 1
            continue
        if log.problems:
            outcomes["reported"] += 1
            assert not log.complete, f"byte {at}: problems but complete"
        else:
            assert _same(log, original), f"byte {at}: read differently, nothing reported"
            assert log.complete
            outcomes["identical"] += 1
    # The first chunk (the run record: object, mesh, regions) is a large part of a small log;
    # damage there refuses the file, damage elsewhere is reported.
    assert outcomes["reported"] > 20 and outcomes["refused"] > 20, outcomes


def test_a_damaged_chunk_is_named_and_skipped_and_the_rest_read(runs, tmp_path, capsys):
    original = read_run(runs["a"])
    chunks = _chunks(runs["a"])
    offset, length = chunks[len(chunks) // 2]
    data = bytearray(runs["a"].read_bytes())
    data[offset + length - 5] ^= 0xFF  # inside the chunk's compressed records
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    log = read_run(path)
    assert not log.complete
    (problem,) = [p for p in log.problems if "chunk at byte" in p]
    assert f"the chunk at byte {offset} (steps " in problem and "skipped" in problem
    lost = {s.step for s in original.steps} - {s.step for s in log.steps}
    assert lost and f"missing {min(lost)}" in " ".join(log.problems)
    kept = {s.step: s for s in log.steps}
    for s in original.steps:
        if s.step in kept:
            assert np.array_equal(kept[s.step].object_from_grasp, s.object_from_grasp)
    from explorer.cli import main as explore

    assert explore([str(path), "--summary"]) == 0
    out = capsys.readouterr().out
    assert "(incomplete)" in out and f"! the chunk at byte {offset}" in out
    from cgdf.cli import main as cgdf

    assert cgdf(["eval", str(path), "--metrics", "tg,se"]) == 0
    assert f"! run log: the chunk at byte {offset}" in capsys.readouterr().out


def test_a_run_with_a_missing_step_is_not_complete(model_and_chair, tmp_path):
    from cgdf.runlog.mcap_log import McapRunLog
    from cgdf.runlog.records import RunEnd, RunInfo, RunSummary, StepRecord

    chair = model_and_chair
    log = McapRunLog(tmp_path / "gap.mcap")
    log.start(RunInfo({"threshold": 0.0}, chair.cloud))
    poses = np.tile(np.eye(4), (1, 2, 1, 1))
    e = np.zeros((1, 2))
    for step in (0, 1, 3):
        log.step(StepRecord(step, 1.0, 0.1, 0.01, poses, e, e * np.nan, e > 0, e))
    log.finish(RunEnd(poses, e, e, e < 1, None, np.zeros((0, 1), int), np.zeros(0),
                      RunSummary(grasps=2, threshold=0.0, kept=1.0, steps=4, sets=0)))
    log.close()
    back = read_run(tmp_path / "gap.mcap")
    assert not back.complete and [s.step for s in back.steps] == [0, 1, 3]
    assert any("missing 2" in p for p in back.problems)
    assert any("counts 4 steps, the file holds 3" in p for p in back.problems)


@pytest.fixture
def model_and_chair():
    from cgdf.objects import make_procedural
    from cgdf.sampling.inputs import from_object

    return from_object(make_procedural("chair", 0))
