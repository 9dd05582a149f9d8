"""One stepper per scheme; the time loop reaches them through ``refresh``, ``evaluate`` and ``advance``.

A stepper is a named tuple class (its tables and work arrays) defined in one
module, with three njit functions registered in that module's ``IMPL``:

``refresh(scheme, pos, radius, pi, pj, prm) -> scheme``
    tables that follow the Verlet list (called at the start of each chunk and
    after each list build);
``evaluate(scheme, pos, posb, ref, radius, pi, pj, prm, st, h) -> (e, worst, sigma, P)``
    forces, energy, largest relative overlap and wall stresses at the current
    positions (the fused vector steppers also write the step into ``posb``);
``advance(scheme, pos, posb, ref, pi, pj, prm, st, h, clipped) -> (status, h, due, swapped)``
    take the step of size ``h`` (the adaptive stepper may shrink it), give the
    rebuild verdict for the next step (-1: let the loop test it) and whether
    the new positions are in ``posb``.

An ``IMPL`` entry may name a fourth function,

``inner(scheme, st, prm, grid, rec_step, rec_val, counts, t, strain, step) -> k``
    record the samples the step just taken holds within it (as the steps ``step + 1 .. step + k``; the
    step's end becomes ``step + k + 1``): :mod:`.localsteps`' substeps.  The others take :func:`no_inner`.

A stepper module may also name ``BUILD_PAIRS``, the Verlet-list builder its
loops use, or a dict of them by class name (the vector steppers test the
candidates in lanes, the 2-D steppers use :func:`simcore.cells.build_pairs_2d`);
the others use :func:`simcore.cells.build_pairs`.  Every builder gives the same list.

:func:`simcore.loop.loop_for` binds the loop's calls of its list builder,
``refresh``, ``evaluate`` and ``advance`` to a class's functions
(:func:`functions`, which imports the stepper's module only then) and compiles
one loop per class, cached apart; the stepper's glue is inlined into it.

Steppers: :mod:`.meanfield` (2-D mean-field scalar pass: explicit, block and
Jacobi trapezoid), :mod:`.explicit`, :mod:`.block`, :mod:`.implicit` (full
trapezoid and adaptive, conjugate gradients), :mod:`.rosenbrock` (ROS2 and
ROS34PW2 with step control), :mod:`.chebyshev` (``rkc``, under the same
control), and the vector steppers of :mod:`simcore.accel.steppers` and :mod:`simcore.accel.chebyshev`.
"""
from __future__ import annotations

import importlib

from ..config import jit_glue


def functions(cls):
    """``(build_pairs, refresh, evaluate, advance, inner)`` of the stepper class ``cls``: its module's ``IMPL`` entry
    (:func:`no_inner` when it names no ``inner``),
    and its ``BUILD_PAIRS`` (the class's entry, when that is a dict) or :func:`simcore.cells.build_pairs`."""
    from ..cells import build_pairs

    mod = importlib.import_module(cls.__module__)
    builder = getattr(mod, "BUILD_PAIRS", build_pairs)
    if isinstance(builder, dict):
        builder = builder.get(cls.__name__, build_pairs)
    impl = tuple(mod.IMPL[cls.__name__])
    return (builder,) + impl + ((no_inner,) if len(impl) == 3 else ())


def refresh(scheme, pos, radius, pi, pj, prm):
    """See the module docstring (bound by :func:`simcore.loop.loop_for`)."""
    raise NotImplementedError


def evaluate(scheme, pos, posb, ref, radius, pi, pj, prm, st, h):
    """See the module docstring (bound by :func:`simcore.loop.loop_for`)."""
    raise NotImplementedError


def advance(scheme, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """See the module docstring (bound by :func:`simcore.loop.loop_for`)."""
    raise NotImplementedError


def inner(scheme, st, prm, grid, rec_step, rec_val, counts, t, strain, step):
    """See the module docstring (bound by :func:`simcore.loop.loop_for`)."""
    raise NotImplementedError


@jit_glue
def no_inner(scheme, st, prm, grid, rec_step, rec_val, counts, t, strain, step):
    """The ``inner`` of a stepper whose steps record nothing within them."""
    return 0
