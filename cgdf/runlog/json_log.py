"""A minimal MCAP log of JSON records (training losses), zstd-chunked and indexed. Log time is
the training step, publish time the wall clock."""

from __future__ import annotations

import json
import time
from pathlib import Path


class JsonMcapLog:
    """``log(topic, step, record)`` appends one JSON message; ``close()`` writes the index.
    Chunks are small so a killed run keeps almost everything it logged."""

    def __init__(self, path: str | Path, metadata: dict | None = None) -> None:
        from mcap.writer import CompressionType, Writer

        self._file = open(path, "wb")
        self._writer = Writer(self._file, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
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

    def close(self) -> None:
        if self._file.closed:
            return
        self._writer.finish()
        self._file.close()


def read_json_log(path: str | Path) -> dict[str, list[dict]]:
    """Every record by topic, in log order."""
    from mcap.reader import make_reader

    out: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out
