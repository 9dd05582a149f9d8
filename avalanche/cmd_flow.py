"""``avalanche flow``: the flow curve of paper Sec. VI A (Fig. 7) and constant-stress flow (Eq. 6-7).

One steady-shear run per strain rate of the same equilibrated packing (one seed, as the
paper), each to ``--strain``; from each the average, maximum and rms of the wall stress beyond
``--skip-strain`` with block-bootstrap errors; then Bingham and Herschel-Bulkley fits of the
maximum and of the average with 95 % intervals and their AIC, and the curve of Eq. 7.  With
``--stresses``, constant-stress runs of the same packing give the mean strain rate against
the applied stress beside the rate-controlled curve.

Example::

    avalanche flow                              # 12 x 12, phi = 1, w = 0.75, 13 rates 1e-5..10
    avalanche flow --drag contact               # the same with bubble-bubble dissipation
    avalanche flow --dim 3 --n 6 --rates 1e-4 1e-3 1e-2 1e-1
    avalanche flow --stresses 0.012 0.015 0.02 0.03
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time

import numpy as np
import pandas as pd

from .cli import UsageError, add_sweep_arguments, check_outputs, check_sweep

__all__ = ["register", "run", "flow_tasks", "rate_settings", "DEFAULT_RATES"]

DEFAULT_RATES = tuple(float(f"{r:.3g}") for r in np.logspace(-5, 1, 13))
#: strain per step of the fast runs, and strain between uniform samples
STRAIN_PER_STEP = 1e-3
SAMPLE_STRAIN = 1e-3
#: local error tolerance of the error-controlled flow runs (length units), and the rate below which
#: they replace the fixed step outside 2-D mean-field
ERROR_TOL = 1e-5
ERROR_CONTROLLED_BELOW = 1e-3


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "flow", help="reproduce the flow curve (Fig. 7): wall stress vs strain rate, Bingham and HB fits",
        description="Steady shear of one packing over a grid of strain rates; average, maximum and rms "
                    "wall stress with block-bootstrap errors; Bingham and Herschel-Bulkley fits; "
                    "optionally constant-stress runs (docs/rheology.md).")
    add_sweep_arguments(p, "fig7.png")
    p.add_argument("--seed", type=int, default=0, help="the packing (default 0)")
    p.add_argument("--dim", type=int, default=2, choices=[2, 3])
    p.add_argument("--drag", default="mean-field", choices=["mean-field", "contact"])
    p.add_argument("--rates", type=float, nargs="+", default=None, metavar="RATE",
                   help="strain rates (tau_d units; default 13 log-spaced 1e-5..10)")
    p.add_argument("--strain", type=float, default=3.0, help="strain of each run (default 3)")
    p.add_argument("--skip-strain", type=float, default=0.5, help="transient left out (default 0.5)")
    p.add_argument("--fit-max-rate", type=float, default=0.1,
                   help="fit the rates up to this one (default 0.1; docs/rheology.md)")
    p.add_argument("--stresses", type=float, nargs="+", default=(), metavar="SIGMA",
                   help="applied stresses of constant-stress runs (default none)")
    p.add_argument("--stress-time", type=float, default=2e4, help="duration of each constant-stress run")
    p.add_argument("--aspect", type=int, nargs="+", default=[1], metavar="A",
                   help="wall lengths of the constant-stress runs, in units of the square's (default 1)")
    p.add_argument("--bootstrap", type=int, default=500, metavar="B", help="bootstrap replicates (default 500)")
    p.set_defaults(func=run)


def _check(args):
    rates = args.rates or DEFAULT_RATES
    if any(not (np.isfinite(r) and r > 0) for r in rates):
        raise UsageError("--rates must be positive")
    if not args.strain > args.skip_strain >= 0:
        raise UsageError("--strain must exceed --skip-strain >= 0")
    if any(not (np.isfinite(s) and s > 0) for s in args.stresses) or not args.stress_time > 0:
        raise UsageError("--stresses and --stress-time must be positive")
    if any(a < 1 for a in args.aspect) or (args.dim == 3 and set(args.aspect) != {1}):
        raise UsageError("--aspect values must be integers >= 1 (1 in 3-D)")
    if set(args.aspect) != {1} and not args.stresses:
        raise UsageError("--aspect applies to the constant-stress runs: give --stresses too")
    fitted = sum(r <= args.fit_max_rate for r in set(rates))
    if not fitted >= FIT_MIN_RATES:
        raise UsageError(f"--fit-max-rate {args.fit_max_rate:g} leaves {fitted} of the {len(set(rates))} rates to fit; "
                         f"the fits need at least {FIT_MIN_RATES}")
    check_sweep(args)
    check_outputs(args.out_dir, outputs(args), args.overwrite)
    return sorted(set(rates))


#: the fewest rates the command fits: the Bingham fit's two parameters and one degree of freedom
FIT_MIN_RATES = 3


def outputs(args) -> list[str]:
    """The files the command writes into ``--out-dir``."""
    sfx = _suffix(args.dim, args.drag)
    names = [f"flow{sfx}.csv", f"flow_fits{sfx}.csv"] + ([f"flow_stress{sfx}.csv"] if args.stresses else [])
    return names + ([] if args.no_figures else [f"fig7{sfx}.png"])


def rate_settings(rate: float, dim: int, drag: str):
    """The settings of one flow run (docs/rheology.md).

    The fixed step (the steady-shear default without a rate: 'trapezoid-jacobi' in 2-D mean-field,
    'trapezoid' otherwise) with a step of at most 1e-3 strain; except below
    ``ERROR_CONTROLLED_BELOW`` outside 2-D mean-field, where 'rosenbrock' at ``ERROR_TOL``
    replaces the fixed-step sparse trapezoid (its conjugate-gradient solve every 0.1 tau_d
    is 3.3 times (contact drag) and 1.9 times (3-D) slower at rate 1e-4 for the same
    averages; about even at 1e-3; benchmarks/results/flow_cost.csv).
    """
    from simcore.settings import DEFAULT_DT, default_settings

    dt = float(f"{min(DEFAULT_DT['steady-shear'], STRAIN_PER_STEP / rate):.6g}")
    if (dim == 2 and drag == "mean-field") or rate >= ERROR_CONTROLLED_BELOW:
        return default_settings(dim, drag, dt=dt, allow_deep_overlaps=True)
    return default_settings(dim, drag, integrator="rosenbrock", dt=dt, tol=ERROR_TOL, allow_deep_overlaps=True)


def _suffix(dim, drag):
    return ("" if dim == 2 else "_3d") + ("" if drag == "mean-field" else "_contact")


def flow_tasks(runs_dir, params, rates, strain, drag, stresses=(), stress_time=2e4, aspects=(1,)):
    """Steady-shear tasks, one per rate (and constant-stress ones, one per stress and wall length)."""
    import dataclasses

    from simcore.protocols import Recording
    from simcore.stress import RampSettings

    from .sweep import Task

    p = params
    base = os.path.join(os.fspath(runs_dir), "flow", f"{p.dim}d_{drag}", f"N{p.n:02d}_phi{p.phi:.4f}_w{p.w:g}_seed{p.seed}")
    tasks = []
    for r in rates:
        st = rate_settings(r, p.dim, drag)
        stride = max(1, int(round(SAMPLE_STRAIN / (r * st.dt))))
        tasks.append(Task(name=f"rate{r:g}", path=os.path.join(base, f"rate{r:g}_strain{strain:g}.h5"),
                          protocol="steady-shear", params=p, settings=st,
                          options=(("rate", r), ("strain", strain), ("record", Recording(stride=stride)))))
    for a in aspects:
        for s in stresses:
            tag = f"stress{s:g}" + (f"_aspect{a}" if a != 1 else "")
            tasks.append(Task(name=tag, path=os.path.join(base, f"{tag}_t{stress_time:g}.h5"),
                              protocol="stress-flow", params=dataclasses.replace(p, aspect=int(a)),
                              settings=RampSettings(),
                              options=(("stress", s), ("t_end", stress_time), ("strain_max", 20.0))))
    return tasks


def _points(tasks, results, skip, n_boot, rng):
    from .rheology import flow_point, flow_rate

    rows, srows = [], []
    for t, r in zip(tasks, results):
        if r.status == "failed":
            print(f"FAILED {r.name}: {r.error}")
            continue
        if t.protocol == "steady-shear":
            rows.append({**flow_point(t.path, skip_strain=skip, n_boot=n_boot, rng=rng), "wall_s": r.run_wall_s})
        else:
            srows.append({**flow_rate(t.path, n_boot=n_boot, rng=rng), "wall_s": r.run_wall_s})
    return pd.DataFrame(rows), pd.DataFrame(srows)


def _fits(df, max_rate):
    from .rheology import fit_bingham, fit_herschel_bulkley

    d = df[df["rate"] <= max_rate]
    out = {}
    for what in ("max", "mean", "drive_max", "drive_mean"):
        for name, fn in (("bingham", fit_bingham), ("herschel_bulkley", fit_herschel_bulkley)):
            try:
                err = d[f"{what.replace('drive_', '')}_err"]
                out[f"{name}_{what}"] = {**fn(d["rate"], d[what], err), "max_rate": max_rate}
            except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
                out[f"{name}_{what}"] = {"error": str(exc)}
    return out


def _print(df, sdf, fits):
    cols = ["rate", "mean", "mean_err", "max", "max_err", "rms", "drift", "steps", "wall_s"]
    print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    if len(sdf):
        print(sdf[[c for c in ("aspect", "stress", "rate", "rate_err", "rate_cv", "eq7_rate", "static", "strain_final",
                               "wall_s")
                   if c in sdf]].to_string(
            index=False, float_format=lambda v: f"{v:.4g}"))
    for key, f in fits.items():
        if "error" in f:
            print(f"{key}: {f['error']}")
            continue
        names = [k for k in ("sigma_y", "mu_p", "k", "n") if k in f]
        body = ", ".join(f"{k} = {f[k]:.4g} [{f[k + '_lo']:.4g}, {f[k + '_hi']:.4g}]" for k in names)
        print(f"{key} (rates <= {f['max_rate']:g}): {body}; chi2/dof = {f['chi2']:.3g}/{f['dof']}, "
              f"AIC = {f['aic']:.4g}")


def run(args: argparse.Namespace) -> int:
    """The command; with ``--json`` the tables and progress go to stderr and only the JSON to stdout."""
    if not args.json:
        return _run(args)
    with contextlib.redirect_stdout(sys.stderr):
        code, summary = _run(args)
    print(json.dumps(summary, default=float))
    return code


def _run(args):
    from simcore.system import SystemParams

    from .sweep import run_sweep, summarize

    rates = _check(args)
    params = SystemParams(n=args.n, phi=args.phi, w=args.w, dim=args.dim, seed=args.seed)
    tasks = flow_tasks(args.runs_dir, params, rates, args.strain, args.drag, args.stresses, args.stress_time,
                       args.aspect)
    t0 = time.perf_counter()
    print(f"flow: {len(rates)} rates, {len(args.stresses)} stresses, {args.dim}-D {args.drag}, N = {args.n}, "
          f"strain {args.strain:g} per rate", flush=True)
    results = run_sweep(tasks, scheduler=args.scheduler, workers=args.workers)
    print(f"{summarize(results)}; {time.perf_counter() - t0:.1f} s wall", flush=True)
    rng = np.random.default_rng(12345)
    df, sdf = _points(tasks, results, args.skip_strain, args.bootstrap, rng)
    if not len(df):
        raise UsageError("every run failed; nothing to analyse")
    fits = _fits(df, args.fit_max_rate)
    b = fits.get("bingham_drive_max", {})
    if len(sdf) and "mu_p" in b:
        from .rheology import eq7_rate

        sdf["eq7_rate"] = eq7_rate(sdf["stress"], b["sigma_y"], b["mu_p"])
    sfx = _suffix(args.dim, args.drag)
    os.makedirs(args.out_dir, exist_ok=True)
    df.to_csv(os.path.join(args.out_dir, f"flow{sfx}.csv"), index=False)
    if len(sdf):
        sdf.to_csv(os.path.join(args.out_dir, f"flow_stress{sfx}.csv"), index=False)
    pd.DataFrame([{"fit": k, **v} for k, v in fits.items()]).to_csv(
        os.path.join(args.out_dir, f"flow_fits{sfx}.csv"), index=False)
    _print(df, sdf, fits)
    if not args.no_figures:
        from .rheology_plots import plot_fig7

        fig = os.path.join(args.out_dir, f"fig7{sfx}.png")
        plot_fig7(df, sdf, fits, [t.path for t in tasks if t.protocol == "steady-shear"], fig)
        print(f"figure: {fig}")
    code = 1 if any(r.status == "failed" for r in results) else 0
    if not args.json:
        return code
    return code, {"points": df.to_dict("records"), "stress_controlled": sdf.to_dict("records"), "fits": fits,
                  "wall_s": time.perf_counter() - t0}
