"""Stability map: the largest step each fixed-step scheme runs stably at, beside its linear bound.

For real sheared packings (2-D, mean-field drag) and each of 'euler',
'trapezoid-block' and 'trapezoid-jacobi' (2 sweeps), the script bisects on the
step ``h`` for the largest one at which a run stays stable, and sets it beside
the scheme's linear stability bound at the packing the run starts from
(:func:`simcore.stability.linear_bound`; the guard refuses above ``stability.FRACTION`` of it).

A packing: build and equilibrate (``phi, w, alpha, n``, seed 0), then
pre-shear it at the run's rate to a strain of ``PRESHEAR_STRAIN`` with
'trapezoid-jacobi' at ``SAFE_DT`` (at rate 0: an affine step strain of
``STEP_STRAIN`` instead).  A trial at ``h`` runs the scheme from there for
``max(MIN_STEPS, a strain of RUN_STRAIN)`` steps (``ZERO_RATE_STEPS`` at rate 0)
with ``stability="watch"`` (no bound checked up front, the in-run watch on),
and is unstable only when the run raises a :class:`simcore.runner.BlowUpError`:

``blowup``  a plain :class:`BlowUpError` (non-finite positions, an overlap beyond
            the model's limit, a failed solve),
``watch``   the in-run watch stopped it (:class:`simcore.runner.UnstableRunError`:
            a growing step-to-step oscillation of E, or E rising at zero rate).

Accuracy is not a criterion: ``stress_dev``, the relative difference of the
final shear stress of the run at ``measured`` from that of the same scheme at
``SAFE_DT`` at the same time, is reported for information only (it measures
event timing, not stability).  ``--no-stress-dev`` skips its reference runs.

The bisection starts from ``[0.5, 4] x bound`` (widened when an end is on the
wrong side) and stops at ``BISECT_RTOL``; ``measured`` is the largest stable
step it found, ``criterion`` what fired at the smallest unstable one.  The
verdict need not be monotone in ``h``, so the steps ``SCAN x measured`` are
tried after it: ``first_fail`` is the smallest of them that fails (NaN when
none does), ``scan`` lists each one's verdict.

Usage:  python benchmarks/stability_map.py [--quick] [--no-stress-dev] [-n N]
Writes benchmarks/results/stability_map.csv and docs/figures/stability_map.png.
"""
from __future__ import annotations

import argparse
import copy
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from simcore import runner as _runner  # noqa: E402  (its _VECTOR_FAILED: whether the process fell back)
from simcore.cells import build_pairs  # noqa: E402
from simcore.protocols import prepare  # noqa: E402
from simcore.runner import BlowUpError, Runner, UnstableRunError  # noqa: E402
from simcore.stability import bulk_matrices, linear_bound  # noqa: E402
from simcore.settings import IntegratorSettings  # noqa: E402
from simcore.system import SystemParams  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from bench_step import cpu_model  # noqa: E402
CSV = os.path.join(HERE, "results", "stability_map.csv")
FIGURE = os.path.join(HERE, "..", "docs", "figures", "stability_map.png")

SCHEMES = ("euler", "trapezoid-block", "trapezoid-jacobi")
BASE = dict(phi=1.0, w=0.75, alpha=2.0, rate=1e-3)
SWEEPS = {"phi": (0.84, 0.9, 1.0, 1.15, 1.3), "w": (0.0, 0.1, 0.75), "alpha": (2.0, 2.5, 3.0),
          "rate": (0.0, 1e-3, 0.1)}
QUICK_SWEEPS = {"phi": (1.0, 1.3), "w": (0.75,), "alpha": (2.0,), "rate": (1e-3,)}
SAFE_DT = 0.05
PRESHEAR_STRAIN = 0.01
STEP_STRAIN = 1e-3
MIN_STEPS = 2000
RUN_STRAIN = 0.005
ZERO_RATE_STEPS = 3000
BISECT_RTOL = 0.02
#: after the bisection, these multiples of ``measured`` are tried (the verdict need not be monotone in h)
SCAN = (1.05, 1.1, 1.2, 1.5)
#: the bisection's bracket may widen to these multiples of the bound
H_FLOOR, H_CAP = 1.0 / 16, 32.0


def grid_points(sweeps):
    """``(varied, point)`` pairs: the base point once, then one parameter changed at a time."""
    points = [("base", dict(BASE))]
    for name, values in sweeps.items():
        points += [(name, {**BASE, name: v}) for v in values if v != BASE[name]]
    return points


class Packings:
    """Equilibrated and pre-sheared packings, each made once."""

    def __init__(self, n):
        self.n, self.equilibrated, self.started = n, {}, {}

    def equilibrate(self, phi, w, alpha):
        key = (phi, w, alpha)
        if key not in self.equilibrated:
            system, _, e_wall = prepare(SystemParams(n=self.n, phi=phi, w=w, alpha=alpha, seed=0, dim=2))
            self.equilibrated[key] = (system, e_wall)
        return self.equilibrated[key]

    def start(self, point):
        """``(system, e_wall, strain0)``: the packing a trial at ``point`` starts from."""
        key = tuple(point[k] for k in ("phi", "w", "alpha", "rate"))
        if key not in self.started:
            system, e_wall = self.equilibrate(point["phi"], point["w"], point["alpha"])
            self.started[key] = preshear(system, e_wall, point["rate"])
        return self.started[key]


def preshear(system, e_wall, rate):
    """A copy of ``system`` sheared to ``PRESHEAR_STRAIN`` at ``rate`` (rate 0: an affine step strain)."""
    out = copy.copy(system)
    if rate == 0.0:
        out.pos = system.pos.copy()
        out.pos[:, 0] += STEP_STRAIN * (out.pos[:, 1] - 0.5 * system.params.H)
        return out, e_wall, STEP_STRAIN
    st = IntegratorSettings(integrator="trapezoid-jacobi", dt=SAFE_DT, stability="off")
    r = Runner(system, st, rate=rate, e_wall=e_wall, stride=1000)
    r.advance(until=PRESHEAR_STRAIN / rate)
    out.pos = r.pos.copy()
    return out, e_wall, r.strain


def bound_of(system, scheme):
    """The linear stability bound of ``scheme`` at ``system``'s packing (the guard's number)."""
    p = system.params
    pi, pj = build_pairs(system.pos, system.radius, p.L, 0.3, system.role.astype(np.int8))
    K, A = bulk_matrices(system.pos, system.radius, pi, pj, p.L, p.alpha, p.n_bulk)
    return linear_bound(scheme, K, A, sweeps=2)


def trial_steps(h, rate):
    """Steps of a trial at ``h``: ``MIN_STEPS`` or a strain of ``RUN_STRAIN`` (``ZERO_RATE_STEPS`` at rate 0)."""
    if rate == 0.0:
        return ZERO_RATE_STEPS
    return max(MIN_STEPS, int(math.ceil(RUN_STRAIN / (rate * h))))


def reference_stress(start, scheme, rate, t):
    """The shear stress of ``scheme`` at ``SAFE_DT`` from ``start`` at time ``t`` (linear between samples)."""
    system, e_wall, strain0 = start
    st = IntegratorSettings(integrator=scheme, dt=SAFE_DT, stability="off")
    r = Runner(system, st, rate=rate, e_wall=e_wall, strain0=strain0, stride=1)
    out = r.advance(until=t + SAFE_DT)
    return float(np.interp(t, out["time"], out["stress"]))


def trial(start, scheme, h, rate):
    """``(verdict, t, stress, stepper, where)`` of a run of ``scheme`` at ``h`` from ``start``: verdict None
    (stable; t and stress at its end), 'watch' (UnstableRunError) or 'blowup' (any other BlowUpError)."""
    system, e_wall, strain0 = start
    st = IntegratorSettings(integrator=scheme, dt=h, stability="watch")
    r = Runner(system, st, rate=rate, e_wall=e_wall, strain0=strain0, stride=1000, guard=False)
    try:
        out = r.advance(steps=trial_steps(h, rate))
    except UnstableRunError as exc:
        return "watch", math.nan, math.nan, r.stepper, exc.step
    except BlowUpError as exc:
        return "blowup", math.nan, math.nan, r.stepper, exc.step
    return None, float(out["time"][-1]), float(out["stress"][-1]), r.stepper, r.step


def bracket(stable, bound):
    """``(lo, hi, why)``: a stable and an unstable step around the limit (lo or hi None past the floor or cap)."""
    lo, hi = 0.5 * bound, 4.0 * bound
    while stable(lo) is not None:
        lo, hi = 0.5 * lo, lo
        if lo < H_FLOOR * bound:
            return None, hi, stable(hi)
    why = stable(hi)
    while why is None:
        lo, hi = hi, 2.0 * hi
        if hi > H_CAP * bound:
            return lo, None, None
        why = stable(hi)
    return lo, hi, why


def measure(stable, bound):
    """``(measured, criterion)``: the largest stable step to ``BISECT_RTOL`` and what fired just above it."""
    lo, hi, why = bracket(stable, bound)
    if lo is None:
        return math.nan, f"unstable down to {H_FLOOR:g} x bound ({why})"
    if hi is None:
        return lo, f"stable up to {H_CAP:g} x bound"
    while hi / lo > 1.0 + BISECT_RTOL:
        mid = math.sqrt(lo * hi)
        fired = stable(mid)
        lo, hi, why = (mid, hi, why) if fired is None else (lo, mid, fired)
    return lo, why


def map_point(packings, point, scheme, log, stress_dev=True):
    """The row fields of ``scheme`` at ``point``: bound, measured, criterion, first_fail, scan, stress_dev."""
    start = packings.start(point)
    bound = bound_of(start[0], scheme)
    runs = {}

    def stable(h):
        if h not in runs:
            n_failed = len(_runner._VECTOR_FAILED)
            runs[h] = res = trial(start, scheme, h, point["rate"])
            why, _, _, stepper, step = res
            log(f"    h = {h:.4g} ({h / bound:.3f} x bound): {why or 'stable'} at step {step} [{stepper}]")
            if len(_runner._VECTOR_FAILED) > n_failed:
                log(f"    !! the process fell back to the scalar kernel during this trial: {_runner._VECTOR_FAILED[-1]}")
        return runs[h][0]

    measured, why = measure(stable, bound)
    first_fail, scan = math.nan, []
    if math.isfinite(measured):
        for f in SCAN:
            fired = stable(f * measured)
            scan.append(f"{f:g}:{fired or 'stable'}")
            if fired is not None and not math.isfinite(first_fail):
                first_fail = f * measured
    dev = math.nan
    if stress_dev and math.isfinite(measured):
        _, t, s, _, _ = runs[measured]
        s_ref = reference_stress(start, scheme, point["rate"], t)
        dev = abs(s - s_ref) / abs(s_ref) if s_ref else math.nan
    return dict(bound=bound, measured=measured, criterion=why, first_fail=first_fail, scan=" ".join(scan),
                stress_dev=dev)


COLUMNS = ("scheme,phi,w,alpha,rate,n,bound,measured,ratio,first_fail,first_fail_ratio,criterion,stress_dev,"
           "scan")


def write_csv(rows, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}\n")
        fh.write(COLUMNS + "\n")
        for r in rows:
            fh.write(f"{r['scheme']},{r['phi']:g},{r['w']:g},{r['alpha']:g},{r['rate']:g},{r['n']},"
                     f"{r['bound']:.5g},{r['measured']:.5g},{r['ratio']:.4g},{r['first_fail']:.5g},"
                     f"{r['first_fail_ratio']:.4g},{r['criterion']},{r['stress_dev']:.3g},{r['scan']}\n")


def run_map(sweeps, n, log=print, stress_dev=True):
    """Every row of the map: one per grid point and scheme (a failed point gets NaNs and its error)."""
    packings, rows = Packings(n), []
    for varied, point in grid_points(sweeps):
        for scheme in SCHEMES:
            t0 = time.perf_counter()
            try:
                f = map_point(packings, point, scheme, log, stress_dev)
            except Exception as exc:  # a packing that does not equilibrate: recorded, the map goes on
                f = dict(bound=math.nan, measured=math.nan, first_fail=math.nan, scan="", stress_dev=math.nan,
                         criterion=f"failed: {type(exc).__name__}: {exc}"[:120])
            b = f["bound"]
            row = dict(scheme=scheme, varied=varied, n=n, **f, **point,
                       ratio=f["measured"] / b if b else math.nan,
                       first_fail_ratio=f["first_fail"] / b if b else math.nan)
            row["criterion"] = row["criterion"].replace(",", ";")
            rows.append(row)
            log(f"{scheme:>16} {varied:>5} phi={point['phi']:g} w={point['w']:g} alpha={point['alpha']:g} "
                f"rate={point['rate']:g}: bound {b:.4g} measured {f['measured']:.4g} ratio {row['ratio']:.3f} "
                f"[{row['criterion']}] first_fail {row['first_fail_ratio']:.3f} x bound ({f['scan']}) "
                f"stress_dev {f['stress_dev']:.3g} ({time.perf_counter() - t0:.1f} s)")
    return rows


def plot(rows, sweeps, path):
    """Measured limit (filled) and bound (open) against phi per scheme, small panels for w, alpha, rate; the
    first failing step of the scan above ``measured`` as crosses."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 6.5))
    gs = fig.add_gridspec(2, 3, height_ratios=(1.6, 1))
    panels = [("phi", fig.add_subplot(gs[0, :]))] + [(k, fig.add_subplot(gs[1, i])) for i, k in
                                                   enumerate(("w", "alpha", "rate"))]
    colours = dict(zip(SCHEMES, ("C0", "C1", "C2")))
    for name, ax in panels:
        values = sorted(set(sweeps[name]) | {BASE[name]})
        for scheme in SCHEMES:
            sel = [next((r for r in rows if r["scheme"] == scheme and r[name] == v and
                         all(r[k] == BASE[k] for k in BASE if k != name)), None) for v in values]
            x = np.arange(len(values)) if name == "rate" else np.array(values, float)
            b = [r["bound"] if r else math.nan for r in sel]
            m = [r["measured"] if r else math.nan for r in sel]
            ff = [r["first_fail"] if r else math.nan for r in sel]
            ax.plot(x, m, "o-", color=colours[scheme], label=f"{scheme} measured")
            ax.plot(x, b, "s--", mfc="none", color=colours[scheme], label=f"{scheme} bound")
            ax.plot(x, ff, "x", ms=8, mew=1.5, color=colours[scheme], label=f"{scheme} first fail (scan)")
        if name == "rate":
            ax.set_xticks(np.arange(len(values)), [f"{v:g}" for v in values])
        ax.set_yscale("log")
        ax.set_xlabel({"phi": "gas fraction phi", "w": "polydispersity w", "alpha": "alpha",
                       "rate": "strain rate"}[name])
        ax.set_ylabel("h (tau_d)")
        ax.grid(alpha=0.3, which="both")
    lo, hi = panels[0][1].get_ylim()
    panels[0][1].set_ylim(lo, hi * 2.2)  # room for the legend above the curves
    panels[0][1].legend(ncol=3, fontsize=7, loc="upper center")
    panels[0][1].set_title(f"largest stable step (blow-up or watch only): measured (filled), linear bound (open), "
                           f"first failing scan step (x)\nbase phi={BASE['phi']:g} w={BASE['w']:g} "
                           f"alpha={BASE['alpha']:g} rate={BASE['rate']:g}", fontsize=9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a tiny grid (smoke run)")
    ap.add_argument("--no-stress-dev", action="store_true", help="skip the reference runs of stress_dev")
    ap.add_argument("-n", type=int, default=None, help="bubbles per side (default 10; 6 with --quick)")
    ap.add_argument("-o", "--output", default=CSV)
    ap.add_argument("--figure", default=FIGURE)
    args = ap.parse_args(argv)
    sweeps = QUICK_SWEEPS if args.quick else SWEEPS
    n = args.n or (6 if args.quick else 10)
    t0 = time.perf_counter()
    rows = run_map(sweeps, n, log=lambda m: print(m, flush=True), stress_dev=not args.no_stress_dev)
    write_csv(rows, args.output)
    plot(rows, sweeps, args.figure)
    fell = _runner._VECTOR_FAILED
    print(f"vector fallback in this process: {'yes: ' + fell[0][:200] if fell else 'no'}")
    print(f"wrote {args.output} and {args.figure} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
