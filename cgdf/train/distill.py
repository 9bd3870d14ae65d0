"""Distilling the energy model into a student that reads the shape at fewer query points.

Sampling spends nearly all its time in the per-point feature MLP, run at every query point of
every grasp in every context. A student keeps the teacher's encoder and feature MLP (copied and
frozen: both are the same function of a point, whichever point it is) and has a head over fewer
points on the gripper, so each grasp costs what its points cost. Only the head is trained:

- it starts from the teacher's head with each teacher point's column block added to the
  student point nearest it, so the student begins close to the teacher;
- it is fitted to the teacher's energy and tangent gradient (the score the sampler follows) at
  the poses the teacher's own part-guided sampler visits on the training objects: every
  ``record_every``-th step of its trajectories, read in the whole cloud's context and in the
  region's (part guidance reads both).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from cgdf.data.grasp_file import read_grasp_file
from cgdf.data.make import split_names
from cgdf.data.torch_dataset import GraspDataset
from cgdf.model import GraspEnergyModel
from cgdf.model.checkpoint import data_fingerprint, load_model, save_checkpoint
from cgdf.model.energy import ShapeLatent, pose_to_center_rotation
from cgdf.model.first_order import energy_and_gradient
from cgdf.model.noise import sigma
from cgdf.objects.surface import sample_surface
from cgdf.runlog.records import StepRecord
from cgdf.sampling.regions import random_regions
from cgdf.sampling.reseed import NEVER
from cgdf.sampling.sampler import SamplerConfig, sample
from cgdf.train.distill_config import DistillConfig
from cgdf.train.trainer import calibrate_threshold


def check_teacher(model: GraspEnergyModel) -> None:
    """Refuses a model whose head is not over per-point tri-plane features."""
    if model.config.arch != "cgdf":
        raise ValueError(f"distillation needs a cgdf model, got arch {model.config.arch!r}")


def student_from(teacher: GraspEnergyModel, query_points: int,
                 closing_points: int) -> GraspEnergyModel:
    """A model with ``teacher``'s encoder and feature MLP (copied) and a head over
    ``query_points`` gripper points and ``closing_points`` points between the jaws, whose first
    layer sums the teacher's column blocks onto the nearest student point."""
    check_teacher(teacher)
    config = replace(teacher.config, n_query_points=query_points,
                     n_closing_points=closing_points)
    student = GraspEnergyModel.from_config(config)
    student.encoder.load_state_dict(teacher.encoder.state_dict())
    student.mlp.load_state_dict(teacher.mlp.state_dict())
    head_t, head_s = teacher.head, student.head
    for i in (1, 3):  # the layer norm and the output layer are the same shape in both
        head_s[i].load_state_dict(head_t[i].state_dict())
    nearest = torch.cdist(teacher.query_offsets, student.query_offsets).argmin(dim=1)
    f = config.point_features
    w_t = head_t[0].weight.detach().view(-1, teacher.config.n_points, f)
    w_s = w_t.new_zeros(w_t.shape[0], config.n_points, f)
    w_s.index_add_(1, nearest, w_t)
    with torch.no_grad():
        head_s[0].weight.copy_(w_s.reshape(w_t.shape[0], -1))
        head_s[0].bias.copy_(head_t[0].bias)
    for p in list(student.encoder.parameters()) + list(student.mlp.parameters()):
        p.requires_grad_(False)
    return student


@dataclass
class TrajectoryPoses:
    """One object's recorded teacher run: poses ``(T, 4, 4)`` (object frame, m), their
    diffusion times ``(T,)`` and the region each steered toward ``(T,)``."""

    cloud: torch.Tensor  # (1, N, 3)
    regions: list[np.ndarray]
    poses: torch.Tensor
    k: torch.Tensor
    region: torch.Tensor


class _Recorder:
    """A step sink that keeps every ``every``-th step's poses."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.poses: list[np.ndarray] = []
        self.k: list[np.ndarray] = []
        self.region: list[np.ndarray] = []

    def start(self, info) -> None:
        pass

    def step(self, record: StepRecord) -> None:
        if record.step % self.every:
            return
        r, g = record.object_from_grasp.shape[:2]
        self.poses.append(record.object_from_grasp.reshape(r * g, 4, 4))
        self.k.append(np.full(r * g, record.k))
        self.region.append(np.repeat(np.arange(r), g))

    def finish(self, end) -> None:
        pass

    def close(self) -> None:
        pass


def record_trajectories(teacher: GraspEnergyModel, cloud: np.ndarray, regions: list[np.ndarray],
                        config: DistillConfig, seed: int) -> TrajectoryPoses:
    """Runs the teacher's part-guided sampler (its defaults but the recall of strays, as the
    shipped student was distilled) on ``regions`` of ``cloud`` and keeps every
    ``config.record_every``-th step."""
    recorder = _Recorder(config.record_every)
    sample(teacher, cloud, regions, SamplerConfig(n_grasps=config.trajectory_grasps, seed=seed,
                                                  reseed=NEVER),
           threshold=0.0, sink=recorder)
    return TrajectoryPoses(
        cloud=torch.as_tensor(cloud, dtype=torch.float32).unsqueeze(0), regions=regions,
        poses=torch.as_tensor(np.concatenate(recorder.poses), dtype=torch.float32),
        k=torch.as_tensor(np.concatenate(recorder.k), dtype=torch.float32),
        region=torch.as_tensor(np.concatenate(recorder.region)))


def _contexts(model: GraspEnergyModel, t: TrajectoryPoses) -> list[ShapeLatent]:
    """The whole cloud's latent, then each region's (one frame)."""
    full, parts = model.encode_with_regions(t.cloud, t.regions)
    return [full, *parts]


def _tangent(model: GraspEnergyModel, latent: ShapeLatent, centers: torch.Tensor,
             rotations: torch.Tensor, k: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``model``'s energy ``(G,)`` and tangent gradient ``(G, 6)`` at grasps ``(1, G)`` in the
    one context of ``latent``, by the sampler's own path."""
    e, _, g_c, g_w = energy_and_gradient(model, latent, centers, rotations, k, steer=0)
    return e[0], torch.cat([model.config.translation_unit * g_c, g_w], dim=-1)[0]


@dataclass
class HeadTargets:
    """What fitting the head needs at ``N`` poses, for the student's ``P`` points: its inputs
    ``features (N, P, F)``, their derivatives along each point's position ``jacobian
    (N, P, F, 3)``, the points' offsets from the grasp center ``arms (N, P, 3)`` (object frame),
    the diffusion times ``k (N,)``, and the teacher's energy ``(N,)`` and tangent gradient
    ``(N, 6)``."""

    features: torch.Tensor
    jacobian: torch.Tensor
    arms: torch.Tensor
    k: torch.Tensor
    energy: torch.Tensor
    gradient: torch.Tensor

    FIELDS = ("features", "jacobian", "arms", "k", "energy", "gradient")

    @staticmethod
    def cat(parts: list["HeadTargets"]) -> "HeadTargets":
        return HeadTargets(*(torch.cat([getattr(p, f) for p in parts]) for f in HeadTargets.FIELDS))

    def take(self, rows: torch.Tensor) -> "HeadTargets":
        return HeadTargets(*(getattr(self, f)[rows] for f in self.FIELDS))


def head_targets(teacher: GraspEnergyModel, student: GraspEnergyModel, latent: ShapeLatent,
                 poses: torch.Tensor, k: torch.Tensor) -> HeadTargets:
    """:class:`HeadTargets` at ``poses (N, 4, 4)``, times ``k (N,)``, in one context."""
    centers, rotations = pose_to_center_rotation(poses[None], teacher.grasp_center)
    energy, gradient = _tangent(teacher, latent, centers, rotations, k[None])
    arms = torch.einsum("nij,pj->npi", rotations[0], student.query_offsets)
    n, p = arms.shape[:2]
    points = (centers[0, :, None] + arms).reshape(1, n * p, 3).requires_grad_(True)
    with torch.enable_grad():
        features = student.point_features(latent, points, k[None], second_order=False)[0]
        columns = [torch.autograd.grad(features[:, j].sum(), points, retain_graph=True)[0][0]
                   for j in range(features.shape[-1])]
    jacobian = torch.stack(columns, dim=1).view(n, p, -1, 3)
    return HeadTargets(features.detach().view(n, p, -1), jacobian, arms, k, energy, gradient)


def head_energy_and_gradient(student: GraspEnergyModel, t: HeadTargets):
    """The student head's energy ``(N,)`` and tangent gradient ``(N, 6)`` from its inputs
    (differentiable in the head's weights): the chain rule through the frozen features, each
    point moving by ``unit · v_t + v_ω × arm``."""
    features = t.features.detach().requires_grad_(True)
    energy = student.head(features.flatten(1)).squeeze(-1)
    if student.config.energy_scaling == "sigma":
        energy = energy / sigma(t.k)
    (d_features,) = torch.autograd.grad(energy.sum(), features, create_graph=True)
    d_points = torch.einsum("npf,npfi->npi", d_features, t.jacobian)
    d_center = d_points.sum(1) * student.config.translation_unit
    d_omega = torch.linalg.cross(t.arms, d_points).sum(1)
    return energy, torch.cat([d_center, d_omega], dim=-1)


def pool_targets(teacher: GraspEnergyModel, student: GraspEnergyModel,
                 pools: list[TrajectoryPoses], max_poses: int, seed: int) -> HeadTargets:
    """:func:`head_targets` at up to ``max_poses`` of each pool's poses, in the whole cloud's
    context and in the region each steered toward."""
    rng = np.random.default_rng(seed)
    parts = []
    for t in pools:
        latents = _contexts(teacher, t)
        pick = torch.as_tensor(rng.permutation(len(t.poses))[:max_poses])
        parts.append(head_targets(teacher, student, latents[0], t.poses[pick], t.k[pick]))
        for r in range(len(t.regions)):
            rows = pick[t.region[pick] == r]
            if len(rows):
                parts.append(head_targets(teacher, student, latents[1 + r], t.poses[rows],
                                          t.k[rows]))
    return HeadTargets.cat(parts)


def match_errors(student: GraspEnergyModel, t: HeadTargets, e_scale: float,
                 g_scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean squared energy and gradient errors, divided by ``e_scale`` and ``g_scale``."""
    energy, gradient = head_energy_and_gradient(student, t)
    return ((energy - t.energy).square().mean() / e_scale,
            (gradient - t.gradient).square().sum(-1).mean() / g_scale)


def distill(teacher: GraspEnergyModel, pools: list[TrajectoryPoses], config: DistillConfig, *,
            log=print) -> tuple[GraspEnergyModel, list[dict]]:
    """Fits a :func:`student_from` head to the teacher at the pooled poses; returns the student
    and the history of its relative errors (every 100 steps)."""
    if not pools:
        raise ValueError("distill: no recorded trajectories")
    teacher.eval()
    student = student_from(teacher, config.query_points, config.closing_points)
    student.eval()
    targets = pool_targets(teacher, student, pools, config.poses_per_object, config.seed)
    e_scale = targets.energy.var().clamp_min(1e-8).item()
    g_scale = targets.gradient.square().sum(-1).mean().clamp_min(1e-8).item()
    params = [p for p in student.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=config.lr)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, config.steps)
    generator = torch.Generator().manual_seed(config.seed)
    history, running, start = [], [], time.perf_counter()
    for step in range(1, config.steps + 1):
        rows = torch.randint(len(targets.energy), (config.batch,), generator=generator)
        e, g = match_errors(student, targets.take(rows), e_scale, g_scale)
        optimizer.zero_grad()
        (e + config.gradient_weight * g).backward()
        optimizer.step()
        scheduler.step()
        running.append((e.item(), g.item()))
        if step % 100 == 0 or step == config.steps:
            e_mean, g_mean = np.mean(running, axis=0)
            history.append({"step": step, "energy": float(e_mean), "gradient": float(g_mean),
                            "seconds": time.perf_counter() - start})
            log(f"step {step}: energy error {e_mean:.4f}, gradient error {g_mean:.4f} "
                f"(relative)")
            running = []
    return student, history


def fidelity(teacher: GraspEnergyModel, student: GraspEnergyModel,
             pools: list[TrajectoryPoses], max_poses: int = 256, seed: int = 0) -> dict:
    """How closely ``student`` follows ``teacher`` at pooled poses (held-out objects' pools for
    a fair read), both read by the sampler's own path: squared energy and gradient errors
    relative to the teacher's spread, the energies' correlation and the gradients' mean cosine."""
    rng = np.random.default_rng(seed)
    rows = {"teacher": [], "student": []}
    for t in pools:
        pick = torch.as_tensor(rng.permutation(len(t.poses))[:max_poses])
        centers, rotations = pose_to_center_rotation(t.poses[pick][None], teacher.grasp_center)
        for z in _contexts(teacher, t):
            for name, model in (("teacher", teacher), ("student", student)):
                rows[name].append(_tangent(model, z, centers, rotations, t.k[pick][None]))
    e_t, g_t = (torch.cat(x) for x in zip(*rows["teacher"]))
    e_s, g_s = (torch.cat(x) for x in zip(*rows["student"]))
    return {"energy_error": ((e_s - e_t).square().mean() / e_t.var()).item(),
            "gradient_error": ((g_s - g_t).square().sum(-1).mean()
                               / g_t.square().sum(-1).mean()).item(),
            "energy_correlation": torch.corrcoef(torch.stack([e_t, e_s]))[0, 1].item(),
            "gradient_cosine": torch.nn.functional.cosine_similarity(g_s, g_t, -1).mean().item()}


def object_pools(teacher: GraspEnergyModel, data: str | os.PathLike, names: list[str],
                 config: DistillConfig, *, seed: int, label: str = "",
                 log=print) -> list[TrajectoryPoses]:
    """Recorded teacher runs on each of the objects ``names`` of ``data``: a fresh cloud of its
    mesh and random regions (object ``i`` seeded with ``seed + i``)."""
    pools, start = [], time.perf_counter()
    for i, name in enumerate(names):
        f = read_grasp_file(Path(data) / "grasps" / f"{name}.h5")
        if f.mesh is None:
            raise ValueError(f"{name}: no mesh to draw a cloud from")
        rng = np.random.default_rng(seed + i)
        cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, config.cloud_points, rng)
        regions = random_regions(cloud, config.regions, config.region_points, rng)
        pools.append(record_trajectories(teacher, cloud, regions, config, seed + i))
        log(f"{label} {i + 1}/{len(names)} {name}: {len(pools[-1].poses)} poses "
            f"({time.perf_counter() - start:.0f} s)")
    return pools


def run_distillation(teacher_path: str | os.PathLike, data: str | os.PathLike,
                     out: str | os.PathLike, config: DistillConfig, *, overwrite: bool = False,
                     log=print) -> dict:
    """Distils the checkpoint ``teacher_path`` on ``data``'s training objects into
    ``out/model.pt`` (the teacher's lineage kept under ``initialised_from``, δ recalibrated on
    the validation split, or on the training split when there is none); returns the student's
    fidelity on that split's objects."""
    out = Path(out)
    target = out / "model.pt"
    if target.exists() and not overwrite:
        raise ValueError(f"{target} exists: pass --overwrite to replace it, or choose another "
                         f"--out")
    teacher, meta = load_model(teacher_path)
    check_teacher(teacher)
    train_names = split_names(data, "train")
    if not train_names:
        raise ValueError(f"{data}: the train split has no objects to distil on")
    train = object_pools(teacher, data, train_names, config, seed=config.seed, label="train",
                         log=log)
    student, history = distill(teacher, train, config, log=log)
    val_split, val_names = "val", _names_or_none(data, "val")
    if not val_names:
        val_split, val_names = "train", train_names
    val = object_pools(teacher, data, val_names, config, seed=config.seed + 1_000_003,
                       label=val_split, log=log)
    quality = fidelity(teacher, student, val, seed=config.seed)
    threshold = calibrate_threshold(student, GraspDataset(data, val_split, augment=False))
    lineage = {"path": str(teacher_path), "step": int(meta.get("step", 0)),
               "data_fingerprint": meta.get("data_fingerprint"), "distilled": True}
    if meta.get("initialised_from") is not None:
        lineage["initialised_from"] = meta["initialised_from"]
    if target.exists() and not overwrite:  # appeared while this ran
        raise ValueError(f"{target} appeared during the distillation: not replaced; pass "
                         f"--overwrite or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(target, student, extra={
        "distill_config": config.to_dict(), "initialised_from": lineage,
        "data_fingerprint": data_fingerprint(data, train_names),
        "step": config.steps, "fit_history": history, "fidelity": {val_split: quality},
        "energy_threshold": threshold})
    return {"model": str(target), val_split: quality, "energy_threshold": threshold}


def _names_or_none(data, split: str) -> list[str]:
    try:
        return split_names(data, split)
    except ValueError:  # a dataset without that split
        return []
