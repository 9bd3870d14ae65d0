"""``cgdf evaluator label`` (the generator's samples on a dataset, labelled by exact checks) and
``cgdf evaluator train`` (the grasp evaluator on those labels)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from cgdf.checkpoints import DEFAULT_MODEL
from cgdf.cli.options import add_command, defaults, progress_argument, seed_argument, subcommands
from cgdf.train.evaluator_config import EvaluatorTrainConfig, LabelSettings


_TRAIN_OPTIONS = (  # (EvaluatorTrainConfig field, help); defaults are the fields'
    ("steps", "optimiser steps"),
    ("batch_objects", "objects per step"),
    ("grasps_per_object", "labelled grasps per object and step"),
    ("pairs_per_object", "labelled arm pairs per object and step"),
    ("lr", "peak learning rate"),
    ("set_weight", "weight of the pairs' force-closure loss"),
    ("eval_every", "steps between validations and checkpoints"),
    ("max_minutes", "stop with a checkpoint after this wall time (0: no limit)"),
)


def register(sub) -> None:
    ev = add_command(sub, "evaluator", "the grasp evaluator: label a generator's samples with "
                                       "exact checks, then train on them")
    evsub = subcommands(ev, "evaluator_command")
    label = add_command(evsub, "label", "sample with a generator on a dataset's objects and "
                                        "label every grasp and pair by exact checks (resumable)")
    label.add_argument("--data", required=True, help="dataset directory (`cgdf dataset make`)")
    label.add_argument("--out", required=True, type=Path,
                       help="labels directory (OUT/labels/<object>.h5, OUT/labels.json)")
    label.add_argument("--model", type=Path, default=DEFAULT_MODEL,
                       help="the generator whose samples are labelled")
    label.add_argument("--split", default="train", help="dataset split to label")
    label.add_argument("--max-objects", type=int, default=None, help="first N objects")
    label.add_argument("--workers", type=int, default=1, help="parallel processes")
    label.add_argument("--overwrite", action="store_true",
                       help="redo objects labelled with other settings (else refused)")
    s = defaults(LabelSettings)
    label.add_argument("--part-grasps", type=int, default=s["part_grasps"],
                       help="part-guided grasps per region and object")
    label.add_argument("--free-grasps", type=int, default=s["free_grasps"],
                       help="unconstrained grasps per object")
    seed_argument(label)
    progress_argument(label)
    label.set_defaults(func=_label)
    train = add_command(evsub, "train", "train the grasp evaluator on labelled grasps")
    train.add_argument("--labels", required=True, type=Path, help="from `cgdf evaluator label`")
    train.add_argument("--val", type=Path, default=None,
                       help="held-out labels to validate on (e.g. of the val split)")
    train.add_argument("--out", required=True, type=Path,
                       help="run directory: evaluator.pt and history.json")
    train.add_argument("--overwrite", action="store_true",
                       help="replace an evaluator.pt already in OUT")
    t = defaults(EvaluatorTrainConfig)
    for name, text in _TRAIN_OPTIONS:
        train.add_argument("--" + name.replace("_", "-"), type=type(t[name]), default=t[name],
                           help=text)
    seed_argument(train)
    progress_argument(train)
    train.set_defaults(func=_train)


def _label(args: argparse.Namespace) -> int:
    from cgdf.train.evaluator_data import make_labels

    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    settings = LabelSettings(part_grasps=args.part_grasps, free_grasps=args.free_grasps)
    files = make_labels(args.model, args.data, args.out, split=args.split, settings=settings,
                        seed=args.seed, workers=args.workers, max_objects=args.max_objects,
                        progress=not args.no_progress, overwrite=args.overwrite)
    print(f"{args.out}: labels of {len(files)} objects (split {args.split}, generator "
          f"{args.model})")
    print(f"next: cgdf evaluator train --labels {args.out} --out RUN")
    return 0


def _train(args: argparse.Namespace) -> int:
    from cgdf.outputs import check_outputs
    from cgdf.train.evaluator import train_evaluator

    check_outputs({"OUT/evaluator.pt": args.out / "evaluator.pt"}, {}, overwrite=args.overwrite)
    config = EvaluatorTrainConfig(
        steps=args.steps, batch_objects=args.batch_objects,
        grasps_per_object=args.grasps_per_object, pairs_per_object=args.pairs_per_object,
        lr=args.lr, set_weight=args.set_weight, eval_every=args.eval_every,
        max_minutes=args.max_minutes, seed=args.seed)
    command = ["cgdf", "evaluator", "train", "--labels", str(args.labels), "--out", str(args.out)]
    command += ["--val", str(args.val)] if args.val is not None else []
    for name, _ in _TRAIN_OPTIONS:  # every setting, defaults included: the run's full recipe
        command += ["--" + name.replace("_", "-"), str(getattr(args, name))]
    command = shlex.join(command + ["--seed", str(args.seed)])
    path = train_evaluator(args.labels, args.out, val=args.val, config=config,
                           progress=not args.no_progress, command=command)
    print(f"{path}: the evaluator (history in {args.out / 'history.json'})")
    return 0
