"""Packed tensors: a small self-describing binary message for exact arrays in MCAP.

Layout: ``u32`` little-endian header length, a UTF-8 JSON header ``{"fields": [{"name", "dtype",
"shape", "offset", "nbytes"}], "attrs": {...}}``, then the arrays' raw little-endian bytes.
Reading gives back the arrays bit for bit.
"""

from __future__ import annotations

import json
import struct

import numpy as np

ENCODING = "cgdf.packed"
SCHEMA_NAME = "cgdf.PackedTensors"
SCHEMA_TEXT = __doc__.encode()


class PackedError(ValueError):
    """A message that is not a complete packed-tensor record."""


def pack(arrays: dict[str, np.ndarray], attrs: dict | None = None) -> bytes:
    fields, blobs, offset = [], [], 0
    for name, value in arrays.items():
        a = np.ascontiguousarray(value)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        blob = a.tobytes()
        fields.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape),
                       "offset": offset, "nbytes": len(blob)})
        blobs.append(blob)
        offset += len(blob)
    header = json.dumps({"fields": fields, "attrs": attrs or {}}).encode()
    return struct.pack("<I", len(header)) + header + b"".join(blobs)


def unpack(data: bytes) -> tuple[dict[str, np.ndarray], dict]:
    if len(data) < 4:
        raise PackedError("packed message shorter than its header length")
    (n,) = struct.unpack_from("<I", data)
    try:
        header = json.loads(data[4:4 + n])
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PackedError(f"packed message header is not JSON ({exc})") from exc
    body = memoryview(data)[4 + n:]
    arrays = {}
    for f in header["fields"]:
        end = f["offset"] + f["nbytes"]
        if end > len(body):
            raise PackedError(f"packed field {f['name']!r} runs past the message end")
        arrays[f["name"]] = np.frombuffer(body[f["offset"]:end], dtype=np.dtype(f["dtype"])
                                          ).reshape(f["shape"]).copy()
    return arrays, header.get("attrs", {})
