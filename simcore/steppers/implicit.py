"""The full trapezoid (sparse J, conjugate gradients) and the adaptive step built on it.

``trapezoid``: ``(A - h/2 J) dr = h (F + beta v_aff + w) + h/2 c``, solved by
preconditioned CG with the previous step as warm start (the affine term's
``d v_x / d y`` enters with the previous step's ``dr_y``).  ``adaptive``: the
same step with the embedded explicit-Euler estimate ``err = |dr - h v|``; the
step follows ``h *= clip(0.9 (tol/err)**0.5, 0.2, 5)`` (docs/integrators.md).
"""
from __future__ import annotations

import collections

import numpy as np

from ..config import jit
from ..solvers import cg_solve
from .common import BLOWUP, SOLVER_FAILED, move
from .sparse import FIELDS, drag, new_fields, pair_tables, sparse_evaluate, velocities

Trapezoid = collections.namedtuple("Trapezoid", FIELDS)
Adaptive = collections.namedtuple("Adaptive", FIELDS)


def new(adaptive, n, d, m, vel, drprev):
    return (Adaptive if adaptive else Trapezoid)(*new_fields(n, d, m, vel, drprev))


@jit
def trapezoid_refresh(s, pos, radius, pi, pj, prm):
    kb, contact = pair_tables(s, pi)
    return Trapezoid(s.f, kb, contact, s.rhs, s.dr, s.vel, s.drprev)


@jit
def adaptive_refresh(s, pos, radius, pi, pj, prm):
    kb, contact = pair_tables(s, pi)
    return Adaptive(s.f, kb, contact, s.rhs, s.dr, s.vel, s.drprev)


@jit
def solve_step(s, pos, pi, pj, prm, h):
    """``dr`` of the full trapezoid into ``s.dr``; the CG iterations, -1 if it did not converge."""
    nb, nw, rate, H = prm.nb, prm.nw, prm.rate, prm.H
    lap, bet = drag(prm)
    vw_top = 0.5 * rate * H
    rhs, kb, dr, drprev = s.rhs, s.kb, s.dr, s.drprev
    d = pos.shape[1]
    for i in range(nb):
        for a in range(d):
            rhs[i, a] = h * s.f[i, a]
        rhs[i, 0] += h * bet * rate * ((pos[i, 1] - 0.5 * H) + 0.5 * drprev[i, 1])
    for k in range(pi.size):
        if s.contact[k] and pj[k] >= nb:
            i, j = pi[k], pj[k]
            sgn = -1.0 if j < nb + nw else 1.0
            for a in range(d):
                rhs[i, a] -= 0.5 * h * kb[k, a, 0] * sgn * vw_top * h
            if lap != 0.0:
                rhs[i, 0] += h * sgn * vw_top
    for i in range(nb):
        for a in range(d):
            dr[i, a] = drprev[i, a]
    return cg_solve(dr, rhs, pi, pj, kb, s.contact, nb, bet, lap, 0.5 * h, prm.cgtol, prm.cgmax)


@jit
def trapezoid_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    it = solve_step(s, pos, pi, pj, prm, h)
    if it < 0:
        return SOLVER_FAILED, h, -1, False
    st[0].cg_iterations += it
    return move(pos, s.dr, s.drprev, prm, h), h, -1, False


@jit
def _error(s, nb, h):
    """The local error estimate ``max_i |dr_i - h v_i|``."""
    err = 0.0
    for i in range(nb):
        q = 0.0
        for a in range(s.dr.shape[1]):
            u = s.dr[i, a] - h * s.vel[i, a]
            q += u * u
        err = max(err, q)
    return np.sqrt(err)


@jit
def adaptive_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """Shrink ``h`` until the estimate meets ``prm.tol``, take the step, propose the next ``h``."""
    it = velocities(s, pos, pi, pj, prm)
    if it < 0:
        return SOLVER_FAILED, h, -1, False
    rec = st[0]
    rec.cg_iterations += it
    while True:
        it = solve_step(s, pos, pi, pj, prm, h)
        if it < 0:
            return SOLVER_FAILED, h, -1, False
        rec.cg_iterations += it
        err = _error(s, prm.nb, h)
        if not np.isfinite(err):
            return BLOWUP, h, -1, False  # a NaN would make the step shrink forever
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * np.sqrt(prm.tol / err)))
        if err <= prm.tol:
            if not clipped:
                rec.h = min(prm.hmax, h * fac)
            break
        rec.rejected += 1
        h *= fac
        rec.h = h
        clipped = False
    return move(pos, s.dr, s.drprev, prm, h), h, -1, False


IMPL = {"Trapezoid": (trapezoid_refresh, sparse_evaluate, trapezoid_advance),
        "Adaptive": (adaptive_refresh, sparse_evaluate, adaptive_advance)}
