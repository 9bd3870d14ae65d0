"""Negatives mined from the model's own samples.

Denoising alone leaves the small model's energy lowest at grasps that fail (tilted against the
surface normals, colliding, or closing on air): its samples reach lower energies than the dataset's
grasps even on training objects. Every few steps the trainer samples a handful of grasps on the
step's objects with a short Langevin schedule, checks them against the exact mesh, and keeps the
failures; the energy contrast then pushes those above the good grasps. The pool is the latest
round's failures per object, stored in the object's own frame so that any later augmentation
rotation can be applied. A share of each round's grasps can be sampled part-guided onto a random
region (a tenth of the cloud, as the paper's targets), so the pools also hold the failures of
constrained sampling; the round can start and anneal as ``cgdf sample`` does (region starts, the
falling noise) or as every shipped recipe mined (object starts, constant noise).
"""

from __future__ import annotations

import numpy as np
import torch

from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.torch_dataset import GraspDataset, GraspItem, rotation_lift
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.grasp import check_grasps
from cgdf.model import GraspEnergyModel
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import NEVER
from cgdf.sampling.sampler import SamplerConfig, sample
from cgdf.train.config import MiningConfig


class NegativeMiner:
    """Pools of failed samples per training object (index into ``dataset``)."""

    def __init__(self, dataset: GraspDataset, config: MiningConfig, seed: int,
                 gripper: str) -> None:
        self.dataset, self.config, self.seed, self.gripper = dataset, config, seed, gripper
        self.pools: dict[int, np.ndarray] = {}  # (F, 4, 4) failures, object frame
        self.colliding: dict[int, np.ndarray] = {}  # (F,) which of them collide
        self._meshes: dict = {}

    def mine(self, model: GraspEnergyModel, items: list[GraspItem], step: int) -> dict[str, float]:
        """Samples on each item's cloud and replaces its object's pool with the failures (a
        round without failures keeps the old pool); returns the shares of samples that
        succeeded (antipodal, collision-free) and that collided, as ``mined_success`` and
        ``mined_colliding``. Leaves the model in ``eval()`` mode."""
        success, colliding = [], []
        for item in items:
            index = item.index
            lift = rotation_lift(item.rotation.cpu())
            poses = lift.T @ self._sample(model, item.points.cpu().numpy(), step, index)
            check = check_grasps(self._mesh(index), poses, gripper=self.gripper)  # object frame
            ok = check.success
            success.append(ok.mean())
            colliding.append(check.collision.mean())
            if not ok.all():
                self.pools[index] = poses[~ok]
                self.colliding[index] = check.collision[~ok]
        return {"mined_success": float(np.mean(success)),
                "mined_colliding": float(np.mean(colliding))}

    def export(self, indices) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """The pools of those of ``indices`` that have one: ``{index: (failures, colliding)}``,
        for another process's :meth:`merge`."""
        return {i: (self.pools[i], self.colliding[i]) for i in indices if i in self.pools}

    def merge(self, pools: dict[int, tuple[np.ndarray, np.ndarray]]) -> None:
        """Takes :meth:`export`'s pools in place of this miner's own for those objects."""
        for index, (failures, colliding) in pools.items():
            self.pools[int(index)], self.colliding[int(index)] = failures, colliding

    def _sample(self, model: GraspEnergyModel, cloud: np.ndarray, step: int,
                index: int) -> np.ndarray:
        """One round's grasps ``(grasps, 4, 4)`` on ``cloud`` (item frame): the unconstrained
        ones first, then the part-guided ones."""
        s = self.config
        n_guided = round(s.guided_share * s.grasps)
        out = []
        if n_guided < s.grasps:
            unguided = self.round_config(step, index, s.grasps - n_guided, "none")
            out.append(sample(model, cloud, None, unguided, threshold=0.0).object_from_grasp[0])
        if n_guided:
            guided = self.round_config(step, index, n_guided, "part")
            rng = np.random.default_rng(guided.seed)
            region = random_regions(cloud, 1, max(1, len(cloud) // 10), rng)
            out.append(sample(model, cloud, region, guided, threshold=0.0).object_from_grasp[0])
        return np.concatenate(out)

    def round_config(self, step: int, index: int, n_grasps: int | None = None,
                     guidance: str = "none") -> SamplerConfig:
        """The sampler settings of one object's mining round (seeded by step, object and
        guidance, so the two parts of a round start from different grasps)."""
        s = self.config
        seed = self.seed * 1_000_003 + step * 4099 + index + (1 << 40 if guidance == "part" else 0)
        noise_end = s.noise_scale if s.noise == "constant" else LangevinSchedule().noise_end
        # Neither re-seeding (it needs an evaluator) nor the recall of strays: the pools keep
        # the raw sampler's failures.
        return SamplerConfig(n_grasps=n_grasps or s.grasps, guidance=guidance, start=s.start,
                             schedule=LangevinSchedule(steps=s.steps, fit_steps=s.fit_steps,
                                                       noise_start=s.noise_scale,
                                                       noise_end=noise_end),
                             seed=seed, reseed=NEVER)

    def fill(self, items: list[GraspItem], step: int) -> None:
        """Replaces the first ``per_object`` negatives of each item whose object has a pool by
        draws from it, turned into the item's frame."""
        for item in items:
            index = item.index
            pool = self.pools.get(index)
            if pool is None or item.negatives is None:
                continue
            rng = np.random.default_rng([self.seed, step, index])
            n = min(self.config.per_object, len(item.negatives))
            lift = rotation_lift(item.rotation.cpu())
            draws = lift @ pool[self._draw(index, n, rng)]
            negatives = item.negatives.clone()
            negatives[:n] = torch.as_tensor(draws, dtype=negatives.dtype)
            item.negatives = negatives

    def _draw(self, index: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """Indices into the object's pool: ``colliding_share`` of the ``n`` from its colliding
        failures (if any), the rest from all of it."""
        colliding = np.flatnonzero(self.colliding[index])
        n_colliding = round(self.config.colliding_share * n) if len(colliding) else 0
        rest = rng.integers(len(self.pools[index]), size=n - n_colliding)
        return np.concatenate([colliding[rng.integers(len(colliding), size=n_colliding)], rest])

    def state_dict(self) -> dict:
        def tensors(pools: dict) -> dict:
            return {str(i): torch.as_tensor(p) for i, p in sorted(pools.items())}
        return {"poses": tensors(self.pools), "colliding": tensors(self.colliding)}

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict`'s pools; an empty dict means no pools yet."""
        if state and set(state) != {"poses", "colliding"}:
            raise ValueError(f"mined pools: expected 'poses' and 'colliding', got {sorted(state)}")
        self.pools = {int(i): p.cpu().numpy() for i, p in state.get("poses", {}).items()}
        self.colliding = {int(i): p.cpu().numpy() for i, p in state.get("colliding", {}).items()}
        if self.pools.keys() != self.colliding.keys():
            raise ValueError("mined pools: the poses and collision flags name different objects")

    def _mesh(self, index: int):
        if index not in self._meshes:
            name = self.dataset.names[index]
            f = read_grasp_file(self.dataset.root / "grasps" / f"{name}.h5")
            if f.mesh is None:
                raise ValueError(f"{name}: no mesh to check mined grasps against")
            self._meshes[index] = f.mesh.to_kin()
        return self._meshes[index]

