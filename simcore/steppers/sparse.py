"""The steppers on the general scalar pass (any dimension, both drags): the shared evaluation and velocities.

:func:`sparse_evaluate` gives the forces, the stiffness block of every listed
pair and the contact flags (:func:`simcore.forces.forces_and_stiffness`);
the explicit, block, full-trapezoid and adaptive steppers build on them.
"""
from __future__ import annotations

import numpy as np

from ..config import jit
from ..forces import forces_and_stiffness
from ..solvers import cg_solve
from .common import wall_observables

#: the fields of every sparse stepper: forces, pair blocks, contact flags, work rows, the step, the state's
#: velocities (warm start of the contact solve) and last displacement
FIELDS = ["f", "kb", "contact", "rhs", "dr", "vel", "drprev"]


def new_fields(n, d, m, vel, drprev):
    """The arrays of :data:`FIELDS` for ``n`` bubbles in ``d`` dimensions and ``m`` listed pairs."""
    return (np.zeros((n, d)), np.zeros((m, d, d)), np.zeros(m, np.bool_), np.zeros((n, d)), np.zeros((n, d)), vel,
            drprev)


@jit
def pair_tables(s, pi):
    """``kb`` and ``contact`` sized for the list ``pi`` (new arrays only when its length changed)."""
    if s.kb.shape[0] == pi.size:
        return s.kb, s.contact
    d = s.kb.shape[1]
    return np.zeros((pi.size, d, d)), np.zeros(pi.size, np.bool_)


@jit
def sparse_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    e, worst = forces_and_stiffness(pos, radius, pi, pj, prm.L, prm.alpha, s.f, s.kb, s.contact)
    sig, P = wall_observables(s.f, prm.nb, prm.nw)
    return e, worst, sig, P


@jit
def drag(prm):
    """``(lap, bet)``: the weight of the contact Laplacian and of the background drag (Eq. 3)."""
    return (1.0, prm.beta) if prm.contact else (0.0, 1.0)


@jit
def velocities(s, pos, pi, pj, prm):
    """Bulk velocities at the current positions into ``s.vel``; CG iterations (0 for mean-field), -1 on failure."""
    lap, bet = drag(prm)
    return _velocities(pos, s.f, pi, pj, s.kb, s.contact, s.vel, prm.nb, prm.H, prm.rate, bet, lap,
                       0.5 * prm.rate * prm.H, prm.cgtol, prm.cgmax, s.rhs)


@jit
def _velocities(pos, f, pi, pj, kb, contact, vel, nb, H, rate, bet, lap, vw_top, cgtol, cgmax, rhs):
    """Bulk velocities at the current positions (Eq. 3); returns CG iterations (0 for mean-field)."""
    n, d = pos.shape
    for i in range(nb, n):
        for a in range(d):
            vel[i, a] = 0.0
        vel[i, 0] = -vw_top if i < n - (n - nb) // 2 else vw_top
    if lap == 0.0:
        for i in range(nb):
            for a in range(d):
                vel[i, a] = f[i, a]
            vel[i, 0] += rate * (pos[i, 1] - 0.5 * H)
        return 0
    for i in range(nb):
        for a in range(d):
            rhs[i, a] = f[i, a]
        rhs[i, 0] += bet * rate * (pos[i, 1] - 0.5 * H)
    for k in range(pi.size):
        if contact[k] and pj[k] >= nb:
            for a in range(d):
                rhs[pi[k], a] += vel[pj[k], a]
    return cg_solve(vel, rhs, pi, pj, kb, contact, nb, bet, lap, 0.0, cgtol, cgmax)
