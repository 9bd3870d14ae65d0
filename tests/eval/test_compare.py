"""`cgdf eval A.mcap B.mcap ...` on real short runs: one row per run, named by the settings in
which the runs differ, with the metrics each run gets when evaluated alone."""

from __future__ import annotations

import json
import re

from cgdf.cli import main
from cgdf.eval.run_eval import evaluate, format_report, load_run_grasps
from cgdf.runlog.settings import differing, run_labels

FAST = ("tg", "fc", "se")


def _json(argv, capsys) -> dict:
    capsys.readouterr()
    assert main(["eval", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)  # stdout is the JSON alone


def _table(text: str, runs: int) -> list[list[str]]:
    """The header and rows of the table (cells are two or more spaces apart)."""
    return [re.split(r" {2,}", line.strip()) for line in text.splitlines()[:runs + 1]]


def test_runs_differing_in_guidance_get_one_row_each(runs, naive_run, capsys):
    files = [runs["a"], naive_run]
    report = _json([*files, "--metrics", ",".join(FAST)], capsys)
    assert report["differing"] == {"guidance": ["part", "naive"], "n_grasps": [8, 6]}
    labels = ["guidance=part, n_grasps=8", "guidance=naive, n_grasps=6"]
    assert [r["label"] for r in report["runs"]] == labels
    assert [r["file"] for r in report["runs"]] == [str(f) for f in files]
    alone = [evaluate(load_run_grasps(f), FAST) for f in files]
    assert [r["metrics"] for r in report["runs"]] == alone
    assert alone[0]["grasps"] == 16 and alone[1]["grasps"] == 12  # rows cannot be swapped

    assert main(["eval", *map(str, files), "--metrics", ",".join(FAST)]) == 0
    header, *rows = _table(capsys.readouterr().out, 2)
    assert header == ["run", "grasps", "TG", "TG kept", "FC DA²", "FC cone", "colliding",
                      "sets cone", "SE"]
    assert [r[0] for r in rows] == labels
    for row, metrics in zip(rows, alone):
        assert row[1:] == [str(metrics["grasps"])] + [
            f"{metrics[k]:.1%}" for k in ("tg", "tg_kept", "fc_da2", "fc_cone", "fc_collision",
                                          "sets_fc_cone", "se")]


def test_seeds_label_rows_and_an_unconstrained_run_shows_dashes(runs, capsys):
    files = [runs["a"], runs["b"], runs["free"]]
    report = _json([*files, "--metrics", "tg,se"], capsys)
    assert report["differing"] == {"guidance": ["part", "part", "none"], "seed": [1, 2, 1],
                                   "regions": [2, 2, 0]}
    assert [r["label"] for r in report["runs"]] == [
        "guidance=part, seed=1, regions=2", "guidance=part, seed=2, regions=2",
        "guidance=none, seed=1, regions=0"]
    free = report["runs"][2]["metrics"]
    assert "tg" not in free and free["se"] == evaluate(load_run_grasps(runs["free"]), ("se",))["se"]
    assert report["runs"][1]["metrics"]["tg"] == evaluate(load_run_grasps(runs["b"]), ("tg",))["tg"]

    assert main(["eval", *map(str, files), "--metrics", "tg,se"]) == 0
    out = capsys.readouterr().out
    header, *rows = _table(out, 3)
    assert header == ["run", "grasps", "TG", "TG kept", "SE"]
    assert rows[2] == ["guidance=none, seed=1, regions=0", "8", "-", "-", f"{free['se']:.1%}"]
    assert "-" not in rows[0] + rows[1]
    assert "-: the run cannot support the metric" in out
    assert f"guidance=part, seed=2, regions=2: {runs['b']}" in out


def test_runs_that_differ_in_nothing_are_named_by_their_paths(runs, capsys):
    # A samples file records no sampler settings: that is no difference from its run log.
    files = [runs["a"], runs["a"].with_suffix(".h5"), runs["a_again"]]
    report = _json([*files, "--metrics", "se"], capsys)
    assert report["differing"] == {}
    assert [r["label"] for r in report["runs"]] == [str(f) for f in files]
    assert report["runs"][1]["settings"]["steps"] is None
    assert report["runs"][0]["settings"]["steps"] == 6
    assert report["metrics"] == ["se"]
    # Two of three runs sharing a label get their path tails added.
    report = _json([runs["a"], runs["a_again"], runs["b"], "--metrics", "se"], capsys)
    assert [r["label"] for r in report["runs"]] == ["seed=1 (a)", "seed=1 (a_again)", "seed=2"]


def test_several_runs_with_gsr_by_default(runs, capsys):
    # The unconstrained run's arm sets hold one arm each: no ranked-set FC, and no TG.
    report = _json([runs["a"], runs["free"], "--workers", "1"], capsys)
    assert report["metrics"] == ["tg", "fc", "gsr", "se"]
    assert [r["metrics"]["gsr_pairs"] for r in report["runs"]] == [8, 4]
    a, free = (r["metrics"] for r in report["runs"])
    assert "tg" not in free and "sets" not in free and free["fc_pairs"] == 4
    assert main(["eval", str(runs["a"]), str(runs["free"]), "--workers", "1"]) == 0
    header, *rows = _table(capsys.readouterr().out, 2)
    for row, run in zip(rows, report["runs"]):
        metrics = run["metrics"]
        assert row[header.index("GSR")] == f"{metrics['gsr']:.1%}"
        assert row[header.index("GSR free")] == f"{metrics['gsr_collision_free']:.1%}"
    assert [rows[1][header.index(h)] for h in ("TG", "TG kept", "sets cone")] == ["-"] * 3
    assert rows[0][header.index("sets cone")] == f"{a['sets_fc_cone']:.1%}"


def test_trace_and_unknown_metrics_with_several_runs_are_refused(runs, tmp_path, capsys):
    trace = tmp_path / "lift.rrd"
    assert main(["eval", str(runs["a"]), str(runs["b"]), "--trace", str(trace)]) == 2
    err = capsys.readouterr().err
    assert "--trace saves a lift episode of one run; 2 runs were given" in err
    assert not trace.exists()
    assert main(["eval", str(runs["a"]), str(runs["b"]), "--metrics", "tg,cd"]) == 2
    assert "unknown ['cd']" in capsys.readouterr().err
    assert main(["eval", str(runs["a"]), str(tmp_path / "none.mcap")]) == 2
    assert "no such run" in capsys.readouterr().err


def test_one_run_keeps_its_report(runs, capsys):
    capsys.readouterr()
    assert main(["eval", str(runs["a"]), "--metrics", "tg,fc,se"]) == 0
    run = load_run_grasps(runs["a"])
    assert capsys.readouterr().out == format_report(str(runs["a"]), evaluate(run, FAST)) + "\n"
    assert main(["eval", str(runs["a"]), "--metrics", "se", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == evaluate(run, ("se",))


def test_differing_settings_and_labels():
    settings = [{"model": "a", "model_hash": "1", "seed": 0, "steps": None, "x": 0.5},
                {"model": "b", "model_hash": "2", "seed": 0, "steps": 6, "x": 0.25}]
    diff = differing(settings)
    assert diff == {"model": ["a", "b"], "x": [0.5, 0.25]}  # a hash only where stems agree
    assert run_labels(["p", "q"], diff) == ["model=a, x=0.5", "model=b, x=0.25"]
    settings[1]["model"] = "a"
    assert differing(settings) == {"model_hash": ["1", "2"], "x": [0.5, 0.25]}
    assert run_labels(["p", "q"], {"seed": [None, 3]}) == ["seed=?", "seed=3"]
    # Nothing differs: the shortest path tails that tell the runs apart.
    assert run_labels(["x/a/run.mcap", "y/b/run.mcap"], {}) == ["a/run", "b/run"]
    assert run_labels(["x/a.mcap", "x/b.mcap"], {}) == ["a", "b"]
