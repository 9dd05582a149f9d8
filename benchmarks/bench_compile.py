"""Compile time of the README's main job with an empty numba cache, for two checkouts side by side.

The main job (README quick start, install excluded)::

    avalanche simulate steady-shear --n 12 --rate 1e-4 --strain 5 --seed 1 -o run.h5
    avalanche detect run.h5 -o events.csv
    avalanche fit run.h5 --figure fig9.png

is run for each checkout twice in a row with a fresh numba cache directory:
the first run compiles, the second loads every kernel from the cache, so the
difference of their wall times is the compile time.  Checkouts alternate,
``--repeats`` times; the medians go to ``benchmarks/results/compile.csv``
with the CPU model.

Usage:  python benchmarks/bench_compile.py [--against DIR] [--repeats 2] [--strain 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from bench_step import cpu_model  # noqa: E402

CLI = "import sys; from avalanche.cli import main; sys.exit(main(sys.argv[1:]))"


def main_job(root, cache, workdir, strain):
    """Wall seconds of the three commands, and the simulate step's stderr (the compile notice)."""
    env = dict(os.environ, PYTHONPATH=root, NUMBA_CACHE_DIR=cache)
    cmds = [["simulate", "steady-shear", "--n", "12", "--rate", "1e-4", "--strain", str(strain), "--seed", "1",
             "-o", "run.h5", "--overwrite", "--quiet"],
            ["detect", "run.h5", "-o", "events.csv"],
            ["fit", "run.h5", "--figure", "fig9.png"]]
    t0 = time.perf_counter()
    err = ""
    for c in cmds:
        out = subprocess.run([sys.executable, "-c", CLI, *c], env=env, cwd=workdir, capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError(f"{root}: {' '.join(c)} failed:\n{out.stderr[-2000:]}")
        err += out.stderr
    return time.perf_counter() - t0, err


def measure(root, strain):
    """(cold seconds, warm seconds, the cold run's stderr) for one checkout."""
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as w1, \
            tempfile.TemporaryDirectory() as w2:
        cold, err = main_job(root, cache, w1, strain)
        warm, _ = main_job(root, cache, w2, strain)  # a fresh directory: the commands refuse to overwrite
    return cold, warm, err


def _commit(root):
    """The short commit of the checkout at ``root`` (with ``+`` when its tracked files differ from it)."""
    rev = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", root, "diff", "--quiet", "HEAD"], capture_output=True)
    return (rev.stdout.strip() or "?") + ("+" if dirty.returncode else "")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="DIR", help="a second checkout ('main'), measured alternately")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--strain", type=float, default=5.0)
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "compile.csv"))
    args = ap.parse_args(argv)
    roots = {"this": os.path.dirname(HERE)}
    if args.against:
        roots["main"] = os.path.abspath(args.against)
    res = {k: [] for k in roots}
    for _ in range(args.repeats):
        for name, root in roots.items():
            cold, warm, err = measure(root, args.strain)
            res[name].append((cold, warm))
            notice = [line for line in err.splitlines() if "compiling" in line]
            print(f"{name}: cold {cold:.1f} s, warm {warm:.1f} s, compile {cold - warm:.1f} s; "
                  f"{len(notice)} compile notice(s) on stderr", flush=True)
    cpu = cpu_model()
    commits = ", ".join(f"{name} = {_commit(root)}" for name, root in roots.items())
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# cpu: {cpu}\n# README main job at strain {args.strain}, medians of {args.repeats}; {commits}\n")
        fh.write("checkout,cold_s,warm_s,compile_s\n")
        for name, rows in res.items():
            cold = statistics.median(r[0] for r in rows)
            warm = statistics.median(r[1] for r in rows)
            fh.write(f"{name},{cold:.2f},{warm:.2f},{cold - warm:.2f}\n")
            print(f"median {name}: compile {cold - warm:.1f} s (cold {cold:.1f}, warm {warm:.1f})")
    if args.against:
        c = {n: statistics.median(r[0] - r[1] for r in rows) for n, rows in res.items()}
        print(f"compile time this/main: {c['this'] / c['main']:.2f}  (cpu: {cpu})")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
