"""The paper's block trapezoid on the general scalar pass (mean-field drag, any dimension).

Co-moving form: ``dr = a + du`` with ``a = h rate (y - H/2) x_hat`` and
``(I - h/2 J_ii) du_i = h F_i + h/2 c_i``, ``c_i = sum_j K_ij (a_i - a_j)``
(docs/integrators.md); ``J_ii`` holds ``d v_x / d y = rate`` too.
"""
from __future__ import annotations

import collections

import numpy as np

from ..config import jit
from ..solvers import solve_small
from .common import move
from .sparse import FIELDS, new_fields, pair_tables, sparse_evaluate

Block = collections.namedtuple("Block", FIELDS + ["blocks", "Mi", "bi", "xs"])


def new(n, d, m, nb, vel, drprev):
    return Block(*new_fields(n, d, m, vel, drprev), np.zeros((nb, d, d)), np.zeros((d, d)), np.zeros(d), np.zeros(d))


@jit
def refresh(s, pos, radius, pi, pj, prm):
    kb, contact = pair_tables(s, pi)
    return Block(s.f, kb, contact, s.rhs, s.dr, s.vel, s.drprev, s.blocks, s.Mi, s.bi, s.xs)


@jit
def _blocks_and_terms(s, pos, pi, pj, nb, h, rate):
    """The diagonal blocks of J into ``s.blocks`` and ``h/2 c_i`` (the prescribed wall motion) into ``s.rhs``."""
    blocks, rhs, kb, contact = s.blocks, s.rhs, s.kb, s.contact
    d = pos.shape[1]
    blocks[:] = 0.0
    for i in range(nb):
        for a in range(d):
            rhs[i, a] = 0.0
    for k in range(pi.size):
        if contact[k]:
            i, j = pi[k], pj[k]
            blocks[i] += kb[k]
            rel = h * rate * (pos[i, 1] - pos[j, 1])
            for a in range(d):
                rhs[i, a] += 0.5 * h * kb[k, a, 0] * rel
            if j < nb:
                blocks[j] += kb[k]
                for a in range(d):
                    rhs[j, a] -= 0.5 * h * kb[k, a, 0] * rel


@jit
def advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    nb, rate, H = prm.nb, prm.rate, prm.H
    d = pos.shape[1]
    _blocks_and_terms(s, pos, pi, pj, nb, h, rate)
    Mi, bi, xs, dr = s.Mi, s.bi, s.xs, s.dr
    for i in range(nb):
        for a in range(d):
            for b in range(d):
                Mi[a, b] = -0.5 * h * s.blocks[i, a, b]
            Mi[a, a] += 1.0
            bi[a] = h * s.f[i, a] + s.rhs[i, a]
        Mi[0, 1] -= 0.5 * h * rate
        solve_small(Mi, bi, xs)
        for a in range(d):
            dr[i, a] = xs[a]
        dr[i, 0] += h * rate * (pos[i, 1] - 0.5 * H)
    return move(pos, dr, s.drprev, prm, h), h, -1, False


IMPL = {"Block": (refresh, sparse_evaluate, advance)}
