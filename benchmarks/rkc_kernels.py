"""``rkc``'s two force passes side by side: the scalar pass against the vector one (``simcore.accel.chebyshev``).

For each size, one equilibrated packing is sheared at ``--rate`` to ``--strain`` by ``rkc`` at ``--tol`` with
``kernel='scalar'`` and ``kernel='vector'``, alternating, the fastest of ``--repeats`` timings of each kept.
Both take nearly as many steps (the error estimates differ by round-off, and the step control follows them);
the table gives the wall time, the steps, the force passes, the time per pass and the scalar-over-vector ratio
of the wall times.  ``settings.VECTOR_RKC_MIN_BUBBLES``,
where ``kernel='auto'`` takes the vector pass, is read off this table.

    python benchmarks/rkc_kernels.py                    # N = 12, 18, 24, 30; rate 1e-5, strain 1, tol 1e-4

Writes ``benchmarks/results/rkc_kernels.csv`` (the CPU model on its first line).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout's packages, not an installed copy
sys.path.insert(0, HERE)

from simcore.minimize import equilibrate  # noqa: E402
from simcore.protocols import wall_energy  # noqa: E402
from simcore.runner import Runner  # noqa: E402
from simcore.settings import IntegratorSettings  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

from bench_step import cpu_model  # noqa: E402


def one_size(n, args):
    """Both kernels on one packing of ``n x n``: a row per kernel."""
    s = build_system(SystemParams(n=n, phi=1.0, w=0.75, seed=args.seed))
    equilibrate(s)
    ew = wall_energy(s)
    best, runs = {}, {}
    for kernel in ("scalar", "vector"):  # compile and warm up outside the timings
        Runner(s, IntegratorSettings(integrator="rkc", tol=args.tol, kernel=kernel), rate=args.rate, e_wall=ew,
               stride=0).advance(until=1e-3 / args.rate)
    for _ in range(args.repeats):
        for kernel in ("scalar", "vector"):
            r = Runner(s, IntegratorSettings(integrator="rkc", tol=args.tol, kernel=kernel), rate=args.rate,
                       e_wall=ew, stride=0)
            t0 = time.perf_counter()
            r.advance(until=args.strain / args.rate)
            w = time.perf_counter() - t0
            if w < best.get(kernel, float("inf")):
                best[kernel], runs[kernel] = w, r
    rows = []
    for kernel in ("scalar", "vector"):
        r = runs[kernel]
        passes = int(r.state["cg_iterations"][0])
        rows.append(dict(n=n, bubbles=r.pos.shape[0], kernel=kernel, stepper=r.stepper, wall_s=best[kernel],
                         steps=r.step, passes=passes, us_per_pass=1e6 * best[kernel] / passes,
                         scalar_over_vector=best["scalar"] / best[kernel] if kernel == "vector" else 1.0))
        print(rows[-1], flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[12, 18, 24, 30])
    ap.add_argument("--rate", type=float, default=1e-5)
    ap.add_argument("--strain", type=float, default=1.0)
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--repeats", type=int, default=2, help="timings per run (the fastest is kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "rkc_kernels.csv"))
    args = ap.parse_args(argv)
    rows = [row for n in args.sizes for row in one_size(n, args)]
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; rkc tol {args.tol:g}, rate {args.rate:g}, strain {args.strain:g}, seed "
                 f"{args.seed}, wall = the fastest of {args.repeats}\n")
        fh.write(",".join(rows[0]) + "\n")
        for row in rows:
            fh.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in row.values()) + "\n")
    print("wrote", args.output)


if __name__ == "__main__":
    main()
