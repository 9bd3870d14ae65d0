"""argparse pieces shared by ``cgdf`` and ``cgdf-explore``: the help formatter, subcommands with a
default, and the defaults of a config dataclass. Light to import (no torch)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Mapping


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default after its help unless it has none (``None``, ``False``)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        default = action.default
        if default is None or default is False or default == []:
            return action.help
        return super()._get_help_string(action)


class _AnyName(Mapping):
    """The subcommand table as argparse's ``choices``, accepting any first word (the default
    subcommand takes the ones that name no subcommand)."""

    def __init__(self, table: dict) -> None:
        self.table = table

    def __contains__(self, name: object) -> bool:
        return True

    def __getitem__(self, name: str):
        return self.table[name]

    def __iter__(self):
        return iter(self.table)

    def __len__(self) -> int:
        return len(self.table)


class SubcommandsWithDefault(argparse._SubParsersAction):
    """Subcommands where a first word that names none of them runs the default one, so that
    ``cgdf eval RUN.mcap`` is ``cgdf eval run RUN.mcap`` beside ``cgdf eval table``. The default
    subcommand's options follow its first argument."""

    def __init__(self, *args, default_command: str | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.default_command = default_command
        if default_command is not None:
            self.choices = _AnyName(self._name_parser_map)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        if self.default_command and values and values[0] not in self._name_parser_map:
            values = [self.default_command, *values]
        super().__call__(parser, namespace, values, option_string)


def subcommands(parser: argparse.ArgumentParser, dest: str, *, default: str | None = None,
                required: bool = True):
    """``parser``'s subcommands (``default`` runs when the first word names none of them)."""
    return parser.add_subparsers(dest=dest, metavar="COMMAND", required=required,
                                 action=SubcommandsWithDefault, default_command=default)


def add_command(sub, name: str, help: str, **kwargs) -> argparse.ArgumentParser:
    """A subcommand parser with the shared formatter and its help as its description."""
    parser = sub.add_parser(name, help=help, description=help, formatter_class=HelpFormatter,
                            **kwargs)
    parser.set_defaults(prog=parser.prog)  # the leaf command's name, for its error messages
    return parser


def dispatch(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parses ``argv`` and runs the chosen command's ``func``; with no command, prints the help.
    A user's mistake (``ValueError``, ``FileNotFoundError``) is one line on stderr, status 2;
    Ctrl-C one line, status 130 (commands close what they were writing on the way out)."""
    args = parser.parse_args(_with_default_command(parser, sys.argv[1:] if argv is None
                                                   else list(argv)))
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"{args.prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{args.prog}: interrupted", file=sys.stderr)
        return 130


def _with_default_command(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``argv`` with the default subcommand put first when it starts with one of that
    subcommand's options (``cgdf-explore --summary`` is ``cgdf-explore replay --summary``, which
    then names what is missing)."""
    own = {s for a in parser._actions for s in a.option_strings}
    for action in parser._actions:
        if isinstance(action, SubcommandsWithDefault) and action.default_command:
            if argv and argv[0].startswith("-") and argv[0] not in own:
                return [action.default_command, *argv]
    return argv


def defaults(cls) -> dict:
    """Each field's default of the dataclass ``cls`` (a default factory is called)."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out
