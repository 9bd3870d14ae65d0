"""Training: denoising score matching + SDF, with an applied LR schedule, gradient clipping,
periodic validation, MCAP loss logs and checkpoints that resume exactly.

Every random choice of step ``s`` (which objects, their subsamples and rotation, the noise) is a
function of ``(seed, s)``, so a resumed run takes the same next step as one never stopped.
Data parallel under ``torchrun``: each rank takes its share of the step's objects (for the
losses and for mining) and the gradients are averaged with ``torch.distributed.all_reduce`` (gloo
on CPU, nccl on GPU); the mined pools are exchanged, so every rank holds all of them.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import replace
from pathlib import Path

import torch

from cgdf.data.torch_dataset import GraspBatch, GraspDataset, GraspItem, ItemConfig
from cgdf.diffusion.langevin import START_MARGIN, initial_grasps_around
from cgdf.diffusion.score import contrast_loss, denoising_loss, draw_noise, sdf_loss
from cgdf.model import (GraspEnergyModel, ModelConfig, center_rotation_to_pose,
                        pose_to_center_rotation)
from cgdf.model.checkpoint import data_fingerprint, load_model, read_checkpoint, save_checkpoint
from cgdf.model.noise import K_MIN
from cgdf.train.config import TrainConfig
from cgdf.train.loop import StepLoop
from cgdf.train.mining import NegativeMiner


class NonFiniteTraining(ValueError):
    """A training step whose loss or gradient is NaN or infinite (training diverged)."""

    @classmethod
    def at(cls, step: int, losses: dict, grad_norm, optimizer) -> "NonFiniteTraining":
        """The error for training step ``step``: its losses, gradient norm and learning rate."""
        return cls(f"training step {step}: the loss or its gradient is not finite ("
                   + ", ".join(f"{k} {v.item():.4g}" for k, v in losses.items())
                   + f", gradient norm {grad_norm.item():.4g}); nothing of this step is kept "
                   f"(lower --lr, now {optimizer.param_groups[0]['lr']:.3g})")


def item_config(config: TrainConfig) -> ItemConfig:
    """What each training item holds (cloud, SDF samples, grasps and negatives)."""
    return ItemConfig(n_points=config.cloud_points, n_sdf=config.sdf_points,
                      n_grasps=config.grasps_per_object,
                      n_negatives=config.negatives_per_object if config.negative_weight else 0)


def fill_random_negatives(items: list[GraspItem], n: int, generator: torch.Generator,
                          grasp_center: torch.Tensor,
                          margin: float = START_MARGIN) -> None:
    """Replaces the last ``n`` negatives of each item by random poses around its cloud, drawn
    like the sampler's starting poses."""
    for item in items:
        centers, rotations = initial_grasps_around(item.points.cpu().unsqueeze(0), n,
                                                   generator, margin)
        negatives = item.negatives.clone()
        poses = center_rotation_to_pose(centers, rotations, grasp_center.cpu())[0]
        negatives[len(negatives) - n:] = poses.to(negatives.dtype)
        item.negatives = negatives


def lr_factor(step: int, c: TrainConfig) -> float:
    """Linear warm-up, then cosine decay to ``min_lr_ratio``."""
    if step < c.warmup_steps:
        return (step + 1) / c.warmup_steps
    t = min(1.0, (step - c.warmup_steps) / max(1, c.steps - c.warmup_steps))
    return c.min_lr_ratio + (1 - c.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t))


def rank_device(device: torch.device, local_rank: int) -> torch.device:
    """The device of one ``torchrun`` process: a bare ``cuda`` means the process's own GPU
    (``cuda:LOCAL_RANK``), so N ranks on a node use its N GPUs; an explicit index or the CPU
    stays as given."""
    if device.type == "cuda" and device.index is None:
        return torch.device("cuda", local_rank)
    return device


class _Distributed:
    """Rank and world size under ``torchrun``; a single process otherwise. The collectives'
    scalars live on ``device`` (nccl reduces only GPU tensors)."""

    def __init__(self, device: torch.device) -> None:
        self.enabled = "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1
        self.device = device
        if self.enabled and not torch.distributed.is_initialized():
            backend = "nccl" if device.type == "cuda" else "gloo"
            if device.type == "cuda":
                torch.cuda.set_device(device)
            torch.distributed.init_process_group(backend)
        self.rank = torch.distributed.get_rank() if self.enabled else 0
        self.world = torch.distributed.get_world_size() if self.enabled else 1

    @property
    def part(self) -> slice:
        """This rank's share of a step's objects (for its losses and its mining)."""
        return slice(self.rank, None, self.world)

    def average_gradients(self, model: torch.nn.Module) -> None:
        if not self.enabled:
            return
        for p in model.parameters():
            if p.grad is not None:
                torch.distributed.all_reduce(p.grad)
                p.grad /= self.world

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """Means over ranks of per-rank scalars (the losses of each rank's share)."""
        if not self.enabled:
            return values
        t = torch.tensor(list(values.values()), dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(t)
        return dict(zip(values, (t / self.world).tolist()))

    def any(self, flag: bool) -> bool:
        """Whether ``flag`` holds on any rank (so that all ranks stop at the same step)."""
        if not self.enabled:
            return flag
        t = torch.tensor([float(flag)], device=self.device)
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
        return bool(t.item())

    def gather(self, obj) -> list:
        """Every rank's ``obj`` (any picklable value), in rank order."""
        if not self.enabled:
            return [obj]
        out = [None] * self.world
        torch.distributed.all_gather_object(out, obj)
        return out

    def broadcast(self, model: torch.nn.Module) -> None:
        if self.enabled:
            for t in model.state_dict().values():
                torch.distributed.broadcast(t, 0)


def _at_plane_resolution(config: ModelConfig, resolution: int, resume: bool) -> ModelConfig:
    """``config`` with ``resolution`` tri-plane cells per side. The tri-plane weights are
    convolutions over the planes and per-point layers, so a checkpoint's weights load at any
    resolution; a resumed run keeps the one it was started with."""
    if config.arch != "cgdf":
        raise ValueError(f"plane resolution: a {config.arch} model has no tri-planes")
    if resume and resolution != config.plane_resolution:
        raise ValueError(f"plane resolution: the run being resumed has "
                         f"{config.plane_resolution} cells per side, not {resolution}")
    return replace(config, plane_resolution=resolution)


def refuse_earlier_run(out: Path, files: tuple[str, ...] = ("model.pt", "last.pt",
                                                              "train.mcap")) -> None:
    """A new run into a directory that holds one (any of ``files``) would replace its
    checkpoints and log."""
    found = [n for n in files if (out / n).exists()]
    if found:
        raise ValueError(f"{out} holds a training run ({', '.join(found)}): pass --resume to "
                         f"continue it, --overwrite to replace it, or choose another --out")


class Trainer(StepLoop):
    """Owns the model, optimiser, schedule, data and logs of one run directory."""

    status_keys = ("score", "sdf", "val_score", "val_sdf")

    def __init__(self, data: str | os.PathLike, out: str | os.PathLike, model_config: ModelConfig,
                 config: TrainConfig, *, device: str = "cpu", resume: bool = False,
                 init: str | os.PathLike | None = None, rerun: str | None = None,
                 overwrite: bool = False, plane_resolution: int | None = None) -> None:
        self.out = Path(out)
        if not resume and not overwrite:
            refuse_earlier_run(self.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.device = rank_device(torch.device(device), int(os.environ.get("LOCAL_RANK", 0)))
        self.dist = _Distributed(self.device)
        self.data_root = Path(data)
        self.step = 0
        self.history: list[dict] = []
        self.threshold: float | None = None
        self.initialised_from: dict | None = None
        payload = None
        start = None  # weights to start from (``init``), when not resuming
        if init is not None and not resume:
            start, meta = load_model(init, self.device)  # validated against its own config
            model_config = start.config
            self.initialised_from = {"path": str(init), "step": int(meta.get("step", 0)),
                                     "data_fingerprint": meta.get("data_fingerprint")}
            if meta.get("initialised_from") is not None:  # keep the whole lineage
                self.initialised_from["initialised_from"] = meta["initialised_from"]
        if resume:
            payload = read_checkpoint(self.out / "last.pt", self.device)
            model_config = ModelConfig.from_dict(payload["model_config"])
            config = TrainConfig.from_dict({**payload["train_config"], "steps": config.steps,
                                            "max_minutes": config.max_minutes})
        if plane_resolution is not None:
            model_config = _at_plane_resolution(model_config, plane_resolution, resume)
        if config.batch_objects % self.dist.world:
            raise ValueError(f"batch_objects ({config.batch_objects}) must be a multiple of the "
                             f"number of processes ({self.dist.world})")
        self.config = config
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)  # the same initial weights for the same seed
            self.model = GraspEnergyModel.from_config(model_config).to(self.device)
        if start is not None:
            self.model.load_state_dict(start.state_dict())
        self.train_set = GraspDataset(data, "train", config=item_config(config), seed=config.seed)
        self.val_set = _maybe_dataset(data, "val", config)
        self.fingerprint = data_fingerprint(data, self.train_set.names)
        self.miner = None
        if config.mining.per_object:
            self.miner = NegativeMiner(self.train_set, config.mining, config.seed,
                                       model_config.gripper)
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr,
                                           weight_decay=config.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda s: lr_factor(s, self.config))
        if payload is not None:
            self._restore(payload)
        self.dist.broadcast(self.model)
        self.log = None
        if self.dist.rank == 0:
            from cgdf.runlog.json_log import JsonMcapLog

            name = f"train-{int(time.time())}.mcap" if resume else "train.mcap"
            self.log = JsonMcapLog(self.out / name, metadata={
                "model_config": model_config.to_dict(), "train_config": config.to_dict(),
                "data": str(self.data_root), "data_fingerprint": self.fingerprint,
                "resumed_at": self.step})
        self.rerun = _RerunLosses(rerun) if rerun and self.dist.rank == 0 else None

    # --- one step ---------------------------------------------------------------------

    def batch_indices(self, step: int) -> list[int]:
        """All objects of ``step`` (every rank computes the same list): epochs are seeded
        permutations of the training set."""
        n = len(self.train_set)
        b = self.config.batch_objects
        per_epoch = max(1, n // b)
        epoch, pos = divmod(step, per_epoch)
        g = torch.Generator().manual_seed(self.config.seed * 1_000_003 + epoch)
        perm = torch.randperm(n, generator=g).tolist()
        if n < b:
            perm = (perm * math.ceil(b / n))[:b]
        self.train_set.set_epoch(epoch)
        return perm[pos * b:(pos + 1) * b]

    def losses(self, items: list[GraspItem], generator: torch.Generator,
               share: bool = True) -> dict[str, torch.Tensor]:
        """Losses on this rank's share of ``items`` (the step's objects; all of them when
        ``share`` is false), with the noise of the whole step drawn first so the share does not
        change what each object sees."""
        k, z = draw_noise(len(items), self.config.grasps_per_object, generator, self.device,
                          self.config.noise_draw)
        if share:
            part = self.dist.part
            items, k, z = items[part], k[part], z[part]
        batch = GraspBatch.stack(items, self.device)
        latent = self.model.encode(batch.points)
        centers, rotations = pose_to_center_rotation(batch.grasps, self.model.grasp_center)
        out = {"score": denoising_loss(self.model, latent, centers, rotations, k, z,
                                       self.config.score_weighting),
               "sdf": sdf_loss(self.model, latent, batch.sdf_points, batch.sdf)}
        total = out["score"] + self.config.sdf_weight * out["sdf"]
        if batch.negatives is not None:
            out["negative"] = contrast_loss(self.model, latent, batch.grasps, batch.negatives)
            total = total + self.config.negative_weight * out["negative"]
        out["total"] = total
        return out

    def train_step(self) -> dict[str, float]:
        items = [self.train_set[i] for i in self.batch_indices(self.step)]
        mined = None
        if self.miner is not None:
            if self.step % self.config.mining.every == 0:
                mined = self._mine(items)
            self.miner.fill(items, self.step)
        if self.config.random_negatives:
            g = torch.Generator().manual_seed(self.config.seed * 104_729 + self.step)
            fill_random_negatives(items, self.config.random_negatives, g, self.model.grasp_center)
        self.model.train()
        g = torch.Generator(device=self.device).manual_seed(self.config.seed * 7919 + self.step)
        losses = self.losses(items, g)
        self.optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        self.dist.average_gradients(self.model)
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
        # Every rank must agree to stop, or the others would wait in the next all-reduce.
        if self.dist.any(not (torch.isfinite(losses["total"]) and torch.isfinite(grad_norm))):
            raise NonFiniteTraining.at(self.step, losses, grad_norm, self.optimizer)
        self.optimizer.step()
        self.scheduler.step()
        self.step += 1
        out = self.dist.mean({k: v.item() for k, v in losses.items()})
        out.update(grad_norm=grad_norm.item(), lr=self.optimizer.param_groups[0]["lr"])
        if mined is not None:
            out.update(mined)  # a running check of the model's samples
        return out

    def _mine(self, items: list[GraspItem]) -> dict[str, float]:
        """A mining round: each rank samples on its share of the step's objects (the share its
        losses take), then the new pools are exchanged, so every rank holds the same pools as a
        single process would; returns the round's shares of successes and collisions."""
        share = items[self.dist.part]
        shares = self.miner.mine(self.model, share, self.step)
        if self.dist.enabled:  # one process already holds every pool it mined
            mined = [item.index for item in share]
            for pools in self.dist.gather(self.miner.export(mined)):
                self.miner.merge(pools)
        return self.dist.mean(shares)

    def validate(self) -> dict[str, float]:
        """Mean losses on the validation objects with fixed noise (comparable across steps);
        every rank computes the same numbers."""
        if self.val_set is None:
            return {}
        self.model.eval()
        totals: dict[str, float] = {}
        n = min(len(self.val_set), self.config.val_batches * self.config.batch_objects)
        b = self.config.batch_objects
        count = 0
        for start in range(0, n, b):
            items = [self.val_set[i] for i in range(start, min(n, start + b))]
            g = torch.Generator(device=self.device).manual_seed(12345 + start)
            for k, v in self.losses(items, g, share=False).items():
                totals[k] = totals.get(k, 0.0) + v.item()
            count += 1
        return {f"val_{k}": v / count for k, v in totals.items()}

    # --- hooks of the step loop (StepLoop.run) ----------------------------------------

    def _finish(self) -> None:
        self.threshold = calibrate_threshold(self.model, self.val_set or self.train_set)

    def _agree(self, flag: bool) -> bool:
        return self.dist.any(flag)

    def _shows_progress(self) -> bool:
        return self.dist.rank == 0

    def close(self) -> None:
        """Finishes the loss logs (``run`` does this when training ends)."""
        if self.log is not None:
            self.log.close()
        if self.rerun is not None:
            self.rerun.close()

    def _log(self, topic: str, record: dict) -> None:
        if self.log is not None:
            self.log.log(topic, self.step, record)
        if self.rerun is not None:
            self.rerun.log(topic, self.step, record)

    def save(self) -> None:
        """``last.pt`` (everything to resume) and ``model.pt`` (weights, config, fingerprint)."""
        if self.dist.rank != 0:
            return
        meta = {"train_config": self.config.to_dict(), "data_fingerprint": self.fingerprint,
                "step": self.step, "val_history": self.history}
        if self.initialised_from is not None:
            meta["initialised_from"] = self.initialised_from
        if self.threshold is not None:
            meta["energy_threshold"] = self.threshold
        save_checkpoint(self.out / "model.pt", self.model, extra=meta)
        save_checkpoint(self.out / "last.pt", self.model, extra={
            **meta, "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            **({"mined": self.miner.state_dict()} if self.miner is not None else {})})
        (self.out / "history.json").write_text(json.dumps(self.history, indent=1))

    def _restore(self, payload: dict) -> None:
        if payload.get("data_fingerprint") != self.fingerprint:
            raise ValueError(f"{self.out}/last.pt was trained on other data "
                             f"(fingerprint {payload.get('data_fingerprint')} "
                             f"!= {self.fingerprint})")
        self.model.load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.scheduler.load_state_dict(payload["scheduler"])
        self.step = int(payload["step"])
        self.history = list(payload.get("val_history", []))
        self.initialised_from = payload.get("initialised_from")
        if self.miner is not None:
            self.miner.load_state_dict(payload.get("mined", {}))


def calibrate_threshold(model: GraspEnergyModel, dataset: GraspDataset, *, max_objects: int = 16,
                        quantile: float = 0.9) -> float:
    """The energy threshold δ for naive sampling and kept shares: the ``quantile`` of the
    energies (at ``k_min``) of the dataset's good grasps on up to ``max_objects`` objects, so that
    about nine in ten grasps like the training ones pass."""
    model.eval()
    energies = []
    device = next(model.parameters()).device
    with torch.no_grad():
        for i in range(min(len(dataset), max_objects)):
            item = dataset[i]
            latent = model.encode(item.points.unsqueeze(0).to(device))
            poses = item.grasps.unsqueeze(0).to(device)
            k = torch.full(poses.shape[:2], K_MIN, device=device)
            energies.append(model.energy(latent, poses, k).flatten().cpu())
    return float(torch.quantile(torch.cat(energies), quantile))


def _maybe_dataset(data, split: str, config: TrainConfig) -> GraspDataset | None:
    try:
        return GraspDataset(data, split, config=item_config(config), seed=config.seed + 1)
    except ValueError:
        return None  # an empty split


class _RerunLosses:
    """Loss curves to a rerun ``.rrd`` file on a ``train_step`` timeline."""

    def __init__(self, path: str) -> None:
        import rerun as rr

        self.rr = rr
        self.stream = rr.RecordingStream("cgdf_train")
        self.stream.save(path)

    def log(self, topic: str, step: int, record: dict) -> None:
        self.stream.set_time("train_step", sequence=step)
        for k, v in record.items():
            self.stream.log(f"{topic}/{k}", self.rr.Scalars(float(v)))

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()  # writes the file's footer
