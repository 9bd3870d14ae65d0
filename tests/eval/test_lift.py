"""The MuJoCo lift test behind GSR: real meshes, real physics, real CoACD and rerun files."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cgdf import kin
from cgdf.sim import LiftConfig, convex_parts, simulate_pairs, simulate_sets
from cgdf.sim.lift import align_to_gripper
from tests.eval.test_metrics import grasp_at


def _object(extents):
    box = trimesh.creation.box(extents=extents)
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    return convex_parts(v, f, cache=False), kin.Mesh(v, f)


@pytest.fixture(scope="module")
def bar():
    """A 0.6 m bar, 4 cm square, along x."""
    return _object((0.6, 0.04, 0.04))


@pytest.fixture(scope="module")
def box():
    """A 24 × 6 × 10 cm box (the short side fits the Franka hand's 8 cm opening)."""
    return _object((0.24, 0.06, 0.10))


def from_above(x: float) -> np.ndarray:
    """A DA² pose gripping at ``x`` from above, closing along y (the object's short side)."""
    return grasp_at((x, 0.0, 0.0), approach=(0, 0, -1), closing=(0, 1, 0))


def test_a_well_placed_pair_lifts_a_bar_and_a_box(bar, box):
    for (parts, mesh), x in ((bar, 0.2), (box, 0.08)):
        pair = np.stack([from_above(-x), from_above(x)])[None]
        result = simulate_pairs(parts, mesh, pair)
        assert result.held.all() and not result.start_collision.any()
        assert result.drift[0] < 0.02  # held firmly, not just caught


def test_a_pair_on_one_side_or_with_low_friction_drops_it(bar):
    parts, mesh = bar
    beside = np.stack([grasp_at((x, 0.1, 0.0), (0, 0, -1), (0, 1, 0)) for x in (-0.2, 0.2)])
    good = np.stack([from_above(-0.2), from_above(0.2)])
    result = simulate_pairs(parts, mesh, np.stack([beside, good]))
    assert result.held.tolist() == [False, True]
    assert result.drift[0] > 0.3  # it fell
    # Four fingers × 70 N × μ 0.01 hold 2.8 N, not a 2.9 kg bar (28 N).
    slippery = simulate_pairs(parts, mesh, good[None],
                              settings=LiftConfig(friction=0.01, density=3000.0))
    assert not slippery.held.any()
    shares = result.shares()
    assert shares["gsr"] == 0.5 and shares["gsr_pairs"] == 2
    assert shares["gsr_collision_free"] == 0.5  # the held pair started clear of the bar


def from_end(x: float) -> np.ndarray:
    """A DA² pose gripping the box at ``x`` from its nearer end (approach along -sign(x) x),
    closing along y."""
    return grasp_at((x, 0.0, 0.0), approach=(-np.sign(x), 0, 0), closing=(0, 1, 0))


def test_three_grippers_on_three_faces_lift_a_box_and_three_over_one_face_do_not(box):
    parts, mesh = box
    faces = np.stack([from_end(-0.08), from_end(0.08), from_above(0.0)])
    # Over the top face, grasp centers 3 cm above it: the fingertips close 1.5 cm over the box.
    over_top = np.stack([grasp_at((x, 0.0, 0.08), (0, 0, -1), (0, 1, 0)) for x in (-0.08, 0, 0.08)])
    last_holds = over_top.copy()  # the third gripper alone carries it
    last_holds[2] = from_above(0.0)
    pressed = faces.copy()  # the top hand 1 cm into the box: only the third gripper collides
    pressed[2, 2, 3] -= 0.06
    result = simulate_sets(parts, mesh, np.stack([faces, over_top, last_holds, pressed]))
    assert result.held[:3].tolist() == [True, False, True]
    assert result.drift[0] < 0.02 and result.drift[1] > 0.3  # held firmly; dropped
    assert result.start_collision.tolist() == [False, False, False, True]
    assert result.shares()["gsr_arms"] == 3 and result.shares()["gsr_pairs"] == 4
    # One gripper is a set too: the top grasp alone lifts the 0.6 kg box.
    alone = simulate_sets(parts, mesh, faces[None, 2:])
    assert alone.held.tolist() == [True] and alone.shares()["gsr_arms"] == 1
    with pytest.raises(ValueError, match=r"sets: expected \(N, K, 4, 4\) poses with K >= 1"):
        simulate_sets(parts, mesh, faces[None, :0])
    with pytest.raises(ValueError, match="sets: no arm sets to simulate"):
        simulate_sets(parts, mesh, np.zeros((0, 3, 4, 4)))


def test_a_diverging_episode_fails_instead_of_restarting(bar):
    parts, mesh = bar
    good = np.stack([from_above(-0.2), from_above(0.2)])[None]
    # 10⁹ N on a 1 mg bar: the solver blows up; MuJoCo's silent reset is off, so it shows.
    result = simulate_pairs(parts, mesh, good, settings=LiftConfig(finger_force=1e9,
                                                                     density=1e-3))
    assert result.diverged.tolist() == [True] and not result.held.any()
    assert result.shares()["gsr_diverged"] == 1


def test_parallel_runs_match_serial_runs(bar):
    parts, mesh = bar
    rng = np.random.default_rng(0)
    pairs = np.stack([np.stack([from_above(-a), from_above(b)])
                      for a, b in rng.uniform(0.0, 0.3, (6, 2))])
    pairs[::2, :, 1, 3] += 0.05  # some beside the bar
    serial = simulate_pairs(parts, mesh, pairs, workers=1)
    parallel = simulate_pairs(parts, mesh, pairs, workers=2)
    assert np.array_equal(serial.held, parallel.held)
    assert np.array_equal(serial.drift, parallel.drift)
    assert 0 < serial.held.sum() < len(pairs)


def test_da2_poses_are_moved_to_the_simulated_gripper_center():
    pose = from_above(0.1)[None]
    moved = align_to_gripper(pose, "da2", "franka_long")
    center = lambda p, g: p[0, :3, :3] @ kin.Gripper.named(g).grasp_center + p[0, :3, 3]  # noqa: E731
    assert np.allclose(center(moved, "franka_long"), center(pose, "da2"))
    assert np.allclose(moved[0, :3, :3], pose[0, :3, :3])


def test_convex_parts_of_a_concave_mesh_are_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("CGDF_CACHE", str(tmp_path))
    ring = trimesh.creation.annulus(r_min=0.06, r_max=0.1, height=0.04, sections=24)
    v, f = np.asarray(ring.vertices), np.asarray(ring.faces)
    parts = convex_parts(v, f)
    assert len(parts) > 1  # a hull would fill the hole
    files = list((tmp_path / "coacd").glob("*.npz"))
    assert len(files) == 1
    again = convex_parts(v, f)
    assert all(np.array_equal(a, b) for a, b in zip(parts, again))
    files[0].write_bytes(b"damaged")  # a broken cache entry is recomputed
    assert len(convex_parts(v, f)) == len(parts)
    files[0].write_bytes(files[0].read_bytes()[:60])  # a cut-off zip: its handle is closed too
    assert len(convex_parts(v, f)) == len(parts)
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    assert len(convex_parts(box.vertices, box.faces, cache=False)) == 1


def test_bad_inputs_name_the_problem(bar):
    parts, mesh = bar
    good = np.stack([from_above(-0.2), from_above(0.2)])
    with pytest.raises(ValueError, match=r"pairs: expected \(N, 2, 4, 4\)"):
        simulate_pairs(parts, mesh, good)
    with pytest.raises(ValueError, match="no arm pairs"):
        simulate_pairs(parts, mesh, np.zeros((0, 2, 4, 4)))
    skew = good.copy()
    skew[1, 0, 0] = 3.0
    with pytest.raises(ValueError, match=r"pose \(0, 1\) is not a rigid transform"):
        simulate_pairs(parts, mesh, skew[None])
    with pytest.raises(ValueError, match="friction must be a positive"):
        LiftConfig(friction=0.0)
    with pytest.raises(ValueError, match="lift settings: density must be a positive number"):
        LiftConfig(density="heavy")
    with pytest.raises(ValueError, match="workers: expected at least 1"):
        simulate_pairs(parts, mesh, good[None], workers=0)
    with pytest.raises(ValueError, match="unknown gripper"):
        LiftConfig(gripper="robotiq")
    with pytest.raises(ValueError, match="mesh vertices"):
        convex_parts(np.zeros((2, 3)), np.zeros((1, 3), int))
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    with pytest.raises(ValueError, match="no volume"):
        convex_parts(square, np.array([[0, 1, 2], [0, 2, 3]]), cache=False)
    with pytest.raises(ValueError, match=r"indices must lie in 0..3"):
        convex_parts(square, np.array([[0, 1, 4]]), cache=False)


def test_a_lift_trace_reads_back_with_rerun(bar, tmp_path):
    from rerun.chunk import RrdReader

    from cgdf.sim.trace import trace_episode

    parts, _ = bar
    path = tmp_path / "lift.rrd"
    held, _ = trace_episode(parts, np.stack([from_above(-0.2), from_above(0.2)]), path)
    assert held
    entities = {c.entity_path for c in RrdReader(str(path)).stream()}
    assert {"/object", "/object/part0", "/gripper0/hand", "/gripper1/hand/left_finger"} <= entities
    assert not any(e.startswith("/gripper2") for e in entities)
