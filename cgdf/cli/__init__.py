"""The ``cgdf`` command line: argparse subcommands all the way down. Each builds the configs its
options describe and calls a library function; a user's mistake is one line on stderr and
exit status 2."""

from __future__ import annotations

import argparse
import sys

import cgdf
from cgdf.cli import dataset, evaluate, evaluator, geometry, sample, train
from cgdf.commandline import HelpFormatter, dispatch


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cgdf", formatter_class=HelpFormatter,
        description="Constrained dual-arm grasp generation with SE(3) grasp diffusion fields.")
    parser.add_argument("--version", action="version", version=f"cgdf {cgdf.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in (sample, evaluate, train, evaluator, dataset, geometry):
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    return dispatch(make_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
