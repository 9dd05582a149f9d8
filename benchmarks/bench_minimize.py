"""Tuning of the equilibration minimiser: iterations and wall time to a residual of 1e-12.

20 x 20 packings (w = 0.75 and 0.10; phi = 1.0, 0.90 and 0.85; seed 1) go
through the two-stage equilibration with FIRE at several settings and with
the paper's own overdamped dynamics (explicit Euler of Eq. 3 at dt = 0.2,
capped at 2e6 iterations).  The default FireSettings are the row marked *.

Usage:  python benchmarks/bench_minimize.py [-o benchmarks/results/minimize.csv]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_step import cpu_model  # noqa: E402

from simcore.minimize import FireSettings, equilibrate  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

VARIANTS = {
    "fire default *": FireSettings(),
    "fire dt_max=1": FireSettings(dt_max=1.0),
    "fire dt_max=2": FireSettings(dt_max=2.0),
    "fire alpha0=0.25": FireSettings(alpha0=0.25),
    "fire n_delay=20": FireSettings(n_delay=20),
    "overdamped dt=0.2": FireSettings(method="overdamped", dt0=0.2, max_iter=2_000_000),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=os.path.join(os.path.dirname(__file__), "results", "minimize.csv"))
    ap.add_argument("--n", type=int, default=20)
    args = ap.parse_args(argv)
    build_system(SystemParams(n=4))
    equilibrate(build_system(SystemParams(n=4)))  # compile
    rows = []
    print(f"{'variant':>20} {'w':>5} {'phi':>5} {'bulk iters':>10} {'residual':>9} {'wall s':>7}")
    for w in (0.75, 0.10):
        for phi in (1.0, 0.90, 0.85):
            for name, st in VARIANTS.items():
                s = build_system(SystemParams(n=args.n, phi=phi, w=w, seed=1))
                t0 = time.perf_counter()
                reps = equilibrate(s, st, require=False)
                wall = time.perf_counter() - t0
                b = reps[-1]
                rows.append((name, w, phi, b.iterations, b.residual, b.converged, wall))
                print(f"{name:>20} {w:>5} {phi:>5} {b.iterations:>10} {b.residual:>9.1e} {wall:>7.2f}", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# cpu: {cpu_model()}\n")
        fh.write("variant,w,phi,bulk_iterations,residual,converged,wall_s\n")
        for r in rows:
            fh.write(",".join(str(x) for x in r) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
