"""VCGS training: the CVAE's loss (control-point reconstruction plus β times the KL divergence
to ``N(0, I)``), the trainer's LR schedule, gradient clipping, periodic validation, MCAP loss
logs and checkpoints (``model.pt``, ``last.pt``) that resume exactly.

A training sample is (object, region, one of the region's grasps), the region given to the
network as bits on its cloud, as VCGS trains on CONG's data. Every random choice of step ``s``
(objects, regions, grasps, rotations, the latent noise) is a function of ``(seed, s)``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from cgdf.model.checkpoint import (CheckpointError, checkpoint_arch, data_fingerprint,
                                   read_checkpoint, save_checkpoint)
from cgdf.model.vcgs import ARCH, VcgsConfig, VcgsModel
from cgdf.train.loop import StepLoop
from cgdf.train.trainer import NonFiniteTraining, refuse_earlier_run, lr_factor
from cgdf.train.vcgs_config import VcgsTrainConfig
from cgdf.train.vcgs_data import EmptySplit, RegionBatch, RegionDataset

FLIP = (-1.0, 1.0, -1.0)
"""The parallel-jaw gripper turned half a turn about its approach axis (y) is the same grasp:
``(x, y, z) -> (-x, y, -z)`` in the gripper frame."""


def control_points_at(poses: torch.Tensor, control_points: torch.Tensor) -> torch.Tensor:
    """Gripper-frame points ``(n, 3)`` placed by poses ``(…, 4, 4)``: ``(…, n, 3)``."""
    return (torch.einsum("...ij,nj->...ni", poses[..., :3, :3], control_points)
            + poses[..., None, :3, 3])


def control_point_error(predicted: torch.Tensor, target: torch.Tensor,
                        control_points: torch.Tensor) -> torch.Tensor:
    """Per grasp ``(…)``: the mean over control points of the L1 distance (m) between the
    predicted and the true pose's points, the smaller of the true pose and its half-turn twin
    (:data:`FLIP`)."""
    flip = control_points.new_tensor(FLIP)
    placed = control_points_at(predicted, control_points)
    errors = [(placed - control_points_at(target, points)).abs().sum(-1).mean(-1)
              for points in (control_points, control_points * flip)]
    return torch.minimum(*errors)


def kl_divergence(mean: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """``KL(N(mean, exp(log_var)) || N(0, I))`` per sample ``(…)``, summed over the latent."""
    return 0.5 * (mean.square() + log_var.exp() - 1 - log_var).sum(-1)


def vcgs_losses(model: VcgsModel, batch: RegionBatch, generator: torch.Generator,
                beta: float) -> dict[str, torch.Tensor]:
    """``reconstruction`` (mean control-point L1, m), ``kl`` (nats per grasp) and ``total``
    = reconstruction + β·kl, with ``z`` drawn from the posterior by ``generator``."""
    features, origin = model.encode_cloud(batch.points, batch.in_region)
    mean, log_var = model.posterior(features, origin, batch.grasps)
    noise = torch.randn(mean.shape, generator=generator, device=mean.device)
    predicted = model.decode(features, origin, mean + (0.5 * log_var).exp() * noise)
    reconstruction = control_point_error(predicted, batch.grasps, model.control_points).mean()
    kl = kl_divergence(mean, log_var).mean()
    return {"reconstruction": reconstruction, "kl": kl, "total": reconstruction + beta * kl}


class VcgsTrainer(StepLoop):
    """Owns the model, optimiser, schedule, data and logs of one VCGS run directory."""

    progress_label = "training vcgs"
    status_keys = ("reconstruction", "kl", "val_reconstruction", "val_kl")

    def __init__(self, data: str | os.PathLike, out: str | os.PathLike,
                 model_config: VcgsConfig, config: VcgsTrainConfig, *,
                 regions: str | os.PathLike | None = None, device: str = "cpu",
                 resume: bool = False, overwrite: bool = False) -> None:
        self.out = Path(out)
        if not resume and not overwrite:
            refuse_earlier_run(self.out)
        self.device = torch.device(device)
        self.step = 0
        self.history: list[dict] = []
        payload = None
        if resume:
            payload = _read_last(self.out, self.device)
            model_config = VcgsConfig.from_dict(payload["model_config"])
            config = VcgsTrainConfig.from_dict({**payload["train_config"], "steps": config.steps,
                                                "max_minutes": config.max_minutes})
        self.config = config
        self.train_set = RegionDataset(data, "train", regions=regions)
        self.val_set = _maybe_dataset(data, "val", regions)
        self.fingerprint = data_fingerprint(data, self.train_set.names)
        self.regions_fingerprint = self.train_set.fingerprint()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)  # the same initial weights for the same seed
            self.model = VcgsModel.from_config(model_config).to(self.device)
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr,
                                           weight_decay=config.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda s: lr_factor(s, self.config))
        if payload is not None:
            self._restore(payload)
        self.out.mkdir(parents=True, exist_ok=True)
        from cgdf.runlog.json_log import JsonMcapLog

        name = f"train-{int(time.time())}.mcap" if resume else "train.mcap"
        self.log = JsonMcapLog(self.out / name, metadata={
            "model_config": model_config.to_dict(), "train_config": config.to_dict(),
            "data": str(data), "data_fingerprint": self.fingerprint,
            "regions": str(self.train_set.regions_root), "regions_settings":
            self.train_set.settings, "regions_fingerprint": self.regions_fingerprint,
            "resumed_at": self.step})

    def batch(self, dataset: RegionDataset, rng: np.random.Generator,
              augment: bool) -> RegionBatch:
        c = self.config
        return dataset.batch(rng, objects=c.batch_objects, regions_per_object=c.regions_per_object,
                             grasps_per_region=c.grasps_per_region, cloud_points=c.cloud_points,
                             augment=augment).to(self.device)

    def train_step(self) -> dict[str, float]:
        rng = np.random.default_rng([self.config.seed, self.step])
        batch = self.batch(self.train_set, rng, self.config.augment)
        self.model.train()
        g = torch.Generator(device=self.device).manual_seed(self.config.seed * 7919 + self.step)
        losses = vcgs_losses(self.model, batch, g, self.config.beta)
        self.optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
        if not (torch.isfinite(losses["total"]) and torch.isfinite(grad_norm)):
            raise NonFiniteTraining.at(self.step, losses, grad_norm, self.optimizer)
        self.optimizer.step()
        self.scheduler.step()
        self.step += 1
        out = {k: v.item() for k, v in losses.items()}
        out.update(grad_norm=grad_norm.item(), lr=self.optimizer.param_groups[0]["lr"])
        return out

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Mean losses on ``val_batches`` fixed batches of the validation objects (no rotation,
        fixed latent noise: comparable across steps); ``{}`` without validation objects."""
        if self.val_set is None:
            return {}
        self.model.eval()
        totals: dict[str, float] = {}
        for i in range(self.config.val_batches):
            batch = self.batch(self.val_set, np.random.default_rng([12345, i]), augment=False)
            g = torch.Generator(device=self.device).manual_seed(12345 + i)
            for k, v in vcgs_losses(self.model, batch, g, self.config.beta).items():
                totals[k] = totals.get(k, 0.0) + v.item()
        return {f"val_{k}": v / self.config.val_batches for k, v in totals.items()}

    def close(self) -> None:
        """Finishes the loss log (``run`` does this when training ends)."""
        self.log.close()

    def _log(self, topic: str, record: dict) -> None:
        self.log.log(topic, self.step, record)

    def save(self) -> None:
        """``last.pt`` (everything to resume) and ``model.pt`` (weights, configs, data)."""
        meta = {"train_config": self.config.to_dict(), "data_fingerprint": self.fingerprint,
                "regions_fingerprint": self.regions_fingerprint,
                "regions_settings": self.train_set.settings, "step": self.step,
                "val_history": self.history}
        save_checkpoint(self.out / "model.pt", self.model, extra=meta)
        save_checkpoint(self.out / "last.pt", self.model, extra={
            **meta, "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict()})
        (self.out / "history.json").write_text(json.dumps(self.history, indent=1))

    def _restore(self, payload: dict) -> None:
        for key, ours in (("data_fingerprint", self.fingerprint),
                          ("regions_fingerprint", self.regions_fingerprint)):
            if payload.get(key) != ours:
                raise ValueError(f"{self.out}/last.pt was trained on other data ({key} "
                                 f"{payload.get(key)} != {ours})")
        self.model.load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.scheduler.load_state_dict(payload["scheduler"])
        self.step = int(payload["step"])
        self.history = list(payload.get("val_history", []))


def _read_last(out: Path, device: torch.device) -> dict:
    """``out/last.pt``, refused unless it is a VCGS run's."""
    payload = read_checkpoint(out / "last.pt", device)
    arch = checkpoint_arch(payload)
    if arch != ARCH:
        raise CheckpointError(f"{out}/last.pt is a {arch!r} run, not a VCGS one (resume it "
                              f"with --arch {arch})")
    return payload


def _maybe_dataset(data, split: str, regions) -> RegionDataset | None:
    try:
        return RegionDataset(data, split, regions=regions)
    except EmptySplit:
        return None
