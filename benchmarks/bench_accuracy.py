"""Work-precision: run time against error for every integrator (and the paper's h = 0.2 claim).

Scene: a 12 x 12 foam (phi = 1, w = 0.75, seed 1), equilibrated, then
(a) a step strain of 1e-3 relaxing to t = 20 with the walls fixed, and
(b) steady shear at rate 1e-3 to strain 0.02 (elastic loading, before the first event).
The reference is the full trapezoid at h = 1e-4 (checked against h = 2e-4: their
difference is printed as the reference's own error).  Errors: the largest
bulk-bubble position error at the end (length units) and the relative error
of the final energy and stress.  Each wall time is the median of 3 runs.

Usage:  python benchmarks/bench_accuracy.py [-o benchmarks/results/accuracy.csv]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_step import cpu_model  # noqa: E402

from simcore.integrate import IntegratorSettings, Runner  # noqa: E402
from simcore.protocols import prepare  # noqa: E402
from simcore.system import SystemParams  # noqa: E402

SCHEMES = [("euler", [0.02, 0.05, 0.1, 0.2]), ("trapezoid-block", [0.02, 0.05, 0.1, 0.2, 0.4]),
           ("trapezoid-jacobi", [0.05, 0.1, 0.2, 0.4]),
           ("trapezoid", [0.02, 0.05, 0.1, 0.2, 0.4]), ("adaptive", [1e-6, 1e-7, 1e-8, 1e-9])]


def scene(kind):
    system, _, e_wall = prepare(SystemParams(n=12, phi=1.0, w=0.75, seed=1))
    if kind == "step":
        system.pos[:, 0] += 1e-3 * (system.pos[:, 1] - 0.5 * system.H)
        return system, e_wall, 0.0, 1e-3, 20.0
    return system, e_wall, 1e-3, 0.0, 20.0


def run(kind, integrator, value, repeats=3):
    system, e_wall, rate, strain0, t_end = scene(kind)
    kw = dict(tol=value, dt=0.01) if integrator == "adaptive" else dict(dt=value)
    st = IntegratorSettings(integrator=integrator, **kw)
    times = []
    for _ in range(repeats):
        r = Runner(system, st, rate=rate, e_wall=e_wall, strain0=strain0, stride=0)
        t0 = time.perf_counter()
        out = r.advance(until=t_end)
        times.append(time.perf_counter() - t0)
    nb = system.n_bulk
    return r.unwrapped()[:nb], out["energy"][-1], out["stress"][-1], statistics.median(times), r.step


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=os.path.join(os.path.dirname(__file__), "results", "accuracy.csv"))
    args = ap.parse_args(argv)
    rows = []
    for kind in ("step", "shear"):
        ref_pos, ref_e, ref_s, _, _ = run(kind, "trapezoid", 1e-4, repeats=1)
        chk_pos, chk_e, _, _, _ = run(kind, "trapezoid", 2e-4, repeats=1)
        print(f"[{kind}] reference self-error: position {np.max(np.abs(chk_pos - ref_pos)):.2e}, "
              f"energy {abs(chk_e - ref_e) / abs(ref_e):.2e}")
        print(f"{'scheme':>16} {'h or tol':>9} {'steps':>7} {'wall s':>8} {'pos err':>9} {'E rel err':>9} {'sig rel err':>11}")
        for integ, values in SCHEMES:
            for v in values:
                try:
                    pos, e, s, wall, steps = run(kind, integ, v)
                except Exception as exc:  # an unstable step: report, don't stop
                    print(f"{integ:>16} {v:>9.2g}   unstable: {str(exc)[:60]}")
                    rows.append((kind, integ, v, "", "", "inf", "inf", "inf"))
                    continue
                pe = float(np.max(np.abs(pos - ref_pos)))
                ee = abs(e - ref_e) / abs(ref_e)
                se = abs(s - ref_s) / abs(ref_s)
                rows.append((kind, integ, v, steps, wall, pe, ee, se))
                print(f"{integ:>16} {v:>9.2g} {steps:>7} {wall:>8.3f} {pe:>9.2e} {ee:>9.2e} {se:>11.2e}", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# cpu: {cpu_model()}\n")
        fh.write("scene,integrator,h_or_tol,steps,wall_s,position_error,energy_rel_error,stress_rel_error\n")
        for r in rows:
            fh.write(",".join(str(x) for x in r) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
