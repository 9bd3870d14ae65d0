"""The one interface between the sampler and whatever records a run (MCAP, rerun, memory)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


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

    poses: np.ndarray  # (R, G, 4, 4)
    e_full: np.ndarray  # (R, G)
    e_part: np.ndarray  # (R, G)
    kept: np.ndarray  # (R, G) bool
    collision_free: np.ndarray | None  # (R, G) bool, when checked against a mesh
    set_grasps: np.ndarray  # (S, R) int: grasp index per arm of each ranked set
    set_energy: np.ndarray  # (S,)
    summary: dict
    """Counts and shares for the closing summary (kept, on target, collisions, best sets)."""


class StepSink(Protocol):
    """Receives a run as it happens. ``step`` gets a :class:`cgdf.sampling.sampler.StepRecord`."""

    def start(self, info: RunInfo) -> None: ...

    def step(self, record) -> None: ...

    def finish(self, end: RunEnd) -> None: ...

    def close(self) -> None: ...


class FanOut:
    """Several sinks behind one (e.g. MCAP and rerun together)."""

    def __init__(self, *sinks: StepSink) -> None:
        self.sinks = [s for s in sinks if s is not None]

    def start(self, info: RunInfo) -> None:
        for s in self.sinks:
            s.start(info)

    def step(self, record) -> None:
        for s in self.sinks:
            s.step(record)

    def finish(self, end: RunEnd) -> None:
        for s in self.sinks:
            s.finish(end)

    def close(self) -> None:
        for s in self.sinks:
            s.close()
