"""Cost and accuracy of the flow-curve runs per scheme: why `avalanche flow` takes `rosenbrock` outside 2-D mean-field.

For each scene (drag, dimension, N) and rate, one equilibrated packing is sheared to
``--strain`` by the scene's default fixed step (``dt = min(0.1, 1e-3 / rate)``), by the same
scheme at ``1 / --ref-factor`` of that step (the reference), and by ``rosenbrock`` at each ``--tols``;
side by side in one process.  Per run: wall seconds, steps, and the time-averaged and maximum
wall stress over strain >= ``--skip`` (``avalanche.rheology.flow_point``) with their
differences from the reference.

    python benchmarks/flow_cost.py                 # contact 2-D N = 12, mean-field 3-D N = 6; rates 1e-4, 1e-2
    python benchmarks/flow_cost.py --rates 1e-4 1e-3 --strain 1 --skip 0.2 --ref-factor 2

Writes ``benchmarks/results/flow_cost.csv`` (the CPU model on its first line).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import pandas as pd

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout's packages, not an installed copy
sys.path.insert(0, HERE)

from avalanche.rheology import flow_point  # noqa: E402
from simcore import protocols  # noqa: E402
from simcore.protocols import Recording  # noqa: E402
from simcore.settings import default_settings  # noqa: E402
from simcore.system import SystemParams  # noqa: E402

from bench_step import cpu_model  # noqa: E402

SCENES = {"contact-2d": ("contact", 2, 12), "mean-field-3d": ("mean-field", 3, 6), "mean-field-2d": ("mean-field", 2, 12)}


def one(path, params, settings, rate, strain, skip):
    t0 = time.perf_counter()
    stride = max(1, int(round(1e-3 / (rate * settings.dt))))
    protocols.steady_shear(path, params, settings, rate=rate, strain=strain, overwrite=True,
                           record=Recording(stride=stride))
    wall = time.perf_counter() - t0
    fp = flow_point(path, skip_strain=skip, n_boot=100, rng=0)
    return {"wall_s": wall, "steps": fp["steps"], "mean": fp["mean"], "mean_err": fp["mean_err"], "max": fp["max"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["contact-2d", "mean-field-3d"], choices=list(SCENES))
    ap.add_argument("--rates", type=float, nargs="+", default=[1e-4, 1e-2])
    ap.add_argument("--strain", type=float, default=0.3)
    ap.add_argument("--skip", type=float, default=0.1)
    ap.add_argument("--tols", type=float, nargs="+", default=[1e-5, 1e-6])
    ap.add_argument("--ref-factor", type=float, default=4.0, help="the reference's step is the fixed step over this")
    ap.add_argument("-o", "--out", default=os.path.join(HERE, "results", "flow_cost.csv"))
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "run.h5")
        for scene in a.scenes:
            drag, dim, n = SCENES[scene]
            params = SystemParams(n=n, phi=1.0, w=0.75, seed=0, dim=dim)
            for rate in a.rates:
                dt = min(0.1, 1e-3 / rate)
                fixed = default_settings(dim, drag, dt=dt, allow_deep_overlaps=True)
                runs = [("reference", default_settings(dim, drag, dt=dt / a.ref_factor, allow_deep_overlaps=True)),
                        (f"{fixed.integrator} dt={dt:g}", fixed)]
                runs += [(f"rosenbrock tol={t:g}", default_settings(dim, drag, integrator="rosenbrock", dt=dt, tol=t,
                                                                    allow_deep_overlaps=True)) for t in a.tols]
                one(path, params, runs[1][1], rate, min(a.strain, 2 * a.skip), a.skip / 2)  # compile outside the timing
                ref = None
                for name, st in runs:
                    r = one(path, params, st, rate, a.strain, a.skip)
                    ref = ref or r
                    rows.append({"scene": scene, "rate": rate, "run": name, **r,
                                 "mean_diff": r["mean"] - ref["mean"], "max_diff": r["max"] - ref["max"],
                                 "speedup_vs_fixed": float("nan")})
                    print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in rows[-1].items()}, flush=True)
                fixed_wall = rows[-len(runs) + 1]["wall_s"]
                for row in rows[-len(runs):]:
                    row["speedup_vs_fixed"] = fixed_wall / row["wall_s"]
    df = pd.DataFrame(rows)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        f.write(f"# CPU: {cpu_model()}; strain {a.strain}, window strain >= {a.skip}; "
                f"python benchmarks/flow_cost.py {' '.join(argv or sys.argv[1:])}\n")
        df.to_csv(f, index=False, float_format="%.6g")
    print(df.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


if __name__ == "__main__":
    main()
