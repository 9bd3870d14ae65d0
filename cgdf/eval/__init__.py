"""Metrics: single-grasp checks against the exact mesh, energy AUC (more with the eval issue)."""
