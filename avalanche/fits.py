r"""Maximum-likelihood fits of event-size distributions.

Pure functions first (densities, CDFs, log-likelihoods, estimators, samplers, tests), then a
:class:`Fit` object that ties them together for one data set -- the useful half of the
``powerlaw`` package's design, without its global state: nothing is plotted or configured at
import, and every sampler and bootstrap takes ``rng`` (None, int or Generator).

Candidate distributions, all continuous on ``x >= x_min``:

``power_law``
    :math:`p(x) = \frac{\alpha - 1}{x_\min} (x / x_\min)^{-\alpha}`, ``alpha > 1``.
    MLE :math:`\hat\alpha = 1 + n / \sum \ln(x_i/x_\min)` with standard error
    :math:`(\hat\alpha - 1)/\sqrt{n}`; ``x_min`` by minimising the Kolmogorov-Smirnov distance
    (Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009), Sec. 3).
``truncated_power_law``
    :math:`p(x) = x^{-\tau} e^{-x/x_c} / Z`, with
    :math:`Z = x_c^{1-\tau}\,\Gamma(1-\tau, x_\min/x_c)` (upper incomplete gamma function).
    Any real ``tau`` (the paper's 0.7, and tau <= 0) and ``x_c > 0``.  MLE by numerical
    optimisation; depends on the data only through ``n``, ``sum ln x`` and ``sum x``.
``exponential``
    :math:`p(x) = \lambda e^{-\lambda (x - x_\min)}`, MLE :math:`1/\hat\lambda = \bar x - x_\min`.

Tests: KS goodness of fit with a (semi-)parametric bootstrap p value (CSN Sec. 4), Vuong's
normalised log-likelihood ratio for non-nested pairs (Vuong, Econometrica 57, 307 (1989); CSN
Sec. 5), and the likelihood-ratio test for nested pairs (chi-squared with one degree of
freedom, with the Self & Liang half-weight when the nested point is on the boundary, as
``1/x_c = 0`` is for power law inside truncated power law).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import llvmlite.binding as llvm
import numba
import numpy as np
from numba.extending import get_cython_function_address
from scipy import optimize, special, stats

from simcore.config import jit

__all__ = [
    "MODELS", "log_upper_gamma", "upper_gamma",
    "powerlaw_logpdf", "powerlaw_cdf", "fit_powerlaw", "fit_powerlaw_xmin", "sample_powerlaw",
    "truncated_powerlaw_logpdf", "truncated_powerlaw_cdf", "truncated_powerlaw_lognorm",
    "fit_truncated_powerlaw", "sample_truncated_powerlaw",
    "exponential_logpdf", "exponential_cdf", "fit_exponential", "sample_exponential",
    "ks_distance", "vuong_test", "nested_lr_test",
    "FitResult", "BootstrapResult", "GofResult", "LRTest", "Fit",
]

MODELS = ("power_law", "truncated_power_law", "exponential")

# --------------------------------------------------------------------------------------------
# The upper incomplete gamma function for any real s (no mpmath)
# --------------------------------------------------------------------------------------------


def _log_gamma_cf(s: float, z: np.ndarray) -> np.ndarray:
    """log Gamma(s, z) from the continued fraction (modified Lentz), any real s, z >~ 1.

    Gamma(s,z) = e^-z z^s / (z+1-s- 1(1-s)/(z+3-s- 2(2-s)/(z+5-s- ...)))
    (Numerical Recipes 6.2.7); it converges for all z > 0 and fast once z is of order 1 or
    larger, which is where it is used.
    """
    tiny = 1e-300
    b = z + 1.0 - s
    c = np.full_like(z, 1.0 / tiny)
    d = 1.0 / b
    h = d.copy()
    for i in range(1, 2000):
        an = -i * (i - s)
        b = b + 2.0
        d = an * d + b
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = b + an / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        delta = d * c
        h = h * delta
        if np.all(np.abs(delta - 1.0) < 1e-16):
            break
    return -z + s * np.log(z) + np.log(h)


def _log_gamma_small_z(s: float, z: np.ndarray) -> np.ndarray:
    """log Gamma(s, z) for s < 1 and 0 < z < 1, uniformly in s (integers included).

    Gamma(s, z) = Gamma(s, 1) + int_z^1 t^(s-1) e^-t dt, and expanding e^-t,
    int_z^1 ... = sum_k (-1)^k / k! * (1 - z^(s+k)) / (s+k).  Each bracket is evaluated as
    -expm1((s+k) ln z) / (s+k), whose limit at s+k = 0 is -ln z, so nothing is singular at
    integer s (where Gamma(s) and the lower function both diverge and cancel).  The terms with
    s+k < 0 shrink by a factor of about z each and those with s+k > 0 like 1/k!, so the
    alternating sum loses at most a digit or two.
    """
    lz = np.log(z)
    kmax = 25 + max(0, math.ceil(-s))
    total = np.zeros_like(z)
    fact = 1.0
    for k in range(kmax + 1):
        if k:
            fact *= k
        c = s + k
        if c == 0.0:
            br = -lz
        else:
            br = -np.expm1(c * lz) / c
        total += ((-1.0) ** k / fact) * br
    g1 = math.exp(float(_log_gamma_cf(s, np.array([1.0]))[0]))
    return np.log(g1 + total)


def _log_gamma_scalar(s: float, z: float) -> float:
    """Scalar twin of :func:`log_upper_gamma` (the likelihood's hot path), compiled (:func:`_log_gamma_compiled`):
    the same floating-point operations and special functions as :func:`_log_gamma_python`, so the same bits.
    A result that is not finite is computed again by :func:`_log_gamma_python`, which raises where plain
    floats do (a domain error, an overflow)."""
    if not _COMPILED:
        return _log_gamma_python(s, z)
    v = _log_gamma_compiled(s, z)
    return v if math.isfinite(v) else _log_gamma_python(s, z)


def _external(name: str, nargs: int):
    """scipy.special's ``name`` as a C function (its ``cython_special`` module) that compiled code calls by a
    symbol of its own (``avalanche_<name>``), so the functions that call it are cached like any other.  Its C
    signature is ``double (double, ..., int __pyx_skip_dispatch)``: the calls pass 0 for the last argument."""
    llvm.add_symbol(f"avalanche_{name}", get_cython_function_address("scipy.special.cython_special", name))
    return numba.types.ExternalFunction(f"avalanche_{name}", numba.float64(*(numba.float64,) * nargs, numba.int32))


try:
    _GAMMAINCC = _external("gammaincc", 2)
    _GAMMALN = _external("gammaln", 1)
    #: whether :func:`_log_gamma_scalar` takes the compiled twin: a SciPy whose ``cython_special`` does not
    #: export the two functions leaves the likelihood in plain Python (the same bits, slower)
    _COMPILED = True
except (ImportError, ValueError, AttributeError, KeyError):
    _GAMMAINCC = _GAMMALN = None
    _COMPILED = False


@jit
def _log_gamma_compiled(s, z):
    """:func:`log_upper_gamma`'s three regimes for one ``z`` (``Gamma(s, 1)`` of the small-``z`` series by the
    continued fraction, as there); NaN or an infinity where plain Python floats would raise."""
    if z >= max(1.0, s + 1.0):
        return _log_gamma_cf_scalar(s, z)
    if s < 1.0 and z < 1.0:
        return _log_gamma_series_scalar(s, z, math.exp(_log_gamma_cf_scalar(s, 1.0)))
    return math.log(_GAMMAINCC(s, z, 0)) + _GAMMALN(s, 0)


@jit
def _log_gamma_cf_scalar(s, z):
    """``log Gamma(s, z)`` by the Legendre continued fraction (modified Lentz), where ``z >= max(1, s + 1)`` and for
    ``Gamma(s, 1)``, ``s < 1``, as :func:`_log_gamma_cf` (its array twin) takes them."""
    tiny = 1e-300
    b = z + 1.0 - s
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 5000):
        an = -i * (i - s)
        b += 2.0
        d = an * d + b
        if abs(d) < tiny:
            d = tiny
        c = b + an / c
        if abs(c) < tiny:
            c = tiny
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return -z + s * math.log(z) + math.log(h)


@jit
def _log_gamma_series_scalar(s, z, g1):
    """``log(Gamma(s, 1) + sum_k ...)`` for ``s < 1``, ``z < 1``, ``g1 = Gamma(s, 1)`` (:func:`_log_gamma_small_z`,
    its array twin)."""
    lz = math.log(z)
    total = 0.0
    fact = 1.0
    sign = 1.0
    for k in range(26 + max(0, math.ceil(-s))):
        if k:
            fact *= k
            sign = -sign
        c = s + k
        br = -lz if c == 0.0 else -math.expm1(c * lz) / c
        total += sign * br / fact
    return math.log(g1 + total)


def _log_gamma_python(s: float, z: float) -> float:
    """:func:`_log_gamma_compiled` in plain Python floats (the same functions run uncompiled): the reference
    of the tests, and the path of a result that is not finite, where Python raises."""
    cf, series = _log_gamma_cf_scalar.py_func, _log_gamma_series_scalar.py_func
    if z >= max(1.0, s + 1.0):
        return cf(s, z)
    if s < 1.0 and z < 1.0:
        return series(s, z, math.exp(cf(s, 1.0)))
    return math.log(float(special.gammaincc(s, z))) + float(special.gammaln(s))


def log_upper_gamma(s: float, z) -> np.ndarray:
    r"""Natural log of the upper incomplete gamma function :math:`\Gamma(s, z)`, real s, z > 0.

    :math:`\Gamma(s, z) = \int_z^\infty t^{s-1} e^{-t}\, dt` is finite and positive for every
    real ``s`` when ``z > 0``.  Three regimes, each accurate to about 1e-14 relative
    (checked against mpmath in the tests):

    * ``z >= max(1, s + 1)``: the Legendre continued fraction (any ``s``; evaluated in logs,
      so no underflow for large ``z``);
    * ``z < 1`` and ``s < 1``: :math:`\Gamma(s, 1) + \sum_k \frac{(-1)^k}{k!}
      \frac{1 - z^{s+k}}{s+k}`, with the brackets written through ``expm1`` so that integer
      ``s <= 0`` (tau = 1, 2, ...) and the neighbourhood of them are regular;
    * otherwise (``s >= 1``, or ``s > 0`` with ``1 <= z < s + 1``):
      ``scipy.special.gammaincc(s, z) * gamma(s)``.

    Parameters
    ----------
    s : float
        Real order (``1 - tau`` for the truncated power law).
    z : array_like
        Positive arguments.

    Returns
    -------
    ndarray
        ``log Gamma(s, z)``, same shape as ``z``.
    """
    s = float(s)
    z = np.asarray(z, dtype=np.float64)
    scalar = z.ndim == 0
    z = np.atleast_1d(z)
    if np.any(~(z > 0)):
        raise ValueError("log_upper_gamma needs z > 0")
    out = np.empty_like(z)
    cf = z >= max(1.0, s + 1.0)
    if np.any(cf):
        out[cf] = _log_gamma_cf(s, z[cf])
    ser = ~cf & (z < 1.0) & (s < 1.0)
    if np.any(ser):
        out[ser] = _log_gamma_small_z(s, z[ser])
    sp = ~cf & ~ser
    if np.any(sp):
        out[sp] = np.log(special.gammaincc(s, z[sp])) + special.gammaln(s)
    return out[0] if scalar else out


def upper_gamma(s: float, z) -> np.ndarray:
    """:math:`\\Gamma(s, z)` for real ``s`` and ``z > 0`` (``exp`` of :func:`log_upper_gamma`)."""
    return np.exp(log_upper_gamma(s, z))


# --------------------------------------------------------------------------------------------
# Power law
# --------------------------------------------------------------------------------------------


def powerlaw_logpdf(x, alpha: float, xmin: float) -> np.ndarray:
    """log p(x) of the continuous power law on ``x >= xmin`` (-inf below)."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(divide="ignore"):
        lp = np.log(alpha - 1.0) - np.log(xmin) - alpha * np.log(x / xmin)
    return np.where(x >= xmin, lp, -np.inf)


def powerlaw_cdf(x, alpha: float, xmin: float) -> np.ndarray:
    """P(X <= x) = 1 - (x/xmin)^(1-alpha) for x >= xmin."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x >= xmin, -np.expm1((1.0 - alpha) * np.log(np.maximum(x, xmin) / xmin)), 0.0)


def fit_powerlaw(x, xmin: float) -> tuple[float, float, int]:
    """MLE of the power-law exponent above a fixed ``xmin`` (CSN Eq. 3.1).

    Parameters
    ----------
    x : array_like, shape (n,)
        Data; values below ``xmin`` are ignored.
    xmin : float

    Returns
    -------
    alpha : float
        ``1 + n / sum ln(x_i / xmin)``.
    sigma : float
        Its standard error ``(alpha - 1) / sqrt(n)``.
    n_tail : int
    """
    x = np.asarray(x, dtype=np.float64)
    t = x[x >= xmin]
    n = t.size
    s = float(np.sum(np.log(t / xmin)))
    if n == 0 or s <= 0:
        return float("nan"), float("nan"), n
    alpha = 1.0 + n / s
    return alpha, (alpha - 1.0) / math.sqrt(n), n


def _ks_sorted(xs: np.ndarray, cdf: np.ndarray) -> float:
    n = xs.size
    i = np.arange(1, n + 1)
    return float(max(np.max(i / n - cdf), np.max(cdf - (i - 1) / n)))


def ks_distance(x, cdf_values) -> float:
    """Kolmogorov-Smirnov distance ``max |S(x) - F(x)|`` of data and model CDF.

    Parameters
    ----------
    x : array_like, shape (n,)
        Data.
    cdf_values : array_like, shape (n,)
        Model CDF at each ``x`` (same order as ``x``).
    """
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    return _ks_sorted(x[order], np.asarray(cdf_values, dtype=np.float64)[order])


def fit_powerlaw_xmin(x, *, min_tail: int = 10, max_candidates: int | None = None
                      ) -> tuple[float, float, float, int, float]:
    """Power law with ``xmin`` chosen by minimum KS distance (CSN Sec. 3.3).

    Every distinct data value with at least ``min_tail`` points at or above it (except the
    largest) is tried as ``xmin``; for each, ``alpha`` is the MLE of :func:`fit_powerlaw` and
    ``D`` the KS distance of the tail; the smallest ``D`` wins.

    Parameters
    ----------
    x : array_like, shape (n,)
        Positive data.
    min_tail : int
        Smallest tail considered (very short tails give spuriously small D).
    max_candidates : int, optional
        If given and exceeded, test this many candidates evenly spaced in rank (speed).

    Returns
    -------
    alpha, sigma, xmin, n_tail, D
    """
    xs = np.sort(np.asarray(x, dtype=np.float64))
    xs = xs[xs > 0]
    n = xs.size
    uniq, first = np.unique(xs, return_index=True)
    cand = first[(n - first) >= max(int(min_tail), 2)][: max(len(uniq) - 1, 0)]
    if cand.size == 0:
        raise ValueError(f"too few data for an xmin scan (n = {n}, min_tail = {min_tail})")
    if max_candidates is not None and cand.size > max_candidates:
        cand = cand[np.unique(np.linspace(0, cand.size - 1, max_candidates).astype(int))]
    logs = np.log(xs)
    suffix = np.cumsum(logs[::-1])[::-1]  # suffix[k] = sum_{j>=k} ln x_j
    best = (np.inf, np.nan, np.nan, 0)
    for k in cand:
        nt = n - k
        xm = xs[k]
        s = suffix[k] - nt * logs[k]
        if s <= 0:
            continue
        a = 1.0 + nt / s
        cdf = -np.expm1((1.0 - a) * (logs[k:] - logs[k]))
        i = np.arange(1, nt + 1)
        d = max(np.max(i / nt - cdf), np.max(cdf - (i - 1) / nt))
        if d < best[0]:
            best = (d, a, xm, nt)
    d, a, xm, nt = best
    if not np.isfinite(d):
        raise ValueError("no valid xmin: all candidate tails are degenerate")
    return float(a), float((a - 1.0) / math.sqrt(nt)), float(xm), int(nt), float(d)


def sample_powerlaw(n: int, alpha: float, xmin: float, rng=None) -> np.ndarray:
    """``n`` samples of the power law by inverse CDF: ``xmin * (1-u)**(-1/(alpha-1))``."""
    if not alpha > 1:
        raise ValueError("a power law on [xmin, inf) needs alpha > 1")
    rng = np.random.default_rng(rng)
    u = rng.random(n)
    return xmin * np.exp(-np.log1p(-u) / (alpha - 1.0))


# --------------------------------------------------------------------------------------------
# Power law with exponential cutoff
# --------------------------------------------------------------------------------------------


def truncated_powerlaw_lognorm(tau: float, x_c: float, xmin: float) -> float:
    """``log Z`` with ``Z = int_xmin^inf x^-tau e^(-x/x_c) dx = x_c^(1-tau) Gamma(1-tau, xmin/x_c)``."""
    return (1.0 - tau) * math.log(x_c) + _log_gamma_scalar(1.0 - tau, xmin / x_c)


def truncated_powerlaw_logpdf(x, tau: float, x_c: float, xmin: float) -> np.ndarray:
    """log p(x) of ``x^-tau exp(-x/x_c) / Z`` on ``x >= xmin`` (-inf below)."""
    x = np.asarray(x, dtype=np.float64)
    lz = truncated_powerlaw_lognorm(tau, x_c, xmin)
    with np.errstate(divide="ignore", invalid="ignore"):
        lp = -tau * np.log(x) - x / x_c - lz
    return np.where(x >= xmin, lp, -np.inf)


def truncated_powerlaw_cdf(x, tau: float, x_c: float, xmin: float) -> np.ndarray:
    """P(X <= x) = 1 - Gamma(1-tau, x/x_c) / Gamma(1-tau, xmin/x_c)."""
    x = np.asarray(x, dtype=np.float64)
    xx = np.maximum(x, xmin)
    s = 1.0 - tau
    r = log_upper_gamma(s, xx / x_c) - log_upper_gamma(s, xmin / x_c)
    return np.where(x >= xmin, -np.expm1(np.minimum(r, 0.0)), 0.0)


def _tpl_negll(theta, n, slog, ssum, xmin):
    tau, lxc = theta
    if not (-50.0 < lxc < 50.0) or not (-20.0 < tau < 20.0):
        return np.inf
    xc = math.exp(lxc)
    try:
        lz = truncated_powerlaw_lognorm(tau, xc, xmin)
    except (ValueError, OverflowError, FloatingPointError):
        return np.inf
    v = tau * slog + ssum / xc + n * lz
    return v if np.isfinite(v) else np.inf


def fit_truncated_powerlaw(x, xmin: float | None = None, *,
                           start: tuple[float, float] | None = None
                           ) -> tuple[float, float, float]:
    """MLE of ``tau`` and ``x_c`` for ``p(x) ∝ x^-tau exp(-x/x_c)`` on ``x >= xmin``.

    The log-likelihood is
    ``l = -tau sum ln x_i - sum x_i / x_c - n log Z(tau, x_c)``; it is maximised over
    ``(tau, ln x_c)`` with Nelder-Mead from three starts (gamma-moment estimates, and two
    fixed ones), keeping the best.  ``tau`` may take any real value.

    Parameters
    ----------
    x : array_like, shape (n,)
        Data; values below ``xmin`` are ignored.
    xmin : float, optional
        Lower end; default ``min(x)``.
    start : (tau, x_c), optional
        Start from this point only (used by the bootstrap, whose replicates lie near the
        original fit); default: the three starts above.

    Returns
    -------
    tau, x_c, loglik : float
    """
    x = np.asarray(x, dtype=np.float64)
    if xmin is None:
        xmin = float(np.min(x))
    t = x[x >= xmin]
    n = t.size
    if n < 3:
        raise ValueError("the truncated power-law fit needs at least 3 data points")
    slog, ssum = float(np.sum(np.log(t))), float(np.sum(t))
    mean, var = float(np.mean(t)), float(np.var(t))
    starts = []
    if start is not None:
        starts.append((float(start[0]), math.log(float(start[1]))))
    elif var > 0:  # gamma moments, exact for xmin -> 0: mean = k x_c, var = k x_c^2, k = 1 - tau
        starts.append((1.0 - mean * mean / var, math.log(var / mean)))
    if start is None:
        starts += [(0.5, math.log(max(mean, 1e-300))), (1.5, math.log(max(np.max(t), 1e-300)))]
    best = None
    args = (n, slog, ssum, xmin)
    for s0 in starts:
        r = optimize.minimize(_tpl_negll, np.asarray(s0), args=args, method="Nelder-Mead",
                              options=dict(xatol=1e-9, fatol=1e-11, maxiter=4000))
        if best is None or r.fun < best.fun:
            best = r
    if start is None:
        # one restart from the optimum guards against a premature simplex collapse
        r = optimize.minimize(_tpl_negll, best.x, args=args, method="Nelder-Mead",
                              options=dict(xatol=1e-10, fatol=1e-12, maxiter=4000))
        if r.fun <= best.fun:
            best = r
    if not np.isfinite(best.fun):
        raise ValueError("the truncated power-law fit failed to find a finite likelihood")
    tau, lxc = best.x
    return float(tau), float(math.exp(lxc)), float(-best.fun)


def sample_truncated_powerlaw(n: int, tau: float, x_c: float, xmin: float, rng=None
                             ) -> np.ndarray:
    """``n`` exact samples of ``p(x) ∝ x^-tau exp(-x/x_c)`` on ``x >= xmin``.

    * ``tau < 1``: this is a gamma distribution (shape ``k = 1 - tau``, scale ``x_c``)
      truncated below ``xmin``.  Where the truncation keeps at least half of the gamma
      (``Q(k, xmin / x_c) >= 1/2``, the case of the events, whose ``xmin`` is far below
      ``x_c``), gamma variates (``Generator.gamma``) below ``xmin`` are drawn again; elsewhere
      the inverse CDF through ``scipy.special.gammaincinv`` on the lower regularised function
      (or ``gammainccinv`` on the upper one, whichever is < 1/2, so no precision is lost near
      either end), about a hundred times slower per sample.
    * ``tau >= 1``: rejection from an envelope made of a power law on ``[xmin, x1]`` and an
      exponential on ``[x1, inf)``, ``x1 = max(xmin, x_c)``; the acceptance is at least about
      1/e on the first piece and ``E[(1 + E')^-tau]`` on the second.

    Parameters
    ----------
    n : int
    tau, x_c, xmin : float
    rng : None, int or numpy.random.Generator

    Returns
    -------
    ndarray, shape (n,)
    """
    rng = np.random.default_rng(rng)
    if not (x_c > 0 and xmin > 0):
        raise ValueError("x_c and xmin must be positive")
    if tau < 1.0:
        k = 1.0 - tau
        zmin = xmin / x_c
        q0 = special.gammaincc(k, zmin)
        if q0 >= 0.5:
            out = np.empty(0)
            while out.size < n:
                z = rng.gamma(k, 1.0, size=int((n - out.size) / q0) + 16)
                out = np.concatenate([out, z[z >= zmin]])
            return np.maximum(out[:n] * x_c, xmin)
        p0 = special.gammainc(k, zmin)
        v = rng.random(n)
        p = p0 + v * q0
        q = (1.0 - v) * q0
        z = np.where(p <= 0.5, special.gammaincinv(k, np.minimum(p, 0.5)),
                     special.gammainccinv(k, np.maximum(q, np.finfo(float).tiny)))
        return np.maximum(z * x_c, xmin)
    x1 = max(xmin, x_c)
    # envelope weights: piece 1 = e^(-xmin/x_c) int_xmin^x1 x^-tau dx, piece 2 = x1^-tau x_c e^(-x1/x_c)
    if x1 > xmin:
        if tau == 1.0:
            w1 = math.log(x1 / xmin)
        else:
            w1 = (xmin ** (1 - tau) - x1 ** (1 - tau)) / (tau - 1.0)
        w1 *= math.exp(-xmin / x_c)
    else:
        w1 = 0.0
    w2 = x1 ** (-tau) * x_c * math.exp(-x1 / x_c)
    p1 = w1 / (w1 + w2)
    out = np.empty(0)
    while out.size < n:
        m = int(1.5 * (n - out.size)) + 16
        first = rng.random(m) < p1
        u = rng.random(m)
        prop = np.empty(m)
        if tau == 1.0:
            prop[first] = xmin * (x1 / xmin) ** u[first]
        else:
            a, b = xmin ** (1 - tau), x1 ** (1 - tau)
            prop[first] = (a + u[first] * (b - a)) ** (1.0 / (1 - tau))
        prop[~first] = x1 + rng.exponential(x_c, size=int((~first).sum()))
        acc = np.where(first, np.exp(-(prop - xmin) / x_c), (prop / x1) ** (-tau))
        keep = rng.random(m) < acc
        out = np.concatenate([out, prop[keep]])
    return np.maximum(out[:n], xmin)


# --------------------------------------------------------------------------------------------
# Exponential
# --------------------------------------------------------------------------------------------


def exponential_logpdf(x, lam: float, xmin: float) -> np.ndarray:
    """log p(x) of ``lam exp(-lam (x - xmin))`` on ``x >= xmin``."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x >= xmin, np.log(lam) - lam * (x - xmin), -np.inf)


def exponential_cdf(x, lam: float, xmin: float) -> np.ndarray:
    """P(X <= x) = 1 - exp(-lam (x - xmin))."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x >= xmin, -np.expm1(-lam * (np.maximum(x, xmin) - xmin)), 0.0)


def fit_exponential(x, xmin: float | None = None) -> tuple[float, float]:
    """MLE ``lam = 1 / (mean(x) - xmin)`` above ``xmin``; returns ``(lam, sigma)``,
    ``sigma = lam / sqrt(n)``."""
    x = np.asarray(x, dtype=np.float64)
    if xmin is None:
        xmin = float(np.min(x))
    t = x[x >= xmin]
    d = float(np.mean(t)) - xmin if t.size else 0.0
    if not d > 0:
        return float("nan"), float("nan")
    lam = 1.0 / d
    return lam, lam / math.sqrt(t.size)


def sample_exponential(n: int, lam: float, xmin: float, rng=None) -> np.ndarray:
    """``n`` samples ``xmin + Exp(1/lam)``."""
    rng = np.random.default_rng(rng)
    return xmin + rng.exponential(1.0 / lam, size=n)


# --------------------------------------------------------------------------------------------
# Likelihood-ratio tests
# --------------------------------------------------------------------------------------------


def vuong_test(logp1, logp2) -> tuple[float, float, float]:
    r"""Vuong's test for two non-nested models fitted to the same data.

    With pointwise differences :math:`l_i = \ln p_1(x_i) - \ln p_2(x_i)`,
    :math:`\mathcal{R} = \sum l_i`, :math:`\sigma^2 = \frac1n\sum (l_i - \bar l)^2`,
    the normalised ratio is :math:`\mathcal{R}/(\sigma\sqrt n)`, asymptotically N(0,1) when
    both models are equally close to the truth; the two-sided p value is
    :math:`\mathrm{erfc}(|\mathcal{R}| / \sqrt{2 n \sigma^2})` (CSN Eq. 5.5).

    Returns
    -------
    R, normalized, p : float
        ``R > 0`` favours model 1; small ``p`` means the sign is significant.
    """
    l1 = np.asarray(logp1, dtype=np.float64)
    l2 = np.asarray(logp2, dtype=np.float64)
    d = l1 - l2
    n = d.size
    r = float(np.sum(d))
    sd = float(np.std(d))
    if n == 0 or not sd > 0:
        return r, float("nan"), float("nan")
    z = r / (sd * math.sqrt(n))
    return r, z, float(special.erfc(abs(z) / math.sqrt(2.0)))


def nested_lr_test(loglik_full: float, loglik_nested: float, *, df: int = 1,
                   boundary: bool = False) -> tuple[float, float]:
    r"""Likelihood-ratio test of a nested model against the larger one.

    :math:`2(\ell_\mathrm{full} - \ell_\mathrm{nested}) \sim \chi^2_{df}` under the nested
    model (Wilks).  If the nested point lies on the boundary of the parameter space (``1/x_c = 0``
    for power law inside truncated power law) the null distribution is
    :math:`\frac12\chi^2_0 + \frac12\chi^2_1` (Self & Liang 1987), i.e. half the p value.

    Returns
    -------
    R, p : float
        ``R = loglik_full - loglik_nested`` (>= 0 up to optimiser tolerance) and the p value
        of the nested model; small ``p`` rejects it in favour of the full one.
    """
    r = float(loglik_full - loglik_nested)
    stat = max(2.0 * r, 0.0)
    p = float(stats.chi2.sf(stat, df))
    if boundary:
        p = 0.5 * p if stat > 0 else 1.0
    return r, p


# --------------------------------------------------------------------------------------------
# The Fit object
# --------------------------------------------------------------------------------------------

#: per model of :data:`MODELS`: its parameter names in call order, log-density, CDF and sampler
_MODEL_FUNCTIONS = {
    "power_law": (("alpha",), powerlaw_logpdf, powerlaw_cdf, sample_powerlaw),
    "truncated_power_law": (("tau", "x_c"), truncated_powerlaw_logpdf, truncated_powerlaw_cdf,
                            sample_truncated_powerlaw),
    "exponential": (("lam",), exponential_logpdf, exponential_cdf, sample_exponential),
}


@dataclass(frozen=True)
class FitResult:
    """One fitted candidate.

    Attributes
    ----------
    name : str
        One of :data:`MODELS`.
    params : dict
        ``{"alpha"}``, ``{"tau", "x_c"}`` or ``{"lam"}``.
    xmin : float
    n : int
        Data points used (``x >= xmin``).
    loglik : float
        Maximised log-likelihood.
    ks : float
        KS distance between the data and the fitted CDF.
    sigma : dict
        Asymptotic standard errors where closed-form ones exist (else empty).
    """

    name: str
    params: dict
    xmin: float
    n: int
    loglik: float
    ks: float
    sigma: dict = field(default_factory=dict)


@dataclass(frozen=True)
class BootstrapResult:
    """Parametric-bootstrap confidence intervals.

    Attributes
    ----------
    name : str
    level : float
        Confidence level of ``interval``.
    interval : dict
        Parameter -> (low, high), percentile interval.
    se : dict
        Parameter -> bootstrap standard deviation.
    samples : dict
        Parameter -> ndarray of shape (n_boot,), the refitted values.
    """

    name: str
    level: float
    interval: dict
    se: dict
    samples: dict


@dataclass(frozen=True)
class GofResult:
    """KS goodness of fit: distance ``ks`` and bootstrap ``p`` from ``n_boot`` replicates."""

    name: str
    ks: float
    p: float
    n_boot: int


@dataclass(frozen=True)
class LRTest:
    """Comparison of two fitted candidates on the same data.

    ``R = l_a - l_b`` (> 0 favours ``a``); ``normalized`` and ``p_vuong`` from
    :func:`vuong_test`; ``p_nested`` from :func:`nested_lr_test` when one model is nested in
    the other (NaN otherwise), for the hypothesis that the smaller model suffices.
    """

    a: str
    b: str
    R: float
    normalized: float
    p_vuong: float
    nested: bool
    p_nested: float


# (smaller, larger) -> nested point on the boundary of the larger model's parameter space?
_NESTED = {("power_law", "truncated_power_law"): True,
           ("exponential", "truncated_power_law"): False}


class Fit:
    """Fits of the candidate distributions to one set of event sizes.

    Parameters
    ----------
    x : array_like, shape (n,)
        Positive data (e.g. ``dE / E_b``); non-positive and non-finite values are dropped.
    xmin : float, "ks" or None
        Common lower end for all candidates.  ``None``: ``min(x)`` (fit the whole range, as for
        the paper's Fig. 9); ``"ks"``: chosen by the CSN minimum-KS scan of the pure power law;
        a float: fixed.
    min_tail : int
        Smallest tail for the ``"ks"`` scan.

    Notes
    -----
    Fits are computed lazily and cached; the object holds no random state: every bootstrap
    takes ``rng``.  Models and their parameters: see the module docstring.
    """

    def __init__(self, x, *, xmin: float | str | None = None, min_tail: int = 10):
        v = np.asarray(x, dtype=np.float64).ravel()
        v = v[np.isfinite(v) & (v > 0)]
        if v.size < 3:
            raise ValueError(f"need at least 3 positive data points to fit, got {v.size}")
        self.data = np.sort(v)
        self.min_tail = int(min_tail)
        self._xmin_mode = "ks" if isinstance(xmin, str) else ("min" if xmin is None else "fixed")
        if isinstance(xmin, str):
            if xmin != "ks":
                raise ValueError(f"xmin must be a number, 'ks' or None, got {xmin!r}")
            *_, xm, _, _ = fit_powerlaw_xmin(self.data, min_tail=min_tail)
            self.xmin = xm
        elif xmin is None:
            self.xmin = float(self.data[0])
        else:
            self.xmin = float(xmin)
        self.tail = self.data[self.data >= self.xmin]
        if self.tail.size < 3:
            raise ValueError(f"fewer than 3 data points at or above xmin = {self.xmin:g}")
        self._cache: dict[str, FitResult] = {}

    # -- pure model plumbing (static: usable on bootstrap replicates) ------------------------
    @staticmethod
    def _fit_params(name: str, t: np.ndarray, xmin: float, start: dict | None = None
                    ) -> tuple[dict, dict]:
        if name == "power_law":
            a, s, _ = fit_powerlaw(t, xmin)
            return {"alpha": a}, {"alpha": s}
        if name == "truncated_power_law":
            st = None if start is None else (start["tau"], start["x_c"])
            tau, xc, _ = fit_truncated_powerlaw(t, xmin, start=st)
            return {"tau": tau, "x_c": xc}, {}
        if name == "exponential":
            lam, s = fit_exponential(t, xmin)
            return {"lam": lam}, {"lam": s}
        raise ValueError(f"unknown model {name!r}; choose from {MODELS}")

    @staticmethod
    def _logpdf(name: str, t, params: dict, xmin: float) -> np.ndarray:
        keys, logpdf, _, _ = _MODEL_FUNCTIONS[name]
        return logpdf(t, *(params[k] for k in keys), xmin)

    @staticmethod
    def _cdf(name: str, t, params: dict, xmin: float) -> np.ndarray:
        keys, _, cdf, _ = _MODEL_FUNCTIONS[name]
        return cdf(t, *(params[k] for k in keys), xmin)

    @staticmethod
    def _sample(name: str, n: int, params: dict, xmin: float, rng) -> np.ndarray:
        keys, _, _, sample = _MODEL_FUNCTIONS[name]
        return sample(n, *(params[k] for k in keys), xmin, rng)

    # -- public -----------------------------------------------------------------------------
    def fit(self, name: str) -> FitResult:
        """Maximum-likelihood fit of candidate ``name`` on ``x >= xmin`` (cached)."""
        if name not in self._cache:
            t = self.tail
            params, sigma = self._fit_params(name, t, self.xmin)
            ll = float(np.sum(self._logpdf(name, t, params, self.xmin)))
            ks = _ks_sorted(t, self._cdf(name, t, params, self.xmin))
            self._cache[name] = FitResult(name=name, params=params, xmin=self.xmin, n=t.size,
                                          loglik=ll, ks=ks, sigma=sigma)
        return self._cache[name]

    @property
    def power_law(self) -> FitResult:
        return self.fit("power_law")

    @property
    def truncated_power_law(self) -> FitResult:
        return self.fit("truncated_power_law")

    @property
    def exponential(self) -> FitResult:
        return self.fit("exponential")

    def pdf(self, name: str, x) -> np.ndarray:
        """Fitted density at ``x``, normalised over ``x >= xmin`` (0 below)."""
        r = self.fit(name)
        return np.exp(self._logpdf(name, np.asarray(x, np.float64), r.params, self.xmin))

    def compare(self, a: str, b: str) -> LRTest:
        """Log-likelihood ratio test of candidate ``a`` against ``b`` (see :class:`LRTest`)."""
        ra, rb = self.fit(a), self.fit(b)
        la = self._logpdf(a, self.tail, ra.params, self.xmin)
        lb = self._logpdf(b, self.tail, rb.params, self.xmin)
        r, z, p = vuong_test(la, lb)
        key = (a, b) if (a, b) in _NESTED else ((b, a) if (b, a) in _NESTED else None)
        p_nested = float("nan")
        if key is not None:
            small, large = key
            _, p_nested = nested_lr_test(self.fit(large).loglik, self.fit(small).loglik,
                                         boundary=_NESTED[key])
        return LRTest(a=a, b=b, R=r, normalized=z, p_vuong=p, nested=key is not None,
                      p_nested=p_nested)

    def bootstrap(self, name: str, *, n_boot: int = 200, level: float = 0.95, rng=None
                  ) -> BootstrapResult:
        """Parametric-bootstrap confidence intervals of the parameters of ``name``.

        ``n_boot`` samples of the tail size are drawn from the fitted model (``xmin`` held
        fixed), refitted, and the ``(1 - level)/2`` and ``(1 + level)/2`` percentiles of the
        refitted values form the interval.

        Parameters
        ----------
        name : str
        n_boot : int
        level : float
            In (0, 1).
        rng : None, int or numpy.random.Generator
        """
        rng = np.random.default_rng(rng)
        r = self.fit(name)
        keys = list(r.params)
        vals = {k: np.empty(n_boot) for k in keys}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for i in range(n_boot):
                s = self._sample(name, r.n, r.params, self.xmin, rng)
                try:
                    p, _ = self._fit_params(name, s, self.xmin, start=r.params)
                except ValueError:
                    p = {k: np.nan for k in keys}
                for k in keys:
                    vals[k][i] = p[k]
        lo, hi = 100 * (1 - level) / 2, 100 * (1 + level) / 2
        interval = {k: (float(np.nanpercentile(v, lo)), float(np.nanpercentile(v, hi)))
                    for k, v in vals.items()}
        se = {k: float(np.nanstd(v, ddof=1)) for k, v in vals.items()}
        return BootstrapResult(name=name, level=level, interval=interval, se=se, samples=vals)

    def goodness_of_fit(self, name: str, *, n_boot: int = 200, rng=None) -> GofResult:
        """KS goodness-of-fit p value by bootstrap (CSN Sec. 4.1).

        ``p`` is the fraction of synthetic data sets whose refitted KS distance is at least the
        observed one.  For the power law with ``xmin="ks"`` the bootstrap is semi-parametric:
        each replicate keeps the data's share of points below ``xmin`` (resampled from the data)
        and draws the tail from the model, then repeats the whole ``xmin`` scan.  Otherwise it
        is parametric with ``xmin`` fixed.
        """
        rng = np.random.default_rng(rng)
        r = self.fit(name)
        d0 = r.ks
        worse = 0
        done = 0
        body = self.data[self.data < self.xmin]
        ntot = self.data.size
        semi = name == "power_law" and self._xmin_mode == "ks"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for _ in range(n_boot):
                try:
                    if semi:
                        nt = rng.binomial(ntot, r.n / ntot)
                        s = np.concatenate([
                            self._sample(name, nt, r.params, self.xmin, rng),
                            body[rng.integers(0, body.size, ntot - nt)] if body.size else [],
                        ])
                        *_, d = fit_powerlaw_xmin(s, min_tail=self.min_tail)
                    else:
                        s = np.sort(self._sample(name, r.n, r.params, self.xmin, rng))
                        p, _ = self._fit_params(name, s, self.xmin, start=r.params)
                        d = _ks_sorted(s, self._cdf(name, s, p, self.xmin))
                except ValueError:
                    continue
                done += 1
                worse += d >= d0
        return GofResult(name=name, ks=d0, p=worse / done if done else float("nan"),
                         n_boot=done)
