"""``cgdf evaluator label`` (the generator's samples on a dataset, or the dataset's own grasps on
target regions with perturbed and random negatives, labelled by exact checks) and ``cgdf
evaluator train`` (the grasp evaluator on those labels)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from cgdf.checkpoints import DEFAULT_EVALUATOR, DEFAULT_MODEL
from cgdf.cli.options import (add_command, defaults, progress_argument, reseed_arguments,
                              reseed_from, seed_argument, subcommands)
from cgdf.train.evaluator_config import DatasetLabelSettings, EvaluatorTrainConfig, LabelSettings


_DATASET_OPTIONS = (  # (DatasetLabelSettings field, help); defaults are the fields'
    ("regions_per_object", "regions per object, from its region file"),
    ("positives", "dataset grasps per region"),
    ("perturbations", "perturbed copies per dataset grasp (the failing ones are kept)"),
    ("random_grasps", "random poses per region"),
)
_TRAIN_OPTIONS = (  # (EvaluatorTrainConfig field, help); defaults are the fields'
    ("steps", "optimiser steps"),
    ("batch_objects", "objects per step"),
    ("grasps_per_object", "labelled grasps per object and step"),
    ("pairs_per_object", "labelled arm pairs per object and step"),
    ("lr", "peak learning rate"),
    ("set_weight", "weight of the pairs' force-closure loss"),
    ("adversarial_grasps", "drawn grasps per object and step that first climb the evaluator "
                           "on the step's cloud and are labelled where they end (0: none)"),
    ("adversarial_steps", "climbing steps of those grasps"),
    ("eval_every", "steps between validations and checkpoints"),
    ("max_minutes", "stop with a checkpoint after this wall time (0: no limit)"),
)


def register(sub) -> None:
    ev = add_command(sub, "evaluator", "the grasp evaluator: label a generator's samples with "
                                       "exact checks, then train on them")
    evsub = subcommands(ev, "evaluator_command")
    label = add_command(evsub, "label", "label grasps and pairs on a dataset's objects by exact "
                                        "checks: a generator's samples (CGDF's evaluator) or the "
                                        "dataset's grasps on target regions with perturbed and "
                                        "random negatives (VCGS's); resumable")
    label.add_argument("--data", required=True, help="dataset directory (`cgdf dataset make`)")
    label.add_argument("--out", required=True, type=Path,
                       help="labels directory (OUT/labels/<object>.h5, OUT/labels.json)")
    label.add_argument("--source", choices=("generator", "dataset"), default="generator",
                       help="what is labelled: the generator's samples, or the dataset's grasps "
                            "on the regions of `cgdf dataset regions` (VCGS's way)")
    label.add_argument("--split", default="train", help="dataset split to label")
    label.add_argument("--max-objects", type=int, default=None, help="first N objects")
    label.add_argument("--workers", type=int, default=1, help="parallel processes")
    label.add_argument("--overwrite", action="store_true",
                       help="redo objects labelled with other settings (else refused)")
    s = defaults(LabelSettings)
    generator = label.add_argument_group("--source generator")
    generator.add_argument("--model", type=Path, default=None,
                           help="the generator whose samples are labelled (default: "
                                f"{DEFAULT_MODEL.name})")
    generator.add_argument("--part-grasps", type=int, default=None,
                           help=f"part-guided grasps per region and object ({s['part_grasps']})")
    generator.add_argument("--free-grasps", type=int, default=None,
                           help=f"unconstrained grasps per object ({s['free_grasps']})")
    generator.add_argument("--evaluator", type=Path, default=None,
                           help="the evaluator that guides and re-seeds the generator's runs "
                                f"(default: {DEFAULT_EVALUATOR.name}), for labels of the poses "
                                "the guided sampler reaches")
    generator.add_argument("--evaluator-guidance", type=float, default=None, metavar="LAMBDA",
                           help="evaluator guidance of the part-guided runs' fit steps "
                                f"({s['evaluator_weight']}: none)")
    reseed_arguments(label, recall="none", reseed="none")
    d = defaults(DatasetLabelSettings)
    dataset = label.add_argument_group("--source dataset")
    dataset.add_argument("--regions", type=Path, default=None, metavar="DIR",
                         help="region files (default DATA/regions, from `cgdf dataset regions`)")
    for name, text in _DATASET_OPTIONS:
        dataset.add_argument("--" + name.replace("_", "-"), type=int, default=None,
                             help=f"{text} ({d[name]})")
    seed_argument(label)
    progress_argument(label)
    label.set_defaults(func=_label)
    train = add_command(evsub, "train", "train the grasp evaluator on labelled grasps")
    train.add_argument("--labels", type=Path, nargs="+", default=None,
                       help="from `cgdf evaluator label`; several directories train on all "
                            "their objects' labels (required unless --resume)")
    train.add_argument("--resume", action="store_true",
                       help="continue the run in OUT from OUT/last.pt, with its labels and "
                            "settings (only --max-minutes may be given anew)")
    train.add_argument("--init", type=Path, default=None, metavar="EVALUATOR",
                       help="start from this evaluator's weights (fine-tuning; its sizes are "
                            "kept) instead of random ones")
    train.add_argument("--val", type=Path, default=None,
                       help="held-out labels to validate on (e.g. of the val split)")
    train.add_argument("--out", required=True, type=Path,
                       help="run directory: evaluator.pt, last.pt, history.json, train.mcap")
    train.add_argument("--overwrite", action="store_true",
                       help="replace a run already in OUT")
    train.add_argument("--region-bit", action="store_true",
                       help="the cloud's points carry whether they are in the grasp's target "
                            "region (VCGS's evaluator; needs --source dataset labels)")
    train.add_argument("--local-points", type=int, default=None,
                       help="cloud points each grasp reads, those nearest its gripper's axis "
                            "(default: the evaluator config's)")
    train.add_argument("--surface-normals", action="store_true",
                       help="the cloud's points carry the surface's normal line there, "
                            "estimated from the cloud (so the surface between samples is seen)")
    t = defaults(EvaluatorTrainConfig)
    for name, text in _TRAIN_OPTIONS:
        train.add_argument("--" + name.replace("_", "-"), type=type(t[name]), default=t[name],
                           help=text)
    seed_argument(train)
    progress_argument(train)
    train.set_defaults(func=_train)


def _label(args: argparse.Namespace) -> int:
    from cgdf.train.evaluator_data import make_dataset_labels, make_labels

    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    reseed = reseed_from(args)
    generator_options = {"--model": args.model, "--part-grasps": args.part_grasps,
                         "--free-grasps": args.free_grasps, "--evaluator": args.evaluator,
                         "--evaluator-guidance": args.evaluator_guidance,
                         "--reseed": None if reseed.at == () else args.reseed,
                         "--recall-strays": None if reseed.strays == () else args.recall_strays}
    dataset_options = {"--regions": args.regions, **{
        "--" + n.replace("_", "-"): getattr(args, n) for n, _ in _DATASET_OPTIONS}}
    common = dict(split=args.split, seed=args.seed, workers=args.workers,
                  max_objects=args.max_objects, progress=not args.no_progress,
                  overwrite=args.overwrite)
    if args.source == "generator":
        _refuse(dataset_options, "--source dataset")
        given = {k: v for k, v in (("part_grasps", args.part_grasps),
                                   ("free_grasps", args.free_grasps),
                                   ("evaluator_weight", args.evaluator_guidance))
                 if v is not None}
        settings = LabelSettings(**given, reseed=reseed)
        if args.evaluator is not None and not settings.needs_evaluator:
            raise ValueError("--evaluator guides the labelled runs: give --evaluator-guidance "
                             "above 0 or --reseed STEPS with it")
        model = args.model or DEFAULT_MODEL
        evaluator = args.evaluator or DEFAULT_EVALUATOR
        files = make_labels(model, args.data, args.out, settings=settings, **common,
                            evaluator_path=evaluator if settings.needs_evaluator else None)
        what = f"the generator {model}'s samples"
        if settings.needs_evaluator:
            what += f", guided by {evaluator}"
    else:
        _refuse(generator_options, "--source generator")
        given = {n: getattr(args, n) for n, _ in _DATASET_OPTIONS if getattr(args, n) is not None}
        files = make_dataset_labels(args.data, args.out, regions=args.regions,
                                    settings=DatasetLabelSettings(**given), **common)
        what = "the dataset's grasps on its regions"
    print(f"{args.out}: labels of {len(files)} objects (split {args.split}, {what})")
    bit = " --region-bit" if args.source == "dataset" else ""
    print(f"next: cgdf evaluator train --labels {args.out} --out RUN{bit}")
    return 0


def _refuse(options: dict, belongs_to: str) -> None:
    given = [k for k, v in options.items() if v is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: options of {belongs_to}")


def _train(args: argparse.Namespace) -> int:
    from cgdf.evaluator import EvaluatorConfig
    from cgdf.outputs import check_outputs
    from cgdf.train.evaluator import train_evaluator

    if args.resume:
        return _resume(args)
    if args.labels is None:
        raise ValueError("--labels: required (or --resume to continue the run in --out)")
    check_outputs({"OUT/evaluator.pt": args.out / "evaluator.pt"}, {}, overwrite=args.overwrite)
    config = EvaluatorTrainConfig(
        steps=args.steps, batch_objects=args.batch_objects,
        grasps_per_object=args.grasps_per_object, pairs_per_object=args.pairs_per_object,
        lr=args.lr, set_weight=args.set_weight, adversarial_grasps=args.adversarial_grasps,
        adversarial_steps=args.adversarial_steps, eval_every=args.eval_every,
        max_minutes=args.max_minutes, seed=args.seed)
    sizes = {} if args.local_points is None else {"local_points": args.local_points}
    if sizes and args.init is not None:
        raise ValueError("--local-points: a fine-tune keeps the sizes of its --init")
    evaluator_config = EvaluatorConfig(region_bit=args.region_bit,
                                       surface_normals=args.surface_normals, **sizes)
    command = ["cgdf", "evaluator", "train", "--labels", *map(str, args.labels),
               "--out", str(args.out)]
    command += ["--val", str(args.val)] if args.val is not None else []
    command += ["--init", str(args.init)] if args.init is not None else []
    for name, _ in _TRAIN_OPTIONS:  # every setting, defaults included: the run's full recipe
        command += ["--" + name.replace("_", "-"), str(getattr(args, name))]
    command += ["--seed", str(args.seed)]
    command += ["--local-points", str(args.local_points)] if sizes else []
    command += ["--region-bit"] if args.region_bit else []
    command += ["--surface-normals"] if args.surface_normals else []
    command = shlex.join(command)
    path = train_evaluator(args.labels, args.out, val=args.val, config=config,
                           evaluator_config=evaluator_config, progress=not args.no_progress,
                           command=command, init=args.init, overwrite=args.overwrite)
    print(f"{path}: the evaluator (history in {args.out / 'history.json'})")
    return 0


def _resume(args: argparse.Namespace) -> int:
    """``--resume``: the run's own labels and settings; any other given is refused."""
    from cgdf.train.evaluator import train_evaluator

    t = defaults(EvaluatorTrainConfig)
    unset = {**{name: t[name] for name, _ in _TRAIN_OPTIONS if name != "max_minutes"},
             "labels": None, "val": None, "init": None, "local_points": None,
             "region_bit": False, "surface_normals": False, "overwrite": False, "seed": 0}
    given = ["--" + name.replace("_", "-") for name, default in unset.items()
             if getattr(args, name) != default]
    if given:
        raise ValueError(f"--resume continues {args.out} with its recorded labels and settings; "
                         f"drop {', '.join(given)}")
    path = train_evaluator(None, args.out, config=EvaluatorTrainConfig(
        max_minutes=args.max_minutes), progress=not args.no_progress, resume=True)
    print(f"{path}: the evaluator (history in {args.out / 'history.json'})")
    return 0
