"""``avalanche detect``: events of one run and its Table I row.

Example::

    avalanche detect run.h5                       # the Table I row, with bootstrap errors
    avalanche detect run.h5 --json -o events.csv  # machine-readable row + per-event table
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys

import numpy as np
import pandas as pd

from simcore.settings import check_positive

from .cli import UsageError, check_output
from .events import DEFAULT_THRESHOLD_FACTOR, detect_events
from .numfmt import fmt_pm
from .runio import read_parameters, read_series
from .stats import table_row

__all__ = ["register", "load_events", "run_fingerprint", "run_start_fingerprint", "skip_strain",
           "write_table"]

#: strain blocks of the block bootstrap when ``--blocks`` is not given
DEFAULT_BLOCKS = 40


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "detect", help="detect rearrangement events in a run and print its Table I row",
        description="Detect the energy-drop events of one run file and print N, gamma_m, N_e, "
                    "R_e and the mean, standard deviation and median of dE/E_b, each with a "
                    "bootstrap error (see docs/avalanches.md).")
    p.add_argument("run", help="run file (.h5)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("-o", "--output", metavar="EVENTS",
                   help="write the per-event table (.csv, or .parquet if pyarrow is installed; its columns: "
                        "docs/avalanches.md, \"The events table\")")
    p.add_argument("--overwrite", action="store_true", help="replace an existing EVENTS file")
    p.add_argument("--threshold-factor", type=float, default=DEFAULT_THRESHOLD_FACTOR,
                   metavar="F", help="noise floor factor c in c*eps*max|E|*sqrt(n_terms) "
                                     f"(default {DEFAULT_THRESHOLD_FACTOR:g})")
    p.add_argument("--skip-strain", type=float, default=0.0, metavar="S",
                   help="discard the first S of strain (start-up transient; default 0)")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="B",
                   help="bootstrap replicates for the error bars (default 1000; 0 = none)")
    p.add_argument("--method", choices=("block", "events"), default="block",
                   help="block bootstrap over strain (default) or plain bootstrap over events")
    p.add_argument("--blocks", type=int, default=None, metavar="K",
                   help=f"number of strain blocks for the block bootstrap (default {DEFAULT_BLOCKS})")
    p.add_argument("--seed", type=int, default=12345, help="seed of the bootstrap (fixed by default: the same input prints the same errors)")
    p.set_defaults(func=run)


def skip_strain(series: pd.DataFrame, strain: float) -> pd.DataFrame:
    """The rows with ``strain >= strain[0] + S`` (the steady-state window)."""
    check_positive("--skip-strain", strain, allow_zero=True)
    if strain == 0:
        return series
    g = series["strain"].to_numpy(np.float64)
    keep = g >= g[0] + strain
    if keep.sum() < 2:
        raise UsageError(f"--skip-strain {strain} leaves no data (the run spans "
                         f"{g.max() - g.min():g} of strain)")
    return series.loc[keep].reset_index(drop=True)


def load_events(path, *, threshold_factor: float, skip: float):
    """Read a run, cut the transient and detect its events.

    Returns
    -------
    params : dict
    window : DataFrame
        The analysed part of the series.
    events : DataFrame
        Per-event table, with the extra columns ``n`` (bubbles per side), ``run``
        (:func:`run_fingerprint`) and ``run_start`` (:func:`run_start_fingerprint`).
    """
    params = read_parameters(path)
    _warn_if_not_table1(path, params)
    n = params["n"]
    dim = int(params.get("dim", 2))
    series = read_series(path)
    if len(series) < 2:
        raise UsageError(f"{os.fspath(path)} holds fewer than two samples")
    window = skip_strain(series, skip)
    events = detect_events(window, n=n, threshold_factor=threshold_factor, dim=dim)
    attrs = dict(events.attrs)
    events = events.assign(n=n, run=run_fingerprint(series), run_start=run_start_fingerprint(series))
    events.attrs.update(attrs)
    return params, window, events


def run_fingerprint(series: pd.DataFrame) -> str:
    """The identity of a run's record: 16 hex digits of the SHA-256 of its steps and energies (the whole
    series, before any ``--skip-strain``).  Two copies of one run, or runs that repeat it bit for bit,
    have the same fingerprint: the same events."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(series["step"].to_numpy(), dtype="<i8").tobytes())
    h.update(np.ascontiguousarray(series["energy"].to_numpy(), dtype="<f8").tobytes())
    return h.hexdigest()[:16]


#: the samples at the start of a run's record that :func:`run_start_fingerprint` hashes
RUN_START_SAMPLES = 16


def run_start_fingerprint(series: pd.DataFrame) -> str:
    """:func:`run_fingerprint` of the first :data:`RUN_START_SAMPLES` samples: the same for a run and a longer
    copy of it (resumed, or run again to a larger strain), which share their start bit for bit, so that
    ``fit`` does not pool the events of their common part twice.  Runs that differ in seed, rate or
    integrator differ from the first step on.  A record shorter than that is hashed whole, so its longer
    copy is not caught (such a run holds hardly any events)."""
    return run_fingerprint(series.iloc[:RUN_START_SAMPLES])


def _warn_if_not_table1(path, params) -> None:
    """Say on stderr when a run's events are not those of a finished steady shear (issue 14, item 4)."""
    name = os.fspath(path)
    protocol = params.get("protocol")
    if protocol not in (None, "steady-shear"):
        print(f"warning: {name} is a {protocol} run; its energy drops are not the steady-shear events of "
              "Table I", file=sys.stderr)
    if params.get("stopped"):
        print(f"warning: {name} stopped at a failed step ({params['stopped']}); the numbers cover what it "
              "recorded before it", file=sys.stderr)
    elif not params.get("complete", True):
        print(f"warning: {name} is incomplete (interrupted or still running; continue it with avalanche "
              f"simulate --resume {name}); the numbers cover what it has recorded so far", file=sys.stderr)


def write_table(df: pd.DataFrame, path: str) -> None:
    """Write ``df`` as CSV or Parquet, chosen by the suffix of ``path``."""
    suffix = os.path.splitext(path)[1].lower()
    if suffix == ".csv":
        df.to_csv(path, index=False)
    elif suffix in (".parquet", ".pq"):
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise UsageError("writing Parquet needs pyarrow (pip install pyarrow); "
                             "or write .csv instead") from None
        df.to_parquet(path, index=False)
    else:
        raise UsageError(f"unknown table format {suffix!r} for {path}; use .csv or .parquet")


def _pm(v, e, fmt):
    """``v ± e`` as :func:`avalanche.numfmt.fmt_pm` prints it; ``v`` alone (in ``fmt``) without an error."""
    if e is None or not math.isfinite(e) or e <= 0:
        return format(v, fmt)
    return fmt_pm(v, e)


def run(args: argparse.Namespace) -> int:
    if args.bootstrap < 0:
        raise UsageError("--bootstrap must be >= 0")
    check_positive("--threshold-factor", args.threshold_factor, allow_zero=True)
    check_positive("--skip-strain", args.skip_strain, allow_zero=True)
    if args.blocks is not None and args.method != "block":
        raise UsageError("--blocks applies to the block bootstrap (--method block) only")
    if args.blocks is None:
        args.blocks = DEFAULT_BLOCKS
    if args.blocks < 1:
        raise UsageError(f"--blocks must be >= 1, got {args.blocks}")
    if args.output:
        check_output(args.output, "events table")
        if os.path.exists(args.output) and not args.overwrite:
            raise UsageError(f"{args.output} exists; pass --overwrite to replace it")
    params, window, events = load_events(args.run, threshold_factor=args.threshold_factor,
                                         skip=args.skip_strain)
    n = params["n"]
    if args.output:
        write_table(events, args.output)
        print(f"wrote {len(events)} events to {args.output}", file=sys.stderr if args.json else sys.stdout)
    row = table_row(window, events, n=n, method=args.method, n_boot=args.bootstrap,
                    n_blocks=args.blocks, rng=args.seed)
    if args.json:
        print(json.dumps(row.to_dict()))
        return 0
    print(f"{args.run}: threshold {events.attrs['threshold']:.3g} F0<R> "
          f"(factor {args.threshold_factor:g}), E_b = {_pm(row.e_b, row.e_b_err, '.5g')}, "
          f"errors: {row.method} bootstrap, {row.n_boot} replicates")
    head = ["N", "gamma_m", "N_e", "R_e", "<dE>/E_b", "std", "median"]
    vals = [str(row.n), f"{row.strain:.4g}", str(row.n_events),
            _pm(row.rate, row.rate_err, ".3f"), _pm(row.mean, row.mean_err, ".3f"),
            _pm(row.std, row.std_err, ".3f"), _pm(row.median, row.median_err, ".3f")]
    widths = [max(len(h), len(v)) for h, v in zip(head, vals)]
    print("  ".join(h.rjust(w) for h, w in zip(head, widths)))
    print("  ".join(v.rjust(w) for v, w in zip(vals, widths)))
    return 0
