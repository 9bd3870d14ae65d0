"""How well models' SDFs tell inside from outside near the surface: per object of a split, points
drawn at σ = 3 mm around the exact surface, each model reading the 1000-point cloud the eval table
draws for that object at ``--seed 0``. Run by hand:

    OMP_NUM_THREADS=1 python tools/sdf_near_surface.py --data data/proc120 --split val \\
        cgdf/checkpoints/cgdf_small.pt runs/ft64/model.pt

Prints, per object and model, ``sign/inside``: the share of points within 5 mm of the surface
whose predicted SDF has the true sign, and the share of points at least 1 mm inside the mesh that
the model puts inside (a thin wall the model cannot resolve scores near 0 on the second).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from cgdf.data.make import split_names
from cgdf.eval.table import TableConfig, table_object
from cgdf.model.checkpoint import load_model
from cgdf.objects.surface import sample_surface


def near_surface_signs(model, cloud: np.ndarray, points: np.ndarray,
                       true: np.ndarray) -> tuple[float, float]:
    """(sign agreement within 5 mm of the surface, share of points ≥ 1 mm inside read inside)."""
    with torch.no_grad():
        latent = model.encode(torch.as_tensor(cloud, dtype=torch.float32)[None])
        sdf = model.sdf(latent, torch.as_tensor(points[None], dtype=torch.float32),
                        second_order=False).reshape(-1).numpy()
    near, inside = np.abs(true) < 0.005, true < -0.001
    sign = float(np.mean(np.sign(sdf[near]) == np.sign(true[near])))
    return sign, float(np.mean(sdf[inside] < 0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="checkpoints (model.pt)")
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--points", type=int, default=20000, help="points per object")
    args = parser.parse_args()
    models = [load_model(p)[0] for p in args.models]
    config = TableConfig()
    totals = np.zeros((len(models), 2))
    names = split_names(args.data, args.split)
    for i, name in enumerate(names):
        # The cloud `cgdf eval table --seed 0` draws for the split's object i.
        f, mesh, cloud, _ = table_object(f"{args.data}/grasps/{name}.h5", config, i)
        rng = np.random.default_rng(100 + i)
        surface, _ = sample_surface(f.mesh.vertices, f.mesh.faces, args.points, rng)
        points = surface + rng.normal(size=surface.shape) * 0.003
        true = mesh.signed_distance(points)
        scores = [near_surface_signs(m, cloud, points, true) for m in models]
        totals += scores
        print(name.ljust(22), "  ".join(f"{a:.2f}/{b:.2f}" for a, b in scores), flush=True)
    print("mean".ljust(22), "  ".join(f"{a:.3f}/{b:.3f}" for a, b in totals / len(names)))


if __name__ == "__main__":
    main()
