"""Explicit Euler on the general scalar pass: ``dr = h v`` with ``v`` from the drag closure (Eq. 3)."""
from __future__ import annotations

import collections

from ..config import jit
from .common import SOLVER_FAILED, move
from .sparse import FIELDS, new_fields, pair_tables, sparse_evaluate, velocities

Explicit = collections.namedtuple("Explicit", FIELDS)


def new(n, d, m, vel, drprev):
    return Explicit(*new_fields(n, d, m, vel, drprev))


@jit
def refresh(s, pos, radius, pi, pj, prm):
    kb, contact = pair_tables(s, pi)
    return Explicit(s.f, kb, contact, s.rhs, s.dr, s.vel, s.drprev)


@jit
def advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    it = velocities(s, pos, pi, pj, prm)
    if it < 0:
        return SOLVER_FAILED, h, -1, False
    st[0].cg_iterations += it
    n, d = pos.shape
    for i in range(prm.nb):
        for a in range(d):
            s.dr[i, a] = h * s.vel[i, a]
    return move(pos, s.dr, s.drprev, prm, h), h, -1, False


IMPL = {"Explicit": (refresh, sparse_evaluate, advance)}
