"""Training the grasp evaluator on labelled grasps (:mod:`cgdf.train.evaluator_data`).

Each step takes a few objects; each object gets a fresh surface cloud of its mesh and a random
rotation of everything (the labels hold for any cloud of the mesh, in any frame), a random draw of
its labelled grasps and pairs, and the loss is binary cross-entropy on the three grasp logits
(collision, contacts, antipodal) plus, weighted, on the pairs' force-closure logit. An evaluator
with ``region_bit`` (VCGS's) reads each grasp with the flags of the region it was labelled for,
carried over to the fresh cloud (:func:`cgdf.train.evaluator_data.region_flags`); it needs labels
with regions (``cgdf evaluator label --source dataset``).

Validation (held-out label files, one fixed cloud each) reports the success AUC over all grasps,
the pairs' AUC, and what ranking needs: for the generator's labels the success rate of each
object's ten best-scored final samples against the rate of all of them, for the dataset's the
AUC of its grasps against their failing perturbations.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch.nn.functional import binary_cross_entropy_with_logits as bce
from torch.nn.functional import logsigmoid

from cgdf import kin
from cgdf.evaluator import EvaluatorConfig, GraspEvaluator, load_evaluator, save_evaluator
from cgdf.evaluator.network import success_log_prob
from cgdf.grasp import random_rotations
from cgdf.model.checkpoint import CheckpointError, model_hash
from cgdf.objects.surface import sample_surface
from cgdf.outputs import write_json
from cgdf.train.adversarial import climb, exact_labels
from cgdf.train.evaluator_config import EvaluatorTrainConfig
from cgdf.train.evaluator_data import SOURCES, ObjectLabels, read_labels, region_flags
from cgdf.train.loop import StepLoop
from cgdf.train.trainer import NonFiniteTraining, refuse_earlier_run


def read_label_dir(root: str | Path) -> list[ObjectLabels]:
    """Every object's labels under ``root/labels`` (as written by ``cgdf evaluator label``).

    Raises:
        ValueError: no labels there.
    """
    files = sorted((Path(root) / "labels").glob("*.h5"))
    if not files:
        raise ValueError(f"{root}: no label files under labels/ (run `cgdf evaluator label`)")
    return [read_labels(f) for f in files]


def _grasp_flags(o: ObjectLabels, cloud: np.ndarray, grasps: np.ndarray) -> np.ndarray:
    """``(len(grasps), N)``: each grasp's region flags on ``cloud (N, 3)`` (none for -1)."""
    flags = region_flags(o, cloud)
    region = o.region[grasps]
    return np.where(region[:, None] >= 0, flags[region.clip(0)], False)


def _object_batch(objects: list[ObjectLabels], config: EvaluatorTrainConfig,
                  rng: np.random.Generator, region_bit: bool = False):
    """Clouds ``(B, N, 3)`` (N drawn, see ``cloud_spread``), grasps ``(B, G + 2P, 4, 4)`` (the
    drawn grasps, then the drawn pairs' arms), grasp labels ``(B, G, 3)``, pair labels
    ``(B, P)``, all rotated at random, and with ``region_bit`` each grasp's region flags
    ``(B, G + 2P, N)`` (else ``None``)."""
    clouds, poses, labels, pair_labels, flags = [], [], [], [], []
    turn = random_rotations(len(objects), rng)
    spread = np.log(config.cloud_spread)
    n_points = int(round(config.cloud_points * np.exp(rng.uniform(-spread, spread))))
    for o, r in zip(objects, turn):
        cloud, _ = sample_surface(o.vertices, o.faces, n_points, rng)
        g = rng.integers(0, len(o.object_from_grasp), config.grasps_per_object)
        p = rng.integers(0, len(o.pairs), config.pairs_per_object) if len(o.pairs) else \
            np.zeros(0, int)
        chosen = np.concatenate([g, o.pairs[p].reshape(-1)])
        if region_bit:
            flags.append(_grasp_flags(o, cloud, chosen))
        lift = np.eye(4)
        lift[:3, :3] = r
        clouds.append(cloud @ r.T)
        poses.append(lift @ o.object_from_grasp[chosen])
        labels.append(np.stack([o.collision[g], o.contacts[g], o.antipodal[g]], axis=1))
        pair_labels.append(o.pair_closed[p])
    as_t = lambda xs: torch.as_tensor(np.stack(xs), dtype=torch.float32)  # noqa: E731
    regions = torch.as_tensor(np.stack(flags)) if region_bit else None
    return as_t(clouds), as_t(poses), as_t(labels), as_t(pair_labels), regions, turn


def _with_adversarial(evaluator: GraspEvaluator, batch: tuple, meshes: list[kin.Mesh],
                      config: EvaluatorTrainConfig) -> tuple:
    """The batch with ``config.adversarial_grasps`` of each object's drawn grasps climbed on its
    cloud and labelled where they end, added after the drawn grasps."""
    clouds, poses, labels, pair_labels, regions, turns = batch
    a, g = config.adversarial_grasps, labels.shape[1]
    evaluator.eval()
    climbed = climb(evaluator, clouds, poses[:, :a], config.adversarial_steps,
                    config.adversarial_step)
    found = exact_labels(meshes, turns, climbed, evaluator.config.gripper)
    poses = torch.cat([poses[:, :g], climbed, poses[:, g:]], dim=1)
    return clouds, poses, torch.cat([labels, found], dim=1), pair_labels, regions, turns


def loss_of(evaluator: GraspEvaluator, clouds, poses, labels, pair_labels, regions,
            set_weight: float) -> tuple[torch.Tensor, dict]:
    """The training loss of one batch and its parts (``regions``: per-grasp region flags, for
    an evaluator that reads them)."""
    g = labels.shape[1]
    emb = evaluator.embed(clouds, poses, regions)
    grasp_loss = bce(evaluator.grasp_logits(emb[:, :g]), labels)
    out = {"grasp_loss": float(grasp_loss.detach())}
    loss = grasp_loss
    if pair_labels.shape[1]:
        b, p = pair_labels.shape
        pair_emb = emb[:, g:].reshape(b, p, 2, -1)
        pair_poses = poses[:, g:].reshape(b, p, 2, 4, 4)
        set_loss = bce(evaluator.set_logit(pair_emb, pair_poses, clouds), pair_labels)
        loss = loss + set_weight * set_loss
        out["set_loss"] = float(set_loss.detach())
    return loss, out


def auc(scores: np.ndarray, positive: np.ndarray) -> float | None:
    """Area under the ROC curve (the chance a positive outscores a negative; ties half)."""
    positive = np.asarray(positive, bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(scores, kind="stable")
    ranks = np.empty(len(scores))
    sorted_scores = np.asarray(scores)[order]
    # Average ranks over ties.
    _, first, counts = np.unique(sorted_scores, return_index=True, return_counts=True)
    mean_rank = first + (counts + 1) / 2
    ranks[order] = np.repeat(mean_rank, counts)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def label_scores(evaluator: GraspEvaluator, o: ObjectLabels, cloud: np.ndarray, *,
                 batch: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """log P(success) of every labelled grasp ``(M,)`` and pair ``(P,)`` of ``o`` on
    ``cloud (N, 3)``, each grasp read with its own region's flags when the evaluator reads
    them."""
    c = torch.as_tensor(np.asarray(cloud, dtype=np.float32))[None]
    poses = torch.as_tensor(o.object_from_grasp, dtype=torch.float32)
    flags = region_flags(o, cloud) if evaluator.config.region_bit else None
    emb = []
    with torch.no_grad():
        normals = evaluator.normals_of(c)
        for start in range(0, len(poses), batch):
            ids = np.arange(start, min(start + batch, len(poses)))
            f = None
            if flags is not None:
                region = o.region[ids]
                f = torch.as_tensor(np.where(region[:, None] >= 0, flags[region.clip(0)],
                                             False))[None]
            emb.append(evaluator.embed(c, poses[None, ids], f, normals)[0])
        emb = torch.cat(emb) if emb else torch.zeros(0, evaluator.embed_dim)
        grasp = success_log_prob(evaluator.grasp_logits(emb))
        pairs = torch.as_tensor(o.pairs)
        pair = torch.zeros(0)
        if len(pairs):
            closure = evaluator.set_logit(emb[pairs][None], poses[pairs][None], c)[0]
            pair = grasp[pairs].sum(dim=-1) + logsigmoid(closure)
    return grasp.double().numpy(), pair.double().numpy()


def validate(evaluator: GraspEvaluator, objects: list[ObjectLabels], *, top: int = 10,
             cloud_points: int = 1000, seed: int = 0) -> dict:
    """Success AUC, pair AUC, and (see the module docstring) the top-``top`` success rate of
    final samples or the AUC of the dataset's grasps against their perturbations, with one
    fixed cloud per object."""
    scores, success, pair_scores, pair_closed, top_rates, base_rates = [], [], [], [], [], []
    hard_scores, hard_success = [], []
    finals = [SOURCES.index("part_final"), SOURCES.index("free_final")]
    dataset_way = [SOURCES.index("dataset"), SOURCES.index("hard_negative")]
    for i, o in enumerate(objects):
        cloud, _ = sample_surface(o.vertices, o.faces, cloud_points,
                                  np.random.default_rng(seed + i))
        s, pair = label_scores(evaluator, o, cloud)
        ok = o.antipodal & ~o.collision
        scores.append(s)
        success.append(ok)
        final = np.isin(o.source, finals)
        if final.any():
            best = np.argsort(-s[final], kind="stable")[:top]
            top_rates.append(float(ok[final][best].mean()))
            base_rates.append(float(ok[final].mean()))
        hard = np.isin(o.source, dataset_way)
        hard_scores.append(s[hard])
        hard_success.append(ok[hard])
        if len(o.pairs):
            pair_scores.append(pair)
            pair_closed.append(o.pair_closed)
    out = {"success_auc": auc(np.concatenate(scores), np.concatenate(success))}
    if top_rates:
        out.update({f"top{top}_success": float(np.mean(top_rates)),
                    "final_success": float(np.mean(base_rates)),
                    "worst_top_success": float(np.min(top_rates))})
    if sum(len(h) for h in hard_scores):
        out["hard_negative_auc"] = auc(np.concatenate(hard_scores), np.concatenate(hard_success))
    if pair_scores:
        out["pair_auc"] = auc(np.concatenate(pair_scores), np.concatenate(pair_closed))
    return out


class EvaluatorTrainer(StepLoop):
    """Owns the evaluator, optimiser, schedule, labels and logs of one run directory:
    ``evaluator.pt`` (weights and lineage, at every validation and at the end), ``last.pt``
    (everything to resume), ``history.json`` and the loss log ``train.mcap``.

    ``init`` is an evaluator checkpoint to start from; its sizes replace ``evaluator_config``'s,
    whose inputs (``region_bit``, ``surface_normals``) it must share. ``resume`` continues the
    run in ``out`` exactly as recorded there (its labels, settings and lineage; a new
    ``config.max_minutes`` applies): the draws are sequential, so their generator's state is
    part of ``last.pt``."""

    progress_label = "evaluator"
    status_keys = ("loss",)

    def __init__(self, labels: str | Path | list | None, out: str | Path, *,
                 val: str | Path | None = None,
                 config: EvaluatorTrainConfig = EvaluatorTrainConfig(),
                 evaluator_config: EvaluatorConfig = EvaluatorConfig(),
                 command: str | None = None, init: str | Path | None = None,
                 resume: bool = False, overwrite: bool = False) -> None:
        self.out = Path(out)
        if not resume and not overwrite:
            refuse_earlier_run(self.out, ("evaluator.pt", "last.pt", "train.mcap"))
        payload = None
        if resume:
            resumed, payload = _read_last(self.out)
            lineage = payload["lineage"]
            labels, val = lineage["labels"], lineage["val"]
            config = EvaluatorTrainConfig.from_dict({**payload["train_config"],
                                                     "max_minutes": config.max_minutes})
        roots = [labels] if isinstance(labels, (str, Path)) else list(labels or [])
        if not roots:
            raise ValueError("train_evaluator: no label directories")
        self.objects = [o for root in roots for o in read_label_dir(root)]
        self.val_objects = read_label_dir(val) if val is not None else []
        self.fingerprint = labels_fingerprint(self.objects)
        self.config = config
        self.step, self.history, self._seconds_before = 0, [], 0.0
        self.rng = np.random.default_rng(config.seed)
        if payload is not None:
            if payload["labels_fingerprint"] != self.fingerprint:
                raise ValueError(f"{self.out}/last.pt was trained on other labels than those "
                                 f"now under {', '.join(map(str, roots))}")
            self.evaluator, self.lineage = resumed, lineage
        else:
            self.evaluator, start_meta = _starting_evaluator(init, evaluator_config, config.seed)
            _check_settings(roots, val, self.objects, self.val_objects, self.evaluator.config,
                            config)
            self.lineage = _lineage(roots, val, config, command, init, start_meta, self.objects)
        self.optimizer = torch.optim.AdamW(self.evaluator.parameters(), lr=config.lr,
                                           weight_decay=config.weight_decay)
        # A warm-up of exactly one step (20 steps at 5 %) is an empty phase torch divides by.
        warm_up = 0.05 if config.steps != 20 else 0.1
        self.scheduler = torch.optim.lr_scheduler.OneCycleLR(
            self.optimizer, config.lr, total_steps=config.steps, pct_start=warm_up)
        if payload is not None:
            self._restore(payload)
        self.meshes = functools.cache(
            lambda i: kin.Mesh(self.objects[i].vertices, self.objects[i].faces))
        self.out.mkdir(parents=True, exist_ok=True)
        from cgdf.runlog.json_log import JsonMcapLog

        name = f"train-{int(time.time())}.mcap" if resume else "train.mcap"
        self.log = JsonMcapLog(self.out / name, metadata={
            "evaluator_config": self.evaluator.config.to_dict(), "train_config": asdict(config),
            "labels_fingerprint": self.fingerprint, "resumed_at": self.step})
        self._clock = time.monotonic()
        self._parts: dict[str, float] = {}

    @property
    def path(self) -> Path:
        """The evaluator checkpoint this run writes."""
        return self.out / "evaluator.pt"

    def train_step(self) -> dict[str, float]:
        c = self.config
        chosen = self.rng.choice(len(self.objects), min(c.batch_objects, len(self.objects)),
                                 replace=False)
        batch = _object_batch([self.objects[i] for i in chosen], c, self.rng,
                              self.evaluator.config.region_bit)
        if c.adversarial_grasps:
            batch = _with_adversarial(self.evaluator, batch, [self.meshes(i) for i in chosen], c)
        self.evaluator.train()
        loss, parts = loss_of(self.evaluator, *batch[:5], c.set_weight)
        if c.adversarial_grasps:  # how often climbing the evaluator still succeeds
            found = batch[2][:, -c.adversarial_grasps:]
            parts["climbed_success"] = float(((1 - found[..., 0]) * found[..., 2]).mean())
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.evaluator.parameters(), float("inf"))
        if not (torch.isfinite(loss) and torch.isfinite(grad_norm)):
            raise NonFiniteTraining.at(self.step, {"loss": loss.detach()}, grad_norm,
                                       self.optimizer)
        self.optimizer.step()
        self.scheduler.step()
        self.step += 1
        self._parts = parts
        return {"loss": float(loss.detach()), **parts}

    def validate(self) -> dict[str, float]:
        """The step's record: wall seconds so far, its training losses and, with validation
        labels, :func:`validate`'s scores."""
        self.evaluator.eval()
        record = {"seconds": round(self._elapsed(), 1), **self._parts}
        if self.val_objects:
            record.update(validate(self.evaluator, self.val_objects))
        return record

    def _finish(self) -> None:
        if not self.history or self.history[-1]["step"] != self.step:  # stopped by the clock
            self._record_validation()

    def save(self) -> None:
        meta = {**self.lineage, "step": self.step, "history": self.history}
        save_evaluator(self.path, self.evaluator, extra=meta)
        save_evaluator(self.out / "last.pt", self.evaluator, extra={
            **meta, "lineage": self.lineage, "labels_fingerprint": self.fingerprint,
            "seconds": self._elapsed(), "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(), "rng": self.rng.bit_generator.state})
        write_json(self.out / "history.json", self.history)

    def _restore(self, payload: dict) -> None:
        self.optimizer.load_state_dict(payload["optimizer"])
        self.scheduler.load_state_dict(payload["scheduler"])
        self.rng.bit_generator.state = payload["rng"]
        self.step, self._seconds_before = int(payload["step"]), float(payload["seconds"])
        self.history = list(payload["history"])

    def _elapsed(self) -> float:
        return self._seconds_before + time.monotonic() - self._clock

    def close(self) -> None:
        self.log.close()

    def _log(self, topic: str, record: dict) -> None:
        self.log.log(topic, self.step, record)


def train_evaluator(labels: str | Path | list | None, out: str | Path, *,
                    val: str | Path | None = None,
                    config: EvaluatorTrainConfig = EvaluatorTrainConfig(),
                    evaluator_config: EvaluatorConfig = EvaluatorConfig(),
                    progress: bool = True, command: str | None = None,
                    init: str | Path | None = None, resume: bool = False,
                    overwrite: bool = False) -> Path:
    """Trains an evaluator on the labels under ``labels`` (one directory or several; ``None``
    when resuming) in the run directory ``out`` (:class:`EvaluatorTrainer`); returns the
    evaluator checkpoint's path."""
    trainer = EvaluatorTrainer(labels, out, val=val, config=config,
                               evaluator_config=evaluator_config, command=command, init=init,
                               resume=resume, overwrite=overwrite)
    trainer.run(progress=progress)
    return trainer.path


def labels_fingerprint(objects: list[ObjectLabels]) -> str:
    """A digest of the labelled objects: their names and every grasp's pose and labels."""
    digest = hashlib.sha256()
    for o in objects:
        digest.update(str(o.attrs.get("object", "?")).encode())
        for array in (o.object_from_grasp, o.collision, o.contacts, o.antipodal, o.pairs,
                      o.pair_closed):
            digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()[:16]


def _starting_evaluator(init: str | Path | None, wanted: EvaluatorConfig,
                        seed: int) -> tuple[GraspEvaluator, dict]:
    """A new run's evaluator and the metadata of ``init``: its weights and sizes (a fine-tune
    keeps what its evaluator reads), or fresh weights drawn from ``seed``."""
    torch.manual_seed(seed)
    if init is None:
        return GraspEvaluator(wanted), {}
    start, meta = load_evaluator(init)
    for field, what in (("region_bit", "the region bit"), ("surface_normals", "surface normals")):
        if getattr(start.config, field) != getattr(wanted, field):
            has = "with" if getattr(start.config, field) else "without"
            wants = "with" if getattr(wanted, field) else "without"
            raise ValueError(f"{init}: an evaluator {has} {what} cannot start one {wants} "
                             f"{what}")
    return start, meta


def _check_settings(roots: list, val, objects: list[ObjectLabels],
                    val_objects: list[ObjectLabels], evaluator_config: EvaluatorConfig,
                    config: EvaluatorTrainConfig) -> None:
    if evaluator_config.region_bit:
        for root, group in ((", ".join(map(str, roots)), objects), (val, val_objects)):
            without = [o.attrs.get("object", "?") for o in group if not o.has_regions]
            if without:
                raise ValueError(f"{root}: {len(without)} objects' labels hold no regions (e.g. "
                                 f"{without[0]}); an evaluator with the region bit trains on "
                                 "`cgdf evaluator label --source dataset` labels")
    if config.adversarial_grasps and evaluator_config.region_bit:
        raise ValueError("adversarial grasps climb an evaluator the way guidance does; one with "
                         "the region bit does not guide")


def _lineage(roots: list, val, config: EvaluatorTrainConfig, command: str | None, init,
             start_meta: dict, objects: list[ObjectLabels]) -> dict:
    """What the checkpoint records of where the evaluator came from."""
    ways = sorted({o.attrs.get("source", "generator") for o in objects})
    return {"labels": str(roots[0]) if len(roots) == 1 else [str(r) for r in roots],
            "val": None if val is None else str(val),
            "train_config": asdict(config), "command": command,
            "label_settings": _label_settings(roots[0]) if len(roots) == 1
            else [_label_settings(r) for r in roots],
            "init": None if init is None else {
                "path": str(init), "hash": model_hash(init),
                "step": start_meta.get("step"), "command": start_meta.get("command")},
            "label_source": "+".join(ways)}  # "generator" (CGDF's way) or "dataset" (VCGS's)


def _read_last(out: Path) -> tuple[GraspEvaluator, dict]:
    """The evaluator and state of ``out/last.pt``, refused unless it is a run's."""
    evaluator, payload = load_evaluator(out / "last.pt")
    missing = [k for k in _RESUME_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"{out}/last.pt is an evaluator but not a run to resume "
                              f"(no {', '.join(missing)})")
    return evaluator, payload


_RESUME_KEYS = ("lineage", "train_config", "labels_fingerprint", "seconds", "optimizer",
                "scheduler", "rng", "step", "history")


def _label_settings(root: str | Path) -> dict | None:
    doc = Path(root) / "labels.json"
    return json.loads(doc.read_text()) if doc.is_file() else None

