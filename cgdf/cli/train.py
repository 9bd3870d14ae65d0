"""``cgdf train``, ``cgdf distill`` and ``cgdf model-quality``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cgdf.cli.options import (add_command, defaults, progress_argument, schedule_arguments,
                              schedule_from, seed_argument)
from cgdf.cli.train_vcgs import refuse_vcgs_options, run_arch, train_vcgs, vcgs_arguments
from cgdf.train.config import MINING_CHOICES, TRAIN_CHOICES, MiningConfig, TrainConfig
from cgdf.train.distill_config import DistillConfig

# (flag, config field: ``name`` of TrainConfig or ``mining.name`` of MiningConfig, help). Each
# flag's default is the field's.
_TRAIN_OPTIONS = (
    ("--steps", "steps", "total optimiser steps"),
    ("--max-minutes", "max_minutes", "stop with a checkpoint after this wall time (0: no limit)"),
    ("--lr", "lr", "peak learning rate"),
    ("--batch-objects", "batch_objects", "objects per step"),
    ("--grasps-per-object", "grasps_per_object", "grasps per object (--arch vcgs: per region)"),
    ("--sdf-weight", "sdf_weight", "weight of the auxiliary SDF loss"),
    ("--negative-weight", "negative_weight",
     "weight of the hard-negative energy contrast (0: off)"),
    ("--negatives", "negatives_per_object", "hard negatives per object and step"),
    ("--random-negatives", "random_negatives",
     "of each object's hard negatives, how many are random poses around the cloud"),
    ("--mined-negatives", "mining.per_object",
     "of each object's hard negatives, how many are the model's own failed samples; the rest "
     "stay geometric near misses (0: no mining)"),
    ("--mine-every", "mining.every", "steps between mining rounds"),
    ("--mined-colliding", "mining.colliding_share",
     "share of the mined negatives drawn from failures that collide (0: like any failure)"),
    ("--mined-guided", "mining.guided_share",
     "share of each mining round's samples drawn part-guided onto a random region"),
    ("--mine-noise-scale", "mining.noise_scale",
     "noise of the mining sampler's first annealed step"),
    ("--mine-noise", "mining.noise",
     "the mining sampler's noise: constant, or a ramp to 0.2 as `cgdf sample`'s"),
    ("--mine-start", "mining.start",
     "where part-guided mining grasps start: the object's box, or their region's as `cgdf "
     "sample`'s"),
    ("--noise-draw", "noise_draw", "diffusion times: k uniform (SE3DiF) or log σ uniform"),
    ("--score-weighting", "score_weighting", "score loss |∇E − z/σ| (SE3DiF) or |σ∇E − z|"),
    ("--seed", "seed", "random seed"),
)
# (flag, DistillConfig field, help); each default is the field's.
_DISTILL_OPTIONS = (
    ("--query-points", "query_points", "the student's points on the gripper"),
    ("--closing-points", "closing_points", "the student's points between the jaws (0 to 6)"),
    ("--steps", "steps", "optimiser steps of the head"),
    ("--lr", "lr", "peak learning rate (cosine decay)"),
    ("--batch", "batch", "poses per step"),
    ("--poses-per-object", "poses_per_object",
     "recorded poses per training object to fit at (each read in two contexts)"),
    ("--gradient-weight", "gradient_weight", "weight of the gradient match"),
    ("--trajectory-grasps", "trajectory_grasps",
     "grasps per region of each object's recorded teacher run"),
    ("--record-every", "record_every", "sampler steps between recorded ones"),
    ("--seed", "seed", "random seed"),
)
_CHOICES = {**TRAIN_CHOICES, **MINING_CHOICES}  # by field name: the two share none


def register(sub) -> None:
    train = add_command(sub, "train", "train a grasp energy model by SE(3) denoising score "
                                      "matching (or the VCGS baseline, a CVAE sampler)")
    train.add_argument("--data", required=True, help="dataset directory (from `cgdf dataset make`)")
    train.add_argument("--out", required=True,
                       help="run directory: model.pt and last.pt are rewritten at every "
                            "checkpoint, so a run is done when the command exits (its last "
                            "line names model.pt's step), not when model.pt appears")
    model = train.add_argument_group("model (with --init only --plane-resolution: the rest is "
                                     "the checkpoint's)")
    # No default here, so that an explicit choice can be told from none.
    model.add_argument("--arch", default=argparse.SUPPRESS, choices=("cgdf", "se3diff", "vcgs"),
                       help="tri-plane features (cgdf, the default), one global latent "
                            "(se3diff baseline) or the constrained CVAE sampler (vcgs baseline, "
                            "trained on `cgdf dataset regions` files)")
    model.add_argument("--config", default=argparse.SUPPRESS, choices=("small", "paper"),
                       help="model size: small (CPU, the default) or paper (the peers' sizes, "
                            "for a GPU)")
    model.add_argument("--energy-scaling", default=argparse.SUPPRESS, choices=("none", "sigma"),
                       help="raw energy (none, the default, SE3DiF) or divided by σ(k)")
    model.add_argument("--plane-resolution", type=int, default=argparse.SUPPRESS, metavar="R",
                       help="tri-plane cells per side (small and paper: 32); also with --init, "
                            "whose weights do not depend on it (convolutions over the planes)")
    train.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    train.add_argument("--overwrite", action="store_true",
                       help="start afresh in an OUT that holds a run (its files are replaced)")
    train.add_argument("--init", metavar="CKPT",
                       help="start from this checkpoint's weights and model config (a fresh "
                            "optimiser and schedule: fine-tuning); --resume continues from "
                            "OUT/last.pt instead")
    train.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1, ...)")
    top, mining = defaults(TrainConfig), defaults(MiningConfig)
    g = train.add_argument_group("training (defaults of cgdf.train.TrainConfig)")
    for flag, name, text in _TRAIN_OPTIONS:
        group, _, field = name.rpartition(".")
        default = (mining if group else top)[field]
        g.add_argument(flag, dest=name, type=type(default), default=default, help=text,
                       choices=_CHOICES.get(field), metavar=None if field in _CHOICES else
                       flag[2:].upper().replace("-", "_"))
    train.add_argument("--rerun", metavar="FILE.rrd", help="also log the loss curves to rerun")
    vcgs_arguments(train)
    progress_argument(train)
    train.set_defaults(func=_train)
    distill = add_command(sub, "distill", "distil an energy model into a student that reads the "
                                          "shape at fewer query points (faster sampling)")
    distill.add_argument("teacher", help="checkpoint to distil (a cgdf model.pt)")
    distill.add_argument("--data", required=True,
                         help="dataset directory: the teacher samples on its training objects")
    distill.add_argument("--out", required=True, help="run directory for model.pt")
    distill.add_argument("--overwrite", action="store_true", help="replace OUT/model.pt")
    d = distill.add_argument_group("distillation (defaults of cgdf.train.distill.DistillConfig)")
    for flag, field, text in _DISTILL_OPTIONS:
        default = defaults(DistillConfig)[field]
        d.add_argument(flag, dest=field, type=type(default), default=default, help=text)
    distill.set_defaults(func=_distill)
    quality = add_command(sub, "model-quality", "sample grasps on a dataset split and check "
                                                "them on the meshes")
    quality.add_argument("model", help="checkpoint (model.pt)")
    quality.add_argument("--data", required=True, help="dataset directory")
    quality.add_argument("--split", default="test", help="train, val, test or test_category")
    quality.add_argument("--n-grasps", type=int, default=300, help="grasps sampled per object")
    quality.add_argument("--max-objects", type=int, default=None, help="first N objects only")
    seed_argument(quality)
    schedule_arguments(quality)
    quality.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    progress_argument(quality)
    quality.set_defaults(func=_model_quality)


def train_config(args: argparse.Namespace) -> TrainConfig:
    """The :class:`TrainConfig` the options describe."""
    values = {name: getattr(args, name) for _, name, _ in _TRAIN_OPTIONS}
    mining = {k.partition(".")[2]: v for k, v in values.items() if k.startswith("mining.")}
    top = {k: v for k, v in values.items() if not k.startswith("mining.")}
    return TrainConfig(**top, mining=MiningConfig(**mining))


def _train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from cgdf.model import preset
    from cgdf.train import Trainer

    if run_arch(args) == "vcgs":
        return train_vcgs(args, _TRAIN_OPTIONS)
    refuse_vcgs_options(args)
    config = train_config(args)
    model_flags = [f"--{n.replace('_', '-')}" for n in ("arch", "config", "energy_scaling")
                   if n in args]
    if args.init and model_flags:
        raise ValueError(f"--init takes the model config from {args.init}; drop "
                         f"{', '.join(model_flags)}")
    model_config = preset(getattr(args, "config", "small"), getattr(args, "arch", "cgdf"))
    if "energy_scaling" in args:
        model_config = replace(model_config, energy_scaling=args.energy_scaling)
    trainer = Trainer(args.data, args.out, model_config, config,
                      device=args.device, resume=args.resume, init=args.init, rerun=args.rerun,
                      overwrite=args.overwrite,
                      plane_resolution=getattr(args, "plane_resolution", None))
    result = trainer.run(progress=not args.no_progress)
    print(json.dumps(result))
    print(f"{args.out}/model.pt: step {result['step']}; next: "
          f"cgdf model-quality {args.out}/model.pt --data {args.data}")
    return 0


def _distill(args: argparse.Namespace) -> int:
    from cgdf.train.distill import run_distillation

    config = DistillConfig(**{field: getattr(args, field) for _, field, _ in _DISTILL_OPTIONS})
    result = run_distillation(args.teacher, args.data, args.out, config,
                              overwrite=args.overwrite)
    print(json.dumps(result))
    return 0


def _model_quality(args: argparse.Namespace) -> int:
    from cgdf.eval.model_quality import evaluate_split
    from cgdf.model.checkpoint import load_model

    model, _ = load_model(args.model)
    result = evaluate_split(model, args.data, args.split, n_grasps=args.n_grasps,
                            max_objects=args.max_objects, seed=args.seed,
                            schedule=schedule_from(args), progress=not args.no_progress)
    for o in result.objects:
        print(f"  {o.name}: success {o.success:.1%} colliding {o.colliding:.1%} auc {o.auc:.3f}")
    summary = result.summary()
    print(f"{args.split}: {summary['objects']} objects; success {summary['success']:.1%} "
          f"(lower-energy half {summary['success_low_energy']:.1%}), colliding "
          f"{summary['colliding']:.1%}, coverage {summary['coverage']:.1%}, energy AUC "
          f"{summary['auc']:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(result.to_dict(), indent=1))
    return 0
