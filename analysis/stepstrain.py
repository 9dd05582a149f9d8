"""Step-strain analysis of recorded relaxations (paper Sec. IV, docs/model.md "Observables").

After a step strain ``gamma`` at ``t = 0`` the bulk relaxes with the walls
held fixed.  From the records ``E(t)`` (total elastic energy) and ``sigma(t)``
(shear stress per wall bubble):

- ``G = lim sigma(t) / gamma`` — here the mean of ``sigma / gamma`` over the
  last ``tail`` fraction of the record, with the standard deviation of that
  window as a convergence indicator (it does not shrink with more samples of
  a still-drifting signal, which is the point);
- ``tau_r`` — time constant of the final exponential decay of
  ``E(t) - E(inf)``: a weighted nonlinear least-squares fit of
  ``E(t) = E_inf + A exp(-t / tau)`` on a late window, with ``E_inf`` fitted
  too, and the standard error of ``tau`` from the fit covariance.  Errors are
  taken as relative (weight ``1 / (E - E_inf)``), because the decay spans
  decades; the window starts where the normalised excess
  ``(E - E_end) / (E_0 - E_end)`` first drops below ``start`` (1e-2: faster
  modes gone) and ends where it drops below ``stop`` (1e-4; the last decades
  are dominated by round-off: a step strain of 1e-5 changes E by ~1e-10 of
  itself, so float64 resolves the excess to ~1e-6).

Energies are made relative to the last sample before fitting, so the fit
works on the excess only and float64 cancellation stays harmless.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import plotting


def _arrays(t, *ys):
    t = np.asarray(t, dtype=np.float64).ravel()
    out = [t]
    for y in ys:
        y = np.asarray(y, dtype=np.float64).ravel()
        if y.shape != t.shape:
            raise ValueError(f"every record must have the shape of t {t.shape}, got {y.shape}")
        out.append(y)
    if t.size < 4 or np.any(np.diff(t) <= 0):
        raise ValueError("t must hold at least 4 strictly increasing times")
    return out


def shear_modulus(t: np.ndarray, sigma: np.ndarray, gamma: float, tail: float = 0.1):
    """``G = lim sigma(t) / gamma`` from the late part of the record.

    Parameters
    ----------
    t : (k,) float64
        Times since the step, units ``tau_d``.
    sigma : (k,) float64
        Shear stress per wall bubble, units ``F0``.
    gamma : float
        Step strain (nonzero).
    tail : float
        Fraction of the record (by time, at the end) to average over.

    Returns
    -------
    G, G_spread : float
        Units ``F0 / <R>`` per wall bubble as in the paper (``F0`` per unit strain).
    """
    t, sigma = _arrays(t, sigma)
    if gamma == 0:
        raise ValueError("gamma must be nonzero")
    if not 0 < tail <= 1:
        raise ValueError(f"tail must lie in (0, 1], got {tail}")
    sel = t >= t[-1] - tail * (t[-1] - t[0])
    r = sigma[sel] / gamma
    return float(r.mean()), float(r.std())


def _window(t, y, start, stop):
    """Indices of the late window from the normalised excess of y over its last value."""
    ex = y - y[-1]
    if ex[0] == 0:
        raise ValueError("the record does not relax (E(0) equals E(end))")
    x = ex / ex[0]
    below = np.flatnonzero(x < start)
    i0 = int(below[0]) if below.size else 0
    after = np.flatnonzero((x < stop) & (np.arange(x.size) > i0))
    i1 = int(after[0]) if after.size else x.size
    return i0, i1


def relaxation_time(t: np.ndarray, E: np.ndarray, start: float = 1e-2, stop: float = 1e-4,
                    window: tuple[float, float] | None = None):
    """Time constant of the final exponential decay of ``E(t) - E_inf``, with its uncertainty.

    The fit of :func:`fit_exponential_tail` runs on the window and again on
    its later half (in decades of excess, from ``sqrt(start * stop)``); the
    uncertainty combines the statistical error of the first fit with the
    difference of the two, a measure of contamination by faster modes.

    Parameters
    ----------
    t, E, start, stop, window
        As in :func:`fit_exponential_tail` (``window`` disables the second fit).

    Returns
    -------
    tau, tau_err, E_inf : float
    """
    tau, err, E_inf = fit_exponential_tail(t, E, start, stop, window)
    if window is None:
        try:
            tau2, _, _ = fit_exponential_tail(t, E, float(np.sqrt(start * stop)), stop)
            err = float(np.hypot(err, tau2 - tau))
        except (ValueError, RuntimeError):
            pass
    return tau, err, E_inf


def fit_exponential_tail(t: np.ndarray, E: np.ndarray, start: float = 1e-2, stop: float = 1e-4,
                         window: tuple[float, float] | None = None):
    """Weighted nonlinear least squares of ``E = E_inf + A exp(-t / tau)`` on a late window.

    Parameters
    ----------
    t : (k,) float64
        Times, units ``tau_d``.
    E : (k,) float64
        Energy (any offset).
    start, stop : float
        Window in normalised excess (see module docstring), used unless ``window``.
    window : (t_min, t_max), optional
        Explicit fit window in time.

    Returns
    -------
    tau, tau_err, E_inf : float
        ``tau`` and its standard error from the fit covariance (units ``tau_d``), the fitted asymptote.
    """
    from scipy.optimize import curve_fit

    t, E = _arrays(t, E)
    ref = E[-1]
    y = E - ref
    if window is None:
        i0, i1 = _window(t, y, start, stop)
        sel = np.arange(t.size)
        sel = sel[i0:i1]
    else:
        sel = np.flatnonzero((t >= window[0]) & (t <= window[1]))
    if sel.size < 4:
        raise ValueError(f"the fit window holds {sel.size} samples; need at least 4 (record longer or denser)")
    ts, ys = t[sel], y[sel]
    scale = np.abs(ys[0]) if ys[0] != 0 else 1.0
    ys = ys / scale
    t0 = ts[0]
    # initial guess: log-linear fit with E_inf = E_end
    pos = ys > 0
    if pos.sum() >= 2:
        slope, _ = np.polyfit(ts[pos] - t0, np.log(ys[pos]), 1)
        tau0 = -1.0 / slope if slope < 0 else (ts[-1] - t0)
    else:
        tau0 = ts[-1] - t0
    tau0 = max(tau0, 1e-12)

    def model(tt, c, a, rate):
        return c + a * np.exp(-(tt - t0) * rate)

    p0 = (0.0, ys[0], 1.0 / tau0)
    # relative errors: sigma proportional to the excess of the initial guess, floored
    guess = np.abs(model(ts, *p0)) + 1e-9
    popt, pcov = curve_fit(model, ts, ys, p0=p0, sigma=guess, absolute_sigma=False, maxfev=20000)
    for _ in range(2):
        w = np.abs(model(ts, *popt) - popt[0]) + 1e-9 * abs(popt[1])
        popt, pcov = curve_fit(model, ts, ys, p0=popt, sigma=w, absolute_sigma=False, maxfev=20000)
    c, a, rate = popt
    if not rate > 0:
        raise RuntimeError("the late window does not decay (fitted rate <= 0)")
    rate_err = float(np.sqrt(pcov[2, 2])) if np.isfinite(pcov[2, 2]) else float("nan")
    tau = 1.0 / rate
    return float(tau), float(rate_err / rate**2), float(ref + c * scale)


@dataclasses.dataclass(frozen=True)
class StepStrainResult:
    """Numbers read off one step-strain relaxation."""

    G: float
    G_spread: float
    tau_r: float
    tau_r_err: float
    E_inf: float
    P: float
    Z: float


class StepStrain:
    """G, tau_r, P and Z of a step-strain relaxation (paper Fig. 1, 4).

    Parameters
    ----------
    tail : float
        Fraction of the record averaged for G and P.
    start, stop : float
        Fit window of tau_r in normalised energy excess.
    """

    def __init__(self, tail: float = 0.1, start: float = 1e-2, stop: float = 1e-4):
        self.tail, self.start, self.stop = float(tail), float(start), float(stop)
        self._res = None

    def compute(self, t: np.ndarray, E: np.ndarray, sigma: np.ndarray, gamma: float,
                P: np.ndarray | float | None = None, Z: float | None = None) -> "StepStrain":
        """Analyse records.

        Parameters
        ----------
        t, E, sigma : (k,) float64
        gamma : float
        P : (k,) float64 or float, optional
            Pressure record (late mean reported) or a value.
        Z : float, optional
            Coordination of the relaxed configuration (passed through).
        """
        t, E, sigma = _arrays(t, E, sigma)
        G, spread = shear_modulus(t, sigma, gamma, self.tail)
        tau, tau_err, E_inf = relaxation_time(t, E, self.start, self.stop)
        if P is None:
            Pv = float("nan")
        elif np.ndim(P) == 0:
            Pv = float(P)
        else:
            _, Parr = _arrays(t, P)
            Pv = float(Parr[t >= t[-1] - self.tail * (t[-1] - t[0])].mean())
        self.t, self.E, self.sigma, self.gamma = t, E, sigma, float(gamma)
        self._res = StepStrainResult(G, spread, tau, tau_err, E_inf, Pv,
                                     float("nan") if Z is None else float(Z))
        return self

    @property
    def result(self) -> StepStrainResult:
        if self._res is None:
            raise RuntimeError("call compute(...) first")
        return self._res

    @property
    def G(self) -> float:
        return self.result.G

    @property
    def tau_r(self) -> float:
        return self.result.tau_r

    @property
    def tau_r_err(self) -> float:
        return self.result.tau_r_err

    @property
    def E_inf(self) -> float:
        return self.result.E_inf

    def plot(self, ax=None):
        """Paper Fig. 1 of the records: :func:`analysis.plotting.plot_relaxation` (log t)."""
        res = self.result
        return plotting.plot_relaxation(self.t, self.E, self.sigma, self.gamma, res.E_inf, res.G, ax=ax)
