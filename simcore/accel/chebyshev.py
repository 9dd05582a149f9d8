"""``rkc`` on the group kernels: the stepper of :mod:`simcore.steppers.chebyshev` with its stages' forces by
the vector pass :func:`.bubblepass.bubble_forces`.

Its class :class:`VectorRKC` holds the scalar stepper's fields and the group tables of the list
(:func:`.bubblepass.neighbour_groups`, rebuilt with it).  The step, its control, its error estimate and the
spectral-radius estimate are the scalar stepper's code (copies of its functions with the force pass bound to
:func:`vector_forces`, :func:`simcore.config.rebind`); only the sums of the stages change order, so a run
agrees with the scalar kernel's to round-off, not to the bit.  The spectral radius is estimated on the
scalar stepper's view of the fields (:func:`scalar_view`): its compiled estimate, cached apart, knows no
vector type.
"""
from __future__ import annotations

import collections

import numpy as np

from ..config import jit, jit_glue, rebind
from ..steppers import chebyshev as scalar
from ..steppers.rosenbrock import control_with
from .bubblepass import bubble_forces, neighbour_groups
from .cells8 import build_pairs_lanes
from .pairpass import aligned_rows

#: the list builder of this stepper's loop (simcore.steppers)
BUILD_PAIRS = build_pairs_lanes

_SCALAR = len(scalar.MFRKC._fields)
VectorRKC = collections.namedtuple("VectorRKC", list(scalar.MFRKC._fields) +
                                   ["off", "nbr", "S", "iS", "X", "perm", "acc", "eout", "elanes", "counts"])


def new(n, nb, vel, drprev, radius):
    """A :class:`VectorRKC` for ``n`` bubbles (``nb`` bulk); its group tables follow at the first refresh."""
    e = np.zeros(0, np.int64)
    groups = neighbour_groups(e, e, np.zeros(0), 0, 0, np.zeros((0, 2)), 1.0)
    return VectorRKC(*scalar.new(n, nb, vel, drprev, radius), *groups, aligned_rows(n), np.zeros(1), np.zeros(8),
                     np.zeros(3, np.int64))


@jit
def vrkc_refresh(s, pos, radius, pi, pj, prm):
    """The scalar stepper's tables for the new list (:func:`simcore.steppers.chebyshev.refreshed`) and its group
    tables."""
    g = neighbour_groups(pi, pj, radius, pos.shape[0], prm.nb, pos, prm.L)
    return VectorRKC(*scalar.refreshed(s, radius, pi, pj, prm), *g, s.acc, s.eout, s.elanes, s.counts)


@jit_glue
def vector_tables(s):
    """The arrays :func:`vector_forces` reads (:func:`simcore.steppers.chebyshev.force_tables`)."""
    return s.off, s.nbr, s.S, s.iS, s.X, s.perm, s.acc, s.eout, s.elanes, s.counts


@jit_glue
def vector_forces(t, pos, pi, pj, prm, out):
    """:func:`simcore.steppers.chebyshev.force_pass` by the vector pass: ``(E, 1 if a pair overlaps deeper than
    forces.MAX_RELATIVE_OVERLAP else 0, acc)``, the forces in the first two columns of ``acc`` (``out`` unused)."""
    off, nbr, S, iS, X, perm, acc, eout, elanes, counts = t
    deep = bubble_forces(pos, off, nbr, S, iS, X, perm, prm.L, acc, eout, elanes, counts)
    return eout[0], 1.0 if deep > 0 else 0.0, acc


@jit_glue
def vector_end_forces(s):
    """The array that holds the forces at a try's end: ``acc``."""
    return s.acc


@jit_glue
def scalar_view(s):
    """The :class:`simcore.steppers.chebyshev.MFRKC` of the same arrays."""
    return scalar.MFRKC(*s[:_SCALAR])


@jit_glue
def vector_rho(s, ref, pi, pj, prm, rebuilds):
    """:func:`simcore.steppers.chebyshev.current_rho` on the scalar view."""
    return scalar.current_rho(scalar_view(s), ref, pi, pj, prm, rebuilds)


vrkc_attempt = jit(rebind(scalar.rkc_attempt.py_func, "vrkc_attempt", force_pass=vector_forces,
                          force_tables=vector_tables))
vrkc_evaluate = jit_glue(rebind(scalar.rkc_evaluate.py_func, "vrkc_evaluate", force_pass=vector_forces,
                                force_tables=vector_tables, current_rho=vector_rho))
vrkc_advance = jit_glue(rebind(scalar.rkc_advance.py_func, "vrkc_advance", current_rho=vector_rho,
                               end_forces=vector_end_forces,
                               _control=control_with(vrkc_attempt, "VectorRKC", keeps_margin=True,
                                                     warm_start=False)))

IMPL = {"VectorRKC": (vrkc_refresh, vrkc_evaluate, vrkc_advance)}
