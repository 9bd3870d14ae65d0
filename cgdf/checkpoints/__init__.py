"""The checkpoints shipped with the package (package data, so an installed wheel has them too).
``docs/training.md`` gives the commands that trained them."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def shipped(name: str) -> Path:
    """The path of a shipped checkpoint file, e.g. ``shipped("cgdf_small.pt")``.

    Raises:
        FileNotFoundError: no such file was shipped.
    """
    path = Path(str(files(__name__) / name))
    if not path.is_file():
        known = sorted(p.name for p in Path(str(files(__name__))).glob("*.pt"))
        raise FileNotFoundError(f"no shipped checkpoint {name!r}; shipped: {known}")
    return path


DEFAULT_MODEL = shipped("cgdf_small.pt")
"""The small CGDF model: the default of ``cgdf sample`` and ``cgdf demo``."""
FAST_MODEL = shipped("cgdf_small_fast.pt")
"""The small CGDF model distilled to 13 query points per grasp (``cgdf distill``): about 1.4×
faster sampling for a few points of force closure."""
BASELINE_MODEL = shipped("se3diff_small.pt")
"""The small SE3Diff baseline (one global shape latent)."""
DEFAULT_EVALUATOR = shipped("evaluator_small.pt")
"""The small grasp evaluator, trained on the small CGDF model's own samples: the default of
``--rank evaluator``, ``--evaluator-guidance`` and ``cgdf eval table``'s pipeline row."""
VCGS_MODEL = shipped("vcgs_small.pt")
"""The small VCGS baseline (a constrained CVAE; ``cgdf sample --model`` it, ranked by the
evaluator)."""
VCGS_EVALUATOR = shipped("vcgs_evaluator_small.pt")
"""VCGS's own grasp evaluator, trained VCGS's way (the dataset's grasps on target regions, their
failing perturbations and random poses) with the region bit: what keeps and ranks a VCGS model's
draws by default in ``cgdf sample`` and ``cgdf eval table``."""
