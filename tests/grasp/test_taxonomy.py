"""The failure taxonomy on hand-made grasps around a bar: one pose per class, and the step at
which a trajectory's final class sets in."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cgdf import kin
from cgdf.grasp import place_centers
from cgdf.grasp.centers import grasp_centers
from cgdf.grasp.taxonomy import CLASSES, classify, trajectory_taxonomy

BAR = kin.Mesh.from_trimesh(trimesh.creation.box(extents=(0.5, 0.04, 0.03)))
TOP = np.array([[0.0, 0.0, 0.015], [0.02, 0.0, 0.015]])  # a region on the bar's top middle
DIAGONAL = np.sqrt(0.5)


def _pose(closing, approach, center) -> np.ndarray:
    x, y = (np.asarray(v, float) / np.linalg.norm(v) for v in (closing, approach))
    h = np.eye(4)
    h[:3, 0], h[:3, 1], h[:3, 2] = x, y, np.cross(x, y)
    return place_centers(h, np.asarray(center, float))


CASES = {  # class: (pose, region)
    "fine": (_pose([0, 1, 0], [0, 0, -1], [0, 0, 0]), TOP),  # across the bar, from above
    "off_target": (_pose([0, 1, 0], [0, 0, -1], [0.2, 0, 0]), TOP),  # 20 cm along the bar
    "floating": (_pose([0, 1, 0], [0, 0, -1], [0, 0, 0.05]), TOP),  # 3.5 cm above the top
    "colliding": (_pose([1, 0, 0], [0, 0, -1], [0, 0, 0]), TOP),  # fingers through the bar
    "no_contact": (_pose([0, 1, 0], [0, 0, -1], [0.265, 0, 0]), np.array([[0.25, 0, 0.015]])),
    "slipping": (_pose([0, DIAGONAL, DIAGONAL], [0, DIAGONAL, -DIAGONAL], [0, 0, 0]), TOP),
}


@pytest.mark.parametrize("name", CLASSES)
def test_each_class_has_its_pose(name):
    pose, region = CASES[name]
    assert CLASSES[int(classify(BAR, pose, region))] == name


def test_classes_keep_the_batch_shape():
    poses = np.stack([CASES["fine"][0], CASES["floating"][0]])
    labels = classify(BAR, np.stack([poses, poses[::-1]]), TOP)
    assert labels.shape == (2, 2)
    assert [CLASSES[i] for i in labels[0]] == ["fine", "floating"]


def test_the_onset_is_where_the_final_class_stays_to_the_end():
    fine, far, hit = (CASES[n][0] for n in ("fine", "off_target", "colliding"))
    # Grasp 0 reaches the region at step 3; grasp 1 is fine, collides at step 1, then settles
    # at step 2; grasp 2 ends colliding after being fine throughout.
    steps = np.stack([np.stack(g) for g in (
        (far, fine, fine), (far, hit, fine), (far, fine, fine),
        (fine, fine, fine), (fine, fine, fine))])
    final = np.stack([fine, fine, hit])
    t = trajectory_taxonomy(BAR, steps, final, TOP)
    assert [CLASSES[i] for i in t.final] == ["fine", "fine", "colliding"]
    assert t.onset.tolist() == [3, 2, 5]
    assert t.shares()["fine"] == pytest.approx(2 / 3) and t.shares()["slipping"] == 0.0
    assert t.median_onset()["fine"] == 2.5 and t.median_onset()["floating"] is None


def test_a_thick_part_between_the_jaws_is_not_floating():
    block = kin.Mesh.from_trimesh(trimesh.creation.box(extents=(0.5, 0.07, 0.06)))
    pose = _pose([0, 1, 0], [0, 0, -1], [0, 0, 0])  # across its 7 cm, the center 3 cm deep
    top = np.array([[0.0, 0.0, 0.03], [0.02, 0.0, 0.03]])
    _, distance, _ = block.closest_point(grasp_centers(pose[None], "da2"))
    assert distance[0] == pytest.approx(0.03)
    assert CLASSES[int(classify(block, pose, top))] == "fine"
    lifted = _pose([0, 1, 0], [0, 0, -1], [0, 0, 0.06])  # the same 3 cm, but above the top
    assert CLASSES[int(classify(block, lifted, top))] == "floating"
