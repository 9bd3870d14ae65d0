"""Training the grasp evaluator on labelled grasps (:mod:`cgdf.train.evaluator_data`).

Each step takes a few objects; each object gets a fresh surface cloud of its mesh and a random
rotation of everything (the labels hold for any cloud of the mesh, in any frame), a random draw of
its labelled grasps and pairs, and the loss is binary cross-entropy on the three grasp logits
(collision, contacts, antipodal) plus, weighted, on the pairs' force-closure logit.

Validation (held-out label files, one fixed cloud each) reports the success AUC over all grasps,
the pairs' AUC, and what ranking needs: the success rate of each object's ten best-scored final
samples against the rate of all of them.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch.nn.functional import binary_cross_entropy_with_logits as bce

from cgdf.evaluator import EvaluatorConfig, GraspEvaluator, save_evaluator
from cgdf.grasp import random_rotations
from cgdf.objects.surface import sample_surface
from cgdf.outputs import write_json
from cgdf.progress import ProgressBar
from cgdf.train.evaluator_config import EvaluatorTrainConfig
from cgdf.train.evaluator_data import SOURCES, ObjectLabels, read_labels


def read_label_dir(root: str | Path) -> list[ObjectLabels]:
    """Every object's labels under ``root/labels`` (as written by ``cgdf evaluator label``).

    Raises:
        ValueError: no labels there.
    """
    files = sorted((Path(root) / "labels").glob("*.h5"))
    if not files:
        raise ValueError(f"{root}: no label files under labels/ (run `cgdf evaluator label`)")
    return [read_labels(f) for f in files]


def _object_batch(objects: list[ObjectLabels], config: EvaluatorTrainConfig,
                  rng: np.random.Generator):
    """Clouds ``(B, N, 3)`` (N drawn, see ``cloud_spread``), grasps ``(B, G + 2P, 4, 4)`` (the
    drawn grasps, then the drawn pairs' arms), grasp labels ``(B, G, 3)`` and pair labels
    ``(B, P)``, all rotated at random."""
    clouds, poses, labels, pair_labels = [], [], [], []
    turn = random_rotations(len(objects), rng)
    spread = np.log(config.cloud_spread)
    n_points = int(round(config.cloud_points * np.exp(rng.uniform(-spread, spread))))
    for o, r in zip(objects, turn):
        cloud, _ = sample_surface(o.vertices, o.faces, n_points, rng)
        g = rng.integers(0, len(o.object_from_grasp), config.grasps_per_object)
        p = rng.integers(0, len(o.pairs), config.pairs_per_object) if len(o.pairs) else \
            np.zeros(0, int)
        chosen = np.concatenate([g, o.pairs[p].reshape(-1)])
        lift = np.eye(4)
        lift[:3, :3] = r
        clouds.append(cloud @ r.T)
        poses.append(lift @ o.object_from_grasp[chosen])
        labels.append(np.stack([o.collision[g], o.contacts[g], o.antipodal[g]], axis=1))
        pair_labels.append(o.pair_closed[p])
    as_t = lambda xs: torch.as_tensor(np.stack(xs), dtype=torch.float32)  # noqa: E731
    return as_t(clouds), as_t(poses), as_t(labels), as_t(pair_labels)


def loss_of(evaluator: GraspEvaluator, clouds, poses, labels, pair_labels,
            set_weight: float) -> tuple[torch.Tensor, dict]:
    """The training loss of one batch and its parts."""
    g = labels.shape[1]
    emb = evaluator.embed(clouds, poses)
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


def validate(evaluator: GraspEvaluator, objects: list[ObjectLabels], *, top: int = 10,
             cloud_points: int = 1000, seed: int = 0) -> dict:
    """Success AUC, pair AUC and the top-``top`` success rate of final samples (see the
    module docstring), with one fixed cloud per object."""
    from cgdf.evaluator import grasp_log_success, set_log_success

    scores, success, pair_scores, pair_closed, top_rates, base_rates = [], [], [], [], [], []
    for i, o in enumerate(objects):
        cloud, _ = sample_surface(o.vertices, o.faces, cloud_points,
                                  np.random.default_rng(seed + i))
        s = grasp_log_success(evaluator, cloud, o.object_from_grasp)
        ok = o.antipodal & ~o.collision
        scores.append(s)
        success.append(ok)
        final = np.isin(o.source, [SOURCES.index("part_final"), SOURCES.index("free_final")])
        best = np.argsort(-s[final], kind="stable")[:top]
        top_rates.append(float(ok[final][best].mean()))
        base_rates.append(float(ok[final].mean()))
        if len(o.pairs):
            pair_scores.append(set_log_success(evaluator, cloud, o.object_from_grasp[o.pairs]))
            pair_closed.append(o.pair_closed)
    out = {"success_auc": auc(np.concatenate(scores), np.concatenate(success)),
           f"top{top}_success": float(np.mean(top_rates)),
           "final_success": float(np.mean(base_rates)),
           "worst_top_success": float(np.min(top_rates))}
    if pair_scores:
        out["pair_auc"] = auc(np.concatenate(pair_scores), np.concatenate(pair_closed))
    return out


def train_evaluator(labels: str | Path, out: str | Path, *, val: str | Path | None = None,
                    config: EvaluatorTrainConfig = EvaluatorTrainConfig(),
                    evaluator_config: EvaluatorConfig = EvaluatorConfig(),
                    progress: bool = True, command: str | None = None) -> Path:
    """Trains an evaluator on the labels under ``labels`` and writes ``out/evaluator.pt`` (at
    every validation and at the end) and ``out/history.json``; returns the checkpoint's path."""
    objects = read_label_dir(labels)
    val_objects = read_label_dir(val) if val is not None else []
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    evaluator = GraspEvaluator(evaluator_config)
    optimiser = torch.optim.AdamW(evaluator.parameters(), lr=config.lr,
                                  weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, config.lr, total_steps=config.steps,
                                                   pct_start=0.05)
    lineage = {"labels": str(labels), "val": None if val is None else str(val),
               "train_config": asdict(config), "command": command,
               "label_settings": _label_settings(labels)}
    history, started, path = [], time.monotonic(), out / "evaluator.pt"
    with ProgressBar("evaluator", config.steps, enabled=progress) as bar:
        for step in range(1, config.steps + 1):
            chosen = rng.choice(len(objects), min(config.batch_objects, len(objects)),
                                replace=False)
            batch = _object_batch([objects[i] for i in chosen], config, rng)
            evaluator.train()
            loss, parts = loss_of(evaluator, *batch, config.set_weight)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            bar.update(advance=1, status=f"loss {loss.item():.3f}")
            timed_out = config.max_minutes > 0 and \
                time.monotonic() - started > 60 * config.max_minutes
            if step % config.eval_every == 0 or step == config.steps or timed_out:
                evaluator.eval()
                record = {"step": step, "seconds": round(time.monotonic() - started, 1), **parts}
                if val_objects:
                    record.update(validate(evaluator, val_objects))
                history.append(record)
                save_evaluator(path, evaluator, extra={**lineage, "step": step,
                                                        "history": history})
                write_json(out / "history.json", history)
            if timed_out:
                break
    return path



def _label_settings(root: str | Path) -> dict | None:
    doc = Path(root) / "labels.json"
    return json.loads(doc.read_text()) if doc.is_file() else None

