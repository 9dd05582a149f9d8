"""Reference-count operations per step of the time loop, counted under gdb.

numba keeps arrays alive with atomic increments and decrements (``NRT_incref``,
``NRT_decref``).  At N = 12 a step of the vector kernels is short enough for
them to show in its cost; this script counts them.  It runs a 12 x 12 steady
shear (rate 1e-3, dt 0.1, the vector kernel) under gdb with a breakpoint on
each of the two functions, advances ``--steps`` steps and prints the calls per
step, for this checkout and, with ``--against DIR``, for another one (the
figures are exact counts, not timings; kernels and loop together).  Needs gdb.

``--kernel scalar`` counts the scalar steppers instead.  ``--by-function`` also
names the compiled function each call comes from (the caller's return address
against the addresses of the functions in the time loop's library, which is
compiled afresh in a temporary numba cache for this, since a loop loaded from
the cache has no function table).

Usage:  python benchmarks/nrt_calls.py [--integrators euler trapezoid-jacobi] [--steps 1000] [--against DIR]
                                       [--kernel scalar] [--by-function]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

LOOPS = [("simcore.loop", "run_loop"), ("simcore.accel.steppers", "run_loop_vector"), ("simcore.integrate", "run_chunk")]

CHILD = "LOOPS = " + repr(LOOPS) + r'''
import importlib, os, signal, sys
from simcore.integrate import IntegratorSettings, Runner
from simcore.minimize import FireSettings, equilibrate
from simcore.system import SystemParams, build_system
integ, steps, out, kern = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
s = build_system(SystemParams(n=12, phi=1.0, w=0.75, seed=1))
equilibrate(s, FireSettings(ftol=1e-12))
r = Runner(s, IntegratorSettings(integrator=integ, dt=0.1, tol=1e-6, kernel=kern), rate=1e-3, stride=1000)
r.advance(steps=10)
import numba, numpy as np
probe = numba.njit(lambda a: a.copy())
probe(np.zeros(1))
lib = next(iter(probe.overloads.values())).library  # the two functions are the runtime's, one for every module
open(out, "w").write(" ".join(hex(lib.get_pointer_to_function(n)) for n in ("NRT_incref", "NRT_decref")))
def loops():
    try:  # one loop per stepper class (simcore.loop.loop_for)
        yield from importlib.import_module("simcore.loop").loops().values()
    except AttributeError:
        pass
    for mod, name in LOOPS:  # an older checkout has some of these
        try:
            fn = getattr(importlib.import_module(mod), name)
        except (ImportError, AttributeError):
            continue
        if hasattr(fn, "overloads"):  # a compiled loop, not the Python function it is copied from
            yield fn
with open(out + ".functions", "w") as fh:  # start address and name of every function the loop's library defines
    for d in loops():
        for cres in d.overloads.values():
            module = getattr(cres.library, "_final_module", None)  # None for a loop loaded from the cache
            for fn in (module.functions if module is not None else ()):
                if not fn.is_declaration:
                    fh.write(f"{cres.library.get_pointer_to_function(fn.name)} {fn.name}\n")
os.kill(os.getpid(), signal.SIGTRAP)
r.advance(steps=steps)
os.kill(os.getpid(), signal.SIGTRAP)
'''

GDB = r'''
import gdb
gdb.execute("set pagination off")
gdb.execute("handle SIGTRAP stop nopass")
gdb.execute("run")
count = [0]
sites = {}
class Count(gdb.Breakpoint):
    def stop(self):
        count[0] += 1
        if BY_FUNCTION:  # at the callee's first instruction the return address is on top of the stack
            ra = int(gdb.parse_and_eval("*(unsigned long *)$sp"))
            sites[ra] = sites.get(ra, 0) + 1
        return False
for a in open(ADDRS).read().split():
    Count("*" + a, internal=True)
gdb.execute("continue")
print("NRT_CALLS", count[0])
for ra, c in sites.items():
    print("NRT_SITE", ra, c)
gdb.execute("kill")
'''


def count(root, integrator, steps, kernel="vector", by_function=False):
    """NRT_incref + NRT_decref calls per step of ``integrator`` in the checkout at ``root``; with
    ``by_function`` also {function name: calls per step} (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        child, script, addrs = (os.path.join(tmp, n) for n in ("child.py", "count.py", "addrs.txt"))
        open(child, "w").write(CHILD)
        open(script, "w").write(f"ADDRS = {addrs!r}\nBY_FUNCTION = {by_function!r}\n" + GDB)
        env = dict(os.environ, PYTHONPATH=root)
        if by_function:
            env["NUMBA_CACHE_DIR"] = os.path.join(tmp, "cache")
        out = subprocess.run(["gdb", "-q", "-batch", "-x", script, "--args", sys.executable, child, integrator,
                              str(steps), addrs, kernel], env=env, capture_output=True, text=True)
        table = _functions(addrs + ".functions") if by_function else None
    total, where = None, {}
    for line in out.stdout.splitlines():
        if line.startswith("NRT_CALLS"):
            total = int(line.split()[1]) / steps
        elif line.startswith("NRT_SITE"):
            _, ra, c = line.split()
            name = _function_at(table, int(ra))
            where[name] = where.get(name, 0.0) + int(c) / steps
    if total is None:
        raise RuntimeError(f"{root}: no count\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    return total, where


def _functions(path):
    """(start addresses, names) of the loop library's functions, sorted; names without numba's mangled tail."""
    import re

    rows = []
    if os.path.exists(path):
        for line in open(path):
            a, name = line.split(maxsplit=1)
            rows.append((int(a), re.sub(r"B\d+v\d+B.*", "", name.strip())))
    rows.sort()
    return [a for a, _ in rows], [n for _, n in rows]


def _function_at(table, address):
    import bisect

    k = bisect.bisect_right(table[0], address) - 1
    return table[1][k] if k >= 0 else "(outside the loop's library)"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--integrators", nargs="+", default=["euler", "trapezoid-block", "trapezoid-jacobi"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--against", metavar="DIR", help="a second checkout")
    ap.add_argument("--kernel", choices=("vector", "scalar"), default="vector")
    ap.add_argument("--by-function", action="store_true", help="name the function each call comes from")
    a = ap.parse_args(argv)
    roots = {"this": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}
    if a.against:
        roots["other"] = os.path.abspath(a.against)
    print("integrator        " + "  ".join(f"{k:>8}" for k in roots) + f"   (NRT calls per step, N = 12, {a.kernel})")
    for integ in a.integrators:
        res = [count(r, integ, a.steps, a.kernel, a.by_function) for r in roots.values()]
        print(f"{integ:16s}  " + "  ".join(f"{total:8.1f}" for total, _ in res), flush=True)
        for name, (_, where) in zip(roots, res):
            for fn, c in sorted(where.items(), key=lambda kv: -kv[1]):
                print(f"    {name:>6} {c:8.2f}  {fn}")


if __name__ == "__main__":
    main()
