"""ns per bubble-step of every integrator (issue: simcore speed target).

For N = 12, 30, 100, 300 (2-D, w = 0.75, phi = 1.0 and 0.85) each integrator
advances an equilibrated system at a shear rate of 1e-3 (so the Verlet list is
rebuilt now and then) for a fixed number of steps; the wall time of that call
is divided by steps x bubbles (at least 300 steps for the three fast
integrators, so that the set-up of an ``advance`` call, reported in its own
column, is a few per cent at most).  'euler', 'trapezoid-block' and
'trapezoid-jacobi' run with both force kernels (``IntegratorSettings.kernel``:
'vector', the passes of simcore/accel/pairpass.py and simcore/accel/bubblepass.py as
``simcore.accel.GROUP_MIN_BUBBLES`` picks them, and 'scalar', the scalar
pass), alternating run by run so that the ratio is measured side by side
('auto', the default, takes the vector passes).  "no rebuild" subtracts the measured cost of
the rebuilds that happened (rebuild count x the median time of one call of the
loop's list builder on the same system).  Each figure is the median of 5
runs; compile time is measured once, in a fresh process, before any timing.

With ``--against DIR`` every figure is measured for this checkout and for the
checkout at DIR (say, a ``git worktree`` of main), each in a worker process of
its own that keeps its systems and compiled kernels, the two alternating run
by run; the table gives both and their ratio, and the compile times of both.
The CPU model is written beside the table (first line of the CSV).

Usage:  python benchmarks/bench_step.py [--quick] [--against DIR] [-o benchmarks/results/step.csv]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time


ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
if "--worker" in sys.argv:  # a worker for the checkout named after --worker
    ROOT = os.path.abspath(sys.argv[sys.argv.index("--worker") + 1])
sys.path.insert(0, ROOT)

from simcore.cells import build_pairs  # noqa: E402
from simcore.integrate import IntegratorSettings, Runner  # noqa: E402
from simcore.minimize import equilibrate  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

INTEGRATORS = ["euler", "trapezoid-block", "trapezoid-jacobi", "trapezoid", "adaptive"]
TWO_KERNELS = ("euler", "trapezoid-block", "trapezoid-jacobi")


_WARM = """
import time
t0 = time.perf_counter()
from simcore.integrate import IntegratorSettings, Runner
from simcore.minimize import equilibrate
from simcore.system import SystemParams, build_system
s = build_system(SystemParams(n=6, phi=1.0, seed=0))
equilibrate(s)
for integ in %r:
    Runner(s, IntegratorSettings(integrator=integ), rate=1e-3, stride=100).advance(steps=3)
print(time.perf_counter() - t0)
"""


def cpu_model():
    """The CPU's model name (``/proc/cpuinfo``), for the record beside every table."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform
    return platform.processor() or platform.machine()


def compile_time(root=ROOT):
    """Import + first call of every kernel in a fresh process: (cold cache, warm cache) seconds."""
    import subprocess
    import tempfile

    code = _WARM % (INTEGRATORS,)
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=root)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
    return cold, warm


_SYSTEMS = {}


def equilibrated(n, phi):
    """One equilibrated system per (n, phi), reused by every integrator.

    Residual 1e-12 up to N = 30; 1e-7 above (the step cost does not depend on
    it, and FIRE on 90 000 bubbles to 1e-12 would dominate the benchmark).
    """
    from simcore.minimize import FireSettings

    if (n, phi) not in _SYSTEMS:
        s = build_system(SystemParams(n=n, phi=phi, w=0.75, seed=1))
        equilibrate(s, FireSettings(ftol=1e-12 if n <= 30 else 1e-7))
        _SYSTEMS[(n, phi)] = s
    return _SYSTEMS[(n, phi)]


def time_run(n, phi, integrator, kern, steps, rate=1e-3):
    """One timed run: (seconds for ``steps`` steps, seconds for a one-step call, rebuilds, seconds per list build)."""
    s = equilibrated(n, phi)
    settings = IntegratorSettings(integrator=integrator, dt=0.1, tol=1e-6, kernel=kern)
    r = Runner(s, settings, rate=rate, stride=1000)
    r.advance(steps=1)
    t0 = time.perf_counter()
    r.advance(steps=1)
    single = time.perf_counter() - t0
    b0 = r.rebuilds
    t0 = time.perf_counter()
    r.advance(steps=steps)
    run = time.perf_counter() - t0
    build = _builder(kern)
    args = (s.pos, s.radius, s.L, IntegratorSettings().skin, s.role.astype("int8"))
    build(*args)
    once = []
    for _ in range(5):
        t0 = time.perf_counter()
        build(*args)
        once.append(time.perf_counter() - t0)
    return run, single, r.rebuilds - b0, statistics.median(once)


def _builder(kern):
    """The list builder of the time loop of ``kern``: the lanes builder of ``simcore.accel`` for the vector
    kernels where the checkout has it (an older checkout's ``build_pairs`` tests its candidates in lanes)."""
    if kern != "scalar":
        try:
            from simcore.accel.cells8 import build_pairs_lanes
            return build_pairs_lanes
        except ImportError:
            pass
    return build_pairs


class Worker:
    """A process that times runs with the checkout at ``root`` (``bench_step.py --worker ROOT``)."""

    def __init__(self, root):
        import subprocess

        self.proc = subprocess.Popen([sys.executable, __file__, "--worker", root], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=root))

    def __call__(self, *args):
        import json

        self.proc.stdin.write(json.dumps(args) + "\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())


def worker_loop():
    import json

    for line in sys.stdin:
        print(json.dumps(time_run(*json.loads(line))), flush=True)


def bench(n, phi, integrator, steps, repeats=5, timers=None):
    """{(checkout, kernel): (ns per bubble-step, same without rebuilds, rebuilds, us per rebuild, ms per call)}.

    ``timers`` maps a checkout's name to a function like :func:`time_run` (default: this one, in process);
    checkouts and kernels alternate run by run.  "ms per call" is what one ``advance`` call costs beyond
    its steps (the chunk's set-up): the median time of a one-step call minus one step at the measured rate.
    """
    timers = timers or {"this": time_run}
    kernels = ("vector", "scalar") if integrator in TWO_KERNELS else ("auto",)
    res = {(c, k): [] for c in timers for k in kernels}
    for _ in range(repeats):
        for kern in kernels:
            for c, fn in timers.items():
                res[(c, kern)].append(fn(n, phi, integrator, kern, steps))
    nbub = n * n  # bubbles in all (2-D): bulk and both walls
    out = {}
    for key, rows in res.items():
        med = statistics.median(r[0] for r in rows)
        reb = statistics.median(r[2] for r in rows)
        tb = statistics.median(r[3] for r in rows)
        per = med / steps / nbub * 1e9
        per_no = (med - reb * tb) / steps / nbub * 1e9
        call = (statistics.median(r[1] for r in rows) - med / steps) * 1e3
        out[key] = (per, per_no, reb, tb * 1e6, call)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[12, 30, 100, 300])
    ap.add_argument("--phis", type=float, nargs="+", default=[1.0, 0.85])
    ap.add_argument("--integrators", nargs="+", default=INTEGRATORS, choices=INTEGRATORS)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--against", metavar="DIR", help="a second checkout, measured side by side ('main')")
    ap.add_argument("--big-below-jamming", action="store_true",
                    help="also run N >= 300 below phi = 1 (FIRE on 90 000 bubbles near jamming takes long)")
    ap.add_argument("-o", "--output", default=os.path.join(os.path.dirname(__file__), "results", "step.csv"))
    args = ap.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)
    roots = {"this": ROOT} if not args.against else {"this": ROOT, "main": os.path.abspath(args.against)}
    cpu = cpu_model()
    print(f"cpu: {cpu}")
    for name, root in roots.items():
        cold, warm = compile_time(root)
        print(f"compile ({name}): first call of every kernel in a fresh process {cold:.1f} s with an empty numba "
              f"cache, {warm:.1f} s from the cache")
    timers = {"this": time_run} if not args.against else {c: Worker(r) for c, r in roots.items()}
    rows = []
    print(f"{'N':>4} {'phi':>5} {'integrator':>16} {'kernel':>7} {'checkout':>8} {'ns/bubble-step':>15} "
          f"{'no rebuild':>11} {'rebuilds':>9} {'us/rebuild':>10} {'ms/call':>8} {'steps':>6}")
    for n in args.sizes:
        for phi in args.phis:
            if n >= 300 and phi < 1.0 and not args.big_below_jamming:
                continue
            for integ in args.integrators:
                work = 3e6 if integ in TWO_KERNELS else 6e5
                steps = max(300 if integ in TWO_KERNELS else 20, int(work / n**2))
                if args.quick:
                    steps = max(10, steps // 20)
                out = bench(n, phi, integ, steps, args.repeats, timers)
                for (c, kern), (per, per_no, reb, tb, call) in out.items():
                    rows.append((n, phi, integ, kern, c, per, per_no, reb, tb, steps, call))
                    ratio = f"  this/main {out[('this', kern)][0] / per:.3f}" if c == "main" else ""
                    print(f"{n:>4} {phi:>5} {integ:>16} {kern:>7} {c:>8} {per:>15.1f} {per_no:>11.1f} {reb:>9.0f} "
                          f"{tb:>10.1f} {call:>8.2f} {steps:>6}{ratio}", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# cpu: {cpu}\n")
        fh.write("n,phi,integrator,kernel,checkout,ns_per_bubble_step,ns_per_bubble_step_no_rebuild,rebuilds,"
                 "us_per_rebuild,steps,ms_per_call\n")
        for r in rows:
            fh.write(",".join(str(x) for x in r) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    if "--worker" in sys.argv:
        worker_loop()
    else:
        main()
