"""K-arm sets are scored as K arms: every arm's jaw contacts in one force-closure test, K grippers
lifting together in GSR, and a run with three regions is evaluated over its three-arm sets."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from cgdf import kin
from cgdf.grasp import arm_set_force_closure, dual_arm_force_closure


def _grasp_across(y: float) -> np.ndarray:
    """A DA² grasp closing along x from above (-z), its center at ``(0, y, 0)``."""
    rotation = np.column_stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).astype(float)
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = np.array([0.0, y, 0.0]) - rotation @ kin.Gripper.named("da2").grasp_center
    return pose


def test_three_arms_along_a_bar_close_and_three_at_one_place_do_not():
    bar = kin.Mesh.from_trimesh(trimesh.creation.box((0.05, 0.4, 0.05)))
    spread = np.stack([[_grasp_across(-0.12), _grasp_across(0.0), _grasp_across(0.12)]])
    stacked = np.stack([[_grasp_across(0.0)] * 3])  # six contacts on two points
    closure = arm_set_force_closure(bar, np.concatenate([spread, stacked]))
    assert closure.contacts.all() and not closure.collides.any()
    assert closure.cone_pass.tolist() == [True, False]
    assert closure.epsilon[0] > 0 >= closure.epsilon[1]
    # Two arms are the same test as before.
    pair = spread[:, [0, 2]]
    assert dual_arm_force_closure(bar, pair).cone_pass.tolist() == \
        arm_set_force_closure(bar, pair).cone_pass.tolist() == [True]
    with pytest.raises(ValueError, match="K >= 2"):
        arm_set_force_closure(bar, spread[:, :1])


def test_a_three_region_run_is_scored_over_its_three_arm_sets(runs, capsys):
    from cgdf.cli import main
    from cgdf.eval.run_eval import load_run_grasps

    assert main(["eval", str(runs["other"]), "--metrics", "fc", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    run = load_run_grasps(runs["other"])
    assert run.object_from_grasp.shape[:2] == (3, 5)
    expected = arm_set_force_closure(run.mesh, np.swapaxes(run.object_from_grasp, 0, 1),
                                     gripper=run.gripper).shares()
    assert report["fc_arms"] == 3 and report["fc_pairs"] == 5
    assert report["fc_cone"] == expected["fc_cone"] and report["fc_da2"] == expected["fc_da2"]
    assert main(["eval", str(runs["other"]), "--metrics", "fc"]) == 0
    assert "5 sampled 3-arm sets" in capsys.readouterr().out


def test_a_three_region_run_is_lifted_with_three_grippers(runs, tmp_path, capsys):
    from rerun.chunk import RrdReader

    from cgdf.cli import main
    from cgdf.eval.run_eval import format_report, load_run_grasps
    from cgdf.sim import convex_parts, simulate_sets

    trace = tmp_path / "lift.rrd"
    assert main(["eval", str(runs["other"]), "--metrics", "gsr", "--json", "--workers", "1",
                 "--trace", str(trace), "--trace-pair", "4"]) == 0
    report = json.loads(capsys.readouterr().out)
    run = load_run_grasps(runs["other"])
    expected = simulate_sets(convex_parts(run.mesh.vertices, run.mesh.faces), run.mesh,
                             np.swapaxes(run.object_from_grasp, 0, 1), source_gripper=run.gripper)
    assert report["gsr_arms"] == 3 and report["gsr_pairs"] == 5
    assert report["gsr"] == expected.shares()["gsr"]
    assert report["gsr_start_collision"] == expected.shares()["gsr_start_collision"]
    assert report["trace"]["held"] == bool(expected.held[4])
    entities = {c.entity_path for c in RrdReader(str(trace)).stream()}
    assert {"/gripper0/hand", "/gripper2/hand", "/gripper2/hand/right_finger"} <= entities
    assert "GSR" in (line := format_report("run", report).splitlines()[1])
    assert "of 5 3-arm sets lifted" in line


def test_the_table_with_three_arms_scores_three_arm_sets(fitted_chair, chair_only, tmp_path):
    from dataclasses import replace

    from cgdf.eval.table import run_table
    from tests.eval.test_table import QUICK

    table = run_table([fitted_chair], chair_only, tmp_path / "t3", splits=("test",),
                      config=replace(QUICK, regions=3), progress=False)
    (result,) = table.per_object[("model", "test")]
    for setting in ("constrained", "unconstrained"):
        assert result[setting]["fc_arms"] == 3 and result[setting]["fc_pairs"] == 4
    constrained = result["constrained"]
    assert constrained["regions"] == 3 and len(constrained["tg_per_region"]) == 3
    for setting in ("constrained", "unconstrained"):  # the lift takes all three arms
        assert result[setting]["gsr_arms"] == 3 and result[setting]["gsr_pairs"] == 4
