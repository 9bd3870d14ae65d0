"""The CGDF energy model (tri-plane features) and the SE3Diff baseline (one global latent)."""

from cgdf.model.config import ARCHS, PAPER, PRESETS, SMALL, ModelConfig, preset
from cgdf.model.energy import (
    GraspEnergyModel,
    ShapeLatent,
    center_rotation_to_pose,
    pose_to_center_rotation,
)

__all__ = [
    "ARCHS",
    "PAPER",
    "PRESETS",
    "SMALL",
    "GraspEnergyModel",
    "ModelConfig",
    "ShapeLatent",
    "center_rotation_to_pose",
    "pose_to_center_rotation",
    "preset",
]
