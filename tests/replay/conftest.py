"""Two short real runs (and one longer) sampled with the tiny fitted model, without the
evaluator's re-seeding: 8 grasps a region, half of them copies, would leave few arm sets to show."""

from __future__ import annotations

import pytest

from tests.model.conftest import chair_only, fitted_chair, tiny_data  # noqa: F401


def _sample(fitted_chair, chair_only, out, seed, steps="6", where=("--regions", "2"),
            n_grasps="8"):
    from cgdf.cli import main

    assert main(["sample", str(chair_only / "grasps" / "chair_000000.h5"), "--model",
                 str(fitted_chair), "--out", str(out), *where, "--n-grasps", n_grasps,
                 "--steps", steps, "--fit-steps", "2", "--seed", str(seed), "--reseed", "none",
                 "--no-progress"]) == 0
    return out


@pytest.fixture(scope="session")
def runs(fitted_chair, chair_only, tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return {"a": _sample(fitted_chair, chair_only, root / "a.mcap", 1),
            "a_again": _sample(fitted_chair, chair_only, root / "a_again.mcap", 1),
            "b": _sample(fitted_chair, chair_only, root / "b.mcap", 2),
            "long": _sample(fitted_chair, chair_only, root / "long.mcap", 1, steps="10"),
            "free": _sample(fitted_chair, chair_only, root / "free.mcap", 1,
                            where=("--unconstrained",)),
            # Fewer grasps, three regions, the naive baseline: nothing matches run a one to one.
            "other": _sample(fitted_chair, chair_only, root / "other" / "a.mcap", 1,
                             where=("--regions", "3", "--guidance", "naive"), n_grasps="5")}
