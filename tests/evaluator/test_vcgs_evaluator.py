"""VCGS's own evaluator: labels made from the dataset's grasps on target regions (positives that
pass the exact checks, perturbations that fail them, random poses), trained with the region bit,
and ranking the dataset's grasps above their perturbations."""

from __future__ import annotations

import numpy as np
import pytest

from cgdf.cli import main
from cgdf.data.grasp_file import read_grasp_file
from cgdf.evaluator import load_evaluator
from cgdf.grasp import check_grasps, grasp_centers
from cgdf.objects.surface import sample_surface
from cgdf.train.evaluator import auc, label_scores, train_evaluator
from cgdf.train.evaluator_config import DatasetLabelSettings, EvaluatorTrainConfig
from cgdf.train.evaluator_data import (SOURCES, label_dataset_object, make_dataset_labels,
                                       read_labels, region_flags)
from tests.model.conftest import chair_regions  # noqa: F401

SMALL = DatasetLabelSettings(regions_per_object=6, positives=16, perturbations=2,
                             random_grasps=16, random_pairs=64)


def _chair(chair_only, chair_regions, seed: int = 0):  # noqa: F811
    return label_dataset_object(chair_only / "grasps" / "chair_000000.h5",
                                chair_regions / "chair_000000.h5", SMALL, seed)


def test_positives_pass_the_exact_checks_and_hard_negatives_fail_them(chair_only,
                                                                      chair_regions):  # noqa: F811
    labels = _chair(chair_only, chair_regions)
    f = read_grasp_file(chair_only / "grasps" / "chair_000000.h5")
    mesh = f.mesh.to_kin()
    check = check_grasps(mesh, labels.object_from_grasp)
    for name in ("collision", "contacts", "antipodal"):  # the labels are the checks' verdicts
        assert np.array_equal(getattr(labels, name), getattr(check, name)), name
    kind = {s: labels.source == SOURCES.index(s) for s in ("dataset", "hard_negative", "random")}
    assert all(k.sum() >= 20 for k in kind.values()), {s: int(k.sum()) for s, k in kind.items()}
    assert check.success[kind["dataset"]].all()
    assert not check.success[kind["hard_negative"]].any()
    # Both ways of failing: colliding and losing contact.
    assert check.collision[kind["hard_negative"]].any()
    assert (~check.contacts[kind["hard_negative"]]).any()
    # The positives are the dataset's own arms, each on the region it is labelled for.
    arms = f.transforms.reshape(-1, 4, 4)
    positives = labels.object_from_grasp[kind["dataset"]]
    gap = np.abs(positives[:, None] - arms[None]).reshape(len(positives), len(arms), -1)
    assert np.all(gap.max(axis=2).min(axis=1) < 1e-9)
    centers = grasp_centers(positives)
    for c, r in zip(centers, labels.region[kind["dataset"]]):
        region = labels.region_cloud[labels.region_points[r]]
        assert np.linalg.norm(region - c, axis=1).min() <= 0.03 + 1e-9
    assert len(labels.region_points) == 6 and labels.region.max() == 5
    assert labels.pairs.max() < len(labels.object_from_grasp) and labels.pair_closed.any()
    # A region carries over to another cloud of the mesh by the nearest stored points.
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 700, np.random.default_rng(1))
    flags = region_flags(labels, cloud)
    assert flags.shape == (6, 700) and flags.any(axis=1).all()
    for r in range(6):
        region = labels.region_cloud[labels.region_points[r]]
        inside = np.linalg.norm(cloud[flags[r], None] - region[None], axis=2).min(axis=1)
        assert np.median(inside) < 0.03


def test_labelling_resumes_refuses_other_settings_and_needs_region_files(
        chair_only, chair_regions, tmp_path, capsys):  # noqa: F811
    args = ["evaluator", "label", "--source", "dataset", "--data", str(chair_only), "--regions",
            str(chair_regions), "--out", str(tmp_path / "l"), "--regions-per-object", "3",
            "--positives", "8", "--no-progress"]
    assert main(args) == 0
    assert "--region-bit" in capsys.readouterr().out
    (path,) = (tmp_path / "l" / "labels").glob("*.h5")
    stamp = path.stat().st_mtime_ns
    assert main(args) == 0 and path.stat().st_mtime_ns == stamp  # resumed: nothing redone
    assert main([a if a != "8" else "9" for a in args]) == 2
    assert "made with other settings" in capsys.readouterr().err
    back = read_labels(path)
    assert back.has_regions and len(back.region_points) == 3
    assert back.attrs["source"] == "dataset" and back.attrs["positives"] > 0
    assert main(args + ["--model", "x.pt"]) == 2
    assert "--model: options of --source generator" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="no region file for chair_000000"):
        make_dataset_labels(chair_only, tmp_path / "m", regions=tmp_path / "nothing",
                            progress=False)


def test_after_a_short_fit_dataset_grasps_outscore_their_colliding_perturbations(
        chair_only, chair_regions, tmp_path, slab_labels):  # noqa: F811
    from cgdf.evaluator import EvaluatorConfig
    from cgdf.train.evaluator_data import write_labels

    for split, seeds in (("train", (0, 1)), ("val", (2,))):
        (tmp_path / split / "labels").mkdir(parents=True)
        for seed in seeds:
            write_labels(tmp_path / split / "labels" / f"chair_{seed}.h5",
                         _chair(chair_only, chair_regions, seed), "test")
    config = EvaluatorTrainConfig(steps=300, batch_objects=2, grasps_per_object=96,
                                  pairs_per_object=16, lr=3e-3, eval_every=150,
                                  cloud_points=500)
    path = train_evaluator(tmp_path / "train", tmp_path / "run", val=tmp_path / "val",
                           config=config, evaluator_config=EvaluatorConfig(region_bit=True),
                           progress=False)
    evaluator, meta = load_evaluator(path)
    assert evaluator.config.region_bit and meta["label_source"] == "dataset"
    held_out = _chair(chair_only, chair_regions, seed=7)
    f = read_grasp_file(chair_only / "grasps" / "chair_000000.h5")
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 1000, np.random.default_rng(3))
    scores, _ = label_scores(evaluator, held_out, cloud)
    positive = held_out.source == SOURCES.index("dataset")
    colliding = (held_out.source == SOURCES.index("hard_negative")) & held_out.collision
    both = positive | colliding
    assert colliding.sum() >= 20
    assert auc(scores[both], positive[both]) > 0.8
    assert np.median(scores[positive]) > np.median(scores[colliding])
    assert meta["history"][-1]["hard_negative_auc"] > 0.7  # its own validation agrees
    with pytest.raises(ValueError, match="hold no regions"):
        train_evaluator(slab_labels / "train", tmp_path / "x", config=config,
                        evaluator_config=EvaluatorConfig(region_bit=True), progress=False)
