"""Reference-count operations per step of the time loop, counted under gdb.

numba keeps arrays alive with atomic increments and decrements (``NRT_incref``,
``NRT_decref``).  At N = 12 a step of the vector kernels is short enough for
them to show in its cost; this script counts them.  It runs a 12 x 12 steady
shear (rate 1e-3, dt 0.1, the vector kernel) under gdb with a breakpoint on
each of the two functions, advances ``--steps`` steps and prints the calls per
step, for this checkout and, with ``--against DIR``, for another one (the
figures are exact counts, not timings; kernels and loop together).  Needs gdb.

Usage:  python benchmarks/nrt_calls.py [--integrators euler trapezoid-jacobi] [--steps 1000] [--against DIR]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

CHILD = r'''
import os, signal, sys
from simcore.integrate import IntegratorSettings, Runner
from simcore.minimize import FireSettings, equilibrate
from simcore.system import SystemParams, build_system
integ, steps, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
s = build_system(SystemParams(n=12, phi=1.0, w=0.75, seed=1))
equilibrate(s, FireSettings(ftol=1e-12))
r = Runner(s, IntegratorSettings(integrator=integ, dt=0.1, tol=1e-6, kernel="vector"), rate=1e-3, stride=1000)
r.advance(steps=10)
import numba, numpy as np
probe = numba.njit(lambda a: a.copy())
probe(np.zeros(1))
lib = next(iter(probe.overloads.values())).library  # the two functions are the runtime's, one for every module
open(out, "w").write(" ".join(hex(lib.get_pointer_to_function(n)) for n in ("NRT_incref", "NRT_decref")))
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
class Count(gdb.Breakpoint):
    def stop(self):
        count[0] += 1
        return False
for a in open(ADDRS).read().split():
    Count("*" + a, internal=True)
gdb.execute("continue")
print("NRT_CALLS", count[0])
gdb.execute("kill")
'''


def count(root, integrator, steps):
    """NRT_incref + NRT_decref calls per step of ``integrator`` in the checkout at ``root``."""
    with tempfile.TemporaryDirectory() as tmp:
        child, script, addrs = (os.path.join(tmp, n) for n in ("child.py", "count.py", "addrs.txt"))
        open(child, "w").write(CHILD)
        open(script, "w").write(f"ADDRS = {addrs!r}\n" + GDB)
        env = dict(os.environ, PYTHONPATH=root)
        out = subprocess.run(["gdb", "-q", "-batch", "-x", script, "--args", sys.executable, child, integrator,
                              str(steps), addrs], env=env, capture_output=True, text=True)
    for line in out.stdout.splitlines():
        if line.startswith("NRT_CALLS"):
            return int(line.split()[1]) / steps
    raise RuntimeError(f"{root}: no count\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--integrators", nargs="+", default=["euler", "trapezoid-block", "trapezoid-jacobi"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--against", metavar="DIR", help="a second checkout")
    a = ap.parse_args(argv)
    roots = {"this": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}
    if a.against:
        roots["other"] = os.path.abspath(a.against)
    print("integrator        " + "  ".join(f"{k:>8}" for k in roots) + "   (NRT calls per step, N = 12)")
    for integ in a.integrators:
        print(f"{integ:16s}  " + "  ".join(f"{count(r, integ, a.steps):8.1f}" for r in roots.values()), flush=True)


if __name__ == "__main__":
    main()
