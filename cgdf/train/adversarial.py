"""Adversarial grasps for the evaluator's training: poses the evaluator itself climbs to on one
cloud, labelled by the exact checks.

Guidance steers grasps up the evaluator's log P(success) on the one cloud the sampler has, and it
finds poses where that cloud's samples hide a collision (a fresh cloud of the same mesh shows it
again; docs/results.md). Labels of such poses read on *other* clouds teach the evaluator nothing
it does not know, so each training step makes them on the step's own cloud: a few of the drawn
grasps climb the evaluator as it is, the exact checks label where they end, and they join the
batch read on that same cloud.
"""

from __future__ import annotations

import numpy as np
import torch

from cgdf import kin
from cgdf.diffusion.lie import so3_exp
from cgdf.diffusion.score import tangent_gradient
from cgdf.evaluator import GraspEvaluator
from cgdf.evaluator.network import success_log_prob
from cgdf.grasp import check_grasps
from cgdf.model import center_rotation_to_pose, pose_to_center_rotation


def climb(evaluator: GraspEvaluator, clouds: torch.Tensor, poses: torch.Tensor, steps: int,
          step: tuple[float, float]) -> torch.Tensor:
    """Poses ``(B, A, 4, 4)`` reached from ``poses`` on ``clouds (B, N, 3)`` by ``steps``
    normalised ascent steps of the evaluator's log P(success): ``step[0]`` m for the grasp
    center, ``step[1]`` rad for a turn about it (the moves of the sampler's fit steps)."""
    center_offset = evaluator.grasp_center
    center, rot = (x.detach() for x in pose_to_center_rotation(poses, center_offset))
    normals = evaluator.normals_of(clouds)

    def log_success(c: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        pose = center_rotation_to_pose(c, r, center_offset)
        return success_log_prob(evaluator.grasp_logits(
            evaluator.embed(clouds, pose, normals=normals)))

    for _ in range(steps):
        _, grad = tangent_gradient(log_success, center, rot, 1.0)
        with torch.no_grad():
            move, turn = grad[..., :3], grad[..., 3:]
            center = center + step[0] * move / move.norm(dim=-1, keepdim=True).clamp_min(1e-12)
            turn = step[1] * turn / turn.norm(dim=-1, keepdim=True).clamp_min(1e-12)
            rot = so3_exp(turn) @ rot
    return center_rotation_to_pose(center, rot, center_offset).detach()


def exact_labels(meshes: list[kin.Mesh], turns: np.ndarray, poses: torch.Tensor,
                 gripper: str) -> torch.Tensor:
    """``(B, A, 3)`` collision, contacts and antipodal labels of ``poses (B, A, 4, 4)``, batch
    row ``b`` on ``meshes[b]`` turned by ``turns[b]`` (the batch's random rotation)."""
    out = []
    for mesh, turn, p in zip(meshes, turns, poses.double().numpy()):
        lift = np.eye(4)
        lift[:3, :3] = turn
        check = check_grasps(mesh, np.linalg.inv(lift) @ p, gripper=gripper)
        out.append(np.stack([check.collision, check.contacts, check.antipodal], axis=1))
    return torch.as_tensor(np.stack(out), dtype=torch.float32)
