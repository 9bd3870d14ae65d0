"""Conversion of user input to the contiguous float64 batches the extension takes.

The extension checks values and sizes against the limits in :mod:`cgdf.kin.limits`; this module
only turns what Python cannot convert (huge ints, NaN as a count) into ``ValueError``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def as_batch(value: Any, inner: tuple[int, ...], name: str) -> tuple[np.ndarray, bool]:
    """Returns ``value`` as a C-contiguous float64 array of shape ``(N, *inner)``.

    A single item of shape ``inner`` becomes a batch of one; the flag says so, so callers can
    squeeze the result. Torch tensors are accepted (moved to CPU, detached).

    Raises:
        ValueError: naming ``name``, when the shape is neither ``inner`` nor ``(N, *inner)`` or the
            values are not real numbers.
    """
    if hasattr(value, "detach") and hasattr(value, "cpu"):  # torch.Tensor, without importing torch
        value = value.detach().cpu().numpy()
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(
            f"{name}: expected an array of numbers, got {type(value).__name__}"
        ) from exc
    single = array.shape == inner
    if single:
        array = array[None]
    if array.ndim != len(inner) + 1 or array.shape[1:] != inner:
        expected = ", ".join(["N", *map(str, inner)])
        raise ValueError(f"{name}: expected shape ({expected}) or {inner}, got {array.shape}")
    return np.ascontiguousarray(array), single


def unbatch(array: np.ndarray, single: bool) -> np.ndarray:
    """Drops the batch axis added by :func:`as_batch` for a single item."""
    return array[0] if single else array


def as_int(value: Any, name: str) -> int:
    """``int(value)``, with a ``ValueError`` naming ``name`` for NaN or infinity (the extension
    refuses integers outside its limits, however large, with a ``ValueError`` too)."""
    try:
        return int(value)
    except (OverflowError, ValueError) as exc:
        raise ValueError(f"{name}: expected an integer, got {value!r}") from exc


def as_float(value: Any, name: str) -> float:
    """``float(value)``, with a ``ValueError`` naming ``name`` for an int too large for a float."""
    try:
        return float(value)
    except OverflowError as exc:
        raise ValueError(f"{name}: beyond the float range, got {value!r}") from exc
