"""``cgdf train --arch vcgs``: the VCGS baseline's options and run. It shares ``--steps``,
``--max-minutes``, ``--lr``, ``--batch-objects``, ``--grasps-per-object`` (grasps per region),
``--seed``, ``--config``, ``--device``, ``--resume`` and ``--overwrite`` with the energy models
and refuses the options that only they use."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cgdf.commandline import defaults
from cgdf.train.config import MiningConfig, TrainConfig
from cgdf.train.vcgs_config import VcgsTrainConfig

GRASP_ORIGINS = ("region", "cloud")
"""The choices of :attr:`cgdf.model.vcgs.VcgsConfig.grasp_origin` (kept here: no torch)."""

SHARED = {"steps": "steps", "max_minutes": "max_minutes", "lr": "lr",
          "batch_objects": "batch_objects", "grasps_per_object": "grasps_per_region",
          "seed": "seed"}
"""TrainConfig field -> VcgsTrainConfig field, for the options both arches take."""

_VCGS_OPTIONS = (
    ("--regions", "regions", str, "region files (default DATA/regions, from `cgdf dataset "
                                  "regions DATA`)"),
    ("--beta", "beta", float, "weight of the KL term against the control-point reconstruction"),
    ("--regions-per-object", "regions_per_object", int, "regions per object and step"),
    ("--cloud-points", "cloud_points", int, "points of each training cloud"),
)


def vcgs_arguments(train: argparse.ArgumentParser) -> None:
    """The options only ``--arch vcgs`` takes (without a default, so that a given one can be
    told from none)."""
    d = defaults(VcgsTrainConfig)
    g = train.add_argument_group("VCGS baseline (--arch vcgs only)")
    for flag, dest, kind, text in _VCGS_OPTIONS:
        shown = f" (default {d[dest]})" if dest in d else ""
        g.add_argument(flag, dest=f"vcgs_{dest}", type=kind, default=argparse.SUPPRESS,
                       help=text + shown, metavar=flag[2:].upper().replace("-", "_"))
    g.add_argument("--grasp-origin", dest="vcgs_grasp_origin", choices=GRASP_ORIGINS,
                   default=argparse.SUPPRESS,
                   help="decode grasp centres from the region's mean point (region, the "
                        "default) or from the cloud's centre (cloud, as VCGS)")


def run_arch(args: argparse.Namespace) -> str:
    """The architecture to train: ``--arch``, else (with ``--resume``) the one of
    ``OUT/last.pt``, else ``cgdf``."""
    if "arch" in args:
        return args.arch
    last = Path(args.out) / "last.pt"
    if args.resume and last.is_file():
        from cgdf.model.checkpoint import checkpoint_arch, read_checkpoint

        return checkpoint_arch(read_checkpoint(last))
    return "cgdf"


def refuse_vcgs_options(args: argparse.Namespace) -> None:
    """Raises ``ValueError`` where a VCGS-only option was given to another arch."""
    given = [flag for flag, dest, _, _ in _VCGS_OPTIONS if f"vcgs_{dest}" in args]
    given += ["--grasp-origin"] if "vcgs_grasp_origin" in args else []
    if given:
        raise ValueError(f"{', '.join(given)} {'applies' if len(given) == 1 else 'apply'} to "
                         "--arch vcgs only")


def _energy_only_options(args: argparse.Namespace, options) -> list[str]:
    """The energy-model training options given other values than their defaults."""
    top, mining = defaults(TrainConfig), defaults(MiningConfig)
    changed = []
    for flag, name, _ in options:
        group, _, field = name.rpartition(".")
        if not group and field in SHARED:
            continue
        if getattr(args, name) != (mining if group else top)[field]:
            changed.append(flag)
    return changed


def vcgs_train_config(args: argparse.Namespace) -> VcgsTrainConfig:
    """The :class:`VcgsTrainConfig` the shared and the VCGS options describe."""
    values = {ours: getattr(args, theirs) for theirs, ours in SHARED.items()}
    for _, dest, _, _ in _VCGS_OPTIONS:
        if f"vcgs_{dest}" in args and dest != "regions":
            values[dest] = getattr(args, f"vcgs_{dest}")
    return VcgsTrainConfig(**values)


def train_vcgs(args: argparse.Namespace, options) -> int:
    """Trains the VCGS sampler into ``--out``; ``options`` are the energy models' training
    options (``(flag, dest, help)``), refused where changed."""
    refused = [f"--{n.replace('_', '-')}" for n in ("energy_scaling", "plane_resolution")
               if n in args]
    refused += [flag for flag, given in (("--init", args.init), ("--rerun", args.rerun)) if given]
    refused += _energy_only_options(args, options)
    if refused:
        raise ValueError(f"{', '.join(refused)} {'does' if len(refused) == 1 else 'do'} not "
                         "apply to --arch vcgs")
    from dataclasses import replace

    from cgdf.model.vcgs import vcgs_preset
    from cgdf.train.vcgs import VcgsTrainer

    model_config = vcgs_preset(getattr(args, "config", "small"))
    if "vcgs_grasp_origin" in args:
        model_config = replace(model_config, grasp_origin=args.vcgs_grasp_origin)
    trainer = VcgsTrainer(args.data, args.out, model_config,
                          vcgs_train_config(args), regions=getattr(args, "vcgs_regions", None),
                          device=args.device, resume=args.resume, overwrite=args.overwrite)
    result = trainer.run(progress=not args.no_progress)
    print(json.dumps(result))
    print(f"{args.out}/model.pt: step {result['step']} (a VCGS sampler: "
          "cgdf.model.vcgs.load_vcgs and sample_vcgs)")
    return 0
