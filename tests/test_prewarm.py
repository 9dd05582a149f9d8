"""The second process of a first run (simcore/prewarm.py) compiles the time loop that the run then loads.

With an empty numba cache, ``python -m simcore.prewarm`` for a system and settings must leave in the cache
exactly the loop specialisation that a run of those settings calls: a fresh process making that run
finds it there and compiles no loop.  ``start`` starts nothing once the equilibration is compiled (not a first
run) or with ``SIMCORE_PREWARM=0``.  What the first process compiles ahead of the loop
(``prewarm.ahead``) carries the types of the loop's own calls, and the second process waits for it
(``prewarm.Handoff``) instead of compiling it too.
"""
import dataclasses
import json
import os
import subprocess
import sys
import threading
import time

import numba
import pytest

from simcore import prewarm
from simcore.settings import IntegratorSettings
from simcore.system import SystemParams

ROOT = os.path.join(os.path.dirname(__file__), "..")

RUN = """
import json
from simcore.integrate import IntegratorSettings, Runner
from simcore.loop import loops
from simcore.minimize import equilibrate
from simcore.system import SystemParams, build_system
s = build_system(SystemParams(n=4, phi=1.0, seed=3))
equilibrate(s)
Runner(s, IntegratorSettings(integrator="euler", kernel="scalar"), rate=1e-3, stride=10).advance(steps=20)
st = loops()["MFExplicit"].stats
print(json.dumps([sum(st.cache_hits.values()), sum(st.cache_misses.values())]))
"""


def _env(cache):
    return dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))


def test_the_prewarmed_loop_is_the_one_the_run_loads(tmp_path):
    job = {"params": dataclasses.asdict(SystemParams(n=4, phi=1.0, seed=3)),
           "settings": dataclasses.asdict(IntegratorSettings(integrator="euler", kernel="scalar"))}
    out = subprocess.run([sys.executable, "-m", "simcore.prewarm", json.dumps(job)], env=_env(tmp_path),
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    out = subprocess.run([sys.executable, "-c", RUN], env=_env(tmp_path), capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    hits, misses = json.loads(out.stdout.strip().splitlines()[-1])
    assert hits >= 1 and misses == 0, f"the run compiled its loop again: {hits} hits, {misses} misses"


def test_start_starts_nothing_when_turned_off_or_not_a_first_run(monkeypatch):
    params, settings = SystemParams(n=5, seed=1), IntegratorSettings(integrator="euler")
    monkeypatch.setattr(prewarm.config, "compiled", lambda what: False)
    monkeypatch.setenv("SIMCORE_PREWARM", "0")
    assert prewarm.start(params, settings) is None
    monkeypatch.delenv("SIMCORE_PREWARM")
    monkeypatch.setattr(prewarm.config, "compiled", lambda what: what == prewarm.EQUILIBRATION)
    assert prewarm.start(params, settings) is None


def test_a_cancelled_prewarm_stops(monkeypatch):
    if (os.cpu_count() or 1) < 2:
        pytest.skip("no second process on one core")
    monkeypatch.setattr(prewarm.config, "compiled", lambda what: False)
    pre = prewarm.start(SystemParams(n=7, seed=2), IntegratorSettings(integrator="trapezoid-block", kernel="scalar"))
    assert pre is not None
    pre.cancel()
    assert pre.proc.returncode is not None
    assert not os.path.exists(pre.handoff.path)


def _kernels():
    """Two fresh kernels (not cached) and their arguments, as a share of :func:`prewarm.ahead`'s form."""
    f = numba.njit(lambda x: x + 1.0)
    g = numba.njit(lambda x: 2 * x)
    return [(f, (1.0,)), (g, (3,))]


def test_the_second_process_waits_for_each_kernel_of_the_runs_share(tmp_path, monkeypatch):
    """A kernel of the run's share that the loop reaches compiles (loads, in a real second process) only
    once the run's process has marked it; the wait ends at its own mark, not at the whole share's or the
    time limit."""
    monkeypatch.setattr(prewarm, "HANDOFF_WAIT_S", 30.0)
    share = _kernels()
    prewarm.Handoff(str(tmp_path)).await_share(share)
    run = prewarm.Handoff(str(tmp_path))
    timer = threading.Timer(0.3, run.mark, args=(1,))
    timer.start()
    t0 = time.monotonic()
    share[1][0].compile((numba.int64,))
    waited = time.monotonic() - t0
    timer.join()
    assert 0.25 <= waited < 5.0, waited
    assert "compile" not in vars(share[1][0]) and share[1][0](3) == 6  # the class's compile again
    run.mark(prewarm.Handoff.ALL)  # the share is done: the other kernel no longer waits
    t0 = time.monotonic()
    assert share[0][0](1.0) == 2.0
    assert time.monotonic() - t0 < 5.0


def test_the_wait_for_the_marks_is_bounded_in_all(tmp_path, monkeypatch):
    """A run's process that never marks delays the second process by at most HANDOFF_WAIT_S for its whole
    share, not per kernel."""
    monkeypatch.setattr(prewarm, "HANDOFF_WAIT_S", 0.5)
    share = _kernels()
    prewarm.Handoff(str(tmp_path)).await_share(share)
    t0 = time.monotonic()
    assert share[0][0](1.0) == 2.0 and share[1][0](3) == 6
    assert 0.4 <= time.monotonic() - t0 < 5.0


def test_a_kernel_listed_twice_waits_for_its_last_entry(tmp_path, monkeypatch):
    monkeypatch.setattr(prewarm, "HANDOFF_WAIT_S", 30.0)
    f, g = _kernels()
    share = [f, g, (f[0], (2,))]
    handoff = prewarm.Handoff(str(tmp_path))
    handoff.await_share(share)
    handoff.mark(0)
    timer = threading.Timer(0.3, handoff.mark, args=(2,))
    timer.start()
    t0 = time.monotonic()
    f[0].compile((numba.float64,))
    timer.join()
    assert 0.25 <= time.monotonic() - t0 < 5.0


def test_beside_marks_the_share_even_when_ahead_fails(tmp_path, monkeypatch):
    """The run's process marks its whole share before it equilibrates, whether ``ahead`` compiled it or
    failed, so the second process never waits for a kernel that will not come."""
    class FakePre:
        handoff = prewarm.Handoff(str(tmp_path))

        def wait(self):
            pass

    monkeypatch.setattr(prewarm, "start", lambda *a: FakePre())
    monkeypatch.setattr(prewarm, "ahead", lambda *a: 1 / 0)
    with prewarm.beside(SystemParams(n=4, seed=1), IntegratorSettings(integrator="rkc")):
        assert os.path.exists(os.path.join(str(tmp_path), prewarm.Handoff.ALL))


@pytest.mark.parametrize("n, phi", [(6, 1.0), (12, 0.9)])
def test_the_prewarms_first_list_is_the_list_builds(n, phi):
    """The second process's first Verlet list (NumPy, so that it compiles no list build before the loop)
    holds the pairs of ``simcore.cells.build_pairs``."""
    import numpy as np

    from simcore.cells import build_pairs
    from simcore.system import build_system

    s = build_system(SystemParams(n=n, phi=phi, seed=2))
    pi, pj = prewarm._pairs(s, 0.6)
    qi, qj = build_pairs(s.pos, s.radius, s.L, 0.6, s.role.astype(np.int8))
    assert pi.dtype == qi.dtype == np.int64
    assert set(zip(pi.tolist(), pj.tolist())) == {(min(a, b), max(a, b)) for a, b in zip(qi.tolist(), qj.tolist())}


def test_a_run_refuses_a_malformed_first_list(monkeypatch):
    """``Runner(pairs=...)`` takes a list of ``build_pairs``' form and refuses anything else before any step."""
    import numpy as np

    from simcore.runner import Runner
    from simcore.system import build_system

    s = build_system(SystemParams(n=4, seed=1))
    good = prewarm._pairs(s, 0.3)
    r = Runner(s, IntegratorSettings(integrator="euler", kernel="scalar"), rate=1e-3,
               pairs=(good[0].astype(np.int32), good[1].tolist()))
    assert r.pi.dtype == r.pj.dtype == np.int64 and np.array_equal(r.pi, good[0])
    n = s.pos.shape[0]
    for bad in [(good[0], good[1][:-1]), (good[0], good[1] + n), (good[0], good[0]), (-good[0] - 1, good[1])]:
        with pytest.raises(ValueError, match="pairs"):
            Runner(s, IntegratorSettings(integrator="euler", kernel="scalar"), rate=1e-3, pairs=bad)
    monkeypatch.setattr(prewarm, "NUMPY_PAIRS_MAX", n - 1)  # a larger system: the run's builder makes the list
    assert prewarm._pairs(s, 0.3) is None


AHEAD = """
import json, sys
from simcore import prewarm
from simcore.minimize import equilibrate
from simcore.settings import default_settings
from simcore.system import SystemParams, build_system
params = SystemParams(n=4, phi=1.0, seed=3)
settings = default_settings(2, integrator=sys.argv[1], rate=1e-4)
runner = prewarm._scratch_runner(params, settings)
here, beside = prewarm._shares(runner)
done = prewarm._compile(here) + prewarm._compile(beside)
before = {k.__name__: len(k.signatures) for k in done}
try:
    runner.advance(steps=1)  # compiles the loop in this process, beside the kernels compiled ahead
except Exception:
    pass
equilibrate(build_system(params))  # and the equilibration
print(json.dumps([runner.stepper, len(here), len(beside), before, {k.__name__: len(k.signatures) for k in done}]))
"""


@pytest.mark.parametrize("integrator, stepper", [("rkc", "MFRKC"), ("rosenbrock3", "MFROS34")])
def test_the_kernels_compiled_ahead_are_the_ones_the_loop_calls(tmp_path, integrator, stepper):
    """What a first run's two processes compile ahead (``AHEAD``) has the types of the loop's and the
    equilibration's calls: compiling those afterwards in the same process adds no specialisation of any of
    them (else the other process, which finds them in the cache by their types, would compile them again)."""
    out = subprocess.run([sys.executable, "-c", AHEAD, integrator], env=_env(tmp_path), capture_output=True,
                         text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    ran, n_here, n_beside, before, after = json.loads(out.stdout.strip().splitlines()[-1])
    assert ran == stepper and n_here, (ran, n_here, n_beside)
    assert after == before, f"the loop or the equilibration compiled other specialisations: {before} -> {after}"


def test_nothing_is_compiled_ahead_for_the_vector_steppers(monkeypatch):
    settings = IntegratorSettings(integrator="euler", kernel="vector")
    monkeypatch.setattr(prewarm, "_scratch_runner", lambda *a: pytest.fail("built a Runner"))
    assert prewarm.ahead(SystemParams(n=12, seed=1), settings) == []
