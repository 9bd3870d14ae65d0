"""What a sampling run hands its sinks and what a run log gives back: the run's static content,
one record per diffusion step, and the run's end. numpy only, so viewers need no torch.

Every pose is ``object_from_grasp`` (4×4, metres) in the object frame of the run's cloud."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np


@dataclass
class StepRecord:
    """One outer sampler step, for every region: arrays have a leading ``(R, G)``."""

    step: int
    k: float
    sigma: float
    step_size: float
    object_from_grasp: np.ndarray  # (R, G, 4, 4)
    e_full: np.ndarray  # (R, G) e′ = E(H, k | P)
    e_part: np.ndarray  # (R, G) e″ = E(H, k | P_t); NaN when unconstrained
    active_part: np.ndarray  # (R, G) bool: the part branch is the larger (part-guided)
    grad_norm: np.ndarray  # (R, G)


@dataclass
class RunInfo:
    """What a run is about, known before its first step. Coordinates are the object frame (m)."""

    metadata: dict
    """Config, model (path, hash, arch), seed, versions, guidance, region specs."""
    cloud: np.ndarray  # (N, 3)
    regions: list[np.ndarray] = field(default_factory=list)
    """Index arrays into ``cloud``, one per arm (empty when unconstrained)."""
    region_names: list[str] = field(default_factory=list)
    mesh_vertices: np.ndarray | None = None
    mesh_faces: np.ndarray | None = None
    gripper_segments: np.ndarray | None = None
    """``(S, 2, 3)`` marker line segments of the gripper in its own frame (for viewers)."""


@dataclass
class RunEnd:
    """What a run produced: final grasps and ranked arm sets."""

    object_from_grasp: np.ndarray  # (R, G, 4, 4)
    e_full: np.ndarray  # (R, G)
    e_part: np.ndarray  # (R, G)
    kept: np.ndarray  # (R, G) bool
    collision_free: np.ndarray | None  # (R, G) bool, when checked against a mesh
    set_grasps: np.ndarray  # (S, R) int: grasp index per arm of each ranked set
    set_energy: np.ndarray  # (S,)
    summary: "RunSummary"
    """Counts and shares for the closing summary (kept, on target, collisions, best sets)."""


NO_GRASP_P = 0.5
"""A region whose best final grasp the evaluator gives a lower P(success) than this is reported
as holding few or no grasps that close (how the bar was set: docs/results.md)."""


@dataclass
class RunSummary:
    """The closing counts and shares of a sampling run (the run log's and the grasps file's
    ``summary``). Fields that need a mesh or regions are ``None`` without them."""

    grasps: int
    threshold: float
    """The energy threshold δ."""
    kept: float
    """Share with ``e′ < δ`` (and ``e″ < δ`` with regions)."""
    steps: int
    sets: int
    """Arm sets assembled."""
    collision_free: float | None = None
    kept_and_collision_free: float | None = None
    collisions_rejected: bool | None = None
    on_target: float | None = None
    """TG: share of grasps whose center is within 6 cm of its region."""
    on_target_per_region: dict[str, float] | None = None
    on_target_kept: float | None = None
    best_set_energy: float | None = None
    best_set: list[int] | None = None
    sets_force_closed: float | None = None
    """Share of the arm sets in friction-cone force closure (when ranked by it)."""
    kept_rule: str | None = None
    """What "kept" means when it is not ``e < threshold`` (a VCGS run: the evaluator's odds)."""
    best_set_success: float | None = None
    """The grasp evaluator's success probability of the best set (when ranked by it)."""
    best_success_per_region: dict[str, float] | None = None
    """The grasp evaluator's highest P(success) among each region's final grasps (when the run
    had an evaluator and regions)."""

    def to_dict(self) -> dict:
        """The JSON form: fields that are ``None`` are left out."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, d: dict) -> "RunSummary":
        """Reads :meth:`to_dict`'s form; unknown keys (a newer writer's) are ignored."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def kept_mask(e_full: np.ndarray, e_part: np.ndarray, threshold: float) -> np.ndarray:
    """The sampler's kept rule: e′ under the threshold δ and, where e″ is defined (not NaN: a
    constrained run's), e″ under δ too."""
    e_part = np.asarray(e_part)
    return (np.asarray(e_full) < threshold) & (np.isnan(e_part) | (e_part < threshold))
