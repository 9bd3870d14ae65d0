"""Grasp geometry shared by every stage above the kinematics core: grasp centers, the on-target
test, single-grasp and dual-arm checks against the exact mesh, coverage of a reference set,
arm-set assembly and random rotations. numpy and :mod:`cgdf.kin` only (no torch).

Poses are ``object_from_grasp``: ``(…, 4, 4)`` transforms taking the gripper frame (DA²'s
marker frame, x = closing axis, y = approach) to the object frame, in metres.
"""

from cgdf.grasp.arm_sets import ArmSet, assemble, distinct_sets
from cgdf.grasp.centers import grasp_centers, place_centers
from cgdf.grasp.checks import (GraspCheck, PairClosure, arm_set_force_closure, check_grasps,
                               dual_arm_force_closure,
                               sign_record)
from cgdf.grasp.coverage import grasp_coverage, same_grasps
from cgdf.grasp.rotations import quaternion_matrices, random_rotations
from cgdf.grasp.targets import TARGET_DISTANCE, target_grasps

__all__ = [
    "ArmSet", "GraspCheck", "PairClosure", "TARGET_DISTANCE", "arm_set_force_closure",
    "assemble", "check_grasps", "distinct_sets",
    "dual_arm_force_closure", "grasp_centers", "grasp_coverage", "place_centers",
    "quaternion_matrices", "random_rotations", "same_grasps", "sign_record", "target_grasps",
]
