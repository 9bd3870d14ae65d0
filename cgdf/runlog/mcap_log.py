"""The sampler's run log in MCAP: exact state on our own packed channels, and messages other
viewers read (Foxglove schemas in protobuf, per-step statistics in JSON).

Topics (publish time = wall clock; log time on the diffusion step, see below):

- ``/cgdf/run``    packed: cloud, regions, mesh, gripper marker; attrs: metadata, region names,
  ``time_anchor_ns``
- ``/cgdf/step``   packed, one per diffusion step: poses ``(R, G, 4, 4)``, e′ and e″ ``(R, G)``,
  the active branch, gradient norms; attrs: step, k, σ, step size
- ``/cgdf/final``  packed: final poses and energies, kept and collision-free masks, arm sets;
  attrs: the closing summary
- ``/tf``  ``foxglove.FrameTransform``: ``world`` → ``object`` (identity), once
- ``/object/mesh``  ``foxglove.SceneUpdate``: the mesh as one triangle list, once (with a mesh)
- ``/object/cloud``, ``/object/region_<i>``  ``foxglove.PointCloud``, once
- ``/grasps/region_<i>``  ``foxglove.PosesInFrame``, every step and the final grasps
- ``/markers``  ``foxglove.SceneUpdate``: gripper markers, green when kept at that step
  (e′ < δ, and e″ < δ when e″ is defined), orange when not, grey without a threshold δ
- ``/stats/region_<i>``  JSON (schema ``cgdf.RegionStats``, jsonschema): one message per step,
  the scalars of :data:`STATS_SCHEMA` for a plot panel

Log times: the run is anchored at its start's wall clock rounded down to a whole second
(:attr:`McapRunLog.anchor_ns`, also ``time_anchor_ns`` in ``/cgdf/run``'s attrs); the static
content sits at the anchor and step ``s`` at anchor + ``(s + 1)`` s (:func:`log_time`), so a
viewer's elapsed-time axis counts steps. The final record follows the last step by 1 s.

The file is zstd-chunked and indexed. Each step's messages are flushed as a complete chunk, so a
run killed midway leaves every finished step readable (:func:`read_run` falls back to reading
the records in order when the index at the end is missing).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cgdf.outputs import StagedFile
from cgdf.runlog import packed, paths
from cgdf.runlog.marker import kept_colours
from cgdf.runlog.records import RunEnd, RunInfo, RunSummary, StepRecord, kept_mask

STEP_NS = 1_000_000_000
FRAME = "object"
WORLD = "world"
"""The root of the frame tree; :data:`FRAME` sits in it at identity."""

MESH_COLOUR = (0.8, 0.8, 0.8, 0.5)

STATS_SCHEMA_NAME = "cgdf.RegionStats"
_STATS_FIELDS = {
    "step": ("integer", "diffusion step (0-based)"),
    "k": ("number", "noise level k of the step"),
    "sigma": ("number", "Langevin noise scale σ"),
    "step_size": ("number", "Langevin step size"),
    "e_full_mean": ("number", "mean e′ = E(H, k | P) over the region's grasps (finite ones)"),
    "e_full_min": ("number", "lowest e′"),
    "e_part_mean": ("number", "mean e″ = E(H, k | P_t) (left out when unconstrained)"),
    "e_part_min": ("number", "lowest e″ (left out when unconstrained)"),
    "active_part": ("number", "share of grasps on the part branch (e″ > e′), 0–1"),
    "kept": ("number", "share with e′ < δ (and e″ < δ when defined), 0–1; left out without δ"),
    "grad_norm_mean": ("number", "mean gradient norm"),
}
STATS_SCHEMA = {
    "title": STATS_SCHEMA_NAME,
    "description": "Scalars of one region at one diffusion step (absent fields: undefined)",
    "type": "object",
    "properties": {k: {"type": t, "description": d} for k, (t, d) in _STATS_FIELDS.items()},
    "required": ["step", "k", "sigma", "step_size", "active_part"],
    "additionalProperties": False,
}
"""The JSON schema of the ``/stats/region_<i>`` messages (registered with encoding
``jsonschema``). JSON has no NaN: a statistic that is not finite is left out."""


def log_time(step: int, anchor_ns: int = 0) -> int:
    """Log time of diffusion step ``step`` (0-based) of a run anchored at ``anchor_ns``; the
    run's static content sits at ``anchor_ns``."""
    return int(anchor_ns) + (int(step) + 1) * STEP_NS


def step_stats(record: StepRecord, region: int, threshold: float | None, *,
                 e_full: np.ndarray | None = None, e_part: np.ndarray | None = None) -> dict:
    """One ``/stats/region_<i>`` message (a dict of :data:`STATS_SCHEMA`); ``e_full`` and
    ``e_part`` override the record's (the writer passes the float32 values it logs)."""
    ef = np.asarray(record.e_full if e_full is None else e_full)[region]
    ep = np.asarray(record.e_part if e_part is None else e_part)[region]
    ef_fin, ep_fin = ef[np.isfinite(ef)], ep[np.isfinite(ep)]
    out = {"step": int(record.step), "k": record.k, "sigma": record.sigma,
           "step_size": record.step_size,
           "e_full_mean": ef_fin.mean() if ef_fin.size else None,
           "e_full_min": ef_fin.min() if ef_fin.size else None,
           "e_part_mean": ep_fin.mean() if ep_fin.size else None,
           "e_part_min": ep_fin.min() if ep_fin.size else None,
           "active_part": np.asarray(record.active_part[region]).mean() if ef.size else None,
           "kept": kept_mask(ef, ep, threshold).mean()
           if threshold is not None and ef.size else None,
           "grad_norm_mean": np.asarray(record.grad_norm[region]).mean() if ef.size else None}
    return {k: (v if k == "step" else float(v)) for k, v in out.items()
            if v is not None and (k == "step" or math.isfinite(float(v)))}


class McapRunLog:
    """A :class:`~cgdf.runlog.sink.StepSink` writing one run to an MCAP file.

    ``marker_every`` decimates the gripper markers (the heaviest Foxglove content); the exact
    state on ``/cgdf/step`` and the statistics are written at every step regardless.

    The log is written to ``path.partial`` (locked: a second writer of the same path is
    refused) and renamed to ``path`` when a finished run is closed; a run that stops early
    leaves its steps in ``path.partial`` (:attr:`written`).
    """

    def __init__(self, path: str | os.PathLike, *, marker_every: int = 1,
                 overwrite: bool = False) -> None:
        from mcap.writer import CompressionType, Writer

        if marker_every < 1:
            raise ValueError(f"marker_every must be >= 1, got {marker_every}")
        self.path = Path(path)
        self.marker_every = marker_every
        self._staged = StagedFile(self.path, overwrite=overwrite)
        self._file = self._staged.file
        self._finished = False
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="cgdf")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._segments: np.ndarray | None = None
        self._threshold: float | None = None
        self.anchor_ns: int | None = None
        """The run's time anchor (ns since the epoch, a whole second), set by :meth:`start`."""
        self._steps = 0
        self._closed = False

    def _anchor(self) -> int:
        if self.anchor_ns is None:  # a sink used without start(): anchor at the first message
            self.anchor_ns = time.time_ns() // STEP_NS * STEP_NS
        return self.anchor_ns

    # --- the sink interface -----------------------------------------------------------

    def start(self, info: RunInfo) -> None:
        self.anchor_ns = None
        t0 = self._anchor()
        self._segments = info.gripper_segments
        threshold = info.metadata.get("threshold")
        self._threshold = None if threshold is None else float(threshold)
        self._writer.add_metadata("cgdf.run", {k: json.dumps(v) for k, v in info.metadata.items()})
        arrays = {"cloud": info.cloud}
        if info.regions:
            arrays["region_indices"] = np.concatenate(info.regions).astype(np.int64)
            arrays["region_sizes"] = np.array([len(r) for r in info.regions], dtype=np.int64)
        if info.mesh_vertices is not None:
            arrays["mesh_vertices"] = info.mesh_vertices
            arrays["mesh_faces"] = np.asarray(info.mesh_faces, dtype=np.int64)
        if info.gripper_segments is not None:
            arrays["gripper_segments"] = info.gripper_segments
        self._packed("/cgdf/run", t0, arrays, {"metadata": info.metadata,
                                               "region_names": list(info.region_names),
                                               "time_anchor_ns": t0})
        self._frame_transform(t0)
        if info.mesh_vertices is not None:
            self._mesh(t0, info.mesh_vertices, info.mesh_faces)
        self._point_cloud(f"/{paths.OBJECT_CLOUD}", t0, info.cloud)
        for i, r in enumerate(info.regions):
            self._point_cloud(f"/{paths.region_points(i)}", t0, info.cloud[r])
        self._writer.flush()

    def step(self, record: StepRecord) -> None:
        t = log_time(record.step, self._anchor())
        e_full = record.e_full.astype(np.float32)
        e_part = record.e_part.astype(np.float32)
        for i in range(record.object_from_grasp.shape[0]):
            self._poses(f"/{paths.region_grasps(i)}", t, record.object_from_grasp[i])
            self._json(f"/{paths.region_stats(i)}", t,
                       step_stats(record, i, self._threshold, e_full=e_full, e_part=e_part))
        if self._segments is not None and record.step % self.marker_every == 0:
            self._markers(t, record.object_from_grasp,
                          kept_colours(e_full, e_part, self._threshold))
        self._packed("/cgdf/step", t, {
            "poses": record.object_from_grasp, "e_full": e_full, "e_part": e_part,
            "active_part": record.active_part, "grad_norm": record.grad_norm.astype(np.float32),
        }, {"step": record.step, "k": record.k, "sigma": record.sigma,
            "step_size": record.step_size})
        self._writer.flush()  # a complete chunk per step: a killed run keeps what it did
        self._steps += 1

    def finish(self, end: RunEnd) -> None:
        t = log_time(self._steps, self._anchor())
        arrays = {"poses": end.object_from_grasp, "e_full": end.e_full.astype(np.float32),
                  "e_part": end.e_part.astype(np.float32), "kept": end.kept,
                  "set_grasps": end.set_grasps.astype(np.int64),
                  "set_energy": end.set_energy.astype(np.float64)}
        if end.collision_free is not None:
            arrays["collision_free"] = end.collision_free
        self._packed("/cgdf/final", t, arrays, {"summary": end.summary.to_dict()})
        for i in range(end.object_from_grasp.shape[0]):
            self._poses(f"/{paths.region_grasps(i)}", t, end.object_from_grasp[i])
        self._finished = True

    def close(self) -> None:
        """Ends the file; renames it to :attr:`path` if the run finished."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        if self._finished:
            self._staged.commit()
        else:
            self._staged.abandon()

    @property
    def written(self) -> Path:
        """Where the log is: :attr:`path` once a finished run is closed, else its partial."""
        return self.path if self._staged.done else self._staged.partial

    # --- messages ---------------------------------------------------------------------

    def _channel(self, topic: str, schema: str, encoding: str, schema_data: bytes,
                 schema_encoding: str, message_encoding: str) -> int:
        if topic not in self._channels:
            if schema not in self._schemas:
                self._schemas[schema] = self._writer.register_schema(
                    name=schema, encoding=schema_encoding, data=schema_data)
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=message_encoding, schema_id=self._schemas[schema])
        return self._channels[topic]

    def _write(self, channel: int, t: int, data: bytes) -> None:
        self._writer.add_message(channel, log_time=t, publish_time=time.time_ns(), data=data)

    def _packed(self, topic: str, t: int, arrays: dict, attrs: dict) -> None:
        ch = self._channel(topic, packed.SCHEMA_NAME, "", packed.SCHEMA_TEXT, "",
                           packed.ENCODING)
        self._write(ch, t, packed.pack(arrays, attrs))

    def _json(self, topic: str, t: int, message: dict) -> None:
        ch = self._channel(topic, STATS_SCHEMA_NAME, "", json.dumps(STATS_SCHEMA).encode(),
                           "jsonschema", "json")
        self._write(ch, t, json.dumps(message, allow_nan=False).encode())

    def _proto(self, topic: str, t: int, message) -> None:
        from mcap_protobuf.schema import build_file_descriptor_set

        name = message.DESCRIPTOR.full_name
        if topic not in self._channels and name not in self._schemas:
            fds = build_file_descriptor_set(type(message)).SerializeToString()
            self._schemas[name] = self._writer.register_schema(name=name, encoding="protobuf",
                                                               data=fds)
        ch = self._channel(topic, name, "", b"", "protobuf", "protobuf")
        self._write(ch, t, message.SerializeToString())

    def _frame_transform(self, t: int) -> None:
        """``world`` → ``object`` at identity, so viewers have a frame tree."""
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

        msg = FrameTransform(parent_frame_id=WORLD, child_frame_id=FRAME)
        msg.timestamp.FromNanoseconds(t)
        msg.translation.x = msg.translation.y = msg.translation.z = 0.0
        msg.rotation.w = 1.0
        self._proto(f"/{paths.TRANSFORMS}", t, msg)

    def _mesh(self, t: int, vertices: np.ndarray, faces: np.ndarray) -> None:
        """The mesh as one entity with one triangle list (three corners per face, no indices)."""
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
        update = SceneUpdate()
        entity = update.entities.add(frame_id=FRAME, id="mesh")
        entity.timestamp.FromNanoseconds(t)
        tri = entity.triangles.add()
        tri.pose.orientation.w = 1.0
        tri.color.r, tri.color.g, tri.color.b, tri.color.a = MESH_COLOUR
        for x, y, z in corners.reshape(-1, 3).tolist():
            tri.points.add(x=x, y=y, z=z)
        self._proto(f"/{paths.OBJECT_MESH}", t, update)

    def _point_cloud(self, topic: str, t: int, points: np.ndarray) -> None:
        """Positions only (x, y, z float32): viewers colour a cloud by its topic."""
        from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
        from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

        msg = PointCloud(frame_id=FRAME, point_stride=12)
        msg.timestamp.FromNanoseconds(t)
        msg.pose.orientation.w = 1.0
        for i, axis in enumerate("xyz"):
            msg.fields.add(name=axis, offset=4 * i, type=PackedElementField.FLOAT32)
        msg.data = np.ascontiguousarray(points, dtype="<f4").tobytes()
        self._proto(topic, t, msg)

    def _poses(self, topic: str, t: int, poses: np.ndarray) -> None:
        from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame

        msg = PosesInFrame(frame_id=FRAME)
        msg.timestamp.FromNanoseconds(t)
        quats = _quaternions(poses[:, :3, :3])
        for p, q in zip(poses, quats):
            pose = msg.poses.add()
            pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p[:3, 3])
            pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (
                float(v) for v in q)
        self._proto(topic, t, msg)

    def _markers(self, t: int, poses: np.ndarray, colours: np.ndarray) -> None:
        """Gripper markers at ``poses (R, G, 4, 4)`` coloured ``colours (R, G, 4)``."""
        from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        update = SceneUpdate()
        seg = self._segments.reshape(-1, 3)
        for r in range(poses.shape[0]):
            entity = update.entities.add(frame_id=FRAME, id=paths.region_key(r))
            entity.timestamp.FromNanoseconds(t)
            for pose, colour in zip(poses[r], colours[r]):
                pts = seg @ pose[:3, :3].T + pose[:3, 3]
                line = entity.lines.add(type=LinePrimitive.LINE_LIST, thickness=0.002)
                line.pose.orientation.w = 1.0
                line.color.r, line.color.g, line.color.b, line.color.a = (float(c) for c in colour)
                for p in pts:
                    line.points.add(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        self._proto(f"/{paths.MARKERS}", t, update)


def _quaternions(r: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` rotations → ``(N, 4)`` quaternions ``(x, y, z, w)``."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_quat()


# --- reading -------------------------------------------------------------------------------


class RunLogError(ValueError):
    """A file that is not an MCAP run log, or holds no run."""


@dataclass
class RunLog:
    """A run read back; arrays exactly as logged."""

    path: Path
    metadata: dict
    cloud: np.ndarray
    regions: list[np.ndarray]
    region_names: list[str]
    mesh_vertices: np.ndarray | None
    mesh_faces: np.ndarray | None
    gripper_segments: np.ndarray | None
    steps: list[StepRecord] = field(default_factory=list)
    final: RunEnd | None = None
    complete: bool = False
    """False when the file lacks its index (killed run) or its final record."""
    problems: list[str] = field(default_factory=list)
    """What is missing or could not be read."""
    time_anchor_ns: int | None = None
    """Log time of the run's static content (step ``s`` at + ``(s + 1)`` s); ``None`` in logs
    written before the anchor was recorded (their static content sits at 0)."""

    @property
    def summary(self) -> RunSummary | None:
        return None if self.final is None else self.final.summary


def read_run(path: str | os.PathLike) -> RunLog:
    """Reads a run log record by record, checking every chunk's checksum: a damaged chunk is
    reported (its byte offset and steps) and skipped, and the rest is still read. ``complete``
    holds only when the file is whole and every step from 0 to the final record is there once.

    Raises:
        FileNotFoundError: no such file.
        RunLogError: not an MCAP file, or an MCAP file without a readable run record.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such run log")
    with open(path, "rb") as f:
        magic = f.read(8)
    if magic != b"\x89MCAP0\r\n":
        raise RunLogError(f"{path}: not an MCAP file")
    problems: list[str] = []
    messages, whole, damaged = read_messages(path, problems)
    run, steps, final = None, [], None
    for topic, data in messages:
        if topic not in ("/cgdf/run", "/cgdf/step", "/cgdf/final"):
            continue
        try:
            arrays, attrs = packed.unpack(data)
            if topic == "/cgdf/run":
                run = (arrays, attrs)
            elif topic == "/cgdf/step":
                steps.append(_step_record(arrays, attrs))
            else:
                final = _run_end(arrays, attrs)
        except Exception as exc:  # noqa: BLE001 - any damage to a record is reported, not raised
            problems.append(f"{topic}: unreadable record ({type(exc).__name__}: {exc})")
    if run is None:
        problems += [d.describe(0) for d in damaged]
        detail = f" ({'; '.join(problems)})" if problems else ""
        if not whole:
            raise RunLogError(f"{path}: the file ends or is damaged before the run's first "
                              f"record is complete{detail}")
        raise RunLogError(f"{path}: an MCAP file, but not a cgdf run log (no readable /cgdf/run "
                          f"record){detail}")
    arrays, attrs = run
    problems += [d.describe(attrs.get("time_anchor_ns", 0)) for d in damaged]
    regions = []
    if "region_sizes" in arrays:
        regions = np.split(arrays["region_indices"], np.cumsum(arrays["region_sizes"])[:-1])
    steps.sort(key=lambda s: s.step)
    contiguous = _check_steps(steps, final, problems)
    return RunLog(path, attrs.get("metadata", {}), arrays["cloud"], list(regions),
                  attrs.get("region_names", []), arrays.get("mesh_vertices"),
                  arrays.get("mesh_faces"), arrays.get("gripper_segments"), steps,
                  final, whole and contiguous and final is not None and not problems, problems,
                  time_anchor_ns=attrs.get("time_anchor_ns"))


def _check_steps(steps: list[StepRecord], final: RunEnd | None, problems: list[str]) -> bool:
    """Whether the steps are 0, 1, …, N − 1, each once, and N is what the final record says."""
    numbers = [s.step for s in steps]
    ok = numbers == list(range(len(numbers)))
    if not ok:
        missing = sorted(set(range(max(numbers, default=-1) + 1)) - set(numbers))
        repeated = sorted({n for n in numbers if numbers.count(n) > 1})
        problems.append(f"steps not 0…N−1 once each (missing {_ranges(missing) or 'none'}, "
                        f"repeated {_ranges(repeated) or 'none'})")
    if final is None:
        problems.append(f"no final record: the run stopped after {len(steps)} step(s)")
    elif final.summary.steps != len(steps):
        problems.append(f"the final record counts {final.summary.steps} steps, the file holds "
                        f"{len(steps)}")
        ok = False
    return ok


def _ranges(numbers: list[int]) -> str:
    """``[1, 2, 3, 7]`` → ``1–3, 7``."""
    out, i = [], 0
    while i < len(numbers):
        j = i
        while j + 1 < len(numbers) and numbers[j + 1] == numbers[j] + 1:
            j += 1
        out.append(str(numbers[i]) if i == j else f"{numbers[i]}–{numbers[j]}")
        i = j + 1
    return ", ".join(out)


def _step_record(arrays: dict, attrs: dict) -> StepRecord:
    """A ``/cgdf/step`` message as written by :meth:`McapRunLog.step` (``poses`` in the file is
    the record's ``object_from_grasp``)."""
    return StepRecord(step=int(attrs["step"]), k=float(attrs["k"]), sigma=float(attrs["sigma"]),
                      step_size=float(attrs["step_size"]), object_from_grasp=arrays["poses"],
                      e_full=arrays["e_full"], e_part=arrays["e_part"],
                      active_part=arrays["active_part"], grad_norm=arrays["grad_norm"])


def _run_end(arrays: dict, attrs: dict) -> RunEnd:
    """A ``/cgdf/final`` message as written by :meth:`McapRunLog.finish`."""
    return RunEnd(object_from_grasp=arrays["poses"], e_full=arrays["e_full"],
                  e_part=arrays["e_part"], kept=arrays["kept"],
                  collision_free=arrays.get("collision_free"), set_grasps=arrays["set_grasps"],
                  set_energy=arrays["set_energy"],
                  summary=RunSummary.from_dict(attrs["summary"]))


@dataclass
class DamagedChunk:
    """A chunk that failed to decompress or its checksum: where it is and what it held."""

    offset: int
    start_ns: int
    end_ns: int
    why: str

    def describe(self, anchor_ns: int | None = None) -> str:
        """One line naming the byte offset and, for a run log (``anchor_ns`` given), the
        diffusion steps (1 s each after the run's anchor) whose messages it held."""
        held = ""
        if anchor_ns is not None:
            first = (self.start_ns - anchor_ns) // STEP_NS - 1
            last = (self.end_ns - anchor_ns) // STEP_NS - 1
            held = f" (steps {first}–{last})" if -1 <= first <= last < 10**7 else \
                " (steps unknown)"
        return f"the chunk at byte {self.offset}{held} is damaged ({self.why}); skipped"


def read_messages(path: str | os.PathLike, problems: list[str]):
    """``(topic, data)`` of every message in file order, whether the file is whole (it reaches
    its footer with the data section's checksum right), and the damaged chunks. Each chunk is
    decompressed and checked against its CRC on its own, so a damaged one is skipped and the
    rest still read; damage that breaks the record framing ends the reading there (reported in
    ``problems``)."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Chunk, Footer, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    out, topics, whole, damaged = [], {}, False, []
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=True, validate_crcs=True)
        offset = f.tell()
        try:
            for record in reader.records:
                inner = [record]
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as exc:  # noqa: BLE001 - zstd, CRC, framing errors alike
                        damaged.append(DamagedChunk(offset, record.message_start_time,
                                                    record.message_end_time, _why(exc)))
                        inner = []
                for r in inner:
                    if isinstance(r, Channel):
                        topics[r.id] = r.topic
                    elif isinstance(r, Message) and r.channel_id in topics:
                        out.append((topics[r.channel_id], r.data))
                whole = isinstance(record, Footer)
                offset = f.tell()
        except EndOfFile:
            problems.append(f"no index: the file ends inside a record at byte {offset} (a run "
                            f"that was stopped, or a cut copy)")
        except Exception as exc:  # noqa: BLE001 - a damaged record fails in many ways
            problems.append(f"unreadable from byte {offset} on ({_why(exc)}); kept the "
                            f"{len(out)} messages before it")
    if not whole and not problems:
        problems.append("no index: the file ends before its summary (a run that was stopped)")
    return out, whole, damaged


def _why(exc: Exception) -> str:
    return f"{type(exc).__name__}: {exc}"[:200]
