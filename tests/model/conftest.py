"""A two-object dataset (a procedural chair and stool), its region files, and tiny model configs
for the model and training tests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cgdf.data.labelling import LabelConfig
from cgdf.data.make import ObjectSpec, make_dataset
from cgdf.model import ModelConfig
from cgdf.model.vcgs import VcgsConfig

TINY = ModelConfig(n_query_points=8, vn_hidden=8, c_dim=6, n_blocks=2, knn=8,
                   plane_resolution=16, unet_depth=2, unet_width=8, mlp_hidden=32, mlp_layers=3,
                   energy_hidden=32, time_features=8)
"""Seconds per hundred steps on a CPU; big enough to fit one object."""

FAST = LabelConfig(target_pairs=120, points_per_cell=600, max_rounds=3)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory) -> Path:
    """Two objects, both in ``train``; ``val`` and ``test`` hold one each."""
    root = tmp_path_factory.mktemp("tiny_data")
    specs = [ObjectSpec("chair_000000", "chair", 11), ObjectSpec("stool_000001", "stool", 12)]
    make_dataset(root, specs, config=FAST, progress=False)
    names = [s.name for s in specs]
    (root / "split.json").write_text(json.dumps(
        {"train": names, "val": names[:1], "test": names[1:], "test_category": []}))
    return root


@pytest.fixture(scope="session")
def chair_only(tiny_data, tmp_path_factory) -> Path:
    """The chair of :func:`tiny_data` alone, as a dataset of its own."""
    root = tmp_path_factory.mktemp("chair_only")
    (root / "grasps").mkdir()
    (root / "grasps" / "chair_000000.h5").symlink_to(tiny_data / "grasps" / "chair_000000.h5")
    names = ["chair_000000"]
    (root / "split.json").write_text(json.dumps(
        {"train": names, "val": names, "test": names, "test_category": []}))
    return root


FIT_STEPS = 300


@pytest.fixture(scope="session")
def fitted_chair(chair_only, tmp_path_factory) -> Path:
    """``model.pt`` of :data:`TINY` fitted for a few hundred steps on the chair alone: enough to
    rank its grasps below random poses and to steer a sampler."""
    from dataclasses import replace

    from cgdf.train import TrainConfig, Trainer

    out = tmp_path_factory.mktemp("fitted_chair")
    config = TrainConfig(steps=FIT_STEPS, batch_objects=2, grasps_per_object=32,
                         cloud_points=256, sdf_points=128, lr=3e-3, warmup_steps=10,
                         val_every=10**6, checkpoint_every=10**6, seed=5)
    Trainer(chair_only, out, TINY, replace(config)).run(progress=False)
    return out / "model.pt"


VCGS_TINY = VcgsConfig(point_widths=(32, 64), latent_dim=4, hidden=64, layers=2)
"""A VCGS network of some 30 k parameters: tens of milliseconds per training step."""

REGIONS_FAST = dict(points=300, per_object=12, knn=30)
"""Region settings for the tests: a small cloud, few regions."""


@pytest.fixture(scope="session")
def tiny_regions(tiny_data, tmp_path_factory) -> Path:
    """Region files of :func:`tiny_data`'s two objects (kept apart from the shared dataset)."""
    from cgdf.train.region_data import RegionSettings, make_regions

    out = tmp_path_factory.mktemp("tiny_regions")
    make_regions(tiny_data, out, settings=RegionSettings(**REGIONS_FAST), progress=False)
    return out


@pytest.fixture(scope="session")
def chair_regions(chair_only, tmp_path_factory) -> Path:
    """The chair's regions on a 1000-point cloud (the sampler's size), 24 of them."""
    from cgdf.train.region_data import RegionSettings, make_regions

    out = tmp_path_factory.mktemp("chair_regions")
    make_regions(chair_only, out, settings=RegionSettings(per_object=24), progress=False)
    return out
