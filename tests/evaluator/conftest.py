"""The model fixtures of the model tests, shared with the evaluator tests; a thin slab with
hand-made grasps in each class, labelled by the exact checks; an evaluator fitted on them."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cgdf import kin
from cgdf.grasp import arm_set_force_closure, check_grasps
from tests.model.conftest import chair_only, fitted_chair, tiny_data  # noqa: F401

SLAB = (0.3, 0.2, 0.04)
"""Extents (m): thin enough in z for the jaws (85 mm) to close across."""


def edge_grasps(rng: np.random.Generator, n: int, *, depth=(0.01, 0.03), tilt=0.0,
                edges=(0, 1, 2, 3)) -> np.ndarray:
    """``n`` grasps closing across the slab's thickness from its ``edges`` (-y, +y, -x, +x
    faces' edges): the closing axis along z (turned by ``tilt`` rad about the approach),
    approaching inward, the grasp center ``depth`` (m) in from the edge."""
    hand = kin.Gripper.named("da2")
    poses = np.tile(np.eye(4), (n, 1, 1))
    half = np.array(SLAB) / 2
    for i in range(n):
        edge = edges[rng.integers(len(edges))]
        inward = [np.array([0, 1.0, 0]), np.array([0, -1.0, 0]), np.array([1.0, 0, 0]),
                  np.array([-1.0, 0, 0])][edge]
        along = np.abs(np.cross(inward, [0, 0, 1.0]))
        d = rng.uniform(*depth)
        center = -inward * (half[:2] @ np.abs(inward[:2])) + inward * d \
            + along * rng.uniform(-0.6, 0.6) * (half[:2] @ along[:2])
        closing = np.array([0, 0, 1.0])
        sign = rng.choice([-1.0, 1.0]) * tilt
        c, s = np.cos(sign), np.sin(sign)
        side = np.cross(inward, closing)
        closing = c * closing + s * side
        rot = np.stack([closing, inward, np.cross(closing, inward)], axis=1)
        poses[i, :3, :3] = rot
        poses[i, :3, 3] = center - rot @ hand.grasp_center
    return poses


@pytest.fixture(scope="session")
def slab() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=SLAB)


def slab_grasps(rng: np.random.Generator, n: int) -> np.ndarray:
    """Good, colliding (too deep), slipping (tilted) and floating (outside) grasps, mixed."""
    k = n // 4
    return np.concatenate([edge_grasps(rng, k), edge_grasps(rng, k, depth=(0.075, 0.1)),
                           edge_grasps(rng, k, tilt=0.6), edge_grasps(rng, n - 3 * k,
                                                                      depth=(-0.08, -0.04))])


@pytest.fixture(scope="session")
def slab_labels(slab, tmp_path_factory):
    """A labels directory of two slab 'objects' (different draws) and a held-out one."""
    from cgdf.train.evaluator_data import ObjectLabels, write_labels

    mesh = kin.Mesh.from_trimesh(slab)
    root = tmp_path_factory.mktemp("slab_labels")
    for split, seeds in (("train", (0, 1)), ("val", (2,))):
        (root / split / "labels").mkdir(parents=True)
        for seed in seeds:
            rng = np.random.default_rng(seed)
            poses = slab_grasps(rng, 256)
            check = check_grasps(mesh, poses)
            pairs = np.stack([rng.integers(0, 256, 128), rng.integers(0, 256, 128)], axis=1)
            pairs = pairs[pairs[:, 0] != pairs[:, 1]]
            closed = arm_set_force_closure(mesh, poses[pairs]).cone_pass
            labels = ObjectLabels(poses, check.collision, check.contacts, check.antipodal,
                                  np.zeros(256, np.int8), pairs, closed,
                                  np.asarray(slab.vertices), np.asarray(slab.faces))
            write_labels(root / split / "labels" / f"slab_{seed}.h5", labels, "test")
    return root


@pytest.fixture(scope="session")
def slab_evaluator(slab_labels, tmp_path_factory):
    """An evaluator fitted for a short while on the slab's labels."""
    from cgdf.train.evaluator import train_evaluator
    from cgdf.train.evaluator_config import EvaluatorTrainConfig

    out = tmp_path_factory.mktemp("slab_evaluator")
    config = EvaluatorTrainConfig(steps=500, batch_objects=2, grasps_per_object=96,
                                  pairs_per_object=16, lr=3e-3, eval_every=250)
    return train_evaluator(slab_labels / "train", out, val=slab_labels / "val", config=config,
                           progress=False)
