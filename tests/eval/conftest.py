"""The model fixtures of the model tests, shared with the evaluation tests, and the short real
runs of the replay tests (with one more, naively guided)."""

from __future__ import annotations

import pytest

from tests.model.conftest import chair_only, fitted_chair, tiny_data  # noqa: F401
from tests.replay.conftest import _sample, runs  # noqa: F401


@pytest.fixture(scope="session")
def naive_run(fitted_chair, chair_only, tmp_path_factory):  # noqa: F811
    """Run ``a`` of :func:`runs` (seed 1, two regions) sampled with naive guidance and 6 grasps
    per region instead of 8 (so its metrics cannot equal run ``a``'s by chance)."""
    out = tmp_path_factory.mktemp("naive") / "naive.mcap"
    return _sample(fitted_chair, chair_only, out, 1,
                   where=("--regions", "2", "--guidance", "naive"), n_grasps="6")
