"""The multi-gripper lift test (GSR) in MuJoCo: convex decomposition of the object, the scene of
K free-floating parallel grippers (one per arm) around a free object, and the episode runner."""

from cgdf.sim.decompose import convex_parts
from cgdf.sim.lift import LiftResult, LiftConfig, simulate_pairs, simulate_sets

__all__ = ["LiftResult", "LiftConfig", "convex_parts", "simulate_pairs", "simulate_sets"]
