"""Where a first run's compile time goes: numba's compile events of one command, per function.

Runs one ``avalanche`` command in this process with an empty numba cache
and a listener on numba's ``numba:compile`` and ``numba:llvm_lock`` events
(:mod:`numba.core.event`), and prints, per compiled function, the time spent
compiling it without its callees (``self``), with them (``total``), and the
part of ``self`` that LLVM took.  Only this process is seen: the time loop
that :mod:`simcore.prewarm` compiles in a second process is not, so the
default turns that off.

Usage:  python benchmarks/compile_profile.py [--top 30] [--prewarm] [-- simulate steady-shear --n 12 ...]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

DEFAULT = ["simulate", "steady-shear", "--n", "12", "--rate", "1e-4", "--strain", "0.2", "--seed", "1",
           "-o", "run.h5", "--quiet"]


class Listener:
    """Self and total compile seconds per function, and the LLVM seconds inside each one's own part."""

    def __init__(self):
        self.stack, self.self_s, self.total_s, self.llvm_s = [], {}, {}, {}

    def on_start(self, ev):
        if ev.kind == "numba:compile":
            f = ev.data["dispatcher"].py_func
            self.stack.append([f"{f.__module__}.{f.__qualname__}", time.perf_counter(), 0.0])
        else:
            self.t_llvm = time.perf_counter()

    def on_end(self, ev):
        if ev.kind == "numba:compile":
            name, t0, child = self.stack.pop()
            d = time.perf_counter() - t0
            self.total_s[name] = self.total_s.get(name, 0.0) + d
            self.self_s[name] = self.self_s.get(name, 0.0) + d - child
            if self.stack:
                self.stack[-1][2] += d
        elif self.stack:
            top = self.stack[-1][0]
            self.llvm_s[top] = self.llvm_s.get(top, 0.0) + time.perf_counter() - self.t_llvm


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    cmd = argv[argv.index("--") + 1:] if "--" in argv else DEFAULT
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog="-- COMMAND ...: profile that avalanche command instead of the default "
                                        f"({' '.join(DEFAULT)})")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--prewarm", action="store_true", help="keep simcore.prewarm's second process on")
    args = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    scratch = tempfile.TemporaryDirectory()  # the empty numba cache and the command's files, removed at the end
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(scratch.name, "cache")
    if not args.prewarm:
        os.environ["SIMCORE_PREWARM"] = "0"
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from numba.core import event

    from avalanche.cli import main as cli

    lst = Listener()
    lst_obj = type("L", (event.Listener,), {"on_start": lambda s, ev: lst.on_start(ev),
                                            "on_end": lambda s, ev: lst.on_end(ev)})()
    event.register("numba:compile", lst_obj)
    event.register("numba:llvm_lock", lst_obj)
    here = os.getcwd()
    os.chdir(scratch.name)
    t0 = time.perf_counter()
    try:
        cli(cmd)
    finally:
        wall = time.perf_counter() - t0
        os.chdir(here)
    print(f"{' '.join(cmd)}: {wall:.1f} s wall, {sum(lst.self_s.values()):.1f} s compiling, "
          f"{sum(lst.llvm_s.values()):.1f} s of it in LLVM")
    print(f"{'self_s':>7} {'total_s':>8} {'llvm_s':>7}  function")
    for name, v in sorted(lst.self_s.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"{v:7.2f} {lst.total_s[name]:8.2f} {lst.llvm_s.get(name, 0.0):7.2f}  {name}")
    scratch.cleanup()


if __name__ == "__main__":
    main()
