"""Where ``rkc`` with local substeps wins: its wall time beside the global step's, by size and tolerance.

For each ``--tols`` tolerance, each ``--sizes`` N and each ``--seeds`` packing, one equilibrated N x N
packing (phi = 1, w = 0.75, Table I's) is sheared at ``--rate`` to the strain of ``--strains`` (one per
tolerance) by ``rkc`` with one global step and with ``local_steps=True``, alternating, ``--repeats`` times
each (the fastest timing of each kept).  This is what sets ``simcore.settings.LOCAL_STEPS_MIN_BUBBLES``.

    python benchmarks/local_steps_sizes.py --seeds 0 1         # about 15 min
    python benchmarks/local_steps_sizes.py --sizes 24 30 --seeds 0 1 --tols 1e-4 --strains 2

Writes ``benchmarks/results/local_steps_sizes.csv`` (the CPU model on its first line): per row the wall
seconds of both, their ratio (local / global, below 1 where local steps win), steps and events of both.
"""
from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout's packages, not an installed copy
sys.path.insert(0, HERE)

from simcore.minimize import equilibrate  # noqa: E402
from simcore.protocols import wall_energy  # noqa: E402
from simcore.settings import IntegratorSettings  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

from bench_slow_shear import events_of, shear  # noqa: E402
from bench_step import cpu_model  # noqa: E402


def one(n, seed, tol, strain, args):
    """The row of one packing and tolerance."""
    s = build_system(SystemParams(n=n, phi=1.0, w=0.75, seed=seed))
    equilibrate(s)
    ew = wall_energy(s)
    cfg = {"global": IntegratorSettings(integrator="rkc", tol=tol),
           "local": IntegratorSettings(integrator="rkc", tol=tol, local_steps=True)}
    for st in cfg.values():  # compiled before any timing
        shear(s, ew, st, args.rate, 1e-3)
    best, runs = {k: float("inf") for k in cfg}, {}
    for _ in range(args.repeats):
        for k, st in cfg.items():
            wall, r, out = shear(s, ew, st, args.rate, strain)
            best[k] = min(best[k], wall)
            runs[k] = (r.step, events_of(out, n).size)
    row = dict(n=n, bubbles=s.n_bulk, seed=seed, tol=tol, strain=strain, global_s=best["global"],
               local_s=best["local"], ratio=best["local"] / best["global"], global_steps=runs["global"][0],
               local_steps=runs["local"][0], global_events=runs["global"][1], local_events=runs["local"][1])
    print(", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()), flush=True)
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[12, 18, 24, 30, 42])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--tols", type=float, nargs="+", default=[1e-4, 2e-5])
    p.add_argument("--strains", type=float, nargs="+", default=[2.0, 1.0], help="one per tolerance")
    p.add_argument("--rate", type=float, default=1e-5)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("-o", "--out", default=os.path.join(HERE, "results", "local_steps_sizes.csv"))
    args = p.parse_args(argv)
    if len(args.strains) != len(args.tols):
        p.error("--strains takes one strain per --tols tolerance")
    rows = [one(n, seed, tol, strain, args) for tol, strain in zip(args.tols, args.strains)
            for n in args.sizes for seed in args.seeds]
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; rate {args.rate:g}; fastest of {args.repeats} alternating timings\n")
        fh.write(",".join(rows[0]) + "\n")
        for r in rows:
            fh.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in r.values()) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
