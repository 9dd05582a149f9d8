"""The time loop: refresh the list when due, evaluate, record, step; one compilation per stepper.

The loop is written once, as the Python functions :func:`run_loop`, :func:`loop`,
:func:`_steps` and :func:`_refresh_list`.  They call a scheme's functions by the
names of :mod:`simcore.steppers` (``refresh``, ``evaluate``, ``advance``) and
the list build by ``build_pairs``; :func:`loop_for` copies them with those names
bound to the functions of one stepper class (its module's ``IMPL`` and ``BUILD_PAIRS``) and
compiles the copies: each stepper class has its own compiled loop, cached on its
own (``run_loop_<module>_<class>``), and a run compiles only the stepper it uses.  The
stepper's glue is inlined into its loop once, at numba's untyped IR level.
"""
from __future__ import annotations

import numpy as np

from .cells import build_pairs, copy_into, list_cut, rebuild_due, wrap
from .config import jit_entry, jit_glue, jit_inner, rebind
from .forces import MAX_RELATIVE_OVERLAP
from .recorder import MAX_INNER, buffers_full, record, record_frame
from .stability import unstable
from .steppers import advance, evaluate, functions, inner, no_inner, refresh

#: the most rows one step's inner samples may write (rebound per stepper class by :func:`loop_for`)
INNER_ROWS = 0

# status codes of run_loop
RUNNING, DONE, BUFFER_FULL, BLOWUP, SOLVER_FAILED, UNSTABLE = 0, 1, 2, 3, 4, 5

#: a step that ends within this fraction of its size before ``t_end`` (or a landing time) is stretched to
#: end there: the clock's rounding (``t += dt``) leaves no sliver step of ~1e-13 to take after it.  The
#: stretched step is ``t_end - t``, exact (Sterbenz) whenever it is shorter than ``t_end / 2``, so that
#: ``t + h`` is ``t_end`` and the run ends on it
STRETCH = 1e-9
STRETCH1 = 1.0 + STRETCH


def _refresh_list(pos, image, ref, radius, group, prm, st):
    """Wrap the periodic axes, rebuild the Verlet list (by ``build_pairs``, the stepper class's builder in each
    loop's copy) and take ``pos`` as its reference."""
    s = st[0]
    s.strain_ref = s.strain
    wrap(pos, image, prm.L)
    pi, pj = build_pairs(pos, radius, prm.L, prm.skin, group)
    copy_into(ref, pos)
    s.rebuilds += 1
    return pi, pj


@jit_glue
def _landing(grid, g, t, h):
    """The grid time inside the step ``(t, t + h)`` (stretched by :data:`STRETCH`) that an error-controlled step
    stops at, or -1."""
    while g < grid.size and grid[g] <= t:
        g += 1
    if g < grid.size and grid[g] < t + h * STRETCH1:
        return grid[g]
    return -1.0


def run_loop(pos, posb, image, ref, radius, group, pi, pj, prm, st, grid, buf, scheme):
    """The compiled entry point of a stepper's loop (:func:`loop_for`): :func:`loop`."""
    return loop(pos, posb, image, ref, radius, group, pi, pj, prm, st, grid, buf, scheme)


def loop(pos, posb, image, ref, radius, group, pi, pj, prm, st, grid, buf, scheme):
    """Advance the system until ``prm.step_end``, ``prm.t_end`` or a full buffer.

    ``pos``, ``image``, ``ref``, ``st`` and the buffers are updated in place;
    ``posb`` is the second position buffer of the steppers that write the
    next positions beside the current ones (empty for the others).  One
    Verlet list per pass of this loop; its steps are :func:`_steps`.

    Returns
    -------
    status, pi, pj, scheme
        ``DONE``, ``BUFFER_FULL`` (flush and call again), ``BLOWUP``,
        ``SOLVER_FAILED`` or ``UNSTABLE`` (the watch of :func:`simcore.stability.unstable`;
        the state is that of the step that failed, not yet advanced); the
        current list and the scheme's tables.
    """
    ycut = list_cut(radius, prm.skin)
    scheme = refresh(scheme, pos, radius, pi, pj, prm)
    caller = pos
    flips = 0
    due = -1  # rebuild verdict for this step: -1 unknown (test it), 0 no, 1 yes
    while True:
        status, due, swaps = _steps(pos, posb, ref, radius, pi, pj, prm, st, grid, buf, scheme, image, ycut, due)
        if swaps % 2 == 1:
            pos, posb = posb, pos
        flips += swaps
        if status != RUNNING or due != 1:
            break
        # the rebuild a step asked for, before the next steps test the buffers (a stepper's verdict must not
        # be lost when they fill); after the steps in the source, so numba compiles the list build (which the
        # equilibration also compiles, in the first run's other process) last
        pi, pj = _refresh_list(pos, image, ref, radius, group, prm, st)
        scheme = refresh(scheme, pos, radius, pi, pj, prm)
        due = 0
    if flips % 2 == 1:
        copy_into(caller, pos)  # the caller's array holds the state
    return status, pi, pj, scheme


def _steps(pos, posb, ref, radius, pi, pj, prm, st, grid, buf, scheme, image, ycut, due):
    """The steps of one Verlet list: until a rebuild is due (``RUNNING, 1``), or another status.

    A function of its own, compiled with the loop: within it the scheme and the list are arguments that no
    step reassigns, so numba counts no references to them per step; what it still counts per step is the copy
    of the scheme into its glue (``benchmarks/nrt_calls.py --by-function``).
    Returns the status, the rebuild verdict and how many times the steppers swapped ``pos`` and ``posb``.
    """
    rec_step, rec_val, frame_step, frame_time, frames, counts = buf
    flips = 0
    status = RUNNING
    while True:
        s = st[0]
        t, strain, step = s.t, s.strain, s.step
        if due < 0:
            due = 1 if rebuild_due(pos, ref, strain - s.strain_ref, prm.H, prm.skin, ycut) else 0
        if due == 1:
            break
        if buffers_full(rec_step, frame_step, counts, prm.frame_every, INNER_ROWS):
            status = BUFFER_FULL
            break
        h = s.h
        # the plain clip decides all but the last steps; the second test stretches a step that would leave a sliver
        clipped = t + h > prm.t_end or prm.t_end - t <= STRETCH1 * h
        if clipped:
            h = prm.t_end - t
        land = _landing(grid, s.grid_index, t, h) if prm.land else -1.0
        if land > 0.0 and clipped and abs(land - prm.t_end) <= STRETCH * h:
            land = -1.0  # a grid time a rounding off t_end: the step lands on t_end
        if land > 0.0:
            h = land - t
            clipped = True
        e, worst, sig, P = evaluate(scheme, pos, posb, ref, radius, pi, pj, prm, st, h)
        e += prm.e_wall
        if not np.isfinite(e) or (worst > MAX_RELATIVE_OVERLAP and not prm.deep):
            status = BLOWUP
            break
        if prm.watch and unstable(st, prm, e):
            status = UNSTABLE
            break
        done = step >= prm.step_end or t >= prm.t_end
        record(st, prm, grid, rec_step, rec_val, counts, e, sig, P, done)
        record_frame(st, prm, frame_step, frame_time, frames, counts, pos, image, done)
        if done:
            status = DONE
            break
        status, h, due, swapped = advance(scheme, pos, posb, ref, pi, pj, prm, st, h, clipped)
        if status != RUNNING:
            break
        if swapped:
            pos, posb = posb, pos
            flips += 1
        k = inner(scheme, st, prm, grid, rec_step, rec_val, counts, t, strain, step)
        s.t = land if (land > 0.0 and h == land - t) else t + h
        s.strain = strain + prm.rate * h
        s.step = step + 1 + k
    return status, due, flips


_LOOPS = {}


def loop_for(cls):
    """The compiled time loop of the stepper class ``cls`` (made once per process).

    :func:`run_loop` (cached, ``run_loop_<module>_<class>``, :func:`simcore.config.jit_entry`) inlining :func:`loop`, which
    inlines :func:`_refresh_list` and calls :func:`_steps` (compiled into it, not
    cached apart), with ``build_pairs``, ``refresh``, ``evaluate`` and ``advance``
    bound to the class's functions (:func:`simcore.steppers.functions`).
    """
    key = (cls.__module__, cls.__name__)
    if key not in _LOOPS:
        if any(n == cls.__name__ for _, n in _LOOPS):
            raise RuntimeError(f"two stepper classes named {cls.__name__}: loops() and the compile notices "
                               "name a loop by its class")
        pairs, ref_fn, eval_fn, adv_fn, inner_fn = functions(cls)
        # numba files a cached function under its name: the module's last part keeps the names apart
        name = f"{cls.__module__.rsplit('.', 1)[-1]}_{cls.__name__}"
        steps = jit_inner(rebind(_steps, f"_steps_{name}", evaluate=eval_fn, advance=adv_fn,
                                  inner=inner_fn, INNER_ROWS=0 if inner_fn is no_inner else 2 * MAX_INNER))
        rl = jit_glue(rebind(_refresh_list, f"_refresh_list_{name}", build_pairs=pairs))
        lp = jit_glue(rebind(loop, f"loop_{name}", refresh=ref_fn, _steps=steps, _refresh_list=rl))
        _LOOPS[key] = jit_entry(rebind(run_loop, f"run_loop_{name}", loop=lp))
    return _LOOPS[key]


def loops():
    """The loops :func:`loop_for` has made in this process, by stepper class name (their ``stats`` say whether
    numba compiled them or loaded them from its cache)."""
    return {name: fn for (_, name), fn in _LOOPS.items()}
