"""The sampler's run in rerun as it happens: object, regions, one gripper marker per grasp
(green while its energies are under the threshold δ, orange while not) and energy curves on a
``diffusion_step`` timeline, saved to ``.rrd`` or streamed to a viewer. ``cgdf-explore`` replays
finished runs with more (comparisons, final statuses, tracks)."""

from __future__ import annotations

import os

import numpy as np

from cgdf.outputs import StagedFile
from cgdf.runlog import paths
from cgdf.runlog.marker import KEPT_COLOUR, gripper_strips, kept_colours, marker_polyline
from cgdf.runlog.records import RunEnd, RunInfo, StepRecord

TIMELINE = "diffusion_step"
REGION_COLOURS = [(30, 120, 255), (255, 130, 30), (150, 50, 230), (30, 200, 150)]


def region_colour(i: int) -> tuple[int, int, int]:
    return REGION_COLOURS[i % len(REGION_COLOURS)]


def log_object(stream, prefix: str, cloud: np.ndarray, regions: list[np.ndarray],
               mesh_vertices: np.ndarray | None, mesh_faces: np.ndarray | None) -> None:
    """The object's cloud, mesh and target regions under ``prefix`` (static)."""
    import rerun as rr

    stream.log(f"{prefix}/{paths.OBJECT_CLOUD}",
               rr.Points3D(cloud, radii=0.003, colors=[170, 170, 170]), static=True)
    if mesh_vertices is not None:
        stream.log(f"{prefix}/{paths.OBJECT_MESH}",
                   rr.Mesh3D(vertex_positions=mesh_vertices, triangle_indices=mesh_faces,
                             albedo_factor=[200, 200, 200, 120]), static=True)
    for i, r in enumerate(regions):
        stream.log(f"{prefix}/{paths.region_points(i)}",
                   rr.Points3D(cloud[r], radii=0.006, colors=region_colour(i)), static=True)


class RerunRunLog:
    """A :class:`~cgdf.runlog.sink.StepSink` for rerun: ``path`` saves an ``.rrd`` (written as
    ``path.partial``, locked, renamed when a finished run is closed); ``spawn`` opens the native
    viewer."""

    def __init__(self, path: str | os.PathLike | None = None, *, spawn: bool = False,
                 marker_every: int = 1, overwrite: bool = False) -> None:
        import rerun as rr

        if path is None and not spawn:
            raise ValueError("rerun log: give a file path or spawn=True")
        self.rr = rr
        self.stream = rr.RecordingStream("cgdf")
        self._staged = None if path is None else StagedFile(path, overwrite=overwrite)
        if self._staged is not None:
            self.stream.save(str(self._staged.partial))
        if spawn:
            self.stream.spawn()
        self._finished = False
        self.marker_every = marker_every
        self._polyline: np.ndarray | None = None
        self._threshold: float | None = None

    @staticmethod
    def _path(p: str) -> str:
        return f"/{p}"

    def start(self, info: RunInfo) -> None:
        rr, s = self.rr, self.stream
        if info.gripper_segments is not None:
            self._polyline = marker_polyline(info.gripper_segments)
        self._threshold = info.metadata.get("threshold")
        log_object(s, "", info.cloud, info.regions, info.mesh_vertices, info.mesh_faces)
        s.log(self._path("run"), rr.TextDocument(_metadata_text(info.metadata),
                                                 media_type="text/markdown"), static=True)

    def step(self, record: StepRecord) -> None:
        rr, s = self.rr, self.stream
        s.set_time(TIMELINE, sequence=record.step)
        for i in range(record.object_from_grasp.shape[0]):
            base = self._path(paths.region_grasps(i))
            if self._polyline is not None and record.step % self.marker_every == 0:
                s.log(f"{base}/{paths.MARKERS}", rr.LineStrips3D(
                    gripper_strips(record.object_from_grasp[i], self._polyline),
                    colors=self._colours(record.e_full[i], record.e_part[i]), radii=0.0008,
                    labels=[f"grasp {g}" for g in range(record.e_full.shape[1])],
                    show_labels=False))
            for name, values in (("e_full", record.e_full[i]), ("e_part", record.e_part[i])):
                finite = values[np.isfinite(values)]
                if len(finite):
                    s.log(self._path(paths.region_energy(i, f"{name}_mean")),
                          rr.Scalars(float(finite.mean())))
                    s.log(self._path(paths.region_energy(i, f"{name}_min")),
                          rr.Scalars(float(finite.min())))
            s.log(self._path(paths.region_energy(i, "active_part")),
                  rr.Scalars(float(record.active_part[i].mean())))
        s.log(self._path("schedule/step_size"), rr.Scalars(float(record.step_size)))
        s.log(self._path("schedule/sigma"), rr.Scalars(float(record.sigma)))

    def finish(self, end: RunEnd) -> None:
        rr, s = self.rr, self.stream
        self._finished = True
        s.set_time(TIMELINE, sequence=end.summary.steps)
        if self._polyline is None:
            return
        for i in range(end.object_from_grasp.shape[0]):
            kept = end.object_from_grasp[i][end.kept[i]]
            s.log(self._path(paths.region_final(i)), rr.LineStrips3D(
                gripper_strips(kept, self._polyline), colors=KEPT_COLOUR, radii=0.001))
        for rank, grasps in enumerate(end.set_grasps, start=1):
            poses = np.stack([end.object_from_grasp[r, g] for r, g in enumerate(grasps)])
            s.log(self._path(f"final/sets/{rank}"), rr.LineStrips3D(
                gripper_strips(poses, self._polyline), colors=[250, 200, 30], radii=0.002,
                labels=[f"set {rank}"] * len(poses)))

    def _colours(self, e_full: np.ndarray, e_part: np.ndarray) -> np.ndarray:
        """Kept (under δ) or not, at this step: one meaning at every step."""
        return (kept_colours(e_full, e_part, self._threshold)[:, :3] * 255).round().astype(np.uint8)

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()
        if self._staged is not None:
            self._staged.commit() if self._finished else self._staged.abandon()


def _metadata_text(metadata: dict) -> str:
    import json

    return "\n".join(f"- **{k}**: `{json.dumps(v)}`" for k, v in metadata.items())
