"""``avalanche fit``: maximum-likelihood fits of P(dE/E_b) and a Fig. 9 style figure.

Inputs are run files (events are detected as in ``avalanche detect``) or per-event tables
(``.csv``/``.parquet`` with a column ``x`` = dE/E_b, as written by ``detect -o``).  The inputs of
one N are pooled into one data set (an input that does not say its N is one on its own), and
all the sets pooled once more when there are several.  Printed per data set:

* the power law with exponential cutoff on the whole range (tau, x_c with parametric-bootstrap
  intervals, KS distance and bootstrap p value);
* the pure power law with the CSN minimum-KS x_min;
* an exponential on the events above the mean (the paper's "exp(-0.2 dE/E_b) above");
* likelihood-ratio tests: cutoff vs pure power law (nested), cutoff vs exponential (nested,
  tau = 0), and Vuong's test power law vs exponential, all on the whole range.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np
import pandas as pd

from simcore.settings import check_positive

from .cli import UsageError, check_output
from .events import DEFAULT_THRESHOLD_FACTOR
from .numfmt import fmt_pm
from .progress import Progress
from .stats import log_binned_pdf, plot_pdf

__all__ = ["register", "fit_summary", "save_figure"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fit", help="fit the event-size distribution (power law with cutoff, power law, "
                    "exponential) and draw P(dE/E_b)",
        description="Maximum-likelihood fits of the distribution of x = dE/E_b, with "
                    "parametric-bootstrap intervals, KS goodness of fit and likelihood-ratio "
                    "tests (see docs/avalanches.md).")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="run files (.h5) or event tables (.csv/.parquet with a column x)")
    p.add_argument("--figure", metavar="PNG", help="write a Fig. 9 style plot of P(dE/E_b)")
    p.add_argument("--xmin", default=None,
                   help="lower end of the cutoff fit: a number, or 'ks' for the CSN scan "
                        "(default: the smallest event)")
    p.add_argument("--bootstrap", type=int, default=200, metavar="B",
                   help="parametric-bootstrap replicates for the intervals (default 200)")
    p.add_argument("--gof", type=int, default=100, metavar="B",
                   help="bootstrap replicates for the KS p value (default 100; 0 = skip)")
    p.add_argument("--level", type=float, default=0.95, help="confidence level (default 0.95)")
    p.add_argument("--threshold-factor", type=float, default=None, metavar="F",
                   help=f"noise floor factor for run-file inputs (default {DEFAULT_THRESHOLD_FACTOR:g})")
    p.add_argument("--skip-strain", type=float, default=None, metavar="S",
                   help="discard the first S of strain of run-file inputs (default 0)")
    p.add_argument("--bins-per-decade", type=float, default=5.0, help="for the figure")
    p.add_argument("--json", action="store_true", help="print a JSON list instead of text")
    p.add_argument("--seed", type=int, default=12345, help="seed of the bootstraps (fixed by default: the same input prints the same intervals)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --figure file")
    p.set_defaults(func=run)


def check_figure(path, overwrite):
    """Refuse, before any work, a figure path that cannot be written, without a suffix matplotlib draws
    (it would append one to a bare name), or that exists without ``--overwrite``."""
    from matplotlib.backend_bases import FigureCanvasBase

    check_output(path, "figure")
    ext = os.path.splitext(path)[1][1:].lower()
    kinds = FigureCanvasBase.get_supported_filetypes()
    if ext not in kinds:
        what = f"matplotlib cannot write '.{ext}' files" if ext else "the name has no suffix"
        raise UsageError(f"figure {path}: {what} (give one of {', '.join(sorted(kinds))})")
    if os.path.exists(path) and not overwrite:
        raise UsageError(f"{path} exists; pass --overwrite to replace it")


#: the suffixes of the event tables ``fit`` reads (anything else is a run file)
TABLE_SUFFIXES = (".csv", ".parquet", ".pq")


def _read_input(path: str, args) -> tuple[list[tuple[str, np.ndarray]], set[tuple[str, str]] | None]:
    """The data sets of one input (label, dE/E_b) and the runs its events come from, as pairs of fingerprints
    ``(run, run_start)`` (:func:`.cmd_detect.run_fingerprint`, :func:`.cmd_detect.run_start_fingerprint`; the
    start is empty in a table written before that column); None for a table without a ``run`` column."""
    suffix = os.path.splitext(path)[1].lower()
    if suffix in TABLE_SUFFIXES:
        if not os.path.exists(path):
            raise FileNotFoundError(f"no such event table: {path}")
        if suffix == ".csv":
            try:
                df = pd.read_csv(path, dtype={"run": str, "run_start": str})  # digits only stay a string
            except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
                raise UsageError(f"cannot read {path} as CSV: {e}") from None
        else:
            try:
                df = pd.read_parquet(path)
            except ImportError:
                raise UsageError("reading Parquet needs pyarrow; use .csv") from None
        if "x" not in df:
            raise UsageError(f"{path} has no column 'x' (dE/E_b); write it with "
                             "`avalanche detect RUN -o events.csv`")
        if "censored" in df:
            df = df[~df["censored"].astype(bool)]
        x = pd.to_numeric(df["x"], errors="coerce").to_numpy(np.float64)
        bad = ~(np.isfinite(x) & (x > 0))
        if bad.any():
            raise UsageError(f"{path}: {int(bad.sum())} of its {x.size} values of x (dE/E_b) are not finite numbers "
                             f"> 0, the first in data row {int(np.argmax(bad)) + 1}")
        df = df.assign(x=x)
        runs = None
        if "run" in df:
            start = df["run_start"] if "run_start" in df else pd.Series("", index=df.index)
            keep = df["run"].notna()
            runs = set(zip(df["run"][keep].astype(str), start[keep].fillna("").astype(str)))
        if "n" in df and df["n"].nunique() > 0:
            return [(f"N = {int(k)}", g["x"].to_numpy(np.float64))
                    for k, g in df.groupby("n", sort=True)], runs
        return [(os.path.basename(path), df["x"].to_numpy(np.float64))], runs
    from .cmd_detect import load_events

    params, _, events = load_events(path, threshold_factor=args.threshold_factor,
                                    skip=args.skip_strain)
    return [(f"N = {params['n']}", events["x"].to_numpy(np.float64))], \
        set(zip(events["run"], events["run_start"]))


def fit_summary(x: np.ndarray, *, xmin=None, n_boot: int = 200, n_gof: int = 100,
                level: float = 0.95, rng=None) -> dict:
    """All fits of one data set, as a plain dict (see the module docstring).

    Parameters
    ----------
    x : ndarray, shape (n_events,)
        Sizes dE/E_b.
    xmin : float, "ks" or None
        For the cutoff fit and the tests; see :class:`avalanche.fits.Fit`.
    n_boot, n_gof : int
        Bootstrap replicates for the intervals and for the KS p value.
    level : float
    rng : None, int or numpy.random.Generator
    """
    from .fits import Fit  # scipy.optimize and scipy.stats: imported when a fit is made, not with the CLI

    rng = np.random.default_rng(rng)
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x) & (x > 0)]
    out: dict = {"n_events": int(x.size)}
    f = Fit(x, xmin=xmin)
    t = f.truncated_power_law
    tpl = {"xmin": t.xmin, "n": t.n, "tau": t.params["tau"], "x_c": t.params["x_c"],
           "ks": t.ks, "level": level}
    if n_boot > 1:
        b = f.bootstrap("truncated_power_law", n_boot=n_boot, level=level, rng=rng)
        tpl.update(tau_ci=b.interval["tau"], x_c_ci=b.interval["x_c"],
                   tau_se=b.se["tau"], x_c_se=b.se["x_c"])
    if n_gof > 0:
        tpl["gof_p"] = f.goodness_of_fit("truncated_power_law", n_boot=n_gof, rng=rng).p
    out["truncated_power_law"] = tpl
    try:
        fk = Fit(x, xmin="ks")
        pl = fk.power_law
        out["power_law_csn"] = {"xmin": pl.xmin, "n": pl.n, "alpha": pl.params["alpha"],
                                "alpha_se": pl.sigma["alpha"], "ks": pl.ks}
    except ValueError as exc:
        out["power_law_csn"] = {"error": str(exc)}
    mean = float(np.mean(x))
    try:
        fe = Fit(x, xmin=mean)
        e = fe.exponential
        ex = {"xmin": mean, "n": e.n, "lam": e.params["lam"], "lam_se": e.sigma["lam"],
              "ks": e.ks}
        if n_boot > 1:
            ex["lam_ci"] = fe.bootstrap("exponential", n_boot=n_boot, level=level,
                                        rng=rng).interval["lam"]
        out["exponential_above_mean"] = ex
    except ValueError as exc:
        out["exponential_above_mean"] = {"error": str(exc)}
    tests = {}
    for a, b_ in (("truncated_power_law", "power_law"), ("truncated_power_law", "exponential"),
                  ("power_law", "exponential")):
        lr = f.compare(a, b_)
        tests[f"{a} vs {b_}"] = {"R": lr.R, "normalized": lr.normalized,
                                 "p_vuong": lr.p_vuong, "p_nested": lr.p_nested}
    out["tests"] = tests
    out["_fit"] = f
    return out


def save_figure(path: str, groups: list[tuple[str, np.ndarray]], summaries: list[dict], *,
                bins_per_decade: float = 5.0) -> None:
    """Fig. 9 style figure: log-binned P(x) per data set and the fitted cutoff law(s)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 4.2))
    FigureCanvasAgg(fig)  # the Agg canvas, chosen here: no pyplot, no global backend switch
    ax = fig.add_subplot(1, 1, 1)
    tables = {label: log_binned_pdf(x, bins_per_decade=bins_per_decade) for label, x in groups}
    curves = {}
    lo = min(float(np.min(x[x > 0])) for _, x in groups if np.any(x > 0))
    hi = max(float(np.max(x)) for _, x in groups)
    s = summaries[-1]  # the pooled fit when there are several sets
    f = s["_fit"]
    t = s["truncated_power_law"]
    lo = max(lo, t["xmin"])
    grid = np.clip(np.logspace(np.log10(lo), np.log10(hi), 200), lo, hi)
    # the fitted density is normalised on x >= xmin; rescale by the share of events there
    share = t["n"] / s["n_events"]
    curves[f"fit: tau = {t['tau']:.2f}, x_c = {t['x_c']:.2g}"] = (
        grid, share * f.pdf("truncated_power_law", grid))
    plot_pdf(tables, ax=ax, curves=curves)
    fig.tight_layout()
    fig.savefig(path, dpi=150)


def _fmt_ci(v, ci):
    return f"{v:.4g} [{ci[0]:.4g}, {ci[1]:.4g}]" if ci else f"{v:.4g}"


def _print_summary(label: str, s: dict) -> None:
    t = s["truncated_power_law"]
    print(f"== {label}: {s['n_events']} events")
    pct = f"{100 * t['level']:g}%"
    gof = f", p = {t['gof_p']:.3g}" if "gof_p" in t else ""
    print(f"  power law with cutoff, x >= {t['xmin']:.3g} (n = {t['n']}): "
          f"tau = {_fmt_ci(t['tau'], t.get('tau_ci'))}, "
          f"x_c = {_fmt_ci(t['x_c'], t.get('x_c_ci'))} ({pct} bootstrap), "
          f"KS D = {t['ks']:.3g}{gof}")
    pl = s["power_law_csn"]
    if "error" in pl:
        print(f"  power law (CSN x_min): {pl['error']}")
    else:
        print(f"  power law (CSN x_min), x >= {pl['xmin']:.3g} (n = {pl['n']}): "
              f"alpha = {fmt_pm(pl['alpha'], pl['alpha_se'])}, KS D = {pl['ks']:.3g}")
    ex = s["exponential_above_mean"]
    if "error" in ex:
        print(f"  exponential above the mean: {ex['error']}")
    else:
        print(f"  exponential above the mean, x >= {ex['xmin']:.3g} (n = {ex['n']}): "
              f"lambda = {_fmt_ci(ex['lam'], ex.get('lam_ci'))}, KS D = {ex['ks']:.3g}")
    for name, r in s["tests"].items():
        nested = "" if not math.isfinite(r["p_nested"]) else f", nested p = {r['p_nested']:.3g}"
        print(f"  LR {name}: R = {r['R']:.4g}, Vuong z = {r['normalized']:.3g}, "
              f"p = {r['p_vuong']:.3g}{nested}")


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items() if not k.startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def run(args: argparse.Namespace) -> int:
    xmin = args.xmin
    if xmin is not None and xmin != "ks":
        try:
            xmin = float(xmin)
        except ValueError:
            raise UsageError(f"--xmin must be a number or 'ks', got {args.xmin!r}") from None
    if isinstance(xmin, float):
        check_positive("--xmin", xmin)
    if not 0 < args.level < 1:
        raise UsageError("--level must lie in (0, 1)")
    if args.bootstrap < 0 or args.gof < 0:
        raise UsageError("--bootstrap and --gof must be >= 0")
    tables = all(os.path.splitext(p)[1].lower() in TABLE_SUFFIXES for p in args.inputs)
    given = [f for f, v in (("--threshold-factor", args.threshold_factor), ("--skip-strain", args.skip_strain))
             if v is not None]
    if tables and given:
        raise UsageError(f"{', '.join(given)} {'applies' if len(given) == 1 else 'apply'} to run-file inputs, "
                         "and every input is an event table (detected already)")
    args.threshold_factor = DEFAULT_THRESHOLD_FACTOR if args.threshold_factor is None else args.threshold_factor
    args.skip_strain = 0.0 if args.skip_strain is None else args.skip_strain
    check_positive("--threshold-factor", args.threshold_factor, allow_zero=True)
    check_positive("--skip-strain", args.skip_strain, allow_zero=True)
    check_positive("--bins-per-decade", args.bins_per_decade)
    if args.figure:
        check_figure(args.figure, args.overwrite)
    seen = {}
    for path in args.inputs:
        key = os.path.realpath(path)
        if key in seen:
            raise UsageError(f"{path} is given twice (as {seen[key]}): its events would be pooled twice")
        seen[key] = path
    groups: list[tuple[str, np.ndarray]] = []
    source: dict[str, str] = {}  # run fingerprint -> the first input that holds its events
    starts: dict[str, str] = {}  # the fingerprint of a run's start -> the first input that holds such a run
    for path in args.inputs:
        sets_of, runs = _read_input(path, args)
        if runs is None and len(args.inputs) > 1:
            print(f"warning: {path} has no column 'run': fit cannot tell whether another input holds events of the "
                  "same run", file=sys.stderr)
        for fp, start in sorted(runs or ()):
            if fp in source:
                raise UsageError(f"{source[fp]} and {path} hold the events of the same run (fingerprint {fp}): "
                                 "they would be pooled twice")
            if start and start in starts:
                where = f"{path} holds" if starts[start] == path else f"{starts[start]} and {path} hold"
                raise UsageError(f"{where} events of one run, one of them a longer copy of the other (the same "
                                 f"first samples, fingerprint {start}): the events of their common part would be "
                                 "pooled twice")
            source[fp] = path
            if start:
                starts[start] = path
        groups.extend(sets_of)
    # merge sets with the same label (e.g. several runs of one N)
    merged: dict[str, list[np.ndarray]] = {}
    for label, x in groups:
        merged.setdefault(label, []).append(x)
    groups = [(k, np.concatenate(v)) for k, v in merged.items()]
    rng = np.random.default_rng(args.seed)
    sets = list(groups)
    if len(groups) > 1:
        sets.append(("pooled", np.concatenate([x for _, x in groups])))
    summaries = []
    bar = Progress(len(sets), "fit")
    try:
        for k, (label, x) in enumerate(sets):
            bar(k, f"{label}: {x.size} events, {args.bootstrap} + {args.gof} bootstrap replicates")
            if np.count_nonzero(np.isfinite(x) & (x > 0)) < 10:
                raise UsageError(f"{label}: fewer than 10 events, nothing to fit")
            s = fit_summary(x, xmin=xmin, n_boot=args.bootstrap, n_gof=args.gof, level=args.level,
                            rng=rng)
            s["label"] = label
            summaries.append(s)
    finally:
        bar.close()
    if args.json:
        print(json.dumps([_jsonable(s) for s in summaries]))
    else:
        for s in summaries:
            _print_summary(s["label"], s)
    if args.figure:
        save_figure(args.figure, groups, summaries, bins_per_decade=args.bins_per_decade)
        if not args.json:
            print(f"figure written to {args.figure}")
    return 0
