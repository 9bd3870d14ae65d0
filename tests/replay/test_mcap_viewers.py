"""What viewers other than ours read in a run's MCAP: every Foxglove channel decodes with the
official message classes and holds the run (mesh, frame tree, clouds, poses, markers), the JSON
statistics channels are plottable and agree with the exact records, log times count diffusion
steps from the run's start (not from 1970), and marker colours mean kept / not kept."""

from __future__ import annotations

import json
from collections import defaultdict
from datetime import datetime, timezone

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from cgdf.runlog import packed
from cgdf.runlog.marker import KEPT_COLOUR, NO_THRESHOLD_COLOUR, NOT_KEPT_COLOUR
from cgdf.runlog.mcap_log import McapRunLog, read_run
from cgdf.runlog.records import RunInfo, StepRecord

PROTO = {c.DESCRIPTOR.full_name: c for c in (PointCloud, PosesInFrame, SceneUpdate,
                                             FrameTransform)}
SECOND = 1_000_000_000
YEAR_2020_NS = int(datetime(2020, 1, 1, tzinfo=timezone.utc).timestamp()) * SECOND


def _messages(path):
    """``{topic: [(log_time, publish_time, decoded)]}`` and ``{topic: (schema, channel)}``; a
    protobuf message decoded by the class its schema names, JSON parsed (NaN refused)."""
    from mcap.reader import make_reader

    def no_constant(name):
        raise ValueError(f"JSON constant {name} in a message")

    out, meta = defaultdict(list), {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
            meta[channel.topic] = (schema, channel)
            if channel.message_encoding == "protobuf":
                decoded = PROTO[schema.name].FromString(msg.data)
            elif channel.message_encoding == "json":
                decoded = json.loads(msg.data, parse_constant=no_constant)
            else:
                assert channel.topic.startswith("/cgdf/"), channel.topic
                decoded = packed.unpack(msg.data)
            out[channel.topic].append((msg.log_time, msg.publish_time, decoded))
    return out, meta


def _validate(doc, schema):
    """The subset of JSON Schema our stats schema uses, checked by hand (no jsonschema here)."""
    assert schema["type"] == "object" and isinstance(doc, dict)
    props = schema["properties"]
    assert set(schema["required"]) <= set(doc), (schema["required"], doc)
    if schema.get("additionalProperties") is False:
        assert set(doc) <= set(props), set(doc) - set(props)
    for key, value in doc.items():
        kind = props[key]["type"]
        assert not isinstance(value, bool), key
        if kind == "integer":
            assert isinstance(value, int), (key, value)
        else:
            assert kind == "number" and isinstance(value, (int, float)), (key, value)
            assert np.isfinite(value), (key, value)


def _kept(e_full, e_part, threshold):
    """The sampler's rule written out here: e′ < δ, and e″ < δ where e″ is defined."""
    return (e_full < threshold) & (np.isnan(e_part) | (e_part < threshold))


@pytest.mark.parametrize("name", ["a", "free"])
def test_foxglove_channels_decode_with_the_official_classes(runs, name):
    back = read_run(runs[name])
    msgs, meta = _messages(runs[name])
    n_regions, n_grasps = back.steps[0].e_full.shape
    viewer = {t for t in meta if not t.startswith("/cgdf/")}
    proto = {t for t in viewer if meta[t][1].message_encoding == "protobuf"}
    assert {meta[t][0].name for t in proto} == set(PROTO)
    assert all(meta[t][0].encoding == "protobuf" for t in proto)

    (_, _, tf), = msgs["/tf"]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "object")
    assert tf.rotation.w == 1.0 and (tf.translation.x, tf.translation.y) == (0.0, 0.0)

    (_, _, mesh), = msgs["/object/mesh"]
    assert len(mesh.entities) == 1 and mesh.entities[0].frame_id == "object"
    (tri,) = mesh.entities[0].triangles
    assert len(tri.points) == 3 * len(back.mesh_faces) and not tri.indices
    corners = np.array([[p.x, p.y, p.z] for p in tri.points])
    assert np.allclose(corners, back.mesh_vertices[back.mesh_faces].reshape(-1, 3))
    assert 0 < tri.color.a < 1

    (_, _, cloud), = msgs["/object/cloud"]
    assert cloud.frame_id == "object" and len(cloud.data) // cloud.point_stride == len(back.cloud)
    assert np.array_equal(np.frombuffer(cloud.data, "<f4").reshape(-1, 3),
                          back.cloud.astype(np.float32))
    for i, region in enumerate(back.regions):
        (_, _, points), = msgs[f"/object/region_{i}"]
        assert len(points.data) // points.point_stride == len(region)

    for i in range(n_regions):
        poses = [m for _, _, m in msgs[f"/grasps/region_{i}"]]
        assert len(poses) == len(back.steps) + 1  # every step and the final grasps
        assert all(p.frame_id == "object" and len(p.poses) == n_grasps for p in poses)
        last = back.final.object_from_grasp[i]
        assert np.allclose([[q.position.x, q.position.y, q.position.z] for q in poses[-1].poses],
                           last[:, :3, 3])
    markers = [m for _, _, m in msgs["/markers"]]
    assert len(markers) == len(back.steps)
    for update in markers:
        assert [e.id for e in update.entities] == [f"region_{i}" for i in range(n_regions)]
        assert all(len(e.lines) == n_grasps and e.frame_id == "object" for e in update.entities)


@pytest.mark.parametrize("name", ["a", "free"])
def test_stats_channels_are_plottable_json(runs, name):
    back = read_run(runs[name])
    msgs, meta = _messages(runs[name])
    threshold = back.metadata["threshold"]
    n_regions = back.steps[0].e_full.shape[0]
    json_topics = {t for t in meta if meta[t][1].message_encoding == "json"}
    assert json_topics == {f"/stats/region_{i}" for i in range(n_regions)}
    for i in range(n_regions):
        schema_record, _ = meta[f"/stats/region_{i}"]
        assert schema_record.encoding == "jsonschema"
        schema = json.loads(schema_record.data)
        stats = [m for _, _, m in msgs[f"/stats/region_{i}"]]
        assert [s["step"] for s in stats] == [s.step for s in back.steps]
        for doc in stats:
            _validate(doc, schema)
        for doc, rec in zip(stats, back.steps):
            assert doc["sigma"] == pytest.approx(rec.sigma)
            assert doc["e_full_mean"] == pytest.approx(rec.e_full[i].mean(), rel=1e-5)
            assert doc["e_full_min"] == pytest.approx(rec.e_full[i].min(), rel=1e-5)
            assert doc["active_part"] == pytest.approx(rec.active_part[i].mean())
            assert doc["grad_norm_mean"] == pytest.approx(rec.grad_norm[i].mean(), rel=1e-5)
            if name == "free":
                assert "e_part_mean" not in doc and "e_part_min" not in doc
            else:
                assert doc["e_part_min"] == pytest.approx(rec.e_part[i].min(), rel=1e-5)
        last = back.steps[-1]
        assert stats[-1]["kept"] == pytest.approx(
            _kept(last.e_full[i], last.e_part[i], threshold).mean())


def test_log_times_count_steps_from_the_run_start(runs):
    back = read_run(runs["long"])
    msgs, _ = _messages(runs["long"])
    anchor = back.time_anchor_ns
    assert anchor is not None and anchor % SECOND == 0 and anchor > YEAR_2020_NS
    assert runs["long"].stat().st_mtime_ns >= anchor
    for topic in ("/cgdf/run", "/tf", "/object/mesh", "/object/cloud", "/object/region_0"):
        assert [t for t, _, _ in msgs[topic]] == [anchor], topic
    steps = [t for t, _, _ in msgs["/cgdf/step"]]
    assert steps[0] == anchor + SECOND
    assert np.all(np.diff(steps) == SECOND) and len(steps) == len(back.steps) == 12
    for topic in ("/stats/region_1", "/markers"):
        assert [t for t, _, _ in msgs[topic]] == steps, topic
    assert [t for t, _, _ in msgs["/grasps/region_0"]] == steps + [steps[-1] + SECOND]
    assert [m.timestamp.ToNanoseconds() for _, _, m in msgs["/grasps/region_0"][:-1]] == steps
    # Publish times stay the wall clock: from the anchor on, within the run's few seconds.
    publish = [p for _, p, _ in msgs["/cgdf/step"]]
    assert anchor <= publish[0] <= publish[-1] < anchor + 600 * SECOND


def test_old_logs_without_a_time_anchor_still_read(runs, tmp_path):
    """A log as written before the anchor: static content at 0, step s at (s + 1) s, no
    ``time_anchor_ns``, no viewer channels beyond the packed ones."""
    from mcap.writer import CompressionType, Writer

    msgs, _ = _messages(runs["a"])
    old = tmp_path / "old.mcap"
    with open(old, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="cgdf")
        schema = w.register_schema(name=packed.SCHEMA_NAME, encoding="", data=packed.SCHEMA_TEXT)
        for n, topic in enumerate(("/cgdf/run", "/cgdf/step", "/cgdf/final")):
            ch = w.register_channel(topic=topic, message_encoding=packed.ENCODING,
                                    schema_id=schema)
            for s, (_, _, (arrays, attrs)) in enumerate(msgs[topic]):
                attrs = {k: v for k, v in attrs.items() if k != "time_anchor_ns"}
                t = 0 if n == 0 else (s + 1) * SECOND if n == 1 else len(msgs["/cgdf/step"])
                w.add_message(ch, log_time=t, publish_time=t, data=packed.pack(arrays, attrs))
        w.finish()
    new, was = read_run(runs["a"]), read_run(old)
    assert was.time_anchor_ns is None and new.time_anchor_ns is not None
    assert was.complete and not was.problems and len(was.steps) == len(new.steps)
    assert all(np.array_equal(a.e_full, b.e_full) for a, b in zip(was.steps, new.steps))
    assert np.array_equal(was.final.kept, new.final.kept)


def test_marker_colours_mean_kept_at_every_step(runs):
    back = read_run(runs["long"])
    msgs, _ = _messages(runs["long"])
    threshold = back.metadata["threshold"]
    seen = set()
    for (_, _, update), rec in zip(msgs["/markers"], back.steps, strict=True):
        kept = _kept(rec.e_full, rec.e_part, threshold)
        for i, entity in enumerate(update.entities):
            colours = [(x.color.r, x.color.g, x.color.b, x.color.a) for x in entity.lines]
            is_kept = [np.allclose(c, KEPT_COLOUR) for c in colours]
            assert is_kept == list(kept[i])
            assert all(k or np.allclose(c, NOT_KEPT_COLOUR) for c, k in zip(colours, is_kept))
            seen |= set(is_kept)
    assert seen == {True, False}  # this run has both, so the check above compared something


def _synthetic_run(path, threshold, e_full, e_part, mesh=True):
    """A two-step run written straight through the sink with chosen energies."""
    r, g = e_full.shape
    log = McapRunLog(path)
    metadata = {} if threshold is None else {"threshold": threshold}
    segments = np.array([[[0, 0, 0], [0, 0, 0.1]]], dtype=np.float64)
    cube = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64) * 0.1
    log.start(RunInfo(metadata=metadata, cloud=cube, regions=[np.arange(2)] * r,
                      region_names=[f"r{i}" for i in range(r)],
                      mesh_vertices=cube if mesh else None,
                      mesh_faces=np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
                      if mesh else None, gripper_segments=segments))
    poses = np.broadcast_to(np.eye(4), (r, g, 4, 4)).copy()
    for s in range(2):
        log.step(StepRecord(step=s, k=1.0 - s, sigma=0.1, step_size=0.01,
                            object_from_grasp=poses, e_full=e_full, e_part=e_part,
                            active_part=e_part > e_full, grad_norm=np.ones((r, g))))
    log.close()
    return _messages(log.written)  # unfinished: the log stays at its .partial name


def test_marker_colours_and_kept_share_on_chosen_energies(tmp_path):
    e_full = np.array([[-3.0, -3.0, 1.0, -3.0]])
    e_part = np.array([[-3.0, 1.0, -3.0, np.inf]])  # kept, e″ too high, e′ too high, diverged
    msgs, _ = _synthetic_run(tmp_path / "a.mcap", -2.0, e_full, e_part)
    colours = [(x.color.r, x.color.g, x.color.b, x.color.a)
               for x in msgs["/markers"][-1][2].entities[0].lines]
    assert [np.allclose(c, KEPT_COLOUR) for c in colours] == [True, False, False, False]
    assert msgs["/stats/region_0"][-1][2]["kept"] == 0.25
    # Unconstrained (e″ NaN): kept by e′ alone, and no e″ statistics.
    msgs, _ = _synthetic_run(tmp_path / "b.mcap", -2.0, e_full, np.full_like(e_full, np.nan))
    colours = [(x.color.r, x.color.g, x.color.b, x.color.a)
               for x in msgs["/markers"][-1][2].entities[0].lines]
    assert [np.allclose(c, KEPT_COLOUR) for c in colours] == [True, True, False, True]
    doc = msgs["/stats/region_0"][-1][2]
    assert doc["kept"] == 0.75 and "e_part_mean" not in doc and "e_part_min" not in doc
    # No threshold: grey markers and no kept share.
    msgs, _ = _synthetic_run(tmp_path / "c.mcap", None, e_full, e_part)
    lines = msgs["/markers"][-1][2].entities[0].lines
    assert all(np.allclose((x.color.r, x.color.g, x.color.b, x.color.a), NO_THRESHOLD_COLOUR)
               for x in lines)
    assert "kept" not in msgs["/stats/region_0"][-1][2]


def test_mesh_topic_only_with_a_mesh(runs, tmp_path):
    _, meta = _messages(runs["b"])
    assert meta["/object/mesh"][0].name == "foxglove.SceneUpdate"
    assert "/tf" in meta
    e = np.zeros((1, 2))
    msgs, meta = _synthetic_run(tmp_path / "cloud_only.mcap", 1.0, e, e, mesh=False)
    assert "/object/mesh" not in meta and "/tf" in meta and "/object/cloud" in meta
    msgs, meta = _synthetic_run(tmp_path / "with_mesh.mcap", 1.0, e, e)
    (_, _, update), = msgs["/object/mesh"]
    assert len(update.entities[0].triangles[0].points) == 3 * 4
