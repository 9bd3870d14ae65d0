"""Sampler settings side by side on the validation objects: part-guided sampling with the
shipped model (or ``--model``) under each named setting (any
:class:`~cgdf.sampling.sampler.SamplerConfig` fields, ``reseed`` and ``schedule`` as dicts;
``evaluator``, a checkpoint path, replaces ``--evaluator`` for that setting's guidance,
re-seeding and ranking; the sampler's defaults hold, the recall of strays among them:
``"reseed": {"strays": []}`` turns it off), and per object TG, the failure taxonomy's
class shares, the sampled pairs' friction-cone FC, the share of distinct grasp centers (rounded
to 1 cm) and the FC of the top 10 arm sets by each ranking (the eval table's pipeline rows).
Every setting sees the same clouds and regions. Run by hand:

    OMP_NUM_THREADS=1 python tools/sweep_sampler.py --data data/proc120 --seed 0 \\
        --settings '{"plain": {}, "guided": {"evaluator_weight": 1},
                     "reseeded": {"evaluator_weight": 1, "reseed": {"at": [49, 59, 69]}}}'

Prints one line per object and setting, then the means per setting.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cgdf.checkpoints import DEFAULT_EVALUATOR, DEFAULT_MODEL
from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import split_names
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.eval.table import TableConfig, pipeline_metrics
from cgdf.evaluator import load_evaluator
from cgdf.grasp import arm_set_force_closure, target_grasps
from cgdf.grasp.taxonomy import CLASSES, classify
from cgdf.model.checkpoint import load_model
from cgdf.objects.surface import sample_surface
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import Reseeding
from cgdf.sampling.sampler import SamplerConfig, sample


def one_run(model, evaluator, delta: float, path, setting: dict, seed: int, n: int) -> dict:
    f = read_grasp_file(path)
    mesh = f.mesh.to_kin()
    rng = np.random.default_rng(seed)
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 1000, rng)
    regions = random_regions(cloud, 2, 100, rng)
    fields = dict(setting)
    fields.pop("evaluator", None)
    if "reseed" in fields:
        fields["reseed"] = Reseeding(**fields["reseed"])
    if "schedule" in fields:
        fields["schedule"] = LangevinSchedule(**fields["schedule"])
    start = time.perf_counter()
    r = sample(model, cloud, regions, SamplerConfig(n_grasps=n, seed=seed, **fields),
               threshold=delta, evaluator=evaluator)
    seconds = time.perf_counter() - start
    poses = r.object_from_grasp
    tg = np.mean([target_grasps(poses[k], cloud[g]).mean() for k, g in enumerate(regions)])
    classes = np.concatenate([classify(mesh, poses[k], cloud[g]) for k, g in enumerate(regions)])
    fc = arm_set_force_closure(mesh, np.swapaxes(poses, 0, 1)).shares()["fc_cone"]
    distinct = np.mean([len(np.unique(np.round(p[:, :3, 3] / 0.01), axis=0)) / n for p in poses])
    pipe = pipeline_metrics(r, cloud, regions, mesh, "da2", evaluator, TableConfig())
    return {"tg": tg, "fc": fc, **{c: np.mean(classes == i) for i, c in enumerate(CLASSES)},
            "distinct": distinct, "seconds": seconds,
            **{k.removeprefix("pipeline_"): v["fc_cone"] for k, v in pipe.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--settings", required=True,
                        help='JSON: {"name": {SamplerConfig field: value, ...}, ...}')
    parser.add_argument("--seed", type=int, default=0, help="object i uses seed + i")
    parser.add_argument("--n-grasps", type=int, default=300, help="grasps per region")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    parser.add_argument("--model", default=str(DEFAULT_MODEL), help="energy model checkpoint")
    args = parser.parse_args()
    settings = json.loads(args.settings)
    model, meta = load_model(args.model)
    evaluators = {path: load_evaluator(path)[0] for path in
                  {s.get("evaluator", args.evaluator) for s in settings.values()}}
    rows: dict[str, list[dict]] = {}
    for i, name in enumerate(split_names(args.data, args.split)):
        for label, setting in settings.items():
            evaluator = evaluators[setting.get("evaluator", args.evaluator)]
            rec = one_run(model, evaluator, meta["energy_threshold"],
                          f"{args.data}/grasps/{name}.h5", setting, args.seed + i, args.n_grasps)
            rows.setdefault(label, []).append(rec)
            print(name, label, {k: round(float(v), 3) for k, v in rec.items()}, flush=True)
    for label, recs in rows.items():
        means = {k: round(float(np.mean([r[k] for r in recs])), 3) for k in recs[0]}
        print(f"{label}: {means}; worst object by the evaluator's ranking "
              f"{min(r['evaluator'] for r in recs)}")


if __name__ == "__main__":
    main()
