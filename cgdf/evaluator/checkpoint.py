"""Evaluator checkpoints: weights, config and what trained them, in the project's checkpoint
container (atomic writes, a hash of the contents checked on every read)."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from cgdf.evaluator.network import EvaluatorConfig, GraspEvaluator
from cgdf.model.checkpoint import CheckpointError, read_checkpoint, write_payload

EVALUATOR_FORMAT = "cgdf-evaluator-1"


def save_evaluator(path: str | os.PathLike, evaluator: GraspEvaluator, *,
                   extra: dict | None = None) -> Path:
    """Writes the evaluator and ``extra`` (its lineage: labels, generator, settings, scores)."""
    return write_payload(path, {"format": EVALUATOR_FORMAT,
                                "evaluator_config": evaluator.config.to_dict(),
                                "model": evaluator.state_dict(), **(extra or {})})


def load_evaluator(path: str | os.PathLike,
                   device: str | torch.device = "cpu") -> tuple[GraspEvaluator, dict]:
    """The evaluator in ``eval()`` mode and the checkpoint's other entries.

    Raises:
        CheckpointError: missing, damaged, not an evaluator, or not matching its config.
    """
    payload = read_checkpoint(path, device, kind=EVALUATOR_FORMAT)
    try:
        evaluator = GraspEvaluator(EvaluatorConfig.from_dict(payload["evaluator_config"]))
        evaluator.load_state_dict(payload["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: does not match the evaluator it describes "
                              f"({exc})") from exc
    evaluator.to(device).eval()
    return evaluator, {k: v for k, v in payload.items() if k != "model"}
