"""How good a trained model's own samples are, per held-out object: the share of sampled grasps
that are antipodal and collision-free against the exact mesh, the share of the dataset's good
grasps those successes reproduce (coverage: a sampler that collapses onto a few grasps scores
low), and the energy AUC of the dataset's good grasps against random poses. This is the check
``cgdf train`` models are judged by (part-guided sampling and the paper's metrics live in the
sampler and eval modules)."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import split_names
from cgdf.data.torch_dataset import good_single_grasps
from cgdf.diffusion.langevin import initial_grasps_around
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.eval.metrics import energy_auc
from cgdf.grasp import check_grasps, grasp_coverage
from cgdf.model import GraspEnergyModel, pose_to_center_rotation
from cgdf.model.noise import K_MIN
from cgdf.objects.surface import sample_surface
from cgdf.progress import ProgressBar
from cgdf.sampling.reseed import NEVER
from cgdf.sampling.sampler import SamplerConfig, sample


@dataclass
class ObjectQuality:
    name: str
    success: float
    """Share of sampled grasps antipodal and collision-free."""
    success_low_energy: float
    """The same among the lower-energy half of the samples."""
    colliding: float
    antipodal: float
    coverage: float
    """Share of the dataset's good grasps within 2 cm and 30° of a successful sample (it grows
    with the number of samples)."""
    auc: float
    """P(energy of a dataset grasp < energy of a random pose), both at the smallest noise."""


@dataclass
class ModelQuality:
    objects: list[ObjectQuality] = field(default_factory=list)

    def mean(self, key: str) -> float:
        return float(np.mean([getattr(o, key) for o in self.objects]))

    def summary(self) -> dict:
        keys = ("success", "success_low_energy", "colliding", "antipodal", "coverage", "auc")
        return {"objects": len(self.objects), **{k: self.mean(k) for k in keys}}

    def to_dict(self) -> dict:
        return {"summary": self.summary(), "objects": [asdict(o) for o in self.objects]}


def evaluate_object(model: GraspEnergyModel, path: str | os.PathLike, *, n_grasps: int = 300,
                    n_points: int = 1000, seed: int = 0,
                    schedule: LangevinSchedule = LangevinSchedule()) -> ObjectQuality:
    """Samples ``n_grasps`` unconstrained grasps on a 1000-point cloud of the object's surface and
    checks them against its mesh."""
    f = read_grasp_file(path)
    if f.mesh is None:
        raise ValueError(f"{path}: no mesh to check grasps against")
    rng = np.random.default_rng(seed)
    cloud_np, _ = sample_surface(f.mesh.vertices, f.mesh.faces, n_points, rng)
    cloud = torch.as_tensor(cloud_np, dtype=torch.float32).unsqueeze(0)
    # No recall of strays: single-arm quality measures the model's own samples, as before it.
    config = SamplerConfig(n_grasps=n_grasps, guidance="none", schedule=schedule, seed=seed,
                           reseed=NEVER)
    result = sample(model, cloud_np, None, config, threshold=float("inf"))
    mesh = f.mesh.to_kin()
    check = check_grasps(mesh, result.object_from_grasp[0], gripper=model.config.gripper)
    e = result.e_full[0]
    low = e <= np.median(e)
    good = good_single_grasps(f, 0.5)
    return ObjectQuality(
        name=f.mesh.name, success=float(check.success.mean()),
        success_low_energy=float(check.success[low].mean()),
        colliding=float(check.collision.mean()), antipodal=float(check.antipodal.mean()),
        coverage=grasp_coverage(good, result.object_from_grasp[0][check.success],
                                gripper=model.config.gripper),
        auc=_auc_against_random(model, cloud, good, n_grasps, seed))


def _auc_against_random(model: GraspEnergyModel, cloud: torch.Tensor, good: np.ndarray,
                        n: int, seed: int) -> float:
    g = torch.Generator().manual_seed(seed + 1)
    pick = torch.randperm(len(good), generator=g)[:n]
    good_t = torch.as_tensor(good[pick.numpy()], dtype=torch.float32).unsqueeze(0)
    c_rand, r_rand = initial_grasps_around(cloud, n, g, SamplerConfig.margin)
    with torch.no_grad():
        latent = model.encode(cloud)
        c_good, r_good = pose_to_center_rotation(good_t, model.grasp_center)
        centers = torch.cat([c_good, c_rand], dim=1)
        rotations = torch.cat([r_good, r_rand], dim=1)
        e = model.energy_at(latent, centers, rotations,
                            torch.full(centers.shape[:2], K_MIN))[0].numpy()
    return energy_auc(e[: len(pick)], e[len(pick):])


def evaluate_split(model: GraspEnergyModel, root: str | os.PathLike, split: str = "test", *,
                   n_grasps: int = 300, max_objects: int | None = None, seed: int = 0,
                   schedule: LangevinSchedule = LangevinSchedule(),
                   progress: bool = False) -> ModelQuality:
    """:func:`evaluate_object` over the objects of a dataset split."""
    names = split_names(root, split)[:max_objects]
    if not names:
        raise ValueError(f"{root}: split {split!r} has no objects")
    out = ModelQuality()
    with ProgressBar("model quality", len(names), enabled=progress) as bar:
        for i, name in enumerate(names):
            o = evaluate_object(model, Path(root) / "grasps" / f"{name}.h5", n_grasps=n_grasps,
                                seed=seed + i, schedule=schedule)
            out.objects.append(o)
            bar.update(advance=1, status=f"{name}: success {o.success:.1%}")
    return out
