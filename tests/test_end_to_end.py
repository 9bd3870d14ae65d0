"""The whole product once, through its command lines: a mesh file → a labelled dataset → a few
training steps → part-guided sampling logged to MCAP → the explorer → the paper's metrics and
the table protocol. Small everywhere, real everywhere."""

from __future__ import annotations

import json

from cgdf.cli import main
from cgdf.objects.procedural import make_procedural


def test_mesh_to_dataset_to_training_to_sampling_to_explorer_to_eval(tmp_path, capsys):
    from explorer.cli import main as explore
    from rerun.chunk import RrdReader

    from cgdf.runlog.mcap_log import read_run

    mesh = tmp_path / "stool.obj"
    make_procedural("stool", 3).to_trimesh().export(mesh)
    data, run_dir = tmp_path / "data", tmp_path / "train"
    assert main(["dataset", "make", "--out", str(data), "--meshes", str(mesh), "--pairs", "120",
                 "--no-progress"]) == 0
    (name,) = [p.stem for p in (data / "grasps").glob("*.h5")]
    # One object: it is every split, so training validates and the table evaluates it.
    (data / "split.json").write_text(json.dumps(
        {"train": [name], "val": [name], "test": [name], "test_category": []}))

    assert main(["train", "--data", str(data), "--out", str(run_dir), "--steps", "6",
                 "--batch-objects", "1", "--grasps-per-object", "8", "--no-progress"]) == 0
    model = run_dir / "model.pt"
    assert model.is_file()

    run = tmp_path / "run.mcap"
    assert main(["sample", str(mesh), "--model", str(model), "--out", str(run), "--regions", "2",
                 "--n-grasps", "8", "--steps", "4", "--fit-steps", "2", "--no-progress"]) == 0
    log = read_run(run)
    assert log.complete and len(log.steps) == 6 and len(log.regions) == 2

    rrd = tmp_path / "replay.rrd"
    assert explore([str(run), "--save", str(rrd), "--summary"]) == 0
    assert any(c.entity_path.endswith("/object/cloud") for c in RrdReader(str(rrd)).stream())

    capsys.readouterr()
    assert main(["eval", str(run), "--json", "--workers", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["grasps"] == 16 and report["fc_pairs"] == 8 and report["gsr_pairs"] == 8
    assert 0.0 <= report["tg"] <= 1.0 and 0.0 <= report["gsr"] <= 1.0

    table = tmp_path / "table"
    assert main(["eval", "table", "--models", str(model), "--data", str(data), "--split", "test",
                 "--out", str(table), "--n-grasps", "4", "--steps", "2", "--fit-steps", "1",
                 "--workers", "1", "--no-progress"]) == 0
    doc = json.loads((table / "table.json").read_text())
    means = doc["means"]["model/test"]
    assert means["objects"] == 1 and 0.0 <= means["constrained/gsr"] <= 1.0
    assert (table / "table.md").read_text().count("| 43.51 |") == 1  # the paper's FC beside ours
    assert (table / "distributions.png").read_bytes()[:4] == b"\x89PNG"
