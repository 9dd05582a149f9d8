"""The compiled kernels load from numba's on-disk cache (simcore/config.py) instead of being compiled again.

A kernel that numba cannot cache (a global array it refers to, for one) is compiled anew in every process:
30 s per worker and per CLI call, silently.  A fresh process runs one step of each vector integrator with the
project's cache; a second one must find every vector stepper's loop (``simcore.loop.loop_for``) there and compile none.
"""
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")

CODE = """
import json
from simcore.integrate import IntegratorSettings, Runner
from simcore.loop import loops
from simcore.system import SystemParams, build_system
s = build_system(SystemParams(n=4, phi=1.0, seed=0))
for integ in ("euler", "trapezoid-block", "trapezoid-jacobi"):
    Runner(s, IntegratorSettings(integrator=integ), rate=1e-3, stride=1).advance(steps=2)
st = [fn.stats for fn in loops().values()]
print(json.dumps([sum(sum(s.cache_hits.values()) for s in st), sum(sum(s.cache_misses.values()) for s in st),
                  sorted(loops())]))
"""


def _run():
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        pytest.fail(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_time_loop_loads_from_the_cache():
    _run()  # fills the cache if this test runs first (then it compiles, once)
    hits, misses, names = _run()
    assert names and all(n.startswith("Vector") for n in names)  # one loop per vector stepper class
    assert misses == 0 and hits == len(names), f"a loop compiled again in a fresh process: {hits} hits, {misses} misses"


def test_an_entry_links_its_callees_without_the_module_passes():
    """``jit_entry`` (the time loops' entry points) keeps numba from running LLVM's module passes over the
    linked module again: a small callee that a plain compile inlines stays a call, and the results agree."""
    import re

    import numba

    from simcore import config

    assert getattr(numba.core.codegen.CPUCodeLibrary._optimize_final_module, "link_only", False)

    @numba.njit(cache=False)
    def callee(x):
        return x * 3.0 + 1.0

    def entry_linked(x):
        return callee(x) - 2.0

    def entry_plain(x):
        return callee(x) - 2.0

    config.LINK_ONLY.add(entry_linked.__qualname__)
    try:
        linked, plain = numba.njit(cache=False)(entry_linked), numba.njit(cache=False)(entry_plain)
        assert linked(2.5) == plain(2.5) == 6.5
        ir = {name: f.inspect_llvm(f.signatures[0]) for name, f in (("linked", linked), ("plain", plain))}
    finally:
        config.LINK_ONLY.discard(entry_linked.__qualname__)
    calls = {name: len(re.findall(r" call \S+ @_ZN\S*6callee", text)) for name, text in ir.items()}
    assert calls["linked"] >= 1 and calls["plain"] == 0, calls


def test_the_time_loops_are_entries():
    from simcore import config
    from simcore.loop import loop_for
    from simcore.steppers.meanfield import MFExplicit

    assert loop_for(MFExplicit).py_func.__qualname__ in config.LINK_ONLY
