"""Evaluator guidance on the validation objects: part-guided sampling with the shipped model at
several guidance weights λ, and per object TG, the failure taxonomy's "fine" share, the sampled
pairs' friction-cone FC and the FC of the top 10 arm sets by each ranking (the eval table's
pipeline rows). Run by hand:

    OMP_NUM_THREADS=1 python tools/sweep_evaluator_guidance.py --data data/proc120 \\
        --weights 0,1,3 --seed 0

Prints one line per object and weight, then the means per weight.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cgdf.checkpoints import DEFAULT_EVALUATOR, DEFAULT_MODEL
from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import split_names
from cgdf.eval.table import TableConfig, pipeline_metrics
from cgdf.evaluator import load_evaluator
from cgdf.grasp import arm_set_force_closure, target_grasps
from cgdf.grasp.taxonomy import CLASSES, classify
from cgdf.model.checkpoint import load_model
from cgdf.objects.surface import sample_surface
from cgdf.sampling.regions import random_regions
from cgdf.sampling.sampler import SamplerConfig, sample


def one_run(model, evaluator, delta: float, path, weight: float, seed: int) -> dict:
    f = read_grasp_file(path)
    mesh = f.mesh.to_kin()
    rng = np.random.default_rng(seed)
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 1000, rng)
    regions = random_regions(cloud, 2, 100, rng)
    start = time.perf_counter()
    config = SamplerConfig(n_grasps=100, seed=seed, evaluator_weight=weight)
    r = sample(model, cloud, regions, config, threshold=delta, evaluator=evaluator)
    seconds = time.perf_counter() - start
    poses = r.object_from_grasp
    tg = np.mean([target_grasps(poses[k], cloud[g]).mean() for k, g in enumerate(regions)])
    fine = np.mean([(classify(mesh, poses[k], cloud[g]) == CLASSES.index("fine")).mean()
                    for k, g in enumerate(regions)])
    fc = arm_set_force_closure(mesh, np.swapaxes(poses, 0, 1)).shares()["fc_cone"]
    pipe = pipeline_metrics(r, cloud, regions, mesh, "da2", evaluator, TableConfig())
    return {"tg": tg, "fine": fine, "fc": fc, "seconds": seconds,
            **{k.removeprefix("pipeline_"): v["fc_cone"] for k, v in pipe.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--weights", default="0,1,3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    args = parser.parse_args()
    model, meta = load_model(DEFAULT_MODEL)
    evaluator, _ = load_evaluator(args.evaluator)
    rows: dict[float, list[dict]] = {}
    for i, name in enumerate(split_names(args.data, args.split)):
        for w in (float(x) for x in args.weights.split(",")):
            rec = one_run(model, evaluator, meta["energy_threshold"],
                          f"{args.data}/grasps/{name}.h5", w, args.seed + i)
            rows.setdefault(w, []).append(rec)
            print(name, w, {k: round(float(v), 3) for k, v in rec.items()}, flush=True)
    for w, recs in rows.items():
        means = {k: round(float(np.mean([r[k] for r in recs])), 3) for k in recs[0]}
        print(f"λ {w}: {means}; worst object by the evaluator's ranking "
              f"{min(r['evaluator'] for r in recs)}")


if __name__ == "__main__":
    main()
