"""Rearrangement events: the drops of the elastic energy (or stress) during steady shear.

Definition (docs/model.md, "Observables"; paper Sec. VI.B): an event is a maximal interval over
which the elastic energy ``E`` decreases.  It starts at a local maximum, ends at the next local
minimum, and its size is ``dE = E(start) - E(end) > 0``.  Sizes are reported in units of the
mean bubble energy ``E_b = <E>_t / N**2`` (the time average over the analysed run).

Two practical points make the literal definition well posed on recorded data:

* **Non-uniform sampling.**  The recorder stores every local extremum of ``E`` exactly plus
  samples at a fixed stride.  Detection here depends only on the *ordering of the values*, never
  on the spacing of the samples, and a sample that lies strictly inside a monotone stretch can
  never become an event boundary.  Therefore any subsample that keeps all local extrema (and
  both end points) gives the same events, with the same indices into the original steps.

* **A noise floor with hysteresis.**  In floating point, ``E`` summed over ``n_terms`` pair
  energies carries round-off noise even when nothing moves; without a floor, every ulp-level
  wiggle would be an "event".  A reversal of the direction of ``E`` is accepted only if it
  exceeds the floor ``delta`` (see :func:`noise_floor`): a drop counts only if ``dE > delta``,
  and a drop ends only when ``E`` rises by more than ``delta`` above its running minimum.  A
  noise-level rise inside a real drop therefore does not split it, and a noise-level dip inside a
  rise is not an event.  With ``delta = 0`` this is exactly the literal definition.

Ties: equal consecutive values neither start, split nor end an event.  When ``E`` sits on a
plateau at the top, the event starts at the *last* sample of the plateau (where the drop
begins); on a plateau at the bottom it ends at the *first* sample reaching the minimum.  So the
reported interval is the tightest one that contains the whole drop.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

__all__ = [
    "DEFAULT_THRESHOLD_FACTOR",
    "EVENT_COLUMNS",
    "estimate_n_terms",
    "noise_floor",
    "find_drops",
    "bubble_energy",
    "detect_events",
    "threshold_sensitivity",
]

#: Default ``c`` in ``delta = c * eps * max|E| * sqrt(n_terms)``.  The round-off of a recursive
#: float64 sum of ``n`` positive terms has a standard deviation of about
#: ``u * |E| * sqrt(n/3)`` (u = eps/2), so the difference of two samples has a spread of about
#: ``0.41 * eps * |E| * sqrt(n)``; c = 16 puts the floor near 40 of those standard deviations,
#: which allows for non-Gaussian tails and for summation orders that change when neighbour lists
#: are rebuilt, and is still ~1e-13 |E|, far below the smallest events of the paper
#: (1e-7 E_b = 1e-7 |E| / N**2, i.e. >= 1e-10 |E| for N <= 30).
DEFAULT_THRESHOLD_FACTOR = 16.0

#: Columns of the per-event table returned by :func:`detect_events`, in order.
EVENT_COLUMNS = (
    "start", "end", "step_start", "step_end", "time_start", "time_end",
    "strain_start", "strain_end", "energy_start", "energy_end", "dE", "x",
    "duration", "d_sigma", "censored",
)


def estimate_n_terms(n: int, dim: int = 2) -> int:
    """Upper estimate of the number of pair energies summed into ``E``.

    Parameters
    ----------
    n : int
        Bubbles per side (the system has ``n**dim`` bubbles).
    dim : int
        Spatial dimension, 2 or 3.

    Returns
    -------
    int
        ``(z_max / 2) * n**dim`` with the close-packed coordination ``z_max`` = 6 (2-D) or
        12 (3-D).  An overestimate only raises the floor by a square root, so it is safe.
    """
    z_half = 3 if dim == 2 else 6
    return int(z_half * int(n) ** int(dim))


def noise_floor(energy: np.ndarray, *, n_terms: int,
                factor: float = DEFAULT_THRESHOLD_FACTOR) -> float:
    r"""Round-off floor below which a change of ``E`` is not resolved.

    .. math:: \delta = c \, \varepsilon \, \max_t |E(t)| \, \sqrt{n_\mathrm{terms}}

    with ``eps = 2**-52`` the float64 machine epsilon.  Rationale: ``E`` is a sum of
    ``n_terms`` non-negative pair energies; the rounding errors of the partial sums behave like
    a random walk, giving an error of order ``eps * |E| * sqrt(n_terms)`` (the worst case grows
    like ``n_terms``, but is not reached in practice).  See ``docs/avalanches.md``.

    Parameters
    ----------
    energy : ndarray, shape (n_samples,)
        The series, in F0 <R>.
    n_terms : int
        Number of terms summed into each value (e.g. :func:`estimate_n_terms`).
    factor : float
        The safety factor ``c`` (dimensionless, >= 0).

    Returns
    -------
    float
        ``delta``, in the units of ``energy``.
    """
    if factor < 0:
        raise ValueError(f"threshold factor must be >= 0, got {factor}")
    e = np.asarray(energy, dtype=np.float64)
    if e.size == 0:
        return 0.0
    return float(factor * np.finfo(np.float64).eps * np.max(np.abs(e)) * np.sqrt(max(int(n_terms), 1)))


def _candidate_indices(x: np.ndarray) -> np.ndarray:
    """Indices that can possibly be an event boundary (see :func:`find_drops`).

    A confirmed maximum ``i`` has ``x[i-1] <= x[i] > x[i+1]`` and a confirmed minimum has
    ``x[i-1] > x[i] <= x[i+1]``; all other interior samples are dropped before the Python loop,
    which then runs over the local extrema only.  End points are always kept.
    """
    n = x.size
    if n <= 2:
        return np.arange(n)
    left, mid, right = x[:-2], x[1:-1], x[2:]
    is_max = (left <= mid) & (mid > right)
    is_min = (left > mid) & (mid <= right)
    inner = np.flatnonzero(is_max | is_min) + 1
    return np.concatenate(([0], inner, [n - 1]))


def find_drops(values: np.ndarray, threshold: float = 0.0, *, reduce: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Drops of a series, with hysteresis ``threshold`` (a "zig-zag" filter).

    The series is scanned once.  In a rising phase the running maximum is tracked (ties move
    it forward); the maximum is confirmed when a value falls more than ``threshold`` below it.
    In a falling phase the running minimum is tracked (ties do not move it); the minimum is
    confirmed when a value rises more than ``threshold`` above it.  Each (confirmed maximum,
    following minimum) pair is one drop.

    Parameters
    ----------
    values : ndarray, shape (n_samples,)
        The series in recorded order (only the order of the values matters, not the spacing).
    threshold : float
        Hysteresis ``delta >= 0`` in the units of ``values``: every returned drop has size
        ``> delta``, and reversals of size ``<= delta`` are ignored.
    reduce : bool
        Pre-select the possible extrema with NumPy (fast, default).  ``False`` runs the plain
        loop over every sample; both give identical results (kept for testing).

    Returns
    -------
    start, end : ndarray of int64, shape (n_drops,)
        Indices of the maximum that starts and the minimum that ends each drop.
    left_censored : ndarray of bool, shape (n_drops,)
        The drop was already under way at the first sample (no confirmed rise precedes it).
    right_censored : ndarray of bool, shape (n_drops,)
        The series ends before a rise confirms the end of the drop.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError("find_drops needs a 1-D series")
    if not np.all(np.isfinite(x)):
        raise ValueError("the series contains NaN or infinite values")
    if threshold < 0:
        raise ValueError(f"threshold must be >= 0, got {threshold}")
    idx = _candidate_indices(x) if reduce else np.arange(x.size)
    vals = x[idx].tolist()  # Python floats: the loop is scalar work
    ind = idx.tolist()
    d = float(threshold)
    starts: list[int] = []
    ends: list[int] = []
    rcens = False
    if not vals:
        e = np.zeros(0, dtype=np.int64)
        return e, e.copy(), np.zeros(0, bool), np.zeros(0, bool)
    # mode 0: undetermined; +1 rising (looking for a max); -1 falling (looking for a min)
    mode = 0
    cmax = cmin = 0  # positions in vals
    first_is_max = False
    for k in range(1, len(vals)):
        v = vals[k]
        if mode == 0:
            if v >= vals[cmax]:
                cmax = k
            if v < vals[cmin]:
                cmin = k
            if vals[cmax] - v > d and cmax < k:
                mode = -1
                first_is_max = True
                starts.append(cmax)
                cmin = k
            elif v - vals[cmin] > d and cmin < k:
                mode = 1
                cmax = k
        elif mode == 1:
            if v >= vals[cmax]:
                cmax = k
            elif vals[cmax] - v > d:
                mode = -1
                starts.append(cmax)
                cmin = k
        else:
            if v < vals[cmin]:
                cmin = k
            elif v - vals[cmin] > d:
                mode = 1
                ends.append(cmin)
                cmax = k
    if mode == -1:  # the series ended inside a drop
        ends.append(cmin)
        rcens = True
    n_d = len(starts)
    start = np.asarray([ind[s] for s in starts], dtype=np.int64)
    end = np.asarray([ind[e] for e in ends], dtype=np.int64)
    left = np.zeros(n_d, dtype=bool)
    right = np.zeros(n_d, dtype=bool)
    if n_d:
        left[0] = first_is_max
        right[-1] = rcens
    return start, end, left, right


def bubble_energy(time: np.ndarray, energy: np.ndarray, n: int) -> float:
    r"""Mean energy per bubble, ``E_b = <E>_t / N**2`` (docs/model.md, Observables).

    .. math:: E_b = \frac{1}{N^2 (t_1 - t_0)} \int_{t_0}^{t_1} E(t)\, dt

    evaluated with the trapezoid rule on the recorded (non-uniform) times, so that densely
    stored stretches (near extrema) do not get extra weight.

    Parameters
    ----------
    time : ndarray, shape (n_samples,)
        Times in tau_d, non-decreasing.
    energy : ndarray, shape (n_samples,)
        Elastic energy in F0 <R>.
    n : int
        Bubbles per side; the system holds ``N**2`` bubbles (walls included, as in the paper).

    Returns
    -------
    float
        ``E_b`` in F0 <R>.
    """
    t = np.asarray(time, dtype=np.float64)
    e = np.asarray(energy, dtype=np.float64)
    if t.shape != e.shape or t.ndim != 1 or t.size < 2:
        raise ValueError("bubble_energy needs two 1-D arrays of equal length >= 2")
    span = t[-1] - t[0]
    if not span > 0:
        raise ValueError("the time span of the series is zero; cannot time-average E")
    if np.any(np.diff(t) < 0):
        raise ValueError("times must be non-decreasing")
    return float(np.trapezoid(e, t) / span / float(n) ** 2)


def _as_frame(series) -> pd.DataFrame:
    if isinstance(series, pd.DataFrame):
        return series
    if isinstance(series, Mapping):
        return pd.DataFrame({k: np.asarray(v) for k, v in series.items()})
    raise TypeError("series must be a pandas DataFrame or a mapping of column name to array")


def detect_events(series, *, n: int | None = None, e_b: float | None = None,
                  on: str = "energy", threshold: float | None = None,
                  threshold_factor: float = DEFAULT_THRESHOLD_FACTOR,
                  n_terms: int | None = None, dim: int = 2,
                  keep_censored: bool = False) -> pd.DataFrame:
    """Detect rearrangement events in a recorded time series.

    Parameters
    ----------
    series : DataFrame or mapping of arrays, each shape (n_samples,)
        Columns ``energy`` (F0 <R>) and ``time`` (tau_d) are required; ``step`` (int),
        ``strain`` (dimensionless) and ``stress`` (F0) are used when present (else -1 / NaN).
        As returned by :func:`avalanche.runio.read_series`.  Rows in recorded order.
    n : int, optional
        Bubbles per side.  Needed for ``E_b`` (unless ``e_b`` is given) and for the default
        ``n_terms``.
    e_b : float, optional
        Energy scale for ``x = dE / E_b``; default :func:`bubble_energy` of this series.
    on : {"energy", "stress"}
        The series whose drops define the events.  ``"stress"`` detects stress drops (its own
        floor uses ``max|sigma|``); ``dE`` is still reported over the same interval.
    threshold : float, optional
        Absolute hysteresis in the units of the ``on`` series; overrides ``threshold_factor``.
    threshold_factor : float
        ``c`` of :func:`noise_floor`.
    n_terms : int, optional
        Terms summed in ``E``; default :func:`estimate_n_terms` ``(n, dim)``, or 1000 if ``n``
        is not given.
    dim : int
        Spatial dimension, for the default ``n_terms``.
    keep_censored : bool
        Keep a drop cut by the start or the end of the series (its true size is unknown).

    Returns
    -------
    DataFrame, one row per event, columns :data:`EVENT_COLUMNS`
        ``start``/``end``: row indices into ``series``; ``step_*``, ``time_*`` (tau_d),
        ``strain_*`` at both ends; ``energy_start``/``energy_end`` and ``dE = E(start) - E(end)``
        (F0 <R>); ``x = dE / E_b``; ``duration = time_end - time_start`` (tau_d);
        ``d_sigma = sigma(start) - sigma(end)`` (F0, positive for a stress drop);
        ``censored``.  The frame's ``attrs`` record ``threshold``, ``e_b``, ``n``, ``on``.
    """
    df = _as_frame(series)
    for col in ("energy", "time"):
        if col not in df:
            raise ValueError(f"series lacks the column {col!r}")
    if on not in ("energy", "stress"):
        raise ValueError(f"on must be 'energy' or 'stress', got {on!r}")
    energy = df["energy"].to_numpy(dtype=np.float64)
    time = df["time"].to_numpy(dtype=np.float64)
    m = energy.size
    step = df["step"].to_numpy(dtype=np.int64) if "step" in df else np.full(m, -1, np.int64)
    strain = df["strain"].to_numpy(dtype=np.float64) if "strain" in df else np.full(m, np.nan)
    stress = df["stress"].to_numpy(dtype=np.float64) if "stress" in df else np.full(m, np.nan)
    target = energy if on == "energy" else stress
    if on == "stress" and not np.all(np.isfinite(stress)):
        raise ValueError("on='stress' needs a finite 'stress' column")
    if threshold is None:
        nt = n_terms if n_terms is not None else (estimate_n_terms(n, dim) if n else 1000)
        threshold = noise_floor(target, n_terms=nt, factor=threshold_factor)
    if e_b is None and n is not None and m >= 2:
        e_b = bubble_energy(time, energy, n)
    start, end, lc, rc = find_drops(target, threshold)
    cens = lc | rc
    if not keep_censored:
        keep = ~cens
        start, end, cens = start[keep], end[keep], cens[keep]
    de = energy[start] - energy[end]
    out = pd.DataFrame({
        "start": start, "end": end,
        "step_start": step[start], "step_end": step[end],
        "time_start": time[start], "time_end": time[end],
        "strain_start": strain[start], "strain_end": strain[end],
        "energy_start": energy[start], "energy_end": energy[end],
        "dE": de,
        "x": de / e_b if e_b else np.full(de.size, np.nan),
        "duration": time[end] - time[start],
        "d_sigma": stress[start] - stress[end],
        "censored": cens,
    }, columns=list(EVENT_COLUMNS))
    out.attrs.update(threshold=float(threshold), e_b=float(e_b) if e_b else float("nan"),
                     n=n, on=on)
    return out


def threshold_sensitivity(series, *, n: int, factors: Sequence[float] = (
        0.0, 1.0, 4.0, 16.0, 64.0, 256.0, 1e3, 1e4, 1e5, 1e6),
        n_terms: int | None = None, dim: int = 2) -> pd.DataFrame:
    """How the event count and sizes depend on the noise-floor factor.

    A plateau of ``n_events`` and ``median_x`` over several decades of the factor shows that
    the floor separates noise from physics; a steady drift of ``n_events`` at small factors is
    round-off noise being counted.

    Parameters
    ----------
    series : DataFrame or mapping of arrays
        As for :func:`detect_events`.
    n : int
        Bubbles per side.
    factors : sequence of float
        Values of ``c`` to try.
    n_terms, dim
        As for :func:`detect_events`.

    Returns
    -------
    DataFrame
        Columns ``factor``, ``threshold`` (F0 <R>), ``threshold_x`` (the threshold / E_b),
        ``n_events``, ``median_x``, ``mean_x``, ``min_x``.
    """
    df = _as_frame(series)
    e_b = bubble_energy(df["time"].to_numpy(np.float64), df["energy"].to_numpy(np.float64), n)
    rows = []
    for c in factors:
        ev = detect_events(df, n=n, e_b=e_b, threshold_factor=float(c), n_terms=n_terms, dim=dim)
        x = ev["x"].to_numpy()
        rows.append({
            "factor": float(c), "threshold": ev.attrs["threshold"],
            "threshold_x": ev.attrs["threshold"] / e_b, "n_events": int(x.size),
            "median_x": float(np.median(x)) if x.size else np.nan,
            "mean_x": float(np.mean(x)) if x.size else np.nan,
            "min_x": float(np.min(x)) if x.size else np.nan,
        })
    return pd.DataFrame(rows)
