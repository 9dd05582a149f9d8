"""Rheology of the bubble model (paper Sec. V and VI): flow curves, their fits, stress ramps.

* :func:`flow_point` -- the steady-state wall stress of one steady-shear run: average, maximum
  and rms, with block-bootstrap errors, and a check that the window is long enough.
* :func:`fit_bingham`, :func:`fit_herschel_bulkley` -- ``sigma = sigma_y + mu_p rate`` and
  ``sigma = sigma_y + k rate**n``, weighted by the statistical errors, with 95 % intervals and
  the AIC of each; :func:`eq7_rate` -- the periodic-foam strain rate of the paper's Eq. 7.
* :func:`ramp_summary` -- G, the end of reversibility, the slips, the largest static strain
  and the yield-stress bracket of one ramp branch (Fig. 6).
* :func:`flow_rate` -- the mean strain rate of a constant-stress run (Eq. 6-7).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import optimize, stats

from simcore import runfile

__all__ = ["flow_point", "fit_bingham", "fit_herschel_bulkley", "eq7_rate", "ramp_summary", "flow_rate",
           "block_bootstrap"]

Z95 = stats.norm.ppf(0.975)


def block_bootstrap(x: np.ndarray, fns, n_blocks: int = 20, n_boot: int = 500, rng=None) -> np.ndarray:
    """Standard errors of ``fn(x)`` for each of ``fns`` by resampling ``n_blocks`` contiguous blocks."""
    rng = np.random.default_rng(rng)
    blocks = np.array_split(np.asarray(x, float), n_blocks)
    reps = np.empty((n_boot, len(fns)))
    for b in range(n_boot):
        y = np.concatenate([blocks[i] for i in rng.integers(0, len(blocks), len(blocks))])
        reps[b] = [fn(y) for fn in fns]
    return reps.std(axis=0, ddof=1)


def _rms(x):
    return float(np.sqrt(np.mean((x - x.mean()) ** 2)))


def flow_point(path, *, skip_strain: float = 0.5, samples_per_strain: int = 1000, n_blocks: int = 20,
               n_boot: int = 500, rng=None) -> dict:
    """Steady-state wall stress of a steady-shear run file.

    The window is the strain beyond ``skip_strain``.  The average and the rms are time
    averages: the stored samples (every extremum of sigma and every ``stride``-th step, so
    sigma is monotone between two of them) are interpolated linearly onto
    ``samples_per_strain`` equally spaced times per unit strain, which serves fixed and
    error-controlled steps alike; the maximum is that of the stored samples.  Errors: a
    block bootstrap over ``n_blocks`` contiguous blocks of the window.  ``drift`` is the
    difference of the averages of the window's two halves over its error: |drift| < 2
    says the window is long enough for the average to have settled.

    ``drive_mean`` and ``drive_max`` add to the wall stress (the springs' force on a wall
    bubble, docs/model.md) the drag ``b v_wall`` of a wall bubble moving at
    ``v_wall = rate H / 2`` through a background at rest: the force per wall bubble that
    drives the wall in the constant-stress protocol, where ``<v_j> = 0`` (docs/rheology.md).
    """
    attrs = runfile.read_parameters(path)
    obs = runfile.read_observables(path, ("strain", "shear_stress"))
    strain, sig, t = obs["strain"], obs["shear_stress"], obs["time"]
    win = strain >= skip_strain
    if win.sum() < 2 or strain[-1] - skip_strain <= 0:
        raise ValueError(f"{path}: no samples beyond strain {skip_strain}")
    rate = float(attrs["rate"])
    m = max(2 * n_blocks, int(round((strain[-1] - skip_strain) * samples_per_strain)))
    x = np.interp(np.linspace(t[win][0], t[-1], m), t, sig)
    max_err, = block_bootstrap(sig[win], [np.max], n_blocks, n_boot, rng)
    mean_err, rms_err = block_bootstrap(x, [np.mean, _rms], n_blocks, n_boot, rng)
    h = len(x) // 2
    d_err = math.hypot(*block_bootstrap(x[:h], [np.mean], n_blocks // 2, n_boot, rng),
                       *block_bootstrap(x[h:], [np.mean], n_blocks // 2, n_boot, rng))
    v_wall = 0.5 * rate * float(attrs["H"])
    return {"rate": rate, "drag": str(attrs["drag"]), "dim": int(attrs["dim"]), "n": int(attrs["n"]),
            "v_wall": v_wall, "drive_mean": float(x.mean()) + v_wall, "drive_max": float(sig[win].max()) + v_wall,
            "integrator": str(attrs["integrator"]), "strain_total": float(strain[-1]), "skip_strain": skip_strain,
            "mean": float(x.mean()), "mean_err": float(mean_err), "max": float(sig[win].max()),
            "max_err": float(max_err), "rms": _rms(x), "rms_err": float(rms_err),
            "drift": float((x[h:].mean() - x[:h].mean()) / d_err) if d_err > 0 else 0.0,
            "stored": int(win.sum()), "steps": int(attrs.get("steps", 0))}


def _fit_summary(names, p, cov, chi2, dof, n):
    """Estimates with 95 % intervals; the covariance is scaled by chi2/dof when that exceeds 1."""
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    sd = np.sqrt(np.diag(cov) * scale)
    out = {"chi2": float(chi2), "dof": int(dof), "aic": float(chi2 + 2 * len(p)), "points": int(n),
           "p_value": float(stats.chi2.sf(chi2, dof)) if dof > 0 else math.nan}
    for k, v, s in zip(names, p, sd):
        out[k], out[f"{k}_lo"], out[f"{k}_hi"] = float(v), float(v - Z95 * s), float(v + Z95 * s)
    return out


def fit_bingham(rate, sigma, err) -> dict:
    """Weighted least squares of ``sigma = sigma_y + mu_p rate``: estimates, 95 % intervals, chi2, AIC."""
    rate, sigma, err = (np.asarray(a, float) for a in (rate, sigma, err))
    w = 1.0 / err
    A = np.column_stack([np.ones_like(rate), rate]) * w[:, None]
    p, *_ = np.linalg.lstsq(A, sigma * w, rcond=None)
    cov = np.linalg.inv(A.T @ A)
    chi2 = float(np.sum(((sigma - p[0] - p[1] * rate) * w) ** 2))
    return _fit_summary(("sigma_y", "mu_p"), p, cov, chi2, len(rate) - 2, len(rate))


def fit_herschel_bulkley(rate, sigma, err) -> dict:
    """Weighted fit of ``sigma = sigma_y + k rate**n`` (``sigma_y >= 0``): estimates, 95 % intervals, chi2, AIC.

    An estimate at a bound (``at_bound``) has no meaningful interval."""
    rate, sigma, err = (np.asarray(a, float) for a in (rate, sigma, err))

    def model(g, sy, k, n):
        return sy + k * g ** n

    b = fit_bingham(rate, sigma, err)
    p0 = (min(max(b["sigma_y"], 0.5 * sigma.min()), sigma.min()), max(b["mu_p"], 1e-3), 0.5)
    p, cov = optimize.curve_fit(model, rate, sigma, p0=p0, sigma=err, absolute_sigma=True, maxfev=20000,
                                bounds=([0.0, 0.0, 0.01], [np.inf, np.inf, 3.0]))
    chi2 = float(np.sum(((sigma - model(rate, *p)) / err) ** 2))
    out = _fit_summary(("sigma_y", "k", "n"), p, cov, chi2, len(rate) - 3, len(rate))
    return {**out, "at_bound": bool(p[0] <= 1e-12 or p[2] <= 0.0100001 or p[2] >= 2.99999)}


def eq7_rate(sigma_a, sigma_y: float, mu: float) -> np.ndarray:
    """Mean strain rate of the periodic foam under an applied stress (paper Eq. 7); 0 at or below yield."""
    s = np.asarray(sigma_a, float)
    out = np.zeros_like(s)
    above = s > sigma_y
    out[above] = -sigma_y / (mu * np.log1p(-sigma_y / s[above]))
    return out


def ramp_summary(points: dict, attrs: dict, sign: float) -> dict:
    """Fig. 6's numbers for one branch (``points``: the arrays of :func:`simcore.stress.ramp_points`).

    ``G`` is the branch's linear probe (``G_linear_<direction>``, sigma / gamma at
    ``simcore.stress.LINEAR_PROBE``), ``G_first_level`` sigma / gamma of its first level;
    ``reversible_up_to`` the largest |gamma|
    reached before the first release that leaves more than ``reversible_strain``;
    ``slips`` counts the points flagged as slips.
    """
    key = "positive" if sign > 0 else "negative"
    s, g = np.abs(points["applied_stress"]), np.abs(points["strain"])
    rel = np.abs(points["released_strain"])
    tol = float(attrs.get("reversible_strain", 1e-5))
    bad = np.flatnonzero(np.isfinite(rel) & (rel > tol))
    first_bad = bad[0] if bad.size else len(g)
    ok = np.isfinite(rel[:first_bad])
    rev = g[:first_bad][ok].max() if ok.any() else math.nan
    first = float(s[0] / g[0]) if len(s) else math.nan
    return {"direction": key, "points": int(len(s)), "G": float(attrs.get(f"G_linear_{key}", math.nan)),
            "G_first_level": first,
            "reversible_up_to": float(rev), "largest_static_strain": float(g.max()) if len(g) else 0.0,
            "slips": int(np.sum(points["slip"] > 0)),
            "yield_stress_low": float(attrs.get(f"yield_stress_{key}_low", math.nan)),
            "yield_stress_high": float(attrs.get(f"yield_stress_{key}_high", math.nan)),
            "stop": str(attrs.get(f"yield_stress_{key}_stop", "incomplete"))}


def flow_rate(path, *, skip: float = 0.25, n_blocks: int = 10, n_boot: int = 500, rng=None,
              windows: int = 50) -> dict:
    """Mean strain rate of a constant-stress run: the strain gained over the time after ``skip`` t_final.

    Error: block bootstrap of the per-sample strain increments.  ``rate_cv``: the standard
    deviation of the rate over ``windows`` equal stretches of that time, over the mean (how
    steady the flow is).  A run that came to rest has rate 0 (``static``).
    """
    attrs = runfile.read_parameters(path)
    obs = runfile.read_observables(path, ("strain",))
    t, g = obs["time"], obs["strain"]
    out = {"stress": float(attrs["stress"]), "aspect": int(attrs.get("aspect", 1)), "t_final": float(attrs["t_final"]), "static": bool(attrs["static"]),
           "strain_final": float(attrs["strain_final"])}
    sel = t >= skip * t[-1]
    if out["static"] or sel.sum() < 2 * n_blocks:
        return {**out, "rate": 0.0 if out["static"] else math.nan, "rate_err": math.nan, "rate_cv": math.nan}
    dg, dt = np.diff(g[sel]), np.diff(t[sel])
    rate = dg.sum() / dt.sum()
    err, = block_bootstrap(dg / dt.mean(), [np.mean], n_blocks, n_boot, rng)
    w = [c.sum() / d.sum() for c, d in zip(np.array_split(dg, windows), np.array_split(dt, windows)) if d.sum() > 0]
    return {**out, "rate": float(rate), "rate_err": float(err), "rate_cv": float(np.std(w) / abs(rate))}
