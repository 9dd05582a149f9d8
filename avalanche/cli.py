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
import os
import re
import socket
import sys
from urllib.parse import urlsplit

#: Subcommand modules, in the order they appear in ``avalanche --help``.
COMMANDS = ("simulate", "detect", "fit", "table1", "melt", "ramp", "flow")


class UsageError(Exception):
    """A problem with the user's input, reported without a traceback."""


def check_output(path, what="output"):
    """Refuse, before any work, an output file that cannot be written: a directory, or one in a directory
    that does not exist or is not writable."""
    if os.path.isdir(path):
        raise UsageError(f"{what} {path} is a directory")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise UsageError(f"cannot write {what} {path}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise UsageError(f"cannot write {what} {path}: directory {directory} is not writable")


def check_output_dir(path, what="output directory"):
    """Refuse, before any work, a directory that neither exists writable nor can be created (its nearest
    existing ancestor must be a writable directory)."""
    here = os.path.abspath(path)
    while not os.path.exists(here):
        here = os.path.dirname(here)
    if not os.path.isdir(here) or not os.access(here, os.W_OK):
        raise UsageError(f"cannot write {what} {path}: {here} is not a writable directory")


def add_overwrite_argument(p) -> None:
    """``--overwrite``: a reproduction replaces the tables and figures it finds in ``--out-dir`` only when given it."""
    p.add_argument("--overwrite", action="store_true",
                   help="replace the tables and figures of an earlier run in --out-dir (default: refuse)")


def check_outputs(out_dir, names, overwrite):
    """Refuse, before any work, to replace any of the files ``names`` in ``out_dir`` without ``--overwrite``."""
    there = [os.path.join(out_dir, n) for n in names if os.path.exists(os.path.join(out_dir, n))]
    if there and not overwrite:
        more = f" (and {len(there) - 1} more of this command's outputs)" if len(there) > 1 else ""
        raise UsageError(f"{there[0]} exists{more}; pass --overwrite to replace them, or choose another --out-dir")


def check_scheduler(address, timeout=5.0):
    """Refuse, before any work, a Dask scheduler address where nothing listens (None and 'serial' pass)."""
    if address in (None, "serial"):
        return
    url = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = url.hostname, url.port or 8786
        socket.create_connection((host, port), timeout=timeout).close()
    except (OSError, ValueError) as exc:
        raise UsageError(f"no Dask scheduler answers at {address} ({exc})") from None


def add_sweep_arguments(p, figure: str) -> None:
    """The options every rheology reproduction shares: the packing (--n, --phi, --w), where the run
    files and results go, the Dask scheduler, --json and --no-figures (checked by :func:`check_sweep`)."""
    p.add_argument("--n", type=int, default=12, help="bubbles per side (default 12, as the paper)")
    p.add_argument("--phi", type=float, default=1.0, help="gas fraction (default 1.0)")
    p.add_argument("--w", type=float, default=0.75, help="radius distribution width (default 0.75)")
    p.add_argument("--runs-dir", default=os.path.join("data", "results", "runs"),
                   help="where run files live (default data/results/runs)")
    p.add_argument("--out-dir", default=os.path.join("data", "results"),
                   help="where the tables and figures go (default data/results)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, or 'serial' (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--no-figures", action="store_true", help=f"skip {figure}")
    add_overwrite_argument(p)


def check_sweep(args):
    """The checks every reproduction sweep shares: the packing's phi and w, --out-dir, --runs-dir and
    --scheduler, before any work."""
    if args.n < 3:
        raise UsageError("--n must be >= 3")
    from simcore.system import PHI_MAX

    if not 0 < args.phi <= PHI_MAX or not 0 <= args.w < 1:
        raise UsageError(f"--phi must lie in (0, {PHI_MAX:g}] and --w in [0, 1)")
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be >= 1")
    check_output_dir(args.out_dir)
    check_output_dir(args.runs_dir, "runs directory")
    check_scheduler(args.scheduler)


#: a negative number, exponent notation included ('-1e-4'), taken as an option's value, not as an option
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class _Parser(argparse.ArgumentParser):
    """argparse with the project's one-line errors (no usage dump), and with values such as ``--rate -1e-4``
    read as negative numbers (argparse's own rule knows only ``-1`` and ``-0.5``: no command has an option
    that looks like a number, so nothing else is meant by such a word)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message):
        self.exit(2, f"error: {message} (see '{self.prog} --help')\n")


def _version() -> str:
    from . import __version__

    return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="avalanche",
        description="Durian's bubble model: simulate sheared foams, detect and fit avalanches.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--version", action="version", version=f"avalanche {_version()}")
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
    for p in sub.choices.values():  # --debug after the command too (SUPPRESS: it keeps the value given before)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors")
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
    # ``python -m avalanche.cli``: run the imported module's main, whose UsageError is the one the
    # subcommands raise (this file, run as __main__, defines a second class of that name)
    from avalanche.cli import main as _main

    sys.exit(_main())
