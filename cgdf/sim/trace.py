"""A rerun trace of one lift episode: the object's convex parts and every gripper's boxes, posed
on a ``sim_time`` timeline, for seeing why an arm set dropped its object."""

from __future__ import annotations

import os

import numpy as np

from cgdf import kin
from cgdf.outputs import StagedFile
from cgdf.sim.lift import LiftEpisode, align_to_gripper, check_sets
from cgdf.sim.scene import FINGERS, LiftConfig

TIMELINE = "sim_time"


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    return points, hull.simplices


def trace_episode(parts: list[np.ndarray], arm_set: np.ndarray, path: str | os.PathLike, *,
                  source_gripper: str = "da2", settings: LiftConfig | None = None,
                  fps: float = 50.0) -> tuple[bool, float]:
    """Simulates one arm set ``(K, 4, 4)`` (K = 2: a pair) as :func:`cgdf.sim.simulate_sets`
    does and saves the episode to ``path`` (.rrd), gripper ``i`` as ``gripper{i}``. Returns the
    episode's ``(held, drift)``."""
    import rerun as rr

    settings = settings or LiftConfig()
    arm_set = align_to_gripper(check_sets(np.asarray(arm_set)[None]), source_gripper,
                               settings.gripper)[0]
    arms = len(arm_set)
    episode = LiftEpisode(parts, settings, arms)
    staged = StagedFile(path, overwrite=True)  # the command checked the path; renamed at the end
    stream = rr.RecordingStream("cgdf-lift")
    stream.save(str(staged.partial))
    for j, p in enumerate(parts):
        v, f = _hull(p)
        stream.log(f"object/part{j}", rr.Mesh3D(vertex_positions=v, triangle_indices=f,
                                                albedo_factor=[190, 190, 190, 200]), static=True)
    gripper = kin.Gripper.named(settings.gripper)
    fingers = {p.name: p for p in gripper.parts if p.name in FINGERS}
    fixed = [p for p in gripper.parts if p.name not in FINGERS]
    for i in range(arms):
        stream.log(f"gripper{i}/hand", rr.Boxes3D(centers=[p.center for p in fixed],
                                                  half_sizes=[p.half_extents for p in fixed],
                                                  colors=[80, 120, 220]), static=True)
        for name, p in fingers.items():
            stream.log(f"gripper{i}/hand/{name}", rr.Boxes3D(
                centers=[p.center], half_sizes=[p.half_extents], colors=[220, 140, 60]),
                static=True)
    every = max(1, int(round(1.0 / (fps * settings.timestep))))
    count = [0]
    model = episode.model
    finger_bodies = {(i, name): model.body(f"g{i}_{name}").id
                     for i in range(arms) for name in FINGERS}

    def on_step(t: float, ep: LiftEpisode) -> None:
        count[0] += 1
        if count[0] % every:
            return
        d = ep.data
        stream.set_time(TIMELINE, duration=t)
        stream.log("object", _transform(rr, d.xpos[ep.object], d.xmat[ep.object]))
        for i, g in enumerate(ep.grippers):
            stream.log(f"gripper{i}/hand", _transform(rr, d.xpos[g], d.xmat[g]))
            rot = d.xmat[g].reshape(3, 3)
            for name in FINGERS:
                b = finger_bodies[(i, name)]
                local = rot.T @ (d.xpos[b] - d.xpos[g])  # the finger's slide, in the hand frame
                stream.log(f"gripper{i}/hand/{name}", rr.Transform3D(translation=local))

    try:
        result = episode.run(arm_set, on_step=on_step)
    finally:
        stream.flush()
        stream.disconnect()
    staged.commit()
    return result


def _transform(rr, pos: np.ndarray, xmat: np.ndarray):
    return rr.Transform3D(translation=np.array(pos), mat3x3=np.array(xmat).reshape(3, 3))
