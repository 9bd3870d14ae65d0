"""A minimal MCAP log of JSON records (training losses), zstd-chunked and indexed. Log time is
the training step, publish time the wall clock."""

from __future__ import annotations

import json
import time
from pathlib import Path


class JsonMcapLog:
    """``log(topic, step, record)`` appends one JSON message; ``close()`` writes the index.
    Chunks are small (8 KB, some 25 training steps) and reach the disk as soon as they close,
    so a killed run, or a reader of a running one, sees all but the last few steps."""

    def __init__(self, path: str | Path, metadata: dict | None = None) -> None:
        from mcap.writer import CompressionType, Writer

        self._file = open(path, "wb")
        self._writer = Writer(self._file, chunk_size=8 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="cgdf")
        self._schema = self._writer.register_schema(
            name="cgdf.Record", encoding="jsonschema", data=json.dumps({"type": "object"}).encode())
        self._channels: dict[str, int] = {}
        if metadata:
            self._writer.add_metadata("cgdf", {k: json.dumps(v) for k, v in metadata.items()})

    def log(self, topic: str, step: int, record: dict) -> None:
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=self._schema)
        now = time.time_ns()
        self._writer.add_message(self._channels[topic], log_time=int(step), publish_time=now,
                                 data=json.dumps({"step": int(step), **record}).encode())
        self._file.flush()  # a no-op until the writer closes a chunk

    def close(self) -> None:
        if self._file.closed:
            return
        self._writer.finish()
        self._file.close()


def read_json_log(path: str | Path, problems: list[str] | None = None) -> dict[str, list[dict]]:
    """Every record by topic, in file (= log) order. A log still being written, cut short by a
    killed run, or damaged keeps its readable records; what was wrong is appended to
    ``problems``."""
    from cgdf.runlog.mcap_log import read_messages

    problems = problems if problems is not None else []
    messages, _, damaged = read_messages(path, problems)
    problems += [d.describe() for d in damaged]
    out: dict[str, list[dict]] = {}
    for topic, data in messages:
        out.setdefault(topic, []).append(json.loads(data))
    return out
