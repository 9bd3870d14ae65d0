"""Whether evaluator guidance fits grasps to the one cloud it steers by: on the validation
objects, plain and guided (λ 1, re-seeded after steps 49, 59, 69 and 89) part-guided runs of the
shipped model, and the evaluator's P(collision) of their final grasps, those the exact check
finds colliding and the others, read on the cloud the run steered by and on a fresh cloud of the
same mesh. Run by hand:

    OMP_NUM_THREADS=1 python tools/evaluator_on_fresh_clouds.py --data data/proc120 --seed 0

Prints one line per object and run, then the totals per run.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from cgdf.checkpoints import DEFAULT_EVALUATOR, DEFAULT_MODEL
from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import split_names
from cgdf.evaluator import load_evaluator
from cgdf.grasp import check_grasps
from cgdf.model.checkpoint import load_model
from cgdf.objects.surface import sample_surface
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import NEVER, Reseeding
from cgdf.sampling.sampler import SamplerConfig, sample

# Without the recall of strays, as the runs of docs/results.md were made.
RUNS = {"plain": {"reseed": NEVER},
        "guided": {"evaluator_weight": 1.0, "reseed": Reseeding(at=(49, 59, 69, 89), strays=())}}


def collision_probability(evaluator, cloud: np.ndarray, poses: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        emb = evaluator.embed(torch.as_tensor(cloud, dtype=torch.float32)[None],
                              torch.as_tensor(poses, dtype=torch.float32)[None])
        return torch.sigmoid(evaluator.grasp_logits(emb)[0, :, 0]).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--seed", type=int, default=0, help="object i uses seed + i")
    parser.add_argument("--n-grasps", type=int, default=100, help="grasps per region")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    args = parser.parse_args()
    model, meta = load_model(DEFAULT_MODEL)
    evaluator, _ = load_evaluator(args.evaluator)
    totals = {name: np.zeros(6) for name in RUNS}
    for i, name in enumerate(split_names(args.data, args.split)):
        f = read_grasp_file(f"{args.data}/grasps/{name}.h5")
        mesh = f.mesh.to_kin()
        rng = np.random.default_rng(args.seed + i)
        cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 1000, rng)
        regions = random_regions(cloud, 2, 100, rng)
        fresh, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 1000,
                                  np.random.default_rng(10_000 + args.seed + i))
        for run, fields in RUNS.items():
            config = SamplerConfig(n_grasps=args.n_grasps, seed=args.seed + i, **fields)
            poses = sample(model, cloud, regions, config, threshold=meta["energy_threshold"],
                           evaluator=evaluator).object_from_grasp.reshape(-1, 4, 4)
            hit = check_grasps(mesh, poses).collision
            steer, other = (collision_probability(evaluator, c, poses) for c in (cloud, fresh))
            totals[run] += [hit.sum(), steer[hit].sum(), other[hit].sum(),
                            (~hit).sum(), steer[~hit].sum(), other[~hit].sum()]
            print(f"{name} {run}: colliding {hit.mean():.3f}; P(collision) of the colliding "
                  f"{steer[hit].mean() if hit.any() else float('nan'):.2f} on the steering "
                  f"cloud, {other[hit].mean() if hit.any() else float('nan'):.2f} on a fresh "
                  f"one; of the others {steer[~hit].mean():.2f} / {other[~hit].mean():.2f}",
                  flush=True)
    for run, t in totals.items():
        print(f"{run}: colliding {t[0] / (t[0] + t[3]):.3f}; P(collision) of the colliding "
              f"{t[1] / t[0]:.2f} steering / {t[2] / t[0]:.2f} fresh; of the others "
              f"{t[4] / t[3]:.2f} / {t[5] / t[3]:.2f}")


if __name__ == "__main__":
    main()
