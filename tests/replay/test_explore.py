"""cgdf-explore on real short runs: runs named by what differs, a blueprint built for comparison,
marker colours on one scale, tracked grasps, summaries and diffs that hold for any two runs, and
bad files reported."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from rerun.chunk import RrdReader

from cgdf.runlog.mcap_log import read_run
from explorer.cli import main
from explorer.colours import EnergyScale, status_colours
from explorer.recording import blueprint
from explorer.runs import load_runs
from explorer.stats import STATUS, run_stats


def _rows(path):
    rows, timelines = {}, set()
    for chunk in RrdReader(str(path)).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        timelines.update(chunk.timeline_names)
    return rows, timelines


def _column(path, entity: str, column: str) -> dict[int, list]:
    """Per ``diffusion_step``: the logged values of one component of one entity."""
    out = {}
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if column not in batch.schema.names or "diffusion_step" not in batch.schema.names:
            continue
        for step, value in zip(batch.column("diffusion_step").to_pylist(),
                               batch.column(column).to_pylist()):
            out[step] = value
    return out


def _views(container) -> list:
    """Every view of a blueprint container, depth first."""
    found = []
    for item in getattr(container, "contents", []) or []:
        if hasattr(item, "class_identifier"):
            found.append(item)
        else:
            found += _views(item)
    return found


def test_runs_are_named_by_the_settings_that_differ(runs):
    a, b = load_runs([runs["a"], runs["b"]])
    assert (a.label, b.label) == ("seed=1", "seed=2") and a.colour != b.colour
    part, free = load_runs([runs["a"], runs["free"]])
    assert part.label.startswith("guidance=part") and free.label.startswith("guidance=none")
    # Same settings, same file stem: told apart by their paths.
    x, y = load_runs([runs["a"], runs["a_again"]])
    assert (x.label, y.label) == ("a", "a_again")
    short, long_ = load_runs([runs["a"], runs["long"]])
    # The default recall of strays follows the schedule, so it differs too.
    assert (short.label, long_.label) == ("steps=6, reseed=strays 5", "steps=10, reseed=strays 9")
    # Every `cgdf sample` writing run.mcap: stems collide, the differing setting names them.
    p, q = load_runs([runs["a"], runs["other"]])
    assert p.label == "guidance=part, n_grasps=8, regions=2" and p.key != q.key


def test_blueprint_has_a_view_per_run_and_a_line_per_run_in_every_plot(runs):
    loaded = load_runs([runs["a"], runs["free"]])
    stats = [run_stats(r.log) for r in loaded]
    views = _views(blueprint(loaded, stats, tracks=False).root_container)
    spatial = [v for v in views if v.class_identifier == "3D"]
    assert [str(v.origin) for v in spatial] == [f"/{r.key}" for r in loaded]
    assert [str(v.name) for v in spatial] == [r.label for r in loaded]
    plots = {str(v.name): v for v in views if v.class_identifier == "TimeSeries"}
    assert {"e′ (mean)", "on target", "kept (e under δ)", "colliding with the object",
            "center to surface (m)", "part branch active"} <= set(plots)
    docs = {str(v.origin) for v in views if v.class_identifier == "TextDocument"}
    assert {"/settings", "/legend"} | {f"/{r.key}/run" for r in loaded} <= docs
    assert "e″ (mean)" in plots  # the part-guided run has e″
    kept = str(plots["kept (e under δ)"].contents)
    for r in loaded:
        assert f"/{r.key}/stats/kept" in kept
    # Shares have a fixed 0–1 axis; energies do not.
    assert "[0.0, 1.0]" in str(plots["on target"].properties["ScalarAxis"])
    assert "ScalarAxis" not in plots["e′ (mean)"].properties


def test_recording_holds_every_step_series_and_final_sets(runs, tmp_path, capsys):
    out = tmp_path / "cmp.rrd"
    assert main([str(runs["a"]), str(runs["free"]), "--save", str(out)]) == 0
    assert "/guidance_part" in capsys.readouterr().out
    rows, timelines = _rows(out)
    a, free = load_runs([runs["a"], runs["free"]])
    steps = len(a.log.steps)
    assert rows[f"/{a.key}/grasps/region_0/markers"] == steps
    assert rows[f"/{a.key}/grasps/region_1/markers"] == steps
    assert rows[f"/{free.key}/grasps/region_0/markers"] == steps
    for name in ("e_full_mean", "kept", "on_target", "colliding", "region_distance"):
        assert rows[f"/{a.key}/stats/{name}"] == steps + 1  # + the static series style
    assert f"/{free.key}/stats/on_target" not in rows  # no regions: no TG series
    assert f"/{free.key}/stats/active_part" not in rows  # not part-guided
    n_sets = len(a.log.final.set_grasps)
    assert n_sets > 5 and all(f"/{a.key}/final/sets/{k}" in rows for k in range(1, n_sets + 1))
    assert {"/settings", "/legend"} <= set(rows)
    assert "diffusion_step" in timelines and "noise_level" not in timelines
    # One strip per grasp: hovering names the grasp, its region and energies.
    labels = _column(out, f"/{a.key}/grasps/region_1/markers", "LineStrips3D:labels")
    first = labels[0]
    assert len(first) == 8 and first[3].startswith(f"{a.label} · region_1 grasp 3 · e′ ")
    from explorer.serve import rerun_binary

    verify = subprocess.run([rerun_binary(), "rrd", "verify", str(out)], capture_output=True,
                            text=True)
    assert verify.returncode == 0, verify.stderr


def test_marker_colours_have_one_meaning_across_steps_and_runs(runs, tmp_path):
    out = tmp_path / "energy.rrd"
    assert main([str(runs["a"]), str(runs["b"]), "--save", str(out), "--colour", "energy"]) == 0
    a, b = load_runs([runs["a"], runs["b"]])
    scale = EnergyScale.over([s.e_full for r in (a, b) for s in r.log.steps])
    for run in (a, b):
        colours = _column(out, f"/{run.key}/grasps/region_0/markers", "LineStrips3D:colors")
        for i in (0, len(run.log.steps) - 1):
            logged = np.array(colours[i], dtype=np.uint32)
            expected = scale.colours(run.log.steps[i].e_full[0]).astype(np.uint32)
            packed = (expected[:, 0] << 24) | (expected[:, 1] << 16) | (expected[:, 2] << 8) | 255
            assert np.array_equal(logged, packed)
    # The same energy is the same colour whichever step or run it is in.
    assert np.array_equal(scale.colours(np.array([scale.lo, scale.hi])),
                          scale.colours(np.array([scale.lo - 5, scale.hi + 5])))
    # Status colours: a grasp keeps its final status's colour at every step.
    out = tmp_path / "status.rrd"
    assert main([str(runs["a"]), "--save", str(out)]) == 0
    (run,) = load_runs([runs["a"]])
    status = run_stats(run.log).status
    colours = _column(out, f"/{run.key}/grasps/region_0/markers", "LineStrips3D:colors")
    assert colours[0] == colours[len(run.log.steps) - 1]
    rgb = status_colours(status[0]).astype(np.uint32)
    assert colours[0] == list((rgb[:, 0] << 24) | (rgb[:, 1] << 16) | (rgb[:, 2] << 8) | 255)
    assert set(np.unique(status)) <= set(STATUS)


def test_tracked_grasps_have_a_path_and_a_point_per_step(runs, tmp_path, capsys):
    out = tmp_path / "track.rrd"
    assert main([str(runs["a"]), str(runs["b"]), "--save", str(out), "--track", "2", "1:5"]) == 0
    a, b = load_runs([runs["a"], runs["b"]])
    rows, _ = _rows(out)
    steps = len(a.log.steps)
    for run in (a, b):
        for r, g in ((0, 2), (1, 2), (1, 5)):
            base = f"/{run.key}/track/region_{r}/grasp_{g}"
            assert rows[base] == steps and rows[f"{base}/e_full"] == steps + 1
            path = _static(out, f"{base}/path")
            assert len(path) == 1 and len(path[0]) == steps
            centers = run_stats(run.log).centers[:, r, g]
            assert np.allclose(np.array(path[0]), centers, atol=1e-6)
        assert f"/{run.key}/track/region_0/grasp_5" not in rows  # 1:5 is region 1's only
    assert main([str(runs["a"]), "--save", str(out), "--track", "99", "--overwrite"]) == 2
    assert "has 2 region(s) of 8 grasps" in capsys.readouterr().err
    assert main([str(runs["a"]), "--save", str(out), "--track", "x", "--overwrite"]) == 2
    assert "expected GRASP or REGION:GRASP" in capsys.readouterr().err


def _static(path, entity: str) -> list:
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path == entity and chunk.is_static:
            return chunk.to_record_batch().column("LineStrips3D:strips").to_pylist()[0]
    raise AssertionError(f"{entity}: no static strips")


def test_runs_of_different_length_are_aligned_by_noise_level(runs, tmp_path):
    out = tmp_path / "cmp.rrd"
    assert main([str(runs["a"]), str(runs["long"]), "--save", str(out)]) == 0
    _, timelines = _rows(out)
    assert "noise_level" in timelines


def test_summary_matches_the_log(runs, capsys):
    assert main([str(runs["a"]), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)["runs"]["a"]
    log = read_run(runs["a"])
    assert s["steps"] == len(log.steps) and s["settings"]["seed"] == 1
    first = s["ranges"][0]
    idx = range(first["steps"][0], first["steps"][1] + 1)
    expected = np.mean([log.steps[i].e_full.mean() for i in idx])
    assert abs(first["e_full_mean"] - expected) < 1e-5
    assert s["final"]["kept"] == log.summary.kept
    from cgdf.grasp import target_grasps

    last = s["ranges"][-1]
    tg = [np.mean([target_grasps(log.steps[j].object_from_grasp[i], log.cloud[r]).mean()
                   for i, r in enumerate(log.regions)])
          for j in range(last["steps"][0], last["steps"][1] + 1)]
    assert last["on_target"] == pytest.approx(np.mean(tg))
    delta = log.metadata["threshold"]
    kept = [np.mean((log.steps[j].e_full < delta) & (log.steps[j].e_part < delta))
            for j in range(last["steps"][0], last["steps"][1] + 1)]
    assert last["kept"] == pytest.approx(np.mean(kept))
    assert main([str(runs["a"]), str(runs["b"]), "--summary"]) == 0
    text = capsys.readouterr().out
    assert "seed 1" in text and "seed 2" in text and "first differ at step 0" in text


def test_a_naive_run_reports_no_part_branch_share(runs, capsys):
    assert main([str(runs["other"]), "--json"]) == 0
    (s,) = json.loads(capsys.readouterr().out)["runs"].values()
    assert all("active_part" not in r for r in s["ranges"]) and "kept" in s["ranges"][0]
    assert main([str(runs["other"]), "--summary"]) == 0
    row = capsys.readouterr().out.splitlines()[3].split()
    assert row[3] == "-"  # the part-active column


def test_diff_finds_divergence_and_none_for_identical_runs(runs, capsys):
    assert main(["diff", str(runs["a"]), str(runs["b"])]) == 0
    assert "first differ at step 0" in capsys.readouterr().out
    assert main(["diff", str(runs["a"]), str(runs["a_again"])]) == 0
    out = capsys.readouterr().out
    assert "settings: the same" in out and "identical over all" in out
    assert main(["diff", str(runs["a"]), str(runs["long"])]) == 0
    out = capsys.readouterr().out
    assert "settings: steps 6 vs 10" in out and "first differ" in out


@pytest.mark.parametrize("other", ["other", "free", "long"])
def test_diff_and_summary_hold_for_runs_that_cannot_be_matched(runs, other, capsys):
    assert main(["diff", str(runs["a"]), str(runs[other])]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[2].startswith("settings: ") and lines[2] != "settings: the same"
    if other == "other":
        assert "8 vs 5 grasps per region" in out and "2 vs 3 regions" in out
        assert "grasps cannot be matched one to one" in out
        assert len([ln for ln in lines if "%" in ln and "|" in ln]) == 5  # five progress rows
    assert main(["diff", str(runs["a"]), str(runs[other]), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["settings"]
    assert main([str(runs["a"]), str(runs[other]), "--summary", "--json"]) == 0
    both = json.loads(capsys.readouterr().out)
    assert len(both["runs"]) == 2 and both["compare"]["steps"]
    assert main([str(runs["a"]), str(runs[other]), "--summary"]) == 0


def test_truncated_and_foreign_files(runs, tmp_path, capsys):
    data = runs["a"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) - 6000])  # the index, the final record, the last steps
    assert main([str(cut), "--summary"]) == 0
    text = capsys.readouterr().out
    assert "(incomplete)" in text and "! no index" in text
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:200])
    assert main([str(head), "--summary"]) == 2
    assert "before the run's first record is complete" in capsys.readouterr().err
    assert main([str(cut), "--save", str(tmp_path / "cut.rrd")]) == 0
    assert main(["diff", str(cut), str(runs["a"])]) == 0
    other = tmp_path / "notes.mcap"
    other.write_text("plain text")
    assert main([str(other), "--summary"]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert main([str(runs["a"])]) == 2
    assert "nothing to do" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # no run logs at all: argparse names them
        main(["--summary"])
    assert stop.value.code == 2 and "required: RUN.mcap" in capsys.readouterr().err


def test_a_failed_save_leaves_the_named_file_alone_and_json_stays_pure(runs, tmp_path, capsys):
    out = tmp_path / "mine.rrd"
    out.write_bytes(b"an earlier recording")
    assert main([str(runs["a"]), "--save", str(out), "--track", "99", "--overwrite"]) == 2
    assert "--track 99" in capsys.readouterr().err
    assert out.read_bytes() == b"an earlier recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.rrd"]  # no .partial left
    assert main([str(runs["a"]), "--save", str(out), "--json"]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert main([str(runs["a"]), "--save", str(runs["a"])]) == 2  # a run log is no recording
    assert "expected a .rrd path" in capsys.readouterr().err
    from cgdf.cli import main as cgdf

    assert cgdf(["eval", str(runs["a"]), "--trace", str(runs["b"])]) == 2
    assert "--trace: expected a .rrd path" in capsys.readouterr().err
    assert main([str(runs["a"]), "--save", str(out), "--json", "--overwrite"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["runs"] and str(out) in captured.err
    assert out.stat().st_size > 1000 and not out.with_name("mine.rrd.partial").exists()
