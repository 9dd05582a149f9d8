"""Cost of one try of a step under slow shear: wall time, steps, rejections and CG iterations per try.

One equilibrated packing (phi = 1, w = 0.75, seed 0) is sheared at rate 1e-5 to ``--strain``
by one scheme, after a warm-up of strain 1e-3 that compiles its loop.  The checkout whose
``simcore`` is first on ``sys.path`` is measured, so two checkouts compare side by side with

    python benchmarks/step_cost.py --n 30 --integrator rosenbrock --tol 1e-4 --strain 0.3
    PYTHONPATH=DIR python benchmarks/step_cost.py --n 30 --integrator rosenbrock --tol 1e-4 --strain 0.3

Prints one line (the CPU model first); nothing is written.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--integrator", default="rosenbrock")
    ap.add_argument("--tol", type=float, default=1e-4, help="tolerance of the error-controlled steppers")
    ap.add_argument("--dt", type=float, default=0.1, help="step of the fixed-step schemes")
    ap.add_argument("--strain", type=float, default=0.3)
    a = ap.parse_args(argv)
    from simcore.minimize import equilibrate
    from simcore.protocols import wall_energy
    from simcore.runner import Runner
    from simcore.settings import ADAPTIVE_INTEGRATORS, IntegratorSettings
    from simcore.system import SystemParams, build_system

    sys.path.insert(0, HERE)
    from bench_step import cpu_model

    s = build_system(SystemParams(n=a.n, phi=1.0, w=0.75, seed=0))
    equilibrate(s)
    ew = wall_energy(s)
    adaptive = a.integrator in ADAPTIVE_INTEGRATORS
    st = IntegratorSettings(integrator=a.integrator, tol=a.tol) if adaptive else \
        IntegratorSettings(integrator=a.integrator, dt=a.dt)
    Runner(s, st, rate=1e-5, e_wall=ew, stride=0).advance(until=1e-3 / 1e-5)
    r = Runner(s, st, rate=1e-5, e_wall=ew, stride=0)
    t0 = time.perf_counter()
    r.advance(until=a.strain / 1e-5)
    wall = time.perf_counter() - t0
    tries = r.step + int(r.state["rejected"][0])
    cg = int(r.state["cg_iterations"][0])
    print(f"cpu: {cpu_model()}")
    print(f"N={a.n} {a.integrator} {'tol' if adaptive else 'dt'}={a.tol if adaptive else a.dt:g} strain {a.strain:g}: "
          f"{wall:.2f} s, {r.step} steps, {tries - r.step} rejected, {cg / tries:.1f} CG iterations per try, "
          f"{wall / tries * 1e6:.1f} us per try ({wall / tries / a.n ** 2 * 1e9:.0f} ns per bubble)")


if __name__ == "__main__":
    main()
