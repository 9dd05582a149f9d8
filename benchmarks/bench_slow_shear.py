"""Slow shear side by side: the fixed-step default against the error-controlled ``rosenbrock``.

For each size, one equilibrated packing is sheared at ``--rate`` to ``--strain`` by
``trapezoid-jacobi`` at ``dt = 0.1`` and by ``rosenbrock`` at each ``--tol``, alternating
(``--repeats`` rounds; medians of the wall times).  The events of each run
(:func:`avalanche.events.detect_events`) are compared with the fixed step's: their number,
the mean and median of ``dE / E_b`` and a two-sample Kolmogorov-Smirnov test of the sizes.

    python benchmarks/bench_slow_shear.py                       # 12 x 12 and 30 x 30, strain 2
    python benchmarks/bench_slow_shear.py --sizes 12 --strain 0.5 --repeats 1

Writes ``benchmarks/results/slow_shear.csv`` (the CPU model on its first line).
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from avalanche.events import detect_events
from simcore.minimize import equilibrate
from simcore.protocols import wall_energy
from simcore.runner import Runner
from simcore.settings import IntegratorSettings
from simcore.system import SystemParams, build_system

HERE = os.path.dirname(os.path.abspath(__file__))


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def shear(system, e_wall, settings, rate, strain):
    """One run: (wall seconds, runner, recorded series)."""
    r = Runner(system, settings, rate=rate, e_wall=e_wall, stride=0)
    t0 = time.perf_counter()
    out = r.advance(until=strain / rate)
    return time.perf_counter() - t0, r, out


def events_of(out, n):
    ev = detect_events({"time": out["time"], "energy": out["energy"], "strain": out["strain"],
                        "stress": out["stress"], "step": out["step"]}, n=n)
    return ev["x"].to_numpy()


def compare(x, ref):
    from scipy.stats import ks_2samp

    p = ks_2samp(x, ref).pvalue if x.size and ref.size else float("nan")
    return {"N_e": x.size, "mean": float(np.mean(x)) if x.size else float("nan"),
            "median": float(np.median(x)) if x.size else float("nan"), "ks_p": float(p)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[12, 30])
    ap.add_argument("--rate", type=float, default=1e-5)
    ap.add_argument("--strain", type=float, default=2.0)
    ap.add_argument("--tols", type=float, nargs="+", default=[3e-4, 1e-4])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "slow_shear.csv"))
    args = ap.parse_args(argv)
    rows = []
    for n in args.sizes:
        s = build_system(SystemParams(n=n, phi=1.0, w=0.75, seed=args.seed))
        equilibrate(s)
        ew = wall_energy(s)
        runs = [("trapezoid-jacobi", "dt=0.1", IntegratorSettings(integrator="trapezoid-jacobi", dt=0.1))]
        runs += [("rosenbrock", f"tol={t:g}", IntegratorSettings(integrator="rosenbrock", tol=t)) for t in args.tols]
        for _, _, st in runs:  # compile outside the timings
            shear(s, ew, st, args.rate, 1e-3)
        walls = {k: [] for k in range(len(runs))}
        kept = {}
        for _ in range(args.repeats):
            for k, (_, _, st) in enumerate(runs):
                w, r, out = shear(s, ew, st, args.rate, args.strain)
                walls[k].append(w)
                kept[k] = (r, out)
        ref = events_of(kept[0][1], n)
        base = float(np.median(walls[0]))
        for k, (name, par, _) in enumerate(runs):
            r, out = kept[k]
            c = compare(events_of(out, n), ref)
            wall = float(np.median(walls[k]))
            rows.append(dict(n=n, scheme=name, param=par, wall_s=wall, speedup=base / wall, steps=r.step,
                             rejected=int(r.state["rejected"][0]), cg_iterations=int(r.state["cg_iterations"][0]),
                             **c))
            print(rows[-1], flush=True)
    os.makedirs(os.path.dirname(args.output), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; rate {args.rate:g}, strain {args.strain:g}, medians of {args.repeats}\n")
        keys = list(rows[0])
        fh.write(",".join(keys) + "\n")
        for row in rows:
            fh.write(",".join(f"{row[k]:.6g}" if isinstance(row[k], float) else str(row[k]) for k in keys) + "\n")
    print("wrote", args.output)


if __name__ == "__main__":
    main()
