"""``avalanche table1`` at the paper's strains with its default integrator, with the fixed step and with a tighter
and a looser tolerance, one command after the other on one machine.

Each command runs into fresh run and output directories (so no run is skipped), after one short run that
compiles the kernels; the wall time is the whole command's (runs and analysis), each run's own is its
``run_wall_s`` in the command's ``table1.csv``.  Most of the time is the fixed step's.

    python benchmarks/table1_side_by_side.py            # writes benchmarks/results/table1_side_by_side.csv
"""
from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout's packages, not an installed copy
sys.path.insert(0, HERE)

from avalanche.cmd_table1 import TABLE1_TOL  # noqa: E402
from bench_step import cpu_model  # noqa: E402

#: (label, integrator, tol or dt, extra arguments), in the order they run
COMMANDS = [("avalanche table1 (default)", "rkc", f"tol={TABLE1_TOL:g}", []),
            ("avalanche table1 --integrator trapezoid-jacobi", "trapezoid-jacobi", "dt=0.1",
             ["--integrator", "trapezoid-jacobi"]),
            ("avalanche table1 (default again)", "rkc", f"tol={TABLE1_TOL:g}", []),
            ("avalanche table1 --tol 1e-5", "rkc", "tol=1e-5", ["--tol", "1e-5"]),
            ("avalanche table1 --tol 1e-4", "rkc", "tol=1e-4", ["--tol", "1e-4"])]


def run(extra, tmp, strain_scale):
    """One command: (wall seconds, each run's wall seconds by N)."""
    out = os.path.join(tmp, "out")
    cmd = [sys.executable, "-m", "avalanche.cli", "table1", "--runs-dir", os.path.join(tmp, "runs"), "--out-dir",
           out, "--strain-scale", str(strain_scale), *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=os.path.dirname(HERE), stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    with open(os.path.join(out, "table1.csv")) as fh:
        runs = {int(r["n"]): float(r["run_wall_s"]) for r in csv.DictReader(fh)}
    return wall, runs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--strain-scale", type=float, default=1.0, help="fraction of the paper's strains (default 1)")
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "table1_side_by_side.csv"))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:  # compile the kernels of both integrators first
        for _, _, _, extra in COMMANDS[:2]:
            run(extra, os.path.join(tmp, "warm" + str(len(extra))), 0.01)
    rows = []
    for label, integ, par, extra in COMMANDS:
        with tempfile.TemporaryDirectory() as tmp:
            wall, runs = run(extra, tmp, args.strain_scale)
        rows.append((label, integ, par, wall, runs))
        print(label, f"{wall:.1f} s", runs, flush=True)
    base = rows[1][3]
    sizes = sorted(rows[0][4])
    with open(args.output, "w") as fh:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=HERE).stdout.strip()
        fh.write(f"# CPU: {cpu_model()}; strain scale {args.strain_scale:g} of the paper's strains, commit {commit}, "
                 "one command after the other in this order on the same machine, kernels compiled beforehand, two "
                 "Dask workers; wall = the whole command (runs and analysis)\n")
        fh.write("command,integrator,tol_or_dt,wall_s,speedup_vs_fixed_step,"
                 + ",".join(f"run_wall_s_n{n}" for n in sizes) + "\n")
        for label, integ, par, wall, runs in rows:
            fh.write(f"{label},{integ},{par},{wall:.2f},{base / wall:.2f},"
                     + ",".join(f"{runs[n]:.1f}" for n in sizes) + "\n")
    print("wrote", args.output)


if __name__ == "__main__":
    main()
