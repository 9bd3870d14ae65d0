"""Sampling grasps on target regions: regions, the guided samplers, arm-set assembly."""
