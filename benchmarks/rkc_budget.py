"""Where ``rkc``'s time goes in a slow shear: each kernel of its step timed alone, times how often a run calls it.

One equilibrated packing (``--n`` x ``--n``, phi = 1, w = 0.75, seed 0) is sheared at rate 1e-5 to ``--strain``
by ``rkc`` with one global step at ``--tol`` (the vector pass from ``settings.VECTOR_RKC_MIN_BUBBLES`` on), which gives
the wall time and the counters: force passes, tries (steps and rejected tries) and list builds.  Then each
kernel is called ``--calls`` times in a compiled loop on the run's final state (the fastest of five such
loops), and its cost per call times its count in the run is its share of the wall time:

- per force pass: the force pass (``force_pass``, or the vector copy's) and, for all but the last pass of a
  try, the stage's linear combination (``_stage``);
- per try: the first stage (``_first_stage``) and the error estimate (``_error``);
- per accepted step: the move (``steppers.common.move``), the list margin after it (``cells.list_margin``)
  and the copy of the kept forces (``copy_rows2``);
- per list build: the build, the stepper's tables (``refresh``) and the spectral radius.

What the kernels leave of the wall time is the loop's own work (step control, recording, calls).

    python benchmarks/rkc_budget.py                     # 30 x 30, tol 1e-4, strain 1
    python benchmarks/rkc_budget.py --tol 2e-5          # Table I's tolerance

Writes ``benchmarks/results/rkc_budget.csv`` (the CPU model on its first line).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout's packages, not an installed copy
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from bench_step import cpu_model  # noqa: E402
from simcore.minimize import equilibrate  # noqa: E402
from simcore.runner import Runner, loop_params  # noqa: E402
from simcore.settings import default_settings  # noqa: E402
from simcore.steppers import chebyshev as ch  # noqa: E402
from simcore.cells import list_margin  # noqa: E402
from simcore.steppers.common import move  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

RATE = 1e-5


def kernels(vector):
    """The timed loops, by name: ``name -> (loop, what it is counted per)``; each loop takes the run's state and
    a call count."""
    if vector:
        from simcore.accel import chebyshev as vc
        from simcore.accel.cells8 import build_pairs_lanes as build
        force, tables, refresh, view = vc.vector_forces, vc.vector_tables, vc.vrkc_refresh, vc.scalar_view
    else:
        from simcore.cells import build_pairs_2d as build
        force, tables, refresh = ch.force_pass, ch.force_tables, ch.rkc_refresh
        view = njit(lambda s: s)

    @njit
    def k_force(s, pos, ref, radius, group, pi, pj, prm, k):
        e = 0.0
        for _ in range(k):
            e += force(tables(s), pos, pi, pj, prm, s.f2)[0]
        return e

    @njit
    def k_stage(s, pos, ref, radius, group, pi, pj, prm, k):
        e = 0.0
        for _ in range(k):
            e += ch._stage(pos, s.work, 0, 1, 2, s.f2, s.g0, s.pos2, prm, 1.0, 0.5, 0.1, 0.3, s.dr, 0.1, False)
        return e

    @njit
    def k_first(s, pos, ref, radius, group, pi, pj, prm, k):
        e = 0.0
        for _ in range(k):
            e += ch._first_stage(s.f, pos, s.work, 0, 1, s.g0, s.pos2, prm, 0.1)
        return e

    @njit
    def k_error(s, pos, ref, radius, group, pi, pj, prm, k):
        e = 0.0
        for _ in range(k):
            e += ch._error(s.work, 1, s.g0, s.f2, s.pos2, prm, 0.1)
        return e

    @njit
    def k_move(s, pos, ref, radius, group, pi, pj, prm, k):
        e = 0.0
        dr = np.zeros_like(pos)  # a zero step: the positions stay, the work is the same
        for _ in range(k):
            move(pos, dr, s.drprev, prm, 0.0)
            e += list_margin(pos, ref, 0.0, prm.H, prm.skin, s.ycut)
        return e

    @njit
    def k_copy(s, pos, ref, radius, group, pi, pj, prm, k):
        for _ in range(k):
            ch.copy_rows2(s.f, s.f2)
        return 0.0

    @njit
    def k_build(s, pos, ref, radius, group, pi, pj, prm, k):
        n = 0
        for _ in range(k):
            n += build(pos, radius, prm.L, prm.skin, group)[0].size
        return n

    @njit
    def k_refresh(s, pos, ref, radius, group, pi, pj, prm, k):
        for _ in range(k):
            s = refresh(s, pos, radius, pi, pj, prm)
        return 0.0

    @njit
    def k_rho(s, pos, ref, radius, group, pi, pj, prm, k):
        e = 0.0
        for _ in range(k):
            e += ch.spectral_radius(view(s), ref, pi, pj, prm)
        return e

    return {"force pass": (k_force, "passes"), "stage combination": (k_stage, "stages"),
            "first stage": (k_first, "tries"), "error estimate": (k_error, "tries"),
            "move and margin": (k_move, "steps"), "kept forces copy": (k_copy, "steps"),
            "list build": (k_build, "rebuilds"), "stepper tables": (k_refresh, "rebuilds"),
            "spectral radius": (k_rho, "rebuilds")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--strain", type=float, default=1.0)
    ap.add_argument("--calls", type=int, default=5000, help="calls per timed loop (default 5000)")
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "rkc_budget.csv"))
    args = ap.parse_args(argv)
    system = build_system(SystemParams(n=args.n, phi=1.0, w=0.75, seed=0))
    equilibrate(system)
    r = Runner(system, default_settings(2, rate=RATE, tol=args.tol, local_steps=False), rate=RATE, stride=0)
    r.advance(steps=10)  # compiles the loop
    a = r.state[0].copy()
    t0 = time.perf_counter()
    r.advance(until=args.strain / RATE)
    wall = time.perf_counter() - t0
    b = r.state[0]
    count = {"passes": int(b["cg_iterations"] - a["cg_iterations"]), "steps": int(b["step"] - a["step"]),
             "rebuilds": int(b["rebuilds"] - a["rebuilds"])}
    count["tries"] = count["steps"] + int(b["rejected"] - a["rejected"])
    count["stages"] = count["passes"] - count["tries"]
    prm = loop_params(r.settings, r.geometry, r.rate, r.e_wall, r.stride, r.frame_every, r.extrema,
                      step_end=0, t_end=0.0, final=True)
    s = r.scheme
    state = (s, r.pos.copy(), r.ref.copy(), r.radius, r.group, r.pi, r.pj, prm)
    rows = []
    for name, (fn, per) in kernels(r.vector).items():
        k = max(1, args.calls // 50) if per == "rebuilds" else args.calls
        fn(*state, 2)
        best = min(_timed(fn, state, k) for _ in range(5))
        rows.append((name, per, best / k * 1e6, count[per], best / k * count[per]))
    covered = sum(row[4] for row in rows)
    with open(args.output, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; rkc ({type(s).__name__}) tol {args.tol:g}, {args.n} x {args.n}, rate {RATE:g}, "
                 f"strain {args.strain:g}, seed 0: wall {wall:.3f} s, {count['steps']} steps, {count['tries']} tries, "
                 f"{count['passes']} force passes, {count['rebuilds']} list builds; the kernels cover "
                 f"{covered:.3f} s ({100 * covered / wall:.0f} %)\n")
        fh.write("kernel,per,us_per_call,calls,seconds,share_of_wall\n")
        for name, per, us, calls, sec in rows:
            fh.write(f"{name},{per},{us:.3f},{calls},{sec:.4f},{sec / wall:.4f}\n")
    print(open(args.output).read())


def _timed(fn, state, k):
    t0 = time.perf_counter()
    fn(*state, k)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
