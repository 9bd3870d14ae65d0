"""Checkpoints: state dicts plus the full model config, the training data fingerprint and
(for resuming) optimiser, scheduler and step. Always loaded with ``weights_only=True``.

One format for every architecture: the model config's ``arch`` says which network the weights
belong to (checkpoints without one are energy models). :func:`load_model` loads the energy
models (``cgdf``, ``se3diff``) and refuses others by name; :func:`cgdf.model.vcgs.load_vcgs`
loads the VCGS sampler."""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from pathlib import Path

import torch

from cgdf.model.config import ARCHS, ModelConfig
from cgdf.model.energy import GraspEnergyModel

FORMAT = "cgdf-checkpoint-1"
KINDS = {FORMAT: "CGDF checkpoint", "cgdf-evaluator-1": "grasp evaluator checkpoint"}
"""What each checkpoint format holds, for error messages."""


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or not one of ours."""


def data_fingerprint(root: str | os.PathLike, names: list[str]) -> str:
    """A hash of the training objects' names and grasp arrays (independent of file times)."""
    import h5py

    h = hashlib.sha256()
    for name in sorted(names):
        h.update(name.encode())
        with h5py.File(Path(root) / "grasps" / f"{name}.h5", "r") as f:
            h.update(f["grasps/transforms"][()].tobytes())
    return h.hexdigest()[:16]


def model_hash(path: str | os.PathLike) -> str:
    """A short hash of a checkpoint file's bytes (run logs record which model made them)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


HASH_KEY = "content_sha256"
"""Where a checkpoint keeps the hash of its own contents (checked on every read; checkpoints
written before it existed have none and are read as they are)."""


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, *,
                    extra: dict | None = None) -> Path:
    """Writes ``model`` (any of our networks: a module with a ``config`` that has ``to_dict``)
    atomically (temporary file, then rename).

    Raises:
        CheckpointError: a weight or the energy threshold is not finite (nothing is written).
    """
    return write_payload(path, {"format": FORMAT, "model_config": model.config.to_dict(),
                                "model": model.state_dict(), **(extra or {})})


def write_payload(path: str | os.PathLike, payload: dict) -> Path:
    """Writes any of our checkpoints (weights under ``"model"``) atomically, with the hash of
    its contents.

    Raises:
        CheckpointError: a weight or the energy threshold is not finite (nothing is written).
    """
    path = Path(path)
    problem = non_finite(payload)
    if problem:
        raise CheckpointError(f"{path}: not written, {problem}")
    payload[HASH_KEY] = content_hash(payload)
    tmp = path.with_name(path.name + ".part")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def load_failure(exc: Exception, head: bytes) -> str:
    """One line on why ``torch.load(weights_only=True)`` failed on a file that starts with
    ``head``. torch's own messages run to paragraphs, and for a file that is not a checkpoint
    they advise loading it with ``weights_only=False``, which would run whatever code it holds."""
    text = str(exc)
    foreign = re.search(r"Unsupported global: GLOBAL (\S+)", text)
    if foreign:
        return f"it holds a Python object of type {foreign.group(1)}, which is not loaded"
    if not head.startswith(b"PK\x03\x04"):  # torch.save writes zip archives
        return "not a file torch.save wrote"
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    first = lines[0].split(". ")[0] if lines else type(exc).__name__
    return f"damaged: {first}"


def read_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu", *,
                    kind: str = FORMAT) -> dict:
    """The checkpoint's contents; ``kind`` is the format it must have (the energy model's by
    default; :mod:`cgdf.evaluator` has its own).

    Raises:
        CheckpointError: missing file, not a torch file, not of this kind, or damaged.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    with open(path, "rb") as fh:
        head = fh.read(4)
    if not head:
        raise CheckpointError(f"{path}: not a readable checkpoint (an empty file)")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for bad files
        raise CheckpointError(f"{path}: not a readable checkpoint "
                              f"({load_failure(exc, head)})") from exc
    if not isinstance(payload, dict) or payload.get("format") != kind:
        found = payload.get("format") if isinstance(payload, dict) else None
        raise CheckpointError(f"{path}: not a {KINDS.get(kind, kind)} (format {kind!r} "
                              f"expected, found {found!r})")
    stored = payload.get(HASH_KEY)
    if stored is not None and stored != content_hash(payload):
        raise CheckpointError(f"{path}: damaged (its contents do not match the hash stored "
                              f"beside them)")
    return payload


def content_hash(payload: dict) -> str:
    """SHA-256 of everything in a checkpoint but the stored hash: tensors by name, dtype, shape
    and bytes (wherever they sit: weights, optimiser state), other values as JSON."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in payload.items() if k != HASH_KEY})
    return h.hexdigest()


def _feed(h, obj) -> None:
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous().reshape(-1)
        h.update(f"T|{t.dtype}|{tuple(obj.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, dict):
        h.update(b"{")
        for key in sorted(obj, key=str):
            h.update(f"{key!s}:".encode())
            _feed(h, obj[key])
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(b"[")
        for item in obj:
            _feed(h, item)
        h.update(b"]")
    else:
        h.update(json.dumps(obj, default=repr).encode())


def checkpoint_arch(payload: dict) -> str:
    """The architecture a checkpoint's model config names (``cgdf`` where it names none)."""
    config = payload.get("model_config")
    return str(config.get("arch", "cgdf")) if isinstance(config, dict) else "cgdf"


def load_model(path: str | os.PathLike,
               device: str | torch.device = "cpu") -> tuple[GraspEnergyModel, dict]:
    """The energy model in ``eval()`` mode, and the checkpoint's other entries.

    Raises:
        CheckpointError: see :func:`read_checkpoint`; also a checkpoint of another architecture
            (a VCGS sampler: :func:`cgdf.model.vcgs.load_vcgs`), weights that do not fit their
            config, or non-finite weights.
    """
    payload = read_checkpoint(path, device)
    arch = checkpoint_arch(payload)
    if arch not in ARCHS:
        hint = "; load it with cgdf.model.vcgs.load_vcgs" if arch == "vcgs" else ""
        raise CheckpointError(f"{path}: a {arch!r} checkpoint, not a grasp energy model "
                              f"({', '.join(ARCHS)}){hint}")
    return load_weights(path, payload,
                        lambda d: GraspEnergyModel.from_config(ModelConfig.from_dict(d)), device)


def load_weights(path: str | os.PathLike, payload: dict, build, device) -> tuple:
    """``build(model_config)`` with the checkpoint's weights, on ``device``, in ``eval()`` mode,
    and the checkpoint's other entries.

    Raises:
        CheckpointError: the weights do not fit the config, or are not finite.
    """
    try:
        model = build(payload["model_config"]).to(device)
        model.load_state_dict(payload["model"])
    except (KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: does not match the model it describes ({exc})") from exc
    problem = non_finite(payload)
    if problem:
        raise CheckpointError(f"{path}: {problem} (a diverged training run)")
    model.eval()
    return model, {k: v for k, v in payload.items() if k != "model"}


def non_finite(payload: dict) -> str | None:
    """What in a checkpoint's weights or energy threshold is NaN or infinite, or ``None``."""
    bad = [name for name, t in payload["model"].items()
           if t.is_floating_point() and not torch.isfinite(t).all()]
    if bad:
        return (f"{len(bad)} of {len(payload['model'])} weight tensors are not finite "
                f"({', '.join(bad[:3])}{', ...' if len(bad) > 3 else ''})")
    threshold = payload.get("energy_threshold")
    if threshold is not None and not math.isfinite(float(threshold)):
        return f"the energy threshold is not finite ({threshold})"
    return None
