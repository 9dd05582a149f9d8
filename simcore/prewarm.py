"""Compile a run's time loop in a second process while this one equilibrates (first runs only).

A first run compiles two independent sets of kernels: the equilibration's
(FIRE, the scalar list build, the forces) and its stepper's time loop.  They
share nothing that takes long, so on a machine with two cores or more
:func:`start` launches ``python -m simcore.prewarm`` to compile the time loop
into numba's cache (:data:`simcore.config.CACHE_DIR`) for the same system and
settings, on a packing that is built but not equilibrated, while the caller
equilibrates.  The caller first compiles kernels of the loop that the second process then
loads from the cache, and the second process first compiles kernels that the equilibration
then loads (:func:`ahead`, the stepper module's ``AHEAD``: for ``rkc`` the caller takes its try and its
step control's kernels; for the Rosenbrock steppers the caller takes their step, the second
process the list build), so that the two shares of the work come out closer to even.  The second
process does not race the caller for the caller's share: when its loop's compilation reaches one of
those kernels, it waits for the caller's mark that the kernel is in the cache (:class:`Handoff`;
it compiles the kernel itself only once its wait has run out or the caller is gone).  :meth:`Prewarm.wait`, called before the run's
:class:`simcore.runner.Runner` is made, waits for it; the Runner then loads
the loop from the cache.  The physics does not depend on it: the second
process only fills the cache, and if it fails, is slow or compiles another
specialisation, the run compiles what it needs itself.

Only the first run of the sources starts one (the one that compiles the
equilibration, :data:`EQUILIBRATION`): later runs find most kernels in the cache,
and a second process that only loads them would cost its start-up.
``SIMCORE_PREWARM=0`` turns it off.
"""
from __future__ import annotations

import contextlib
import dataclasses
import importlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import types

import numba
import numpy as np

from . import config

#: seconds :meth:`Prewarm.wait` waits for the second process before going on without it
WAIT_S = 900.0

#: seconds the second process waits, in all, for the caller's marks before it compiles the rest itself
HANDOFF_WAIT_S = 120.0


class Handoff:
    """The marks by which the run's process tells the second one that a kernel of its share is in the cache:
    an empty file per kernel (its index in the share) in a directory of its own, and ``all`` once the share
    is done, compiled or not."""

    ALL = "all"

    def __init__(self, path):
        self.path = path
        self.parent = os.getppid()
        self.deadline = None

    def mark(self, name) -> None:
        """Mark kernel ``name`` (or :attr:`ALL`); a directory gone (a temp cleaner) only costs the wait."""
        try:
            with open(os.path.join(self.path, str(name)), "w"):
                pass
        except OSError:
            pass

    def wait(self, index) -> None:
        """In the second process: wait until kernel ``index`` or the whole share is marked, at most until
        :data:`HANDOFF_WAIT_S` after the first wait, and not once the run's process is gone."""
        marks = [os.path.join(self.path, str(index)), os.path.join(self.path, self.ALL)]
        if self.deadline is None:
            self.deadline = time.monotonic() + HANDOFF_WAIT_S
        while not any(os.path.exists(m) for m in marks):
            if time.monotonic() > self.deadline or os.getppid() != self.parent:
                return
            time.sleep(0.002)

    def await_share(self, kernels) -> None:
        """In the second process: make each kernel of the caller's share ``kernels`` (``(kernel, arguments)``,
        :func:`ahead`'s list) wait for its mark when numba first asks it to compile, and then load from the
        cache what the caller compiled (a kernel listed twice waits for its last entry)."""
        last = {id(kernel): i for i, (kernel, _) in enumerate(kernels)}
        for kernel, _ in kernels:
            def compile(sig, _kernel=kernel, _i=last[id(kernel)]):
                vars(_kernel).pop("compile", None)  # the class's method again
                self.wait(_i)
                return _kernel.compile(sig)

            kernel.compile = compile


#: what :func:`simcore.protocols.prepare` compiles (:func:`simcore.config.compiling`): a prewarm starts only
#: while it is not yet compiled
EQUILIBRATION = "the equilibration kernels"


class Prewarm:
    """The second process of :func:`start`, and the :class:`Handoff` between the two."""

    def __init__(self, proc, handoff):
        self.proc = proc
        self.handoff = handoff

    def cancel(self):
        """Stop the second process (the run failed or was interrupted before it needed the loop)."""
        self.proc.kill()
        self.proc.wait()
        self._clean()

    def wait(self):
        """Wait for the second process (at most :data:`WAIT_S`)."""
        try:
            self.proc.wait(WAIT_S)
        except subprocess.TimeoutExpired:
            self.cancel()
        except BaseException:
            self.cancel()
            raise
        else:
            self._clean()

    def _clean(self):
        shutil.rmtree(self.handoff.path, ignore_errors=True)


def start(params, settings) -> Prewarm | None:
    """Start compiling the time loop of ``settings`` for a system of ``params`` in a second process.

    None (nothing started) once the equilibration is compiled, on a single core, or with
    ``SIMCORE_PREWARM=0``.
    """
    if os.environ.get("SIMCORE_PREWARM", "1") == "0" or (os.cpu_count() or 1) < 2 or config.compiled(EQUILIBRATION):
        return None
    try:
        handoff = Handoff(tempfile.mkdtemp(prefix="simcore-handoff-"))
    except OSError:
        return None
    job = json.dumps({"params": dataclasses.asdict(params), "settings": dataclasses.asdict(settings),
                      "handoff": handoff.path})
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, NUMBA_CACHE_DIR=os.path.dirname(config.CACHE_DIR),
               PYTHONPATH=os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    try:
        proc = subprocess.Popen([sys.executable, "-m", "simcore.prewarm", job], env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        shutil.rmtree(handoff.path, ignore_errors=True)
        return None
    return Prewarm(proc, handoff)


@contextlib.contextmanager
def beside(params, settings):
    """Run the block (the equilibration) while a second process compiles the time loop (:func:`start`), after
    compiling here the loop's kernels that the second process reaches last (:func:`ahead`); wait for it at
    the end, or stop it if the block raises."""
    pre = start(params, settings)
    try:
        if pre is not None:
            try:
                ahead(params, settings, pre.handoff)
            except Exception:  # noqa: BLE001 - only the cache is at stake: the run compiles what it needs itself
                pass
            finally:
                pre.handoff.mark(Handoff.ALL)
        yield
    except BaseException:
        if pre is not None:
            pre.cancel()
        raise
    if pre is not None:
        pre.wait()


#: the largest system whose first list :func:`_pairs` builds (its NumPy arrays grow as the square of the size)
NUMPY_PAIRS_MAX = 2000


def _pairs(system, skin):
    """All pairs within ``R_i + R_j + skin`` (minimum image along the periodic axes), ``i < j``, without the
    wall-wall pairs: a list of ``simcore.cells.build_pairs``' form, by NumPy; None above
    :data:`NUMPY_PAIRS_MAX` bubbles (the run's list builder makes the first list)."""
    pos, r, L = system.pos, system.radius, system.L
    if pos.shape[0] > NUMPY_PAIRS_MAX:
        return None
    d = pos[None, :, :] - pos[:, None, :]
    periodic = np.arange(pos.shape[1]) != 1
    d[..., periodic] -= L * np.round(d[..., periodic] / L)
    near = (d * d).sum(-1) < (r[:, None] + r[None, :] + skin) ** 2
    wall = system.role != 0
    near &= ~(wall[:, None] & wall[None, :])
    pi, pj = np.nonzero(np.triu(near, 1))
    return pi.astype(np.int64), pj.astype(np.int64)


def _scratch_runner(params, settings):
    """A Runner on a built, not equilibrated packing of ``params``: the time loop's arguments, with the loop's
    types.  The rate is a value, not a type: one loop serves every rate.  The first list comes from NumPy
    (:func:`_pairs`): in the second process the list build is then compiled last, inside the loop, by when
    the equilibration has put it in the cache (a system too large for :func:`_pairs` compiles it first, as a
    run does)."""
    from .runner import Runner
    from .system import build_system

    system = build_system(params)
    return Runner(system, settings, rate=1e-3, stride=1000, frame_every=10**18, guard=False,
                  pairs=_pairs(system, settings.skin))


def loop_arguments(runner):
    """The arguments of ``runner``'s time loop by name (those of :func:`simcore.loop.run_loop`), for a stepper
    module's ``AHEAD`` functions (:func:`ahead`)."""
    from .settings import loop_params

    r = runner
    prm = loop_params(r.settings, r.geometry, r.rate, r.e_wall, r.stride, r.frame_every, r.extrema)
    return types.SimpleNamespace(pos=r.pos, posb=r.posb, image=r.image, ref=r.ref, radius=r.radius, group=r.group,
                                 pi=r.pi, pj=r.pj, prm=prm, st=r.state, grid=r.grid, buf=r.buffers, scheme=r.scheme)


def _shares(runner):
    """``(here, beside)``: the kernels that the run's process and the second one compile before the
    equilibration and before the loop (the stepper module's ``AHEAD`` entry for ``runner``'s class; two
    empty lists without one)."""
    cls = type(runner.scheme)
    split = getattr(importlib.import_module(cls.__module__), "AHEAD", {}).get(cls.__name__)
    return split(loop_arguments(runner)) if split is not None else ([], [])


def _compile(kernels, handoff=None) -> list:
    """Compile each ``(kernel, arguments)`` for the arguments' types (a numba type stands for itself), marking
    each one in ``handoff`` once it is done."""
    for i, (kernel, args) in enumerate(kernels):
        kernel.compile(tuple(a if isinstance(a, numba.types.Type) else numba.typeof(a) for a in args))
        if handoff is not None:
            handoff.mark(i)
    return [k for k, _ in kernels]


def ahead(params, settings, handoff=None) -> list:
    """Compile here, before the equilibration, the run's share of the time loop's kernels while the second
    process compiles the loop; returns the kernels compiled.

    A stepper module's ``AHEAD`` maps a class name to a function of :func:`loop_arguments` that returns two
    lists of ``(kernel, arguments)``, the arguments of the loop's types (a numba type stands for itself, for
    the literal flags of a call): what this process compiles (kernels that the second process reaches
    late in the loop, and then loads from the cache) and what the second process compiles before the loop
    (:func:`compile_loop`: kernels the equilibration also needs, such as the list build).  Each kernel of
    the first list is marked in ``handoff`` as it is done; the second process waits for a kernel's mark
    when its loop reaches that kernel, so the list does best with the kernels it reaches first first.
    Nothing is compiled for the vector steppers (their tables compile in the second process) or for a
    class without an entry.
    """
    if settings.uses_vector_kernel(params.dim, params.alpha, params.n_total):
        return []
    return _compile(_shares(_scratch_runner(params, settings))[0], handoff)


def compile_loop(job: dict) -> None:
    """The second process: build the system, make its Runner (:func:`_scratch_runner`), compile its share of the
    kernels (:func:`ahead`) and take one step (which compiles the loop, waiting for the run's process's share
    by the job's :class:`Handoff`)."""
    from .runner import BlowUpError
    from .settings import IntegratorSettings
    from .system import SystemParams

    runner = _scratch_runner(SystemParams(**job["params"]), IntegratorSettings(**job["settings"]))
    here, there = _shares(runner)  # the vector classes name no AHEAD
    if job.get("handoff"):
        Handoff(job["handoff"]).await_share(here)
    _compile(there)
    try:
        runner.advance(steps=1)
    except BlowUpError:  # the unequilibrated packing may blow up: the loop is compiled all the same
        pass


if __name__ == "__main__":
    compile_loop(json.loads(sys.argv[1]))
