"""The vector steppers: the 2-D mean-field harmonic explicit, block and Jacobi trapezoid steps in lanes.

``VectorGroup``   explicit or block step by the group kernels (:func:`.bubblepass.bubble_step`:
                  forces, energy, the step and the rebuild test in one pass)
``VectorJacobi``  the Jacobi trapezoid by the group kernels (:func:`.bubblepass.jacobi_step`, pipelined)
``VectorRows``    all three by the pair rows of :mod:`.pairpass` (rows, pull, block and Jacobi rows,
                  move): the small systems and the boxes too narrow for fixed periodic images

Each writes the next positions into the loop's second buffer ``posb`` and
gives the loop the rebuild verdict of the step it took.
"""
from __future__ import annotations

import collections

import numpy as np

from ..cells import rebuild_threshold2
from ..config import jit_glue
from ..steppers.common import BLOWUP, RUNNING, wall_observables
from .cells8 import build_pairs_lanes
from .bubblepass import bubble_step, group_lag, jacobi_step, jacobi_tables, neighbour_groups
from .pairpass import (STEP_AFFINE, STEP_BLOCK, STEP_EULER, aligned_rows, block_rows, jacobi_rows, pair_rows,
                       pull_rows, pull_structure, step_move)

#: the list builder of the vector steppers' loop (simcore.steppers)
BUILD_PAIRS = build_pairs_lanes

_GROUP = ["off", "nbr", "S", "iS", "X", "perm"]
#: per step: the strain increment since the last build and its rebuild threshold, non-finite moves, far moves
_COMMON = ["kind", "ycut", "acc", "eout", "verdict", "elanes", "gcounts"]
VectorGroup = collections.namedtuple("VectorGroup", _COMMON + _GROUP)
VectorJacobi = collections.namedtuple("VectorJacobi", _COMMON + _GROUP + ["K", "q", "lag", "du", "du2"])
VectorRows = collections.namedtuple("VectorRows", _COMMON + ["S", "iS", "pi8", "pj8", "rowptr", "jptr", "jq", "trows",
                                                             "minv", "du", "du2"])


def new(integrator, grouped, n, nb, ycut):
    """The scheme of ``integrator`` on the group kernels (``grouped``) or the pair rows; tables follow at refresh."""
    kind = STEP_EULER if integrator == "euler" else STEP_BLOCK
    common = (kind, ycut, aligned_rows(n), np.zeros(1), np.zeros(4), np.zeros(8), np.zeros(3, np.int64))
    e = np.zeros(0, np.int64)
    groups = neighbour_groups(e, e, np.zeros(0), 0, 0, np.zeros((0, 2)), 1.0)
    if grouped and integrator == "trapezoid-jacobi":
        K, q = jacobi_tables(groups[0])
        return VectorJacobi(*common, *groups, K, q, 0, np.zeros((n, 2)), np.zeros((n, 2)))
    if grouped:
        return VectorGroup(*common, *groups)
    rows = pull_structure(e, e, np.zeros(0), 0)
    return VectorRows(*common, *rows, np.zeros((nb, 4)), np.zeros((n, 2)), np.zeros((n, 2)))


# The glue below reads the fields of a scheme it needs before any call (simcore.config.jit_glue says why).


@jit_glue
def _verdict(verdict, ycut, st, prm, h):
    """The rebuild test of the step about to be taken (at its end: strain + rate h): ``dgam1, thr2``."""
    dgam1 = st[0].strain + prm.rate * h - st[0].strain_ref
    verdict[0] = dgam1
    thr2 = rebuild_threshold2(dgam1, prm.skin, ycut)
    verdict[1] = thr2
    return dgam1, thr2


@jit_glue
def _observables(verdict, acc, eout, prm, nbad, nfin, far):
    verdict[2] = nfin
    verdict[3] = far
    e = eout[0]
    sig, P = wall_observables(acc, prm.nb, prm.nw)
    return e, 1.0 if nbad > 0 else 0.0, sig, P


@jit_glue
def _accept(verdict):
    """BLOWUP if a displacement was not finite; else the rebuild verdict of the next step."""
    if verdict[2] > 0:
        return BLOWUP, -1, False
    return RUNNING, 1 if verdict[3] > 0 or verdict[1] < 0.0 else 0, True


@jit_glue
def group_refresh(s, pos, radius, pi, pj, prm):
    g = neighbour_groups(pi, pj, radius, pos.shape[0], prm.nb, pos, prm.L)
    return VectorGroup(s.kind, s.ycut, s.acc, s.eout, s.verdict, s.elanes, s.gcounts, *g)


@jit_glue
def group_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    kind, ycut, acc, eout, verdict, elanes, gcounts = s.kind, s.ycut, s.acc, s.eout, s.verdict, s.elanes, s.gcounts
    off, nbr, S, iS, X, perm = s.off, s.nbr, s.S, s.iS, s.X, s.perm
    dgam1, thr2 = _verdict(verdict, ycut, st, prm, h)
    nbad, nfin, far = bubble_step(kind, pos, off, nbr, S, iS, X, perm, prm.L, prm.rate * h, acc, eout, ref, posb,
                                  prm.nb, prm.nw, h, prm.rate, prm.H, 0.5 * prm.rate * prm.H * h, dgam1, thr2, elanes,
                                  gcounts)
    return _observables(verdict, acc, eout, prm, nbad, nfin, far)


@jit_glue
def fused_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    status, due, swapped = _accept(s.verdict)
    return status, h, due, swapped


@jit_glue
def jacobi_refresh(s, pos, radius, pi, pj, prm):
    g = neighbour_groups(pi, pj, radius, pos.shape[0], prm.nb, pos, prm.L)
    K, q = jacobi_tables(g[0])
    lag = group_lag(g[0], g[1], g[5], prm.nb)
    return VectorJacobi(s.kind, s.ycut, s.acc, s.eout, s.verdict, s.elanes, s.gcounts, *g, K, q, lag, s.du, s.du2)


@jit_glue
def jacobi_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    ycut, acc, eout, verdict, elanes, gcounts = s.ycut, s.acc, s.eout, s.verdict, s.elanes, s.gcounts
    off, nbr, S, iS, X, perm = s.off, s.nbr, s.S, s.iS, s.X, s.perm
    K, q, du, du2, lag = s.K, s.q, s.du, s.du2, s.lag
    dgam1, thr2 = _verdict(verdict, ycut, st, prm, h)
    nbad, nfin, far = jacobi_step(pos, off, nbr, S, iS, X, perm, prm.L, prm.rate * h, acc, eout, K, q, du, du2, ref,
                                  posb, prm.nb, prm.nw, h, prm.rate, prm.H, 0.5 * prm.rate * prm.H * h, dgam1, thr2,
                                  prm.sweeps, lag, elanes, gcounts)
    return _observables(verdict, acc, eout, prm, nbad, nfin, far)


@jit_glue
def rows_refresh(s, pos, radius, pi, pj, prm):
    r = pull_structure(pi, pj, radius, pos.shape[0])
    return VectorRows(s.kind, s.ycut, s.acc, s.eout, s.verdict, s.elanes, s.gcounts, *r, s.minv, s.du, s.du2)


@jit_glue
def rows_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    ycut, acc, eout, verdict = s.ycut, s.acc, s.eout, s.verdict
    pi8, pj8, S, iS, trows, rowptr, jptr, jq = s.pi8, s.pj8, s.S, s.iS, s.trows, s.rowptr, s.jptr, s.jq
    _verdict(verdict, ycut, st, prm, h)
    nbad = pair_rows(pos, pi8, pj8, S, iS, prm.L, prm.rate * h, trows, eout)
    pull_rows(rowptr, jptr, jq, trows, acc)
    return _observables(verdict, acc, eout, prm, nbad, 0, 0)


@jit_glue
def rows_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """Displacement, move and rebuild test in one pass (:func:`.pairpass.step_move`) into ``posb``."""
    kind, acc, verdict, minv, du, du2 = s.kind, s.acc, s.verdict, s.minv, s.du, s.du2
    rowptr, jptr, jq, trows = s.rowptr, s.jptr, s.jq, s.trows
    if prm.sweeps > 0:
        block_rows(acc, prm.nb, h, prm.rate, minv, du)
        for sweep in range(prm.sweeps):
            if sweep % 2 == 0:
                jacobi_rows(rowptr, jptr, jq, pi, pj, trows, acc, minv, du, du2, prm.nb, h)
            else:
                jacobi_rows(rowptr, jptr, jq, pi, pj, trows, acc, minv, du2, du, prm.nb, h)
        kind = STEP_AFFINE
    nfin, far = step_move(kind, acc, du2 if prm.sweeps % 2 == 1 else du, pos, ref, posb, prm.nb, prm.nw, h,
                          prm.rate, prm.H, 0.5 * prm.rate * prm.H * h, verdict[0], verdict[1])
    verdict[2] = nfin
    verdict[3] = far
    status, due, swapped = _accept(verdict)
    return status, h, due, swapped


IMPL = {"VectorGroup": (group_refresh, group_evaluate, fused_advance),
        "VectorJacobi": (jacobi_refresh, jacobi_evaluate, fused_advance),
        "VectorRows": (rows_refresh, rows_evaluate, rows_advance)}
