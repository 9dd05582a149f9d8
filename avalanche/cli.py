"""The ``avalanche`` command line.

Each subcommand lives in its own module ``avalanche/cmd_<name>.py`` exposing
``register(subparsers)``, which adds a parser whose ``func`` default takes the
parsed arguments and returns an exit code.  Errors that a user can mend are
raised as :class:`UsageError` and printed as one ``error: ...`` line on stderr;
``--debug`` re-raises them with the traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: Subcommand modules, in the order they appear in ``avalanche --help``.
COMMANDS = ("simulate", "detect", "fit", "table1", "melt")


class UsageError(Exception):
    """A problem with the user's input, reported without a traceback."""


class _Parser(argparse.ArgumentParser):
    """argparse with the project's one-line errors (no usage dump)."""

    def error(self, message):
        self.exit(2, f"error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="avalanche",
        description="Durian's bubble model: simulate sheared foams, detect and fit avalanches.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"avalanche.cmd_{name}")
        except ModuleNotFoundError as exc:  # a subcommand not written yet
            if exc.name != f"avalanche.cmd_{name}":
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UsageError, FileExistsError, FileNotFoundError, PermissionError, ValueError) as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except RuntimeError as exc:  # e.g. simcore.integrate.BlowUpError: the message says what to change
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
