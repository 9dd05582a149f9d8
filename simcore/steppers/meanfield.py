"""The 2-D mean-field steppers on the scalar pass: explicit Euler, block trapezoid, Jacobi trapezoid.

One sweep over the list (:func:`mf_pass_2d`) gives the forces, the energy and,
for the trapezoids, the diagonal blocks and co-moving terms; the block solve
and the Jacobi corrections follow (docs/integrators.md).  The pair terms are
Eq. 1 with one square root and one division per contact (``1/S`` kept per
pair): the ``kernel='scalar'`` pass, and the one for alpha != 2.
"""
from __future__ import annotations

import collections

import numpy as np

from ..cells import build_pairs_2d, min_image
from ..config import jit, jit_glue
from ..forces import reciprocal_block_2d, reciprocal_terms
from .common import inverse_contact_distance, move, wall_observables
from ..solvers import block_solve_2x2

#: explicit Euler, ``dr = h (F + v_aff)``
MFExplicit = collections.namedtuple("MFExplicit", ["f", "dr", "drprev", "sinv"])
#: block trapezoid (``prm.sweeps`` Jacobi corrections make it 'trapezoid-jacobi')
MFBlock = collections.namedtuple("MFBlock", ["f", "dr", "drprev", "sinv", "du", "tmp", "bxx", "bxy", "byy", "cx",
                                             "cy", "kp"])


def new_explicit(n, drprev):
    return MFExplicit(np.zeros((n, 2)), np.zeros((n, 2)), drprev, np.zeros(0))


def new_block(n, nb, drprev):
    z = np.zeros(nb)
    return MFBlock(np.zeros((n, 2)), np.zeros((n, 2)), drprev, np.zeros(0), np.zeros((n, 2)), np.zeros((n, 2)),
                   z, z.copy(), z.copy(), z.copy(), z.copy(), np.zeros((3, 0)))


@jit
def mf_pass_2d(pos, radius, sinv, pi, pj, L, alpha, nb, nw, want_blocks, hr, f, bxx, bxy, byy, cx, cy,
               store, kp):
    """Fused 2-D pass for the mean-field explicit and block schemes.

    One sweep over the list gives the forces (into ``f``), the energy, the
    largest relative overlap and, with ``want_blocks``, the symmetric diagonal
    blocks ``dF_i/dr_i = [[bxx, bxy], [bxy, byy]]`` of the bulk bubbles and the
    co-moving terms ``c_i = sum_j K_ij (a_i - a_j)``, where ``a = hr (y - H/2) x_hat``
    is the affine displacement over the step (``hr = h * rate``); walls move
    exactly affinely, so this also carries the prescribed wall motion.  With
    ``store`` the pair blocks go to ``kp`` (3, m): kxx, kxy, kyy (zero for
    pairs not in contact), for the Jacobi sweeps of 'trapezoid-jacobi'.  Scalar code
    with one square root and one division per contact (``sinv = 1/S`` is kept
    per pair): the ``kernel='scalar'`` pass, and the one for alpha != 2;
    ``simcore.accel`` holds the vector passes.
    """
    n = pos.shape[0]
    for i in range(n):
        f[i, 0] = 0.0
        f[i, 1] = 0.0
    if want_blocks:
        for i in range(nb):
            bxx[i] = 0.0
            bxy[i] = 0.0
            byy[i] = 0.0
            cx[i] = 0.0
            cy[i] = 0.0
    e = 0.0
    worst = 0.0
    for k in range(pi.size):
        i = pi[k]
        j = pj[k]
        dx = min_image(pos[i, 0] - pos[j, 0], L)
        dy = pos[i, 1] - pos[j, 1]
        S = radius[i] + radius[j]
        r2 = dx * dx + dy * dy
        if r2 >= S * S:
            if store:
                kp[0, k] = 0.0
                kp[1, k] = 0.0
                kp[2, k] = 0.0
            continue
        iS = sinv[k]
        ir, q, g, eij = reciprocal_terms(r2, S, iS, alpha)
        e += eij
        if q > worst:
            worst = q
        fx = g * dx
        fy = g * dy
        f[i, 0] += fx
        f[i, 1] += fy
        f[j, 0] -= fx
        f[j, 1] -= fy
        if want_blocks:
            kxx, kxy, kyy = reciprocal_block_2d(dx, dy, ir, iS, q, g, alpha)
            if store:
                kp[0, k] = kxx
                kp[1, k] = kxy
                kp[2, k] = kyy
            # K_ij times the relative affine displacement h rate (y_i - y_j) x_hat
            a = hr * dy
            if i < nb:  # always, for a list built with the roles (no wall-wall pairs)
                bxx[i] += kxx
                bxy[i] += kxy
                byy[i] += kyy
                cx[i] += kxx * a
                cy[i] += kxy * a
            if j < nb:
                bxx[j] += kxx
                bxy[j] += kxy
                byy[j] += kyy
                cx[j] -= kxx * a
                cy[j] -= kxy * a
    return e, worst


@jit
def _jacobi_sweep(pi, pj, kp, nb, hh, rate, h, f, cx, cy, bxx, bxy, byy, du, tmp):
    """One block-Jacobi correction of the full trapezoid system (I - h/2 J) du = b.

    ``J du = D du - O du`` with ``(O du)_i = sum_{bulk j} K_ij du_j``; the
    update solves ``(I - h/2 D_i) du_i' = b_i - h/2 (O du)_i``.  Each sweep
    multiplies the error of the block solution by about ``h/2 |O| / (1 + h/2 |D|)``,
    so one sweep makes the scheme second order (the block solve alone is first).
    """
    for i in range(nb):
        tmp[i, 0] = 0.0
        tmp[i, 1] = 0.0
    for k in range(pi.size):
        j = pj[k]
        if j >= nb or kp[0, k] == 0.0 and kp[1, k] == 0.0 and kp[2, k] == 0.0:
            continue
        i = pi[k]
        kxx, kxy, kyy = kp[0, k], kp[1, k], kp[2, k]
        tmp[i, 0] += kxx * du[j, 0] + kxy * du[j, 1]
        tmp[i, 1] += kxy * du[j, 0] + kyy * du[j, 1]
        tmp[j, 0] += kxx * du[i, 0] + kxy * du[i, 1]
        tmp[j, 1] += kxy * du[i, 0] + kyy * du[i, 1]
    for i in range(nb):
        m00 = 1.0 - hh * bxx[i]
        m01 = -hh * (bxy[i] + rate)
        m10 = -hh * bxy[i]
        m11 = 1.0 - hh * byy[i]
        b0 = h * f[i, 0] + hh * cx[i] - hh * tmp[i, 0]
        b1 = h * f[i, 1] + hh * cy[i] - hh * tmp[i, 1]
        du[i, 0], du[i, 1] = block_solve_2x2(m00, m01, m10, m11, b0, b1)


@jit
def explicit_refresh(s, pos, radius, pi, pj, prm):
    return MFExplicit(s.f, s.dr, s.drprev, inverse_contact_distance(radius, pi, pj))


# The glue below reads the fields of a scheme it needs before any call (simcore.config.jit_glue says why).


@jit_glue
def explicit_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    f, sinv = s.f, s.sinv
    e, worst = mf_pass_2d(pos, radius, sinv, pi, pj, prm.L, prm.alpha, prm.nb, prm.nw, False, prm.rate * h, f,
                          sinv, sinv, sinv, sinv, sinv, False, f)
    sig, P = wall_observables(f, prm.nb, prm.nw)
    return e, worst, sig, P


@jit_glue
def explicit_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    f, dr, drprev, rate, H = s.f, s.dr, s.drprev, prm.rate, prm.H
    for i in range(prm.nb):
        dr[i, 0] = h * (f[i, 0] + rate * (pos[i, 1] - 0.5 * H))
        dr[i, 1] = h * f[i, 1]
    return move(pos, dr, drprev, prm, h), h, -1, False


@jit
def block_refresh(s, pos, radius, pi, pj, prm):
    kp = np.zeros((3, pi.size)) if prm.sweeps > 0 else s.kp
    return MFBlock(s.f, s.dr, s.drprev, inverse_contact_distance(radius, pi, pj), s.du, s.tmp, s.bxx, s.bxy, s.byy,
                   s.cx, s.cy, kp)


@jit_glue
def block_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    f, sinv, bxx, bxy, byy, cx, cy, kp = s.f, s.sinv, s.bxx, s.bxy, s.byy, s.cx, s.cy, s.kp
    e, worst = mf_pass_2d(pos, radius, sinv, pi, pj, prm.L, prm.alpha, prm.nb, prm.nw, True, prm.rate * h, f,
                          bxx, bxy, byy, cx, cy, prm.sweeps > 0, kp)
    sig, P = wall_observables(f, prm.nb, prm.nw)
    return e, worst, sig, P


@jit_glue
def block_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    kp, f, du, dr, drprev, tmp = s.kp, s.f, s.du, s.dr, s.drprev, s.tmp
    bxx, bxy, byy, cx, cy = s.bxx, s.bxy, s.byy, s.cx, s.cy
    status = _block_step(pos, pi, pj, kp, f, du, dr, drprev, tmp, bxx, bxy, byy, cx, cy, prm, h)
    return status, h, -1, False


@jit_glue
def _block_step(pos, pi, pj, kp, f, du, dr, drprev, tmp, bxx, bxy, byy, cx, cy, prm, h):
    """Co-moving block trapezoid: ``dr = a + du``, ``(I - h/2 D_i) du_i = h F_i + h/2 c_i``, then the sweeps."""
    hh = 0.5 * h
    rate, H = prm.rate, prm.H
    for i in range(prm.nb):
        # D_i holds d v_x / d y = rate too
        du[i, 0], du[i, 1] = block_solve_2x2(1.0 - hh * bxx[i], -hh * (bxy[i] + rate), -hh * bxy[i],
                                             1.0 - hh * byy[i], h * f[i, 0] + hh * cx[i], h * f[i, 1] + hh * cy[i])
    for sweep in range(prm.sweeps):
        _jacobi_sweep(pi, pj, kp, prm.nb, hh, rate, h, f, cx, cy, bxx, bxy, byy, du, tmp)
    for i in range(prm.nb):
        dr[i, 0] = du[i, 0] + h * rate * (pos[i, 1] - 0.5 * H)
        dr[i, 1] = du[i, 1]
    return move(pos, dr, drprev, prm, h)


IMPL = {"MFExplicit": (explicit_refresh, explicit_evaluate, explicit_advance),
        "MFBlock": (block_refresh, block_evaluate, block_advance)}

#: the list build of these steppers' loops (2-D only: compiles no 3-D code)
BUILD_PAIRS = build_pairs_2d
