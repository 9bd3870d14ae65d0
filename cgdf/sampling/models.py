"""The checkpoints shipped in the repository's ``models/`` directory."""

from __future__ import annotations

from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
DEFAULT_MODEL = MODELS_DIR / "cgdf_small.pt"
"""The small CGDF model `cgdf demo` uses (see the README for how it was trained)."""
BASELINE_MODEL = MODELS_DIR / "se3diff_small.pt"
