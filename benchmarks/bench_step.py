"""ns per bubble-step of every integrator (issue: simcore speed target).

For N = 12, 30, 100, 300 (2-D, w = 0.75, phi = 1.0 and 0.85) each integrator
advances an equilibrated system at a shear rate of 1e-3 (so the Verlet list is
rebuilt now and then) for a fixed number of steps; the wall time of that call
is divided by steps x bubbles (at least 300 steps for the three fast
integrators, so that the set-up of an ``advance`` call, reported in its own
column, is a few per cent at most).  'euler', 'trapezoid-block' and
'trapezoid-jacobi' run with both force kernels (``IntegratorSettings.kernel``:
'vector', the passes of simcore/pairpass.py and simcore/bubblepass.py as
``simcore.integrate.GROUP_MIN_BUBBLES`` picks them, and 'scalar', the scalar
pass), alternating run by run so that the ratio is measured side by side
('auto', the default, takes the vector passes).  "no rebuild" subtracts the measured cost of
the rebuilds that happened (rebuild count x the median time of one
``build_pairs`` call on the same system).  Each figure is the median of 5
runs; compile time is measured once, in a fresh process, before any timing.

Usage:  python benchmarks/bench_step.py [--quick] [-o benchmarks/results/step.csv]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time


sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from simcore.cells import build_pairs  # noqa: E402
from simcore.integrate import IntegratorSettings, Runner  # noqa: E402
from simcore.minimize import equilibrate  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

INTEGRATORS = ["euler", "trapezoid-block", "trapezoid-jacobi", "trapezoid", "adaptive"]
TWO_KERNELS = ("euler", "trapezoid-block", "trapezoid-jacobi")


_WARM = """
import time
t0 = time.perf_counter()
from simcore.integrate import IntegratorSettings, Runner
from simcore.minimize import equilibrate
from simcore.system import SystemParams, build_system
s = build_system(SystemParams(n=6, phi=1.0, seed=0))
equilibrate(s)
for integ in %r:
    Runner(s, IntegratorSettings(integrator=integ), rate=1e-3, stride=100).advance(steps=3)
print(time.perf_counter() - t0)
"""


def compile_time():
    """Import + first call of every kernel in a fresh process: (cold cache, warm cache) seconds."""
    import subprocess
    import tempfile

    root = os.path.join(os.path.dirname(__file__), "..")
    code = _WARM % (INTEGRATORS,)
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=root)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
    return cold, warm


_SYSTEMS = {}


def equilibrated(n, phi):
    """One equilibrated system per (n, phi), reused by every integrator.

    Residual 1e-12 up to N = 30; 1e-7 above (the step cost does not depend on
    it, and FIRE on 90 000 bubbles to 1e-12 would dominate the benchmark).
    """
    from simcore.minimize import FireSettings

    if (n, phi) not in _SYSTEMS:
        s = build_system(SystemParams(n=n, phi=phi, w=0.75, seed=1))
        equilibrate(s, FireSettings(ftol=1e-12 if n <= 30 else 1e-7))
        _SYSTEMS[(n, phi)] = s
    return _SYSTEMS[(n, phi)]


def bench(n, phi, integrator, steps, repeats=5, rate=1e-3):
    """{kernel: (ns per bubble-step, same without rebuilds, rebuilds, us per rebuild, ms per call)}; kernels alternate.

    "ms per call" is what one ``advance`` call costs beyond its steps (the
    chunk's set-up: tables of the vector pass, work arrays): the median time
    of a one-step call minus one step at the measured rate.  The step counts
    are chosen so that it is a few per cent of a timed call at most.
    """
    s = equilibrated(n, phi)
    kernels = ("vector", "scalar") if integrator in TWO_KERNELS else ("auto",)
    runs = {k: [] for k in kernels}
    single = {k: [] for k in kernels}
    rebuilds = {k: [] for k in kernels}
    for _ in range(repeats):
        for kern in kernels:
            settings = IntegratorSettings(integrator=integrator, dt=0.1, tol=1e-6, kernel=kern)
            r = Runner(s, settings, rate=rate, stride=1000)
            r.advance(steps=1)
            t0 = time.perf_counter()
            r.advance(steps=1)
            single[kern].append(time.perf_counter() - t0)
            b0 = r.rebuilds
            t0 = time.perf_counter()
            r.advance(steps=steps)
            runs[kern].append(time.perf_counter() - t0)
            rebuilds[kern].append(r.rebuilds - b0)
    tb = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        build_pairs(s.pos, s.radius, s.L, IntegratorSettings().skin, s.role)
        tb.append(time.perf_counter() - t0)
    nbub = s.pos.shape[0]
    out = {}
    for kern in kernels:
        med = statistics.median(runs[kern])
        reb = statistics.median(rebuilds[kern])
        per = med / steps / nbub * 1e9
        per_no = (med - reb * statistics.median(tb)) / steps / nbub * 1e9
        call = (statistics.median(single[kern]) - med / steps) * 1e3
        out[kern] = (per, per_no, reb, statistics.median(tb) * 1e6, call)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[12, 30, 100, 300])
    ap.add_argument("--phis", type=float, nargs="+", default=[1.0, 0.85])
    ap.add_argument("--big-below-jamming", action="store_true",
                    help="also run N >= 300 below phi = 1 (FIRE on 90 000 bubbles near jamming takes long)")
    ap.add_argument("-o", "--output", default=os.path.join(os.path.dirname(__file__), "results", "step.csv"))
    args = ap.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)
    cold, warm = compile_time()
    print(f"compile: first call of every kernel in a fresh process {cold:.1f} s with an empty numba cache, "
          f"{warm:.1f} s from the cache")
    rows = []
    print(f"{'N':>4} {'phi':>5} {'integrator':>16} {'kernel':>7} {'ns/bubble-step':>15} {'no rebuild':>11} "
          f"{'rebuilds':>9} {'us/rebuild':>10} {'ms/call':>8} {'steps':>6}")
    for n in args.sizes:
        for phi in args.phis:
            if n >= 300 and phi < 1.0 and not args.big_below_jamming:
                continue
            for integ in INTEGRATORS:
                work = 3e6 if integ in TWO_KERNELS else 6e5
                steps = max(300 if integ in TWO_KERNELS else 20, int(work / n**2))
                if args.quick:
                    steps = max(10, steps // 20)
                for kern, (per, per_no, reb, tb, call) in bench(n, phi, integ, steps).items():
                    rows.append((n, phi, integ, kern, per, per_no, reb, tb, steps, call))
                    print(f"{n:>4} {phi:>5} {integ:>16} {kern:>7} {per:>15.1f} {per_no:>11.1f} {reb:>9.0f} {tb:>10.1f} "
                          f"{call:>8.2f} {steps:>6}", flush=True)
    os.makedirs(os.path.dirname(args.output), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write("n,phi,integrator,kernel,ns_per_bubble_step,ns_per_bubble_step_no_rebuild,rebuilds,us_per_rebuild,"
                 "steps,ms_per_call\n")
        for r in rows:
            fh.write(",".join(str(x) for x in r) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
