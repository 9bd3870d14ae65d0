"""The samplers on a procedural chair and a box with a tiny fitted model: every mode runs,
part guidance finds the target, the run log holds every step exactly (also when the run is cut
short), the rerun recording reads back, arm sets are valid, and seeds reproduce."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from cgdf import kin
from cgdf.model.checkpoint import load_model
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.runlog.mcap_log import McapRunLog, RunLogError, read_run
from cgdf.runlog.sink import FanOut
from cgdf.grasp import assemble
from cgdf.sampling.inputs import from_object, load_input
from cgdf.sampling.regions import random_regions
from cgdf.sampling.run import run
from cgdf.sampling.sampler import SamplerConfig

SHORT = LangevinSchedule(steps=30, fit_steps=10)


@pytest.fixture(scope="module")
def chair(chair_only):
    from cgdf.data.grasp_file import read_grasp_file

    return from_object(read_grasp_file(chair_only / "grasps" / "chair_000000.h5").mesh, seed=0)


@pytest.fixture(scope="module")
def model(fitted_chair):
    m, meta = load_model(fitted_chair)
    return m, meta["energy_threshold"]


class ListSink:
    def __init__(self):
        self.records, self.info, self.end = [], None, None

    def start(self, info):
        self.info = info

    def step(self, record):
        self.records.append(record)

    def finish(self, end):
        self.end = end

    def close(self):
        pass


class StopAfter(ListSink):
    """Interrupts the run after ``k`` steps, as a kill would."""

    def __init__(self, k):
        super().__init__()
        self.k = k

    def step(self, record):
        super().step(record)
        if len(self.records) == self.k:
            raise KeyboardInterrupt


def _run(model, inp, regions, guidance, n=48, seed=0, sink=None, start="region", **kw):
    m, threshold = model
    config = SamplerConfig(n_grasps=n, guidance=guidance, schedule=SHORT, seed=seed, start=start)
    return run(m, inp.cloud, regions, config, threshold=threshold, sink=sink, mesh=inp.mesh(), **kw)


def test_constrained_runs_start_in_their_regions_box(model, chair):
    from cgdf.grasp import grasp_centers

    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(4))
    margin = SamplerConfig.margin
    starts = {}
    for start in ("region", "object"):
        sink = ListSink()
        _run(model, chair, regions, "part", n=64, sink=sink, start=start)
        starts[start] = grasp_centers(sink.records[0].object_from_grasp)  # (2, 64, 3)
    for i, r in enumerate(regions):
        lo, hi = chair.cloud[r].min(axis=0) - margin, chair.cloud[r].max(axis=0) + margin
        inside = ((starts["region"][i] >= lo - 1e-6) & (starts["region"][i] <= hi + 1e-6)).all()
        assert inside
        # The paper's start spreads over the object, much of it outside a region's box.
        outside = ~((starts["object"][i] >= lo) & (starts["object"][i] <= hi)).all(axis=1)
        assert outside.mean() > 0.2
    lo, hi = chair.cloud.min(axis=0) - margin, chair.cloud.max(axis=0) + margin
    assert ((starts["object"] >= lo - 1e-6) & (starts["object"] <= hi + 1e-6)).all()
    with pytest.raises(ValueError, match="start: expected one of"):
        SamplerConfig(start="surface")


def test_noise_falls_linearly_over_the_annealed_steps():
    ramp = LangevinSchedule(steps=4, fit_steps=2, noise_start=0.5, noise_end=0.2)
    assert [p[2] for p in ramp.phases()] == pytest.approx([0.5, 0.4, 0.3, 0.2, 0.0, 0.0])
    one = LangevinSchedule(steps=1, fit_steps=0, noise_start=0.5, noise_end=0.2)
    assert one.phases()[0][2] == 0.2
    default = LangevinSchedule()
    assert (default.noise_at(0), default.noise_at(default.steps - 1)) == (0.5, 0.2)


def test_part_guidance_puts_grasps_on_the_target(model, chair):
    regions = random_regions(chair.cloud, 1, 100, np.random.default_rng(3))
    free = _run(model, chair, [], "none")
    part = _run(model, chair, regions, "part")
    naive = _run(model, chair, regions, "naive")
    from cgdf.grasp import target_grasps

    free_on = target_grasps(free.result.object_from_grasp[0], chair.cloud[regions[0]]).mean()
    # Unconstrained samples also gather where this chair's grasps are (a quarter land on the
    # region with the default noise ramp), so the margin is asked for both ways.
    on = part.summary.on_target
    assert on > 2 * free_on and on > free_on + 0.25, (free_on, part.summary)
    assert naive.summary.on_target > free_on
    for out in (free, part, naive):
        assert out.result.object_from_grasp.shape[1:] == (48, 4, 4)
        assert np.isfinite(out.result.e_full).all()
    assert np.isnan(free.result.e_part).all() and np.isfinite(part.result.e_part).all()


def test_run_log_holds_every_step_bit_exact(model, chair, tmp_path):
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(1))
    memory = ListSink()
    log = McapRunLog(tmp_path / "run.mcap", marker_every=3)
    out = _run(model, chair, regions, "part", n=16, sink=FanOut(log, memory),
               mesh_arrays=(chair.vertices, chair.faces), metadata={"seed": 0})
    log.close()
    back = read_run(tmp_path / "run.mcap")
    assert back.complete and not back.problems
    assert len(back.steps) == len(memory.records) == len(SHORT.phases())
    for logged, rec in zip(back.steps, memory.records):
        assert logged.step == rec.step and logged.k == rec.k
        assert logged.object_from_grasp.shape == (2, 16, 4, 4)
        assert np.array_equal(logged.object_from_grasp, rec.object_from_grasp)
        assert np.array_equal(logged.e_full, rec.e_full.astype(np.float32))
        assert np.array_equal(logged.e_part, rec.e_part.astype(np.float32))
        assert np.array_equal(logged.active_part, rec.active_part)
    assert np.array_equal(back.final.object_from_grasp, out.result.object_from_grasp)
    assert np.array_equal(back.cloud, chair.cloud)
    assert all(np.array_equal(a, b) for a, b in zip(back.regions, regions))
    assert np.array_equal(back.mesh_faces, chair.faces)
    assert back.summary.sets == len(out.sets) and back.metadata["seed"] == 0
    # The active branch is the larger energy, and part guidance steers by it.
    last = memory.records[-1]
    assert np.array_equal(last.active_part, last.e_part > last.e_full)


def test_rerun_loader_reads_our_foxglove_channels(model, chair, tmp_path):
    from rerun.chunk import McapReader

    import pyarrow as pa

    log = McapRunLog(tmp_path / "run.mcap")
    regions = random_regions(chair.cloud, 1, 100, np.random.default_rng(1))
    _run(model, chair, regions, "part", n=8, sink=log, mesh_arrays=(chair.vertices, chair.faces))
    log.close()
    chunks = list(McapReader(str(tmp_path / "run.mcap")).stream())
    entities = {c.entity_path for c in chunks}
    assert {"/object/cloud", "/object/region_0", "/grasps/region_0", "/markers", "/object/mesh",
            "/tf"} <= entities
    # rerun reads the frame transform, and its log-time axis starts at the run, not in 1970.
    tf = next(c.to_record_batch() for c in chunks if c.entity_path == "/tf" and not c.is_static)
    assert tf.column("Transform3D:parent_frame").to_pylist() == [["world"]]
    assert tf.column("Transform3D:child_frame").to_pylist() == [["object"]]
    start = tf.column("message_log_time").cast(pa.int64()).to_pylist()[0]
    assert start == log.anchor_ns and start > 1_577_836_800 * 10**9  # after 2020-01-01


def test_interrupted_run_leaves_its_finished_steps(model, chair, tmp_path):
    path = tmp_path / "cut.mcap"
    log = McapRunLog(path)
    with pytest.raises(KeyboardInterrupt):
        _run(model, chair, [], "none", n=8, sink=FanOut(log, StopAfter(7)))
    # Drop the file without finishing it: no index or footer, as when the process is killed.
    log._file.close()
    assert not path.exists()  # never a half-file under the real name
    back = read_run(log.written)
    assert log.written == path.with_name("cut.mcap.partial")
    assert len(back.steps) == 7 and [s.step for s in back.steps] == list(range(7))
    assert not back.complete and back.final is None
    assert any("no index" in p for p in back.problems)
    assert any("stopped after 7 step" in p for p in back.problems)


def test_truncated_and_foreign_files(model, chair, tmp_path):
    path = tmp_path / "run.mcap"
    log = McapRunLog(path)
    _run(model, chair, [], "none", n=8, sink=log)
    log.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    back = read_run(cut)
    assert 0 < len(back.steps) < len(SHORT.phases()) and not back.complete
    assert any("ends inside a record" in p or "no index" in p for p in back.problems)
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    with pytest.raises(RunLogError, match="not an MCAP file"):
        read_run(text)
    from cgdf.runlog.json_log import JsonMcapLog

    other = JsonMcapLog(tmp_path / "train.mcap")
    other.log("/train", 1, {"loss": 1.0})
    other.close()
    with pytest.raises(RunLogError, match="not a cgdf run log"):
        read_run(tmp_path / "train.mcap")
    with pytest.raises(FileNotFoundError):
        read_run(tmp_path / "none.mcap")


def test_rerun_recording_reads_back(model, chair, tmp_path):
    from rerun.chunk import RrdReader

    from cgdf.runlog.rerun_log import RerunRunLog

    sink = RerunRunLog(tmp_path / "run.rrd")
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(1))
    _run(model, chair, regions, "part", n=8, sink=sink, mesh_arrays=(chair.vertices, chair.faces))
    sink.close()
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(tmp_path / "run.rrd")).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/grasps/region_1/markers"] == len(SHORT.phases())
    assert rows["/energy/region_0/e_part_mean"] == len(SHORT.phases())
    expected = {"/object/cloud", "/object/mesh", "/object/region_0", "/final/region_0"}
    assert expected <= rows.keys()


def test_same_seed_same_grasps(model, chair):
    regions = random_regions(chair.cloud, 1, 100, np.random.default_rng(1))
    a = _run(model, chair, regions, "part", n=8, seed=4).result.object_from_grasp
    b = _run(model, chair, regions, "part", n=8, seed=4).result.object_from_grasp
    c = _run(model, chair, regions, "part", n=8, seed=5).result.object_from_grasp
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_arm_sets_keep_grippers_apart_and_rank_by_energy(model, chair):
    regions = random_regions(chair.cloud, 2, 100, np.random.default_rng(1))
    out = _run(model, chair, regions, "part")
    for s in out.sets:  # the run's sets use kept grasps only
        assert all(out.result.kept[r, g] for r, g in enumerate(s.grasps))
    sets = assemble(out.result.object_from_grasp, out.result.e_full, max_sets=50)
    assert len(sets) == 50
    hand = kin.Gripper.named("da2")
    energies = [s.energy for s in sets]
    assert energies == sorted(energies)
    for s in sets:
        assert not hand.overlaps(s.object_from_grasp[:1], s.object_from_grasp[1:]).any()
        centers = s.object_from_grasp[:, :3, :3] @ hand.grasp_center + s.object_from_grasp[:, :3, 3]
        assert np.linalg.norm(centers[0] - centers[1]) >= 0.05
        energies = [out.result.e_full[r, g] for r, g in enumerate(s.grasps)]
        assert s.energy == pytest.approx(sum(energies))
    ranked = assemble(out.result.object_from_grasp, out.result.e_full, out.result.kept,
                      mesh=chair.mesh())
    closed = [s.fc_closed for s in ranked]
    assert closed == sorted(closed, reverse=True)  # closed sets first
    one = assemble(out.result.object_from_grasp[:1], out.result.e_full[:1])
    assert one and one[0].object_from_grasp.shape == (1, 4, 4)


def test_box_mesh_file_and_collision_rejection(model, tmp_path):
    box = trimesh.creation.box(extents=(0.5, 0.08, 0.06))
    box.export(tmp_path / "bar.stl")
    inp = load_input(tmp_path / "bar.stl")
    assert inp.has_mesh and inp.cloud.shape == (1000, 3)
    regions = random_regions(inp.cloud, 2, 100, np.random.default_rng(0))
    out = _run(model, inp, regions, "part", n=16, reject_collisions=True)
    assert out.summary.collisions_rejected and out.summary.collision_free is not None
    for s in out.sets:
        assert all(out.collision_free[r, g] for r, g in enumerate(s.grasps))
    np.save(tmp_path / "bar.npy", inp.cloud)
    cloud_only = load_input(tmp_path / "bar.npy")
    assert not cloud_only.has_mesh
    trimesh.PointCloud(inp.cloud).export(tmp_path / "bar_points.ply")
    ply = load_input(tmp_path / "bar_points.ply")
    assert not ply.has_mesh and np.allclose(np.sort(ply.cloud, axis=0), np.sort(inp.cloud, axis=0))
    with pytest.raises(ValueError, match="ranking by force closure needs the object's mesh"):
        _run(model, cloud_only, regions, "part", n=4, rank_by="force_closure")
    with pytest.raises(ValueError, match="needs the object's mesh"):
        _run(model, cloud_only, regions, "part", n=4, reject_collisions=True)


def test_guidance_and_regions_must_agree(model, chair):
    with pytest.raises(ValueError, match="unconstrained sampling takes guidance 'none'"):
        _run(model, chair, [], "part", n=4)
    with pytest.raises(ValueError, match=r"cloud: expected shape \(N, 3\)"):
        m, t = model
        run(m, np.zeros((0, 3)), [], SamplerConfig(guidance="none"), threshold=t)


def test_sample_command_writes_log_grasps_and_summary(fitted_chair, chair_only, tmp_path, capsys):
    import h5py

    from cgdf.cli import main

    regions = tmp_path / "regions.json"
    regions.write_text(json.dumps({"regions": [{"kind": "part", "name": "seat", "part": "seat"},
                                               {"kind": "random", "name": "anywhere", "k": 80}]}))
    out = tmp_path / "runs" / "run.mcap"
    h5 = chair_only / "grasps" / "chair_000000.h5"
    assert main(["sample", str(h5), "--model", str(fitted_chair), "--out", str(out),
                 "--region-file", str(regions), "--n-grasps", "12", "--steps", "8",
                 "--fit-steps", "2", "--noise-scale", "0.3", "--rerun", str(tmp_path / "run.rrd"),
                 "--no-progress", "--rank", "force-closure", "--threshold", "1e9"]) == 0
    text = capsys.readouterr().out
    assert "on target" in text and "next: cgdf-explore" in text and "force-closed" in text
    back = read_run(out)
    assert back.complete and back.region_names == ["seat", "anywhere"]
    schedule = back.metadata["sampler"]["schedule"]
    assert (schedule["steps"], schedule["fit_steps"], schedule["noise_start"],
            schedule["noise_end"]) == (8, 2, 0.3, 0.3)
    with h5py.File(out.with_suffix(".h5")) as f:
        assert f["cgdf/samples/poses"].shape == (2, 12, 4, 4)
        assert f["grasps/transforms"].shape[1:] == (2, 4, 4)
    assert main(["sample", str(h5), "--model", str(fitted_chair), "--out", str(out),
                 "--region-file", str(regions)]) == 2
    assert "run.mcap exists; pass --overwrite" in capsys.readouterr().err
    assert main(["sample", str(h5), "--model", str(fitted_chair), "--out", str(out),
                 "--region-file", str(tmp_path / "none.json"), "--overwrite"]) == 2
    assert "no such region file" in capsys.readouterr().err
    regions.write_text(json.dumps({"regions": [{"kind": "part", "part": "wheel"}]}))
    assert main(["sample", str(h5), "--model", str(fitted_chair), "--out", str(out),
                 "--region-file", str(regions), "--overwrite"]) == 2
    assert "no part 'wheel'" in capsys.readouterr().err
    shutil.rmtree(tmp_path / "runs")


def test_a_diverging_update_stops_the_run_at_its_step():
    import torch

    from cgdf.diffusion.langevin import NonFiniteSampling, initial_grasps_around, langevin

    calls = []

    def bowl(c, r, k):  # a quadratic energy whose gradient turns NaN at its seventh evaluation
        calls.append(len(calls))
        grad = torch.cat([2 * c, torch.zeros_like(c)], dim=-1)
        return (c**2).sum(-1), grad * (float("nan") if len(calls) > 6 else 1.0)

    g = torch.Generator().manual_seed(0)
    c0, r0 = initial_grasps_around(torch.rand(1, 50, 3, generator=g), 4, g, 0.05)
    seen = []
    with pytest.raises(NonFiniteSampling, match="sampling step 3 .* not finite"):
        langevin(bowl, c0, r0, 0.125, LangevinSchedule(steps=5, fit_steps=2), g,
                 on_step=lambda state: seen.append(state.step))
    assert seen == [0, 1, 2, 3]  # two evaluations per step; the log keeps the steps before


@pytest.mark.parametrize("flags, message", [
    (["--fit-step", "inf"], "fit_step must be in (0, 1.0], got inf"),
    (["--noise-scale", "1e30"], "noise_start must be in [0, 5.0], got 1e+30"),
    (["--steps", "0"], "--steps must be >= 1"),
])
def test_schedules_out_of_range_are_refused(fitted_chair, chair_only, tmp_path, capsys, flags,
                                            message):
    from cgdf.cli import main

    h5 = chair_only / "grasps" / "chair_000000.h5"
    assert main(["sample", str(h5), "--model", str(fitted_chair), "--out",
                 str(tmp_path / "run.mcap"), *flags]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run.mcap").exists()
