"""Table I's tolerance on several seeds: ``rkc`` at each ``--tols`` against the fixed step of the same seed.

For every seed of ``--seeds``, ``avalanche table1 --sizes ... --seed0 SEED --no-figure`` runs once with
``--integrator trapezoid-jacobi`` (the fixed step, dt 0.1 or ``--ref-dt``) and once with each ``--tol``; each
command's output goes to ``WORK/seed<SEED>_<label>/`` (``label``: ``fixed``, ``fixed_dt<DT>`` for another
``--ref-dt``, or ``tol<TOL>``), and a command whose ``table1.csv`` is already there is not run again; a size
missing from either table is left out.  The rows of every table go to one CSV with the differences
from the fixed step of the same seed in units of the fixed step's standard errors (``z_<column>``), and the
largest ``|z|`` per tolerance and seed over the sizes up to ``--upto`` is printed.

    python benchmarks/table1_tolerance.py --seeds 0 1 2 --tols 1e-5 2e-5 --work /tmp/t1tol
    python benchmarks/table1_tolerance.py --seeds 2 --sizes 18 --tols 3e-6 --work /tmp/t1tol -o extra.csv
    python benchmarks/table1_tolerance.py --seeds 0 2 --sizes 18 30 --tols 2e-5 --ref-dt 0.05 --upto 30 \
        --work /tmp/t1tol -o benchmarks/results/table1_reference_dt0.05.csv

Writes ``benchmarks/results/table1_tolerance.csv`` (the CPU model on its first line).  The fixed-step runs
take minutes each (about 200 s per size at the paper's strains on a 2-core AMD EPYC); ``rkc``'s seconds.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from bench_step import cpu_model  # noqa: E402

COLUMNS = ("rate", "mean", "std", "median")


def table(work, seed, label, sizes, extra):
    """The ``table1.csv`` of one command (run unless its output is there), as a DataFrame indexed by N."""
    import pandas as pd

    out = os.path.join(work, f"seed{seed}_{label}")
    path = os.path.join(out, "table1.csv")
    if not os.path.exists(path):
        cmd = [sys.executable, "-m", "avalanche.cli", "table1", "--sizes", *map(str, sizes), "--seed0", str(seed),
               "--no-figure", "--runs-dir", os.path.join(out, "runs"), "--out-dir", out, *extra]
        print(" ".join(cmd[2:]), flush=True)
        subprocess.run(cmd, check=True, capture_output=True)
    return pd.read_csv(path, comment="#").set_index("n")


def compare(t, ref, sizes):
    """``t``'s rows of ``sizes`` with ``z_<column>`` against ``ref`` (the fixed step of the same seed)."""
    t = t.loc[[n for n in sizes if n in t.index and n in ref.index]].copy()
    for c in COLUMNS:
        t[f"z_{c}"] = (t[c] - ref.loc[t.index, c]) / ref.loc[t.index, f"{c}_err"]
    return t


def main(argv=None):
    import pandas as pd

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 12, 18])
    ap.add_argument("--tols", type=float, nargs="+", default=[1e-5, 2e-5])
    ap.add_argument("--upto", type=int, default=18, help="largest N in the printed |z| summary (default 18)")
    ap.add_argument("--ref-dt", type=float, default=0.1,
                    help="step of the fixed-step reference (tau_d; default 0.1, the record's)")
    ap.add_argument("--work", required=True, help="folder of the commands' outputs (kept, and reused)")
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "table1_tolerance.csv"))
    args = ap.parse_args(argv)
    rows = []
    for seed in args.seeds:
        label, extra = ("fixed", []) if args.ref_dt == 0.1 else (f"fixed_dt{args.ref_dt:g}", ["--dt", f"{args.ref_dt:g}"])
        ref = table(args.work, seed, label, args.sizes, ["--integrator", "trapezoid-jacobi", *extra])
        rows.append(compare(ref, ref, args.sizes).assign(integrator="trapezoid-jacobi", tol=float("nan"), seed0=seed))
        for tol in args.tols:
            t = table(args.work, seed, f"tol{tol:g}", args.sizes, ["--tol", f"{tol:g}"])
            rows.append(compare(t, ref, args.sizes).assign(integrator="rkc", tol=tol, seed0=seed))
    out = pd.concat(rows).reset_index()
    lead = ["integrator", "tol", "seed0", "n", "n_events"] + [f"z_{c}" for c in COLUMNS]
    out = out[lead + [c for c in out.columns if c not in lead]]
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; avalanche table1 --sizes {' '.join(map(str, args.sizes))} --seed0 SEED "
                 f"--no-figure [--integrator trapezoid-jacobi --dt {args.ref_dt:g} | --tol TOL]; z_*: (rkc - fixed) / "
                 f"fixed's standard error, same seed\n")
        out.to_csv(fh, index=False)
    small = out[(out.integrator == "rkc") & (out.n <= args.upto)]
    for (tol, seed), g in small.groupby(["tol", "seed0"]):
        worst = g[[f"z_{c}" for c in COLUMNS]].abs().to_numpy().max()
        print(f"tol {tol:g} seed {seed}: largest |z| up to N = {args.upto}: {worst:.2f}")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
