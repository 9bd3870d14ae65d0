"""The ``cgdf-explore`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cgdf.commandline import HelpFormatter, add_command, dispatch, subcommands
from cgdf.outputs import check_outputs, require_suffix
from explorer import __version__


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cgdf-explore", formatter_class=HelpFormatter,
        description="Replay and compare cgdf sampling runs (MCAP run logs) in the rerun viewer. "
                    "`cgdf-explore diff A.mcap B.mcap` prints how two runs differ.")
    parser.add_argument("--version", action="version", version=f"cgdf-explore {__version__}")
    sub = subcommands(parser, "command", default="replay", required=False)
    replay = add_command(sub, "replay", "replay runs into one recording (the default: "
                                        "`cgdf-explore RUN.mcap ...`)")
    replay.add_argument("runs", nargs="+", metavar="RUN.mcap", help="run logs to replay")
    replay.add_argument("--save", metavar="OUT.rrd", help="write the recording (with blueprint)")
    replay.add_argument("--overwrite", action="store_true", help="replace an existing --save file")
    replay.add_argument("--spawn", action="store_true", help="open the native rerun viewer")
    replay.add_argument("--serve", action="store_true",
                        help="serve the web viewer (from the rerun wheel) on 127.0.0.1 only")
    replay.add_argument("--web-port", type=int, default=9090, help="web viewer port (--serve)")
    replay.add_argument("--grpc-port", type=int, default=9876, help="data port (--serve)")
    replay.add_argument("--summary", action="store_true",
                        help="print a table per run and per step range")
    replay.add_argument("--json", action="store_true", help="print the summary as JSON")
    replay.add_argument("--colour", "--color", choices=("status", "energy"), default="status",
                        help="marker colours: each grasp's final status, or e′ on one scale "
                             "for all steps and runs")
    replay.add_argument("--track", nargs="+", default=[], metavar="[REGION:]GRASP",
                        help="follow these grasps over all steps: center paths and energies")
    replay.add_argument("--marker-every", type=int, default=1,
                        help="replay gripper markers every N steps")
    replay.set_defaults(func=_explore)
    diff = add_command(sub, "diff", "how two runs differ: settings, contents, then steps")
    diff.add_argument("a", metavar="A.mcap")
    diff.add_argument("b", metavar="B.mcap")
    diff.add_argument("--json", action="store_true", help="print JSON")
    diff.set_defaults(func=_diff)
    return parser


def main(argv: list[str] | None = None) -> int:
    return dispatch(make_parser(), argv)


def _explore(args: argparse.Namespace) -> int:
    from explorer.recording import RecordingOptions, Track
    from explorer.runs import load_runs
    from explorer.stats import run_stats

    if not (args.save or args.spawn or args.serve or args.summary or args.json):
        raise ValueError("nothing to do: give --save OUT.rrd, --spawn, --serve or --summary")
    require_suffix("--save", args.save, ".rrd")
    check_outputs({"--save": args.save}, {f"run {i + 1}": p for i, p in enumerate(args.runs)},
                  overwrite=args.overwrite)
    options = RecordingOptions(colour=args.colour, marker_every=args.marker_every,
                               tracks=[Track.parse(t) for t in args.track])
    runs = load_runs(args.runs)
    stats = [run_stats(r.log) for r in runs]
    workdir = None
    if args.serve:
        from explorer.serve import make_workdir

        workdir = make_workdir()
    try:
        rrd = Path(args.save) if args.save else (workdir / "explore.rrd" if workdir else None)
        if rrd or args.spawn:
            _record(runs, stats, options, rrd, args.spawn)
            if args.save:  # on stderr when stdout carries JSON
                print(f"{args.save}: {len(runs)} run(s): "
                      + ", ".join(f"/{r.key} ({r.label})" for r in runs)
                      + f"; open with: rerun {args.save}",
                      file=sys.stderr if args.json else sys.stdout)
        if args.summary or args.json:
            _print_summaries(runs, stats, args.json)
        if workdir is not None:
            from explorer.serve import serve

            what = ", ".join(r.label for r in runs)
            return serve(rrd, args.web_port, args.grpc_port, workdir=workdir, what=what)
    finally:  # the temporary recording and viewer log, whatever ended the command
        if workdir is not None:
            import shutil

            shutil.rmtree(workdir, ignore_errors=True)
    return 0


def _record(runs, stats, options, out: Path | None, spawn: bool) -> None:
    """The recording, written under a temporary name and renamed once complete (a failure
    leaves no half-written ``out``, and an existing one untouched)."""
    from cgdf.outputs import StagedFile
    from explorer.recording import build_recording

    staged = None if out is None else StagedFile(out, overwrite=True)  # checked by the caller
    try:
        stream = build_recording(runs, stats, options, staged and staged.partial, spawn=spawn)
        stream.flush()
        stream.disconnect()
    except BaseException:
        if staged is not None:
            staged.abandon()
            staged.partial.unlink(missing_ok=True)
        raise
    if staged is not None:
        staged.commit()


def _print_summaries(runs, stats, as_json: bool) -> None:
    from explorer.compare import compare, format_compare, format_summary, summary, to_json

    sums = {r.key: summary(r, s) for r, s in zip(runs, stats)}
    pair = compare(runs[0], runs[1], stats[0], stats[1]) if len(runs) == 2 else None
    if as_json:
        print(to_json({"runs": sums, **({"compare": pair} if pair else {})}))
        return
    print("\n\n".join(format_summary(s) for s in sums.values()))
    if pair:
        print("\n" + format_compare(pair))


def _diff(args: argparse.Namespace) -> int:
    from explorer.compare import compare, format_compare, to_json
    from explorer.runs import load_runs
    from explorer.stats import run_stats

    a, b = load_runs([args.a, args.b])
    c = compare(a, b, run_stats(a.log), run_stats(b.log))
    print(to_json(c) if args.json else format_compare(c))
    return 0


if __name__ == "__main__":
    sys.exit(main())
