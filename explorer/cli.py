"""The ``cgdf-explore`` command line."""

from __future__ import annotations

import argparse
import sys

from explorer import __version__


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cgdf-explore",
        description="Replay and compare cgdf sampling runs (MCAP run logs) in the rerun viewer.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"cgdf-explore {__version__}")
    parser.add_argument("runs", nargs="*", metavar="RUN.mcap", help="run logs to replay")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    if not args.runs:
        parser.print_help()
        return 0
    # The MCAP run log and its reader arrive with the samplers; until then say so plainly.
    print(
        "cgdf-explore: error: this version cannot replay runs yet (the MCAP run log lands with "
        "the samplers)",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    sys.exit(main())
