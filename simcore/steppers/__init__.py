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

A stepper module may also name ``BUILD_PAIRS``, the Verlet-list builder its
loop uses (the vector steppers test the candidates in lanes); the others use
:func:`simcore.cells.build_pairs`.  Every builder gives the same list.

numba resolves the three by the scheme's class when it compiles the loop
(:func:`simcore.loop.run_loop` for these steppers, ``accel.steppers.run_loop_vector`` for the
vector ones, cached apart), importing the stepper's module only then; they are inlined into it.

Steppers: :mod:`.meanfield` (2-D mean-field scalar pass: explicit, block and
Jacobi trapezoid), :mod:`.explicit`, :mod:`.block`, :mod:`.implicit` (full
trapezoid and adaptive, conjugate gradients), :mod:`.rosenbrock` (ROS2 and
ROS34PW2 with step control), :mod:`.chebyshev` (``rkc``, under the same
control), and the vector steppers of :mod:`simcore.accel.steppers`.
"""
from __future__ import annotations

import importlib

from numba.extending import overload

from ..config import NJIT_INNER


def _impl(scheme, k):
    cls = scheme.instance_class
    return importlib.import_module(cls.__module__).IMPL[cls.__name__][k]


def build_list(scheme, pos, radius, L, skin, group):
    """See the module docstring (numba only)."""
    raise NotImplementedError


def refresh(scheme, pos, radius, pi, pj, prm):
    """See the module docstring (numba only)."""
    raise NotImplementedError


def evaluate(scheme, pos, posb, ref, radius, pi, pj, prm, st, h):
    """See the module docstring (numba only)."""
    raise NotImplementedError


def advance(scheme, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """See the module docstring (numba only)."""
    raise NotImplementedError


@overload(build_list, jit_options=NJIT_INNER, inline="always")
def _build_list(scheme, pos, radius, L, skin, group):
    from ..cells import build_pairs

    fn = getattr(importlib.import_module(scheme.instance_class.__module__), "BUILD_PAIRS", build_pairs)
    return lambda scheme, pos, radius, L, skin, group: fn(pos, radius, L, skin, group)


@overload(refresh, jit_options=NJIT_INNER, inline="always")
def _refresh(scheme, pos, radius, pi, pj, prm):
    fn = _impl(scheme, 0)
    return lambda scheme, pos, radius, pi, pj, prm: fn(scheme, pos, radius, pi, pj, prm)


@overload(evaluate, jit_options=NJIT_INNER, inline="always")
def _evaluate(scheme, pos, posb, ref, radius, pi, pj, prm, st, h):
    fn = _impl(scheme, 1)
    return lambda scheme, pos, posb, ref, radius, pi, pj, prm, st, h: fn(scheme, pos, posb, ref, radius, pi, pj, prm,
                                                                          st, h)


@overload(advance, jit_options=NJIT_INNER, inline="always")
def _advance(scheme, pos, posb, ref, pi, pj, prm, st, h, clipped):
    fn = _impl(scheme, 2)
    return lambda scheme, pos, posb, ref, pi, pj, prm, st, h, clipped: fn(scheme, pos, posb, ref, pi, pj, prm, st, h,
                                                                          clipped)
