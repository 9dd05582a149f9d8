"""Event statistics: the Table I row of one run, with error bars, and the Fig. 9 density.

Table I of the paper lists, per system size N: the strain span ``gamma_m`` of the run, the
number of events ``N_e``, the rate ``R_e = N_e / ((N**2 - 2N) gamma_m)`` (events per bulk bubble
per unit strain), and the mean, standard deviation and median of ``x = dE / E_b``.  The paper
gives no uncertainties; here each number gets a bootstrap standard error.

Error bars
----------
Default: a **block bootstrap over strain**.  The strain window is cut into ``n_blocks`` equal
blocks; a replicate draws ``n_blocks`` blocks with replacement and recomputes every statistic
from the events *and the energy integral* of the drawn blocks (so ``E_b`` is resampled
consistently with ``dE``, and ``x = dE / E_b`` carries both errors).  Events are not
independent: a large drop is followed by a quiet reloading stretch, events cluster, and
``E_b`` drifts with the slow modes of the packing.  Resampling blocks much longer than the
correlation strain (the rearrangement strain, a few percent) keeps those correlations, so
the error is not underestimated; the Poisson error of ``N_e`` in particular is wrong when
events cluster.  The alternative ``method="events"`` resamples events independently (a plain
bootstrap), takes ``E_b`` as exact and uses the Poisson error ``sqrt(N_e)`` for the rate:
valid only if events are uncorrelated, useful as a comparison.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from .events import bubble_energy

__all__ = ["TableRow", "event_rate", "table_row", "log_binned_pdf", "plot_pdf"]


@dataclass(frozen=True)
class TableRow:
    """One row of Table I, with bootstrap standard errors (``*_err``).

    Attributes
    ----------
    n : int
        Bubbles per side.
    strain : float
        ``gamma_m``, the strain span of the analysed window.
    n_events : int
        ``N_e``.
    rate : float
        ``R_e = N_e / ((N**2 - 2N) gamma_m)``, per bulk bubble per unit strain.
    mean, std, median : float
        Of ``x = dE / E_b`` (``std`` with ddof = 1).
    e_b : float
        ``E_b = <E>_t / N**2`` in F0 <R>.
    method : str
        ``"block"`` or ``"events"``; ``n_boot`` replicates.
    """

    n: int
    strain: float
    n_events: int
    rate: float
    mean: float
    std: float
    median: float
    e_b: float
    rate_err: float
    mean_err: float
    std_err: float
    median_err: float
    e_b_err: float
    method: str = "block"
    n_boot: int = 0

    def to_dict(self) -> dict:
        """The JSON-facing keys (``n``, ``strain``, ``n_events``, ``rate``, ``mean``, ``std``,
        ``median``, ``e_b`` and their ``*_err``); NaN becomes ``None``."""
        d = asdict(self)
        d.pop("method")
        d.pop("n_boot")
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in d.items()}


def event_rate(n_events: int, n: int, strain: float) -> float:
    """``R_e = N_e / ((N**2 - 2N) gamma_m)``: events per bulk bubble per unit strain."""
    n_bulk = n * n - 2 * n
    if n_bulk <= 0 or not strain > 0:
        raise ValueError("event rate needs N > 2 and a positive strain span")
    return n_events / (n_bulk * strain)


def _moments(x: np.ndarray) -> tuple[float, float, float]:
    if x.size == 0:
        return np.nan, np.nan, np.nan
    std = float(np.std(x, ddof=1)) if x.size > 1 else np.nan
    return float(np.mean(x)), std, float(np.median(x))


def _block_integrals(time, energy, strain, edges):
    """Per-block ``int E dt`` and ``int dt`` (trapezoid segments assigned by mid strain)."""
    dt = np.diff(time)
    emid = 0.5 * (energy[1:] + energy[:-1])
    smid = 0.5 * (strain[1:] + strain[:-1])
    b = np.clip(np.searchsorted(edges, smid, side="right") - 1, 0, edges.size - 2)
    nb = edges.size - 1
    return np.bincount(b, emid * dt, nb), np.bincount(b, dt, nb)


def table_row(series, events: pd.DataFrame, *, n: int, method: str = "block",
              n_boot: int = 1000, n_blocks: int = 40, rng=None) -> TableRow:
    """The Table I row of one run with bootstrap errors.

    Parameters
    ----------
    series : DataFrame
        The analysed window of the run (columns ``time``, ``strain``, ``energy``), as used
        for detection; ``gamma_m`` is its strain span and ``E_b`` its time average.
    events : DataFrame
        From :func:`avalanche.events.detect_events` (columns ``dE``, ``strain_start``);
        censored rows, if any, are ignored.
    n : int
        Bubbles per side.
    method : {"block", "events"}
        Block bootstrap over strain (default; see the module docstring) or a plain bootstrap
        over events.
    n_boot : int
        Bootstrap replicates (0 gives NaN errors).
    n_blocks : int
        Number of equal strain blocks for ``method="block"``.
    rng : None, int or numpy.random.Generator
        Seed or generator for the resampling.

    Returns
    -------
    TableRow
    """
    rng = np.random.default_rng(rng)
    time = series["time"].to_numpy(np.float64)
    energy = series["energy"].to_numpy(np.float64)
    strain = series["strain"].to_numpy(np.float64)
    g0, g1 = float(np.min(strain)), float(np.max(strain))
    gamma_m = g1 - g0
    if not gamma_m > 0:
        raise ValueError("the strain does not advance over the series; no event rate")
    ev = events
    if "censored" in ev:
        ev = ev[~ev["censored"].to_numpy(bool)]
    de = ev["dE"].to_numpy(np.float64)
    e_b = bubble_energy(time, energy, n)
    x = de / e_b
    n_e = int(x.size)
    rate = event_rate(n_e, n, gamma_m)
    mean, std, median = _moments(x)
    nan = float("nan")
    errs = dict(rate_err=nan, mean_err=nan, std_err=nan, median_err=nan, e_b_err=nan)
    if method not in ("block", "events"):
        raise ValueError(f"method must be 'block' or 'events', got {method!r}")
    if n_boot > 1 and n_e > 0:
        reps = np.empty((n_boot, 5))
        if method == "block":
            if n_blocks < 2:
                raise ValueError("the block bootstrap needs n_blocks >= 2")
            edges = np.linspace(g0, g1, n_blocks + 1)
            ie, it = _block_integrals(time, energy, strain, edges)
            sb = np.clip(np.searchsorted(edges, ev["strain_start"].to_numpy(np.float64),
                                         side="right") - 1, 0, n_blocks - 1)
            order = np.argsort(sb, kind="stable")
            de_sorted = de[order]
            bounds = np.searchsorted(sb[order], np.arange(n_blocks + 1))
            for r in range(n_boot):
                pick = rng.integers(0, n_blocks, n_blocks)
                eb_r = ie[pick].sum() / it[pick].sum() / float(n) ** 2
                xr = np.concatenate([de_sorted[bounds[b]:bounds[b + 1]] for b in pick]) / eb_r
                reps[r] = (xr.size / ((n * n - 2 * n) * gamma_m), *_moments(xr), eb_r)
        else:
            for r in range(n_boot):
                xr = x[rng.integers(0, n_e, n_e)]
                reps[r] = (nan, *_moments(xr), nan)
        # nanstd: a block replicate can, rarely, hold fewer than two events
        se = np.nanstd(reps, axis=0, ddof=1) if method == "block" else np.std(reps, 0, ddof=1)
        errs = dict(rate_err=float(se[0]), mean_err=float(se[1]), std_err=float(se[2]),
                    median_err=float(se[3]), e_b_err=float(se[4]))
        if method == "events":
            errs["rate_err"] = float(np.sqrt(n_e)) / ((n * n - 2 * n) * gamma_m)
            errs["e_b_err"] = nan
    return TableRow(n=int(n), strain=gamma_m, n_events=n_e, rate=rate, mean=mean, std=std,
                    median=median, e_b=e_b, method=method, n_boot=int(n_boot), **errs)


def log_binned_pdf(x, *, bins_per_decade: float = 5.0, x_min: float | None = None,
                   x_max: float | None = None) -> pd.DataFrame:
    r"""Probability density of ``x`` (e.g. ``dE / E_b``) on logarithmic bins (Fig. 9).

    .. math:: P(x_k) = \frac{n_k}{n_\mathrm{tot}\,(b_{k+1} - b_k)}, \qquad
              \sigma_{P,k} = \frac{\sqrt{n_k}}{n_\mathrm{tot}\,(b_{k+1} - b_k)}

    with ``n_tot`` the number of positive values (so the density integrates to the fraction of
    events inside ``[x_min, x_max]``) and Poisson errors on the counts.

    Parameters
    ----------
    x : array_like, shape (n_events,)
        Positive sizes; non-positive values are ignored.
    bins_per_decade : float
        Bin density; edges are ``x_min * 10**(k / bins_per_decade)``.
    x_min, x_max : float, optional
        Range; default the smallest and largest positive value.

    Returns
    -------
    DataFrame, one row per bin
        ``left``, ``right`` (bin edges), ``center`` (geometric centre), ``count`` (int),
        ``density`` and ``density_err`` (per unit x).
    """
    v = np.asarray(x, dtype=np.float64)
    v = v[np.isfinite(v) & (v > 0)]
    cols = ["left", "right", "center", "count", "density", "density_err"]
    if v.size == 0:
        return pd.DataFrame(columns=cols)
    lo = float(x_min) if x_min is not None else float(v.min())
    hi = float(x_max) if x_max is not None else float(v.max())
    if not (0 < lo < hi):
        hi = lo * 10 ** (1.0 / bins_per_decade)  # a single value: one bin around it
    nbins = max(1, int(np.ceil(np.log10(hi / lo) * bins_per_decade - 1e-9)))
    edges = lo * 10.0 ** (np.arange(nbins + 1) / bins_per_decade)
    edges[-1] = max(edges[-1], hi) * (1 + 1e-12)  # include the largest value
    counts, _ = np.histogram(v, bins=edges)
    width = np.diff(edges)
    norm = v.size * width
    return pd.DataFrame({
        "left": edges[:-1], "right": edges[1:], "center": np.sqrt(edges[:-1] * edges[1:]),
        "count": counts.astype(np.int64), "density": counts / norm,
        "density_err": np.sqrt(counts) / norm,
    }, columns=cols)


def plot_pdf(tables_by_n: Mapping, ax=None, *, curves: Mapping | None = None):
    """Fig. 9 style plot: ``P(dE/E_b)`` on log-log axes, one curve per system size.

    matplotlib is imported here, not at module import; with ``ax=None`` a bare
    :class:`matplotlib.figure.Figure` is made (no pyplot, no global state), which can be saved
    with ``ax.figure.savefig(...)`` on any backend.

    Parameters
    ----------
    tables_by_n : mapping label -> DataFrame
        Tables from :func:`log_binned_pdf`, keyed by N (or any label).
    ax : matplotlib Axes, optional
    curves : mapping label -> (x, y), optional
        Model curves (e.g. fitted densities) drawn as lines.

    Returns
    -------
    matplotlib.axes.Axes
    """
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(5.0, 4.0))
        ax = fig.add_subplot(1, 1, 1)
    markers = "osD^v<>ph*"
    lowest = np.inf
    for k, (label, tab) in enumerate(tables_by_n.items()):
        t = tab[tab["count"] > 0]
        if len(t):
            lowest = min(lowest, float(t["density"].min()))
        ax.errorbar(t["center"], t["density"], yerr=t["density_err"],
                    fmt=markers[k % len(markers)], ms=4, mfc="none", capsize=0,
                    label=f"N = {label}" if isinstance(label, (int, np.integer)) else str(label))
    for label, (cx, cy) in (curves or {}).items():
        ax.plot(cx, cy, "-", lw=1, label=str(label))
    ax.set_xscale("log")
    ax.set_yscale("log")
    if np.isfinite(lowest):
        # a one-count bin has a Poisson bar down to zero: let it run to the frame, not -inf
        ax.set_ylim(bottom=lowest / 10.0)
    ax.set_xlabel(r"$\Delta E / E_b$")
    ax.set_ylabel(r"$P(\Delta E / E_b)$")
    ax.legend(frameon=False, fontsize="small")
    return ax
