"""Slow shear side by side: the fixed step against the error-controlled ``rosenbrock``, ``rosenbrock3`` and ``rkc``.

For each size, one equilibrated packing is sheared at ``--rate`` to ``--strain`` by
``trapezoid-jacobi`` at ``dt = 0.1`` (``--ref-dt``), by ``rosenbrock`` at each ``--tols``, by ``rosenbrock3`` at
each ``--tols3``, by ``rkc`` at each ``--rkc`` and, with local substeps, each ``--rkc-local``, and by each
``--fixed`` scheme and step, alternating
on ``--seeds`` packings (the fastest of ``--repeats`` timings of each run).  The events of each
scheme (:func:`avalanche.events.detect_events`), pooled over the seeds, are compared with the
fixed step's: their number, the mean and median of ``dE / E_b`` with bootstrap standard errors,
and a two-sample Kolmogorov-Smirnov test of the sizes.

    python benchmarks/bench_slow_shear.py                       # 12 x 12 and 30 x 30, strain 2, seed 0
    python benchmarks/bench_slow_shear.py --sizes 12 --seeds 5 -o benchmarks/results/slow_shear_seeds.csv
    python benchmarks/bench_slow_shear.py --sizes 12 --seeds 5 --tols3 --fixed euler:0.25 trapezoid-block:0.5
    python benchmarks/bench_slow_shear.py --sizes 30 --tols --tols3 --rkc 1e-4:0.3 1e-4:0.6 1e-4:0.8
    python benchmarks/bench_slow_shear.py --sizes 30 --tols --tols3 --rkc 1e-4 --rkc-local 1e-4 --repeats 2
    python benchmarks/bench_slow_shear.py --sizes 60 --strain 0.3 --ref-dt 0.05 --tols --tols3 --rkc 1e-4 2e-5 \
        --fixed trapezoid-jacobi:0.1                            # is the fixed step at dt 0.1 converged?

Writes ``benchmarks/results/slow_shear.csv`` (the CPU model on its first line).  Its
``cg_iterations`` column is the stepper's counter of that name: the CG iterations of the
Rosenbrock steppers, the stages (force passes) of ``rkc``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout's packages, not an installed copy
sys.path.insert(0, HERE)

from avalanche.events import detect_events  # noqa: E402
from simcore.minimize import equilibrate  # noqa: E402
from simcore.protocols import wall_energy  # noqa: E402
from simcore.runner import Runner  # noqa: E402
from simcore.settings import IntegratorSettings  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

from bench_step import cpu_model  # noqa: E402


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


def compare(x, ref, rng):
    """Event statistics of ``x`` beside ``ref``: counts, mean and median with bootstrap standard errors, KS p."""
    from scipy.stats import ks_2samp

    def se(v, fn):
        return float(np.std([fn(rng.choice(v, v.size)) for _ in range(400)])) if v.size > 1 else float("nan")

    p = ks_2samp(x, ref).pvalue if x.size and ref.size else float("nan")
    return {"N_e": x.size, "mean": float(np.mean(x)), "mean_se": se(x, np.mean),
            "median": float(np.median(x)), "median_se": se(x, np.median), "ks_p": float(p)}


def schemes(args):
    """The runs of one size: (name, parameter, settings)."""
    dt = args.ref_dt
    runs = [("trapezoid-jacobi", f"dt={dt:g}", IntegratorSettings(integrator="trapezoid-jacobi", dt=dt))]
    runs += [("rosenbrock", f"tol={t:g}", IntegratorSettings(integrator="rosenbrock", tol=t)) for t in args.tols]
    runs += [("rosenbrock3", f"tol={t:g}", IntegratorSettings(integrator="rosenbrock3", tol=t)) for t in args.tols3]
    for spec in args.rkc:
        tol, _, skin = spec.partition(":")
        st = IntegratorSettings(integrator="rkc", tol=float(tol), skin=float(skin) if skin else None)
        runs.append(("rkc", f"tol={float(tol):g} skin={st.skin:g}", st))
    for tol in args.rkc_local:
        st = IntegratorSettings(integrator="rkc", tol=tol, local_steps=True)
        runs.append(("rkc", f"tol={tol:g} local_steps", st))
    for spec in args.fixed:
        name, dt = spec.split(":")
        runs.append((name, f"dt={float(dt):g}", IntegratorSettings(integrator=name, dt=float(dt))))
    return runs


def one_size(n, args):
    """Every scheme on every seed of size ``n``, alternating; per scheme: wall times, steps, pooled events."""
    runs = schemes(args)
    acc = {k: {"wall": [], "steps": 0, "rejected": 0, "cg": 0, "x": []} for k in range(len(runs))}
    for seed in range(args.seed, args.seed + args.seeds):
        s = build_system(SystemParams(n=n, phi=1.0, w=0.75, seed=seed))
        equilibrate(s)
        ew = wall_energy(s)
        for _, _, st in runs:  # compile and warm up outside the timings
            shear(s, ew, st, args.rate, 1e-3)
        for rep in range(args.repeats):
            for k, (_, _, st) in enumerate(runs):
                w, r, out = shear(s, ew, st, args.rate, args.strain)
                a = acc[k]
                if rep > 0:
                    a["wall"][-1] = min(a["wall"][-1], w)
                    continue
                a["wall"].append(w)
                a["steps"] += r.step
                a["rejected"] += int(r.state["rejected"][0])
                a["cg"] += int(r.state["cg_iterations"][0])
                a["x"].append(events_of(out, n))
    return runs, acc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[12, 30])
    ap.add_argument("--rate", type=float, default=1e-5)
    ap.add_argument("--strain", type=float, default=2.0)
    ap.add_argument("--tols", type=float, nargs="*", default=[1e-4], help="tolerances of 'rosenbrock'")
    ap.add_argument("--tols3", type=float, nargs="*", default=[1e-5, 1e-6], help="tolerances of 'rosenbrock3'")
    ap.add_argument("--rkc", nargs="*", default=[], metavar="TOL[:SKIN]",
                    help="tolerances of 'rkc', each with its Verlet skin (default: the integrator's)")
    ap.add_argument("--rkc-local", type=float, nargs="*", default=[], metavar="TOL",
                    help="tolerances of 'rkc' with local substeps (local_steps=True)")
    ap.add_argument("--fixed", nargs="*", default=[], metavar="SCHEME:DT",
                    help="more fixed-step runs, e.g. euler:0.25 trapezoid-block:0.5")
    ap.add_argument("--ref-dt", type=float, default=0.1,
                    help="step of the fixed-step reference, the first run (tau_d; default 0.1)")
    ap.add_argument("--repeats", type=int, default=1, help="timings per run (the fastest is kept)")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--seeds", type=int, default=1, help="packings per size; events pooled over them")
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "slow_shear.csv"))
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = []
    for n in args.sizes:
        runs, acc = one_size(n, args)
        ref = np.concatenate(acc[0]["x"])
        base = sum(acc[0]["wall"])
        for k, (name, par, _) in enumerate(runs):
            a = acc[k]
            wall = sum(a["wall"])
            rows.append(dict(n=n, seeds=args.seeds, scheme=name, param=par, wall_s=wall, speedup=base / wall,
                             steps=a["steps"], rejected=a["rejected"], cg_iterations=a["cg"],
                             **compare(np.concatenate(a["x"]), ref, rng)))
            print(rows[-1], flush=True)
    write(rows, args)


def write(rows, args):
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; rate {args.rate:g}, strain {args.strain:g}, seeds {args.seed}.."
                 f"{args.seed + args.seeds - 1}, wall = sum over seeds of the fastest of {args.repeats}\n")
        keys = list(rows[0])
        fh.write(",".join(keys) + "\n")
        for row in rows:
            fh.write(",".join(f"{row[k]:.6g}" if isinstance(row[k], float) else str(row[k]) for k in keys) + "\n")
    print("wrote", args.output)


if __name__ == "__main__":
    main()
