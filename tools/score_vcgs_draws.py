"""How well grasp evaluators keep the VCGS sampler's draws. On each object of a split: the eval
table's cloud and two random regions (seeded as `cgdf eval table` seeds object i), 400 draws
per region, each checked on the exact mesh and for TG (centre within 6 cm of its region). Per
evaluator: the AUC of its score for success (collision-free and antipodal) and for a
collision-free grasp with both jaws in contact, over all draws; and the shares of the 100 per
region it keeps (what `run_vcgs` keeps) that succeed, are collision-free, touch with both jaws
and are on target, against those of all draws. Run by hand:

    OMP_NUM_THREADS=1 python tools/score_vcgs_draws.py --data data/proc120 --split val \\
        --evaluators cgdf/checkpoints/evaluator_small.pt cgdf/checkpoints/vcgs_evaluator_small.pt

Prints one line per object and evaluator, then the means over objects.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cgdf.checkpoints import DEFAULT_EVALUATOR, VCGS_EVALUATOR, VCGS_MODEL
from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import split_names
from cgdf.evaluator import load_evaluator, regions_log_success
from cgdf.grasp import check_grasps, target_grasps
from cgdf.model.vcgs import load_vcgs, sample_vcgs
from cgdf.objects.surface import sample_surface
from cgdf.sampling.regions import random_regions
from cgdf.train.evaluator import auc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--max-objects", type=int, default=None)
    parser.add_argument("--model", default=str(VCGS_MODEL))
    parser.add_argument("--evaluators", nargs="+",
                        default=[str(DEFAULT_EVALUATOR), str(VCGS_EVALUATOR)])
    parser.add_argument("--keep", type=int, default=100, help="grasps kept per region")
    parser.add_argument("--draws", type=int, default=4, help="draws per kept grasp")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model, _ = load_vcgs(args.model)
    judges = {Path(p).stem: load_evaluator(p)[0] for p in args.evaluators}
    rows: dict[str, list] = {name: [] for name in judges}
    for i, name in enumerate(split_names(args.data, args.split)[:args.max_objects]):
        f = read_grasp_file(Path(args.data) / "grasps" / f"{name}.h5")
        rng = np.random.default_rng(args.seed + i)
        cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 1000, rng)
        regions = random_regions(cloud, 2, 100, rng)
        poses = np.stack([sample_vcgs(model, cloud, r, args.draws * args.keep,
                                      seed=args.seed + i + k) for k, r in enumerate(regions)])
        check = check_grasps(f.mesh.to_kin(), poses.reshape(-1, 4, 4))
        shape = poses.shape[:2]
        labels = {"success": check.success.reshape(shape),
                  "free": ~check.collision.reshape(shape),
                  "touching": (check.contacts & ~check.collision).reshape(shape),
                  "tg": np.stack([target_grasps(poses[k], cloud[r])
                                  for k, r in enumerate(regions)])}
        for label, judge in judges.items():
            score = regions_log_success(judge, cloud, poses, regions)
            kept = np.argsort(-score, axis=1, kind="stable")[:, :args.keep]
            row = {"auc success": auc(score.ravel(), labels["success"].ravel()),
                   "auc touching": auc(score.ravel(), labels["touching"].ravel())}
            for what, value in labels.items():
                row[f"{what} kept"] = np.take_along_axis(value, kept, 1).mean()
                row[f"{what} all"] = value.mean()
            rows[label].append(row)
            print(f"{name:<16} {label:<22} {_line(row)}")
    for label, values in rows.items():
        mean = {k: np.mean([v[k] for v in values if v[k] is not None] or [np.nan])
                for k in values[0]}
        print(f"mean {label:<22} {_line(mean)}")


def _line(row: dict) -> str:
    aucs = "  ".join(f"{k} {'  –  ' if row[k] is None else f'{row[k]:.3f}'}"
                     for k in ("auc success", "auc touching"))
    shares = "  ".join(f"{what} {100 * row[f'{what} kept']:5.1f} % (all "
                       f"{100 * row[f'{what} all']:5.1f} %)"
                       for what in ("success", "free", "touching", "tg"))
    return f"{aucs}  kept: {shares}"


if __name__ == "__main__":
    main()
