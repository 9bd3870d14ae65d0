"""Gripper collision and jaw contacts on real meshes, in arbitrary frames."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from cgdf import kin


def pose(R=np.eye(3), t=(0.0, 0.0, 0.0)) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = R, t
    return H


def centered_on(gripper: kin.Gripper, point) -> np.ndarray:
    """Identity orientation with the grasp center at ``point``."""
    return pose(t=np.asarray(point) - gripper.grasp_center)


@pytest.fixture(scope="module")
def small_box():
    return trimesh.creation.box(extents=(0.04, 0.04, 0.04))


@pytest.mark.parametrize("name", ["da2", "franka_long"])
def test_box_between_open_fingers_is_free_and_gives_its_faces(name, small_box):
    g = kin.Gripper.named(name)
    mesh = kin.Mesh.from_trimesh(small_box)
    H = centered_on(g, [0, 0, 0])
    assert not g.in_collision(mesh, H)
    c = g.contacts(mesh, H)
    assert c.ok
    np.testing.assert_allclose(c.points, [[-0.02, 0, 0], [0.02, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(c.normals, [[1, 0, 0], [-1, 0, 0]], atol=1e-12)


def test_results_do_not_depend_on_the_frame(small_box):
    g = kin.Gripper.named("da2")
    rng = np.random.default_rng(0)
    T = pose(Rotation.random(random_state=1).as_matrix(), [0.3, -0.2, 1.0])
    moved = small_box.copy().apply_transform(T)
    a, b = kin.Mesh.from_trimesh(small_box), kin.Mesh.from_trimesh(moved)
    poses = np.stack([pose(Rotation.random(random_state=s).as_matrix(), rng.uniform(-0.1, 0.1, 3))
                      for s in range(200)])
    moved_poses = T @ poses
    np.testing.assert_array_equal(g.in_collision(a, poses), g.in_collision(b, moved_poses))
    ca, cb = g.contacts(a, poses), g.contacts(b, moved_poses)
    np.testing.assert_array_equal(ca.ok, cb.ok)
    assert ca.ok.any() and (~g.in_collision(a, poses)).any() and g.in_collision(a, poses).any()
    pts = ca.points[ca.ok].reshape(-1, 3)
    np.testing.assert_allclose(trimesh.transform_points(pts, T), cb.points[cb.ok].reshape(-1, 3),
                               atol=1e-12)
    np.testing.assert_allclose(ca.normals[ca.ok] @ T[:3, :3].T, cb.normals[cb.ok], atol=1e-12)


def test_finger_through_the_box_collides(small_box):
    g = kin.Gripper.named("da2")
    mesh = kin.Mesh.from_trimesh(small_box)
    # Shift so the right finger (x in [0.0425, 0.0485]) runs through the box.
    H = centered_on(g, [-0.045, 0, 0])
    assert g.in_collision(mesh, H)
    # Rotate the closing axis onto z and back off along the approach: free again.
    R = Rotation.from_euler("y", 90, degrees=True).as_matrix()
    H = pose(R, [0, -0.2, 0])
    assert not g.in_collision(mesh, H)


def test_gripper_buried_inside_a_large_box_collides():
    g = kin.Gripper.named("franka_long")
    big = kin.Mesh.from_trimesh(trimesh.creation.box(extents=(2.0, 2.0, 2.0)))
    # Wholly inside: no part crosses the surface, yet it must collide.
    assert g.in_collision(big, centered_on(g, [0.2, 0.1, 0.3]))
    assert not g.in_collision(big, centered_on(g, [3.0, 0.0, 0.0]))
    # Its jaws cannot close on a 2 m box.
    assert not g.contacts(big, centered_on(g, [0.2, 0.1, 0.3])).ok


def test_contacts_need_both_pads_on_a_surface_facing_them(small_box):
    g = kin.Gripper.named("da2")
    mesh = kin.Mesh.from_trimesh(small_box)
    # Only the left ray reaches the box.
    off = g.contacts(mesh, centered_on(g, [0.04, 0, 0]))
    assert not off.ok
    # Both rays pass beside the box.
    assert not g.contacts(mesh, centered_on(g, [0, 0.0, 0.05])).ok


def test_geometry_definitions_are_shared(small_box):
    g = kin.Gripper.named("da2")
    assert g.max_opening == pytest.approx(0.085) and g.contact_depth == pytest.approx(0.0675)
    seg = g.marker_segments()
    assert seg.shape == (len(g.parts), 2, 3)
    q = g.query_points(30)
    assert q.shape == (30, 3) and len(np.unique(q, axis=0)) == 30
    # Every query point lies inside (or on) one of the collision boxes.
    inside_some = [any(np.all(np.abs(p - part.center) <= part.half_extents + 1e-12)
                       for part in g.parts)
                   for p in q]
    assert all(inside_some)
    assert set(kin.GRIPPERS) == {"da2", "franka_long"}
    assert repr(g) == 'Gripper.named("da2")'


def test_bad_input(small_box):
    g = kin.Gripper.named("da2")
    mesh = kin.Mesh.from_trimesh(small_box)
    with pytest.raises(ValueError, match='name: unknown gripper "panda"'):
        kin.Gripper.named("panda")
    with pytest.raises(ValueError, match=r"poses: expected shape \(N, 4, 4\)"):
        g.in_collision(mesh, np.eye(3))
    bad = np.stack([np.eye(4), np.eye(4)])
    bad[1, 3, 0] = 1.0
    with pytest.raises(ValueError, match="poses: pose 1: bottom row"):
        g.contacts(mesh, bad)
    with pytest.raises(ValueError, match="poses: non-finite"):
        g.in_collision(mesh, np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="mesh: expected cgdf.kin.Mesh"):
        g.in_collision(small_box, np.eye(4))
    with pytest.raises(ValueError, match="n: must be >= 1 and <= 1000000, got 0"):
        g.query_points(0)


def test_empty_pose_batches(small_box):
    g = kin.Gripper.named("da2")
    mesh = kin.Mesh.from_trimesh(small_box)
    assert g.in_collision(mesh, np.zeros((0, 4, 4))).shape == (0,)
    c = g.contacts(mesh, np.zeros((0, 4, 4)))
    assert c.points.shape == (0, 2, 3) and c.ok.shape == (0,)
    assert kin.friction_cone_closure(np.zeros((0, 4, 3)), np.zeros((0, 4, 3))).epsilon.shape == (0,)


def _translated(t):
    h = np.eye(4)
    h[:3, 3] = t
    return h


def test_two_hands_overlap_only_when_their_boxes_meet():
    g = kin.Gripper.named("da2")
    a = np.stack([np.eye(4)] * 3)
    b = np.stack([np.eye(4), _translated([0, 0, 0.025]), _translated([0, 0, 0.015])])
    np.testing.assert_array_equal(g.overlaps(a, b), [True, False, True])
    assert g.overlaps(np.eye(4), _translated([0.3, 0, 0])) == np.False_
    with pytest.raises(ValueError, match="poses_b: expected 3 poses like poses_a, got 2"):
        g.overlaps(a, b[:2])


def test_swept_gripper_covers_the_approach_path():
    g = kin.Gripper.named("da2")
    cube = kin.Mesh.from_trimesh(trimesh.creation.box(extents=(0.02, 0.02, 0.02)))
    # The cube lies 4-6 cm behind the palm: hit only when backing out.
    h = _translated([0, 0.05, 0])
    assert not g.in_collision(cube, h)
    assert g.swept_back(0.05).in_collision(cube, h)
    assert not g.swept_back(0.005).in_collision(cube, h)  # stem reaches -3.9 cm only
    stem = {p.name: p for p in g.swept_back(0.05).parts}["stem"]
    np.testing.assert_allclose(stem.center[1] - stem.half_extents[1], -0.03375 - 0.05)
    assert g.swept_back(0.05).contact_depth == g.contact_depth
    with pytest.raises(ValueError, match="distance: must be finite and >= 0"):
        g.swept_back(-0.01)
