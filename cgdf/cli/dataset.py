"""``cgdf dataset make | split | info | regions``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cgdf.cli.options import add_command, progress_argument, seed_argument, subcommands
from cgdf.data.labelling import LabelConfig
from cgdf.data.make import DEFAULT_HOLDOUT


def register(sub) -> None:
    dataset = add_command(sub, "dataset", "generate and inspect DA²-style grasp datasets")
    dsub = subcommands(dataset, "dataset_command")
    make = add_command(dsub, "make", "label procedural objects and mesh files into one h5 per "
                                     "object")
    make.add_argument("--out", required=True, help="output directory (resumable)")
    make.add_argument("--procedural", type=int, default=0, help="procedural objects to generate")
    make.add_argument("--meshes", action="append", default=[], metavar="GLOB",
                      help="mesh files to label (OBJ/STL/PLY/GLB); repeatable")
    make.add_argument("--pybullet", type=int, default=None, metavar="N",
                      help="also label the pybullet_data corpus: curated meshes + N random_urdfs")
    make.add_argument("--scale-rule", default="da2", choices=("da2", "fit", "none"),
                      help="mesh-file scaling: da2 (rescale if over 1 unit), fit (always into "
                           "0.6-1.0 m), none")
    make.add_argument("--pairs", type=int, default=LabelConfig().target_pairs,
                      help="dual-arm pairs per object")
    _holdout_argument(make)
    make.add_argument("--workers", type=int, default=1, help="worker processes")
    make.add_argument("--overwrite", action="store_true",
                      help="recompute every object, also where --out was made with other "
                           "settings (refused without it)")
    make.add_argument("--shard", default="0/1", metavar="I/N",
                      help="label only objects I, I+N, I+2N, ... (one command per machine)")
    seed_argument(make)
    progress_argument(make)
    make.set_defaults(func=_make)
    split = add_command(dsub, "split", "rewrite split.json over every finished file (after "
                                       "shards)")
    split.add_argument("dir", help="dataset directory")
    _holdout_argument(split)
    seed_argument(split)
    split.set_defaults(func=_split)
    info = add_command(dsub, "info", "counts and quality histograms of a file")
    info.add_argument("file", help="grasp file (.h5), ours or DA²'s")
    info.add_argument("--mesh-dir", help="where a DA² file's mesh lives")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=_info)
    _register_regions(dsub)


def _register_regions(dsub) -> None:
    from cgdf.train.region_settings import RegionSettings

    d = RegionSettings()
    regions = add_command(dsub, "regions", "draw random target regions on each object's cloud, "
                                           "each with its on-region grasps (VCGS training data)")
    regions.add_argument("dir", help="dataset directory (from `cgdf dataset make`)")
    regions.add_argument("--out", help="where the region files go (resumable; default "
                                       "DIR/regions)")
    regions.add_argument("--per-object", type=int, default=d.per_object,
                         help="regions drawn per object (those holding no grasp are dropped)")
    regions.add_argument("--points", type=int, default=d.points,
                         help="surface points of the cloud the regions are drawn on")
    regions.add_argument("--knn", type=int, default=d.knn, help="points of a kNN region")
    regions.add_argument("--radius-share", type=float, default=d.radius_share,
                         help="share of regions grown as a ball of radius U(0, half the cloud's "
                              "box diagonal) instead")
    regions.add_argument("--distance", type=float, default=d.distance,
                         help="a grasp is on a region when its centre is within this (m) of a "
                              "region point")
    regions.add_argument("--min-quality", type=float, default=d.min_quality,
                         help="only arms of pairs with 0.5 FC + 0.4 Dex + 0.1 Tor at least this")
    regions.add_argument("--overwrite", action="store_true",
                         help="redo every object, also where --out was made otherwise (refused "
                              "without it)")
    seed_argument(regions)
    progress_argument(regions)
    regions.set_defaults(func=_regions)


def _holdout_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--holdout", default=",".join(DEFAULT_HOLDOUT),
                   help="comma-separated categories held out as the test_category split")


def _holdout(text: str) -> tuple[str, ...]:
    return tuple(c for c in text.split(",") if c)


def _make(args: argparse.Namespace) -> int:
    import glob

    from cgdf.data.make import make_dataset, object_specs, shard

    if args.procedural < 0 or args.workers < 1 or args.pairs < 1:
        raise ValueError("--procedural must be >= 0, --workers and --pairs >= 1")
    meshes = []
    for pattern in args.meshes:
        found = sorted(glob.glob(pattern, recursive=True))
        if not found:
            raise FileNotFoundError(f"--meshes {pattern!r} matches no file")
        meshes += found
    if args.pybullet is not None:
        from cgdf.objects.external import pybullet_corpus

        meshes += [str(p) for p in pybullet_corpus(args.pybullet)]
    specs = object_specs(args.procedural, meshes, args.seed, args.scale_rule)
    if not specs:
        raise ValueError("nothing to do: give --procedural N, --meshes GLOB or --pybullet N")
    index, _, count = args.shard.partition("/")
    if not (index.isdigit() and count.isdigit()):
        raise ValueError(f"--shard: expected I/N, got {args.shard!r}")
    specs = shard(specs, int(index), int(count))
    results = make_dataset(args.out, specs, workers=args.workers,
                           config=LabelConfig(target_pairs=args.pairs),
                           holdout=_holdout(args.holdout), seed=args.seed,
                           progress=not args.no_progress, overwrite=args.overwrite)
    _print_make_summary(args.out, results)
    return 0


def _print_make_summary(out: str, results) -> None:
    done = [r for r in results if r.status == "done"]
    skipped = sum(r.status == "skipped" for r in results)
    rejected = [r for r in results if r.status == "rejected"]
    seconds = sum(r.seconds for r in done)
    print(f"{out}: {len(done)} labelled, {skipped} already done, {len(rejected)} rejected; "
          f"{sum(r.pairs for r in done)} pairs in {seconds:.1f} s of labelling")
    for r in rejected[:10]:
        print(f"  rejected {r.name}: {r.reason}")
    if len(rejected) > 10:
        print(f"  ... {len(rejected) - 10} more in {out}/rejected.jsonl")


def _split(args: argparse.Namespace) -> int:
    from cgdf.data.make import write_split

    root = Path(args.dir)
    if not (root / "grasps").is_dir():
        raise FileNotFoundError(f"{root}: not a dataset directory (no grasps/)")
    doc = write_split(root, holdout=_holdout(args.holdout), seed=args.seed)
    counts = ", ".join(f"{k} {len(v)}" for k, v in doc.items() if isinstance(v, list)
                       and k != "holdout_categories")
    print(f"{root / 'split.json'}: {counts}")
    return 0


def _info(args: argparse.Namespace) -> int:
    from cgdf.data.grasp_file import read_grasp_file
    from cgdf.data.info import format_summary, summarize

    summary = summarize(read_grasp_file(args.file, args.mesh_dir))
    print(json.dumps(summary, indent=1) if args.json else format_summary(summary))
    return 0


def _regions(args: argparse.Namespace) -> int:
    from cgdf.train.region_data import make_regions, regions_dir
    from cgdf.train.region_settings import RegionSettings

    settings = RegionSettings(points=args.points, per_object=args.per_object, knn=args.knn,
                              radius_share=args.radius_share, distance=args.distance,
                              min_quality=args.min_quality, seed=args.seed)
    results = make_regions(args.dir, args.out, settings=settings, progress=not args.no_progress,
                           overwrite=args.overwrite)
    done = [r for r in results if r.status == "done"]
    rejected = [r for r in results if r.status == "rejected"]
    empty = sum(r.regions == 0 for r in done)
    print(f"{regions_dir(args.dir, args.out)}: {len(done)} objects done "
          f"({sum(r.regions for r in done)} regions kept, {sum(r.dropped for r in done)} dropped "
          f"for holding no grasp{f', {empty} objects left without one' if empty else ''}), "
          f"{sum(r.status == 'skipped' for r in results)} already done, {len(rejected)} "
          "rejected")
    for r in rejected[:10]:
        print(f"  rejected {r.name}: {r.reason}")
    return 0
