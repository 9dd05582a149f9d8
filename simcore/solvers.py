"""Small dense solves and the preconditioned conjugate gradients of the sparse steppers."""
from __future__ import annotations

import numpy as np

from .config import jit


@jit
def block_solve_2x2(m00, m01, m10, m11, b0, b1):
    """``x = M^-1 b`` for one 2 x 2 block (Cramer's rule); the co-moving block solve of every 2-D stepper."""
    det = m00 * m11 - m01 * m10
    return (m11 * b0 - m01 * b1) / det, (m00 * b1 - m10 * b0) / det


@jit
def solve_small(M, b, x):
    """x = M^-1 b for a 2x2 or 3x3 block (Cramer's rule)."""
    d = b.size
    if d == 2:
        x[0], x[1] = block_solve_2x2(M[0, 0], M[0, 1], M[1, 0], M[1, 1], b[0], b[1])
        return
    c00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    c01 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
    c02 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
    det = M[0, 0] * c00 + M[0, 1] * c01 + M[0, 2] * c02
    c10 = M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]
    c11 = M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]
    c12 = M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]
    c20 = M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]
    c21 = M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]
    c22 = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    x[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
    x[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
    x[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det


@jit
def _matvec(x, y, pi, pj, kb, contact, nb, beta, lap, hh):
    """y = (beta I + lap * Lap - hh * J) x over the bulk unknowns (walls held at 0)."""
    d = x.shape[1]
    for i in range(nb):
        for a in range(d):
            y[i, a] = beta * x[i, a]
    for k in range(pi.size):
        if not contact[k]:
            continue
        i, j = pi[k], pj[k]
        jb = j < nb
        for a in range(d):
            xj = x[j, a] if jb else 0.0
            s = 0.0
            for b in range(d):
                xjb = x[j, b] if jb else 0.0
                s += kb[k, a, b] * (x[i, b] - xjb)
            t = lap * (x[i, a] - xj) - hh * s
            y[i, a] += t
            if jb:
                y[j, a] -= t


@jit
def _precond(pi, pj, kb, contact, nb, beta, lap, hh, pinv):
    """Block-Jacobi preconditioner: inverse diagonal blocks of the CG matrix."""
    d = kb.shape[1]
    blocks = np.zeros((nb, d, d))
    for i in range(nb):
        for a in range(d):
            blocks[i, a, a] = beta
    for k in range(pi.size):
        if not contact[k]:
            continue
        i, j = pi[k], pj[k]
        for a in range(d):
            blocks[i, a, a] += lap
            for b in range(d):
                blocks[i, a, b] -= hh * kb[k, a, b]
        if j < nb:
            for a in range(d):
                blocks[j, a, a] += lap
                for b in range(d):
                    blocks[j, a, b] -= hh * kb[k, a, b]
    e = np.zeros(d)
    col = np.zeros(d)
    for i in range(nb):
        if blocks[i, 0, 0] == 0.0:  # a rattler in the contact closure with beta = 0
            for a in range(d):
                blocks[i, a, a] = 1.0
        for b in range(d):
            e[:] = 0.0
            e[b] = 1.0
            solve_small(blocks[i], e, col)
            for a in range(d):
                pinv[i, a, b] = col[a]


@jit
def _precondition(pinv, r, z, nb):
    """``z = P^-1 r`` with the block-Jacobi preconditioner ``pinv``; returns ``r . z`` (bulk rows)."""
    d = r.shape[1]
    rz = 0.0
    for i in range(nb):
        for a in range(d):
            s = 0.0
            for b in range(d):
                s += pinv[i, a, b] * r[i, b]
            z[i, a] = s
            rz += r[i, a] * s
    return rz


@jit
def cg_solve(x, rhs, pi, pj, kb, contact, nb, beta, lap, hh, rtol, maxit):
    """Preconditioned CG for ``(beta I + lap Lap - hh J) x = rhs`` (bulk rows); x is the warm start.

    Returns the iteration count, or -1 if it did not converge.
    """
    d = x.shape[1]
    pinv = np.empty((nb, d, d))
    _precond(pi, pj, kb, contact, nb, beta, lap, hh, pinv)
    n = x.shape[0]
    work = np.zeros((4, n, d))
    return pcg(x, rhs, pi, pj, kb, contact, nb, beta, lap, hh, pinv, work, rtol, 0.0, maxit)


@jit
def preconditioner(pi, pj, kb, contact, nb, beta, lap, hh, pinv):
    """The block-Jacobi preconditioner of :func:`pcg` into ``pinv`` (nb, d, d): the inverted diagonal blocks."""
    _precond(pi, pj, kb, contact, nb, beta, lap, hh, pinv)


@jit
def pcg(x, rhs, pi, pj, kb, contact, nb, beta, lap, hh, pinv, work, rtol, atol, maxit):
    """CG preconditioned by ``pinv`` for ``(beta I + lap Lap - hh J) x = rhs``; x is the warm start.

    ``work`` (4, n, d) holds the residual and the search vectors.  Stops when
    ``|r|_2 <= max(rtol |rhs|_2, atol)``.  Returns the iteration count, or -1
    if it did not converge within ``maxit``.
    """
    d = x.shape[1]
    r, z, p, q = work[0], work[1], work[2], work[3]
    _matvec(x, q, pi, pj, kb, contact, nb, beta, lap, hh)
    bnorm = 0.0
    for i in range(nb):
        for a in range(d):
            r[i, a] = rhs[i, a] - q[i, a]
            bnorm += rhs[i, a] * rhs[i, a]
    if bnorm == 0.0:
        bnorm = 1.0
    stop = max(rtol * rtol * bnorm, atol * atol)
    rz = _precondition(pinv, r, z, nb)
    for i in range(nb):
        for a in range(d):
            p[i, a] = z[i, a]
    for it in range(maxit + 1):
        rr = 0.0
        for i in range(nb):
            for a in range(d):
                rr += r[i, a] * r[i, a]
        if rr <= stop:
            return it
        if it == maxit:
            break
        _matvec(p, q, pi, pj, kb, contact, nb, beta, lap, hh)
        pq = 0.0
        for i in range(nb):
            for a in range(d):
                pq += p[i, a] * q[i, a]
        if pq == 0.0:
            return -1
        al = rz / pq
        for i in range(nb):
            for a in range(d):
                x[i, a] += al * p[i, a]
                r[i, a] -= al * q[i, a]
        rz_new = _precondition(pinv, r, z, nb)
        be = rz_new / rz
        rz = rz_new
        for i in range(nb):
            for a in range(d):
                p[i, a] = z[i, a] + be * p[i, a]
    return -1


@jit
def bulk_contacts_2d(pi, pj, kp, nb, ci, cj, ck):
    """The pair tables of :func:`pcg_blocks_2d`: into ``ci, cj`` (m) and ``ck`` (3, m) the listed
    bulk-bulk pairs with a non-zero block ``kp`` (kxx, kxy, kyy), in list order; returns their number."""
    mc = 0
    for k in range(pi.size):
        j = pj[k]
        if j >= nb:
            continue
        kxx, kxy, kyy = kp[0, k], kp[1, k], kp[2, k]
        if kxx == 0.0 and kxy == 0.0 and kyy == 0.0:
            continue
        ci[mc] = pi[k]
        cj[mc] = j
        ck[0, mc] = kxx
        ck[1, mc] = kxy
        ck[2, mc] = kyy
        mc += 1
    return mc


@jit
def diagonal_blocks_2d(bxx, bxy, byy, nb, hh, pc):
    """``pc`` (3, nb) = the blocks ``I - hh D_i`` (xx, xy, yy) of the preconditioner of :func:`pcg_blocks_2d`."""
    for i in range(nb):
        pc[0, i] = 1.0 - hh * bxx[i]
        pc[1, i] = -hh * bxy[i]
        pc[2, i] = 1.0 - hh * byy[i]


@jit
def _blocks_matvec_pairs_2d(x, y, ci, cj, ck, mc, hh):
    """``y += hh O x``, the pair part of ``(I - hh J) x`` (``J_ij = -K_ij`` for the bulk pairs).

    ``y_i`` is summed in registers over each run of pairs with the same ``ci``
    (the lists hold them together) and stored once per run: no other pair of
    the run touches ``y_i`` (``cj != ci`` for every pair, and ``x`` is not
    ``y``), so the sums are those of one update per pair in list order, to the
    bit, without a chain of stores and loads through ``y_i``.
    """
    k = 0
    while k < mc:
        i = ci[k]
        a0, a1 = y[i, 0], y[i, 1]
        x0, x1 = x[i, 0], x[i, 1]
        while k < mc and ci[k] == i:
            j = cj[k]
            kxx, kxy, kyy = ck[0, k], ck[1, k], ck[2, k]
            a0 += hh * (kxx * x[j, 0] + kxy * x[j, 1])
            a1 += hh * (kxy * x[j, 0] + kyy * x[j, 1])
            y[j, 0] += hh * (kxx * x0 + kxy * x1)
            y[j, 1] += hh * (kxy * x0 + kyy * x1)
            k += 1
        y[i, 0], y[i, 1] = a0, a1


@jit
def _diag_times_2d(x, i, bxx, bxy, byy, hh):
    """Row ``i`` of ``(I - hh D) x``: the diagonal part of the matrix-vector product."""
    return (x[i, 0] - hh * (bxx[i] * x[i, 0] + bxy[i] * x[i, 1]),
            x[i, 1] - hh * (bxy[i] * x[i, 0] + byy[i] * x[i, 1]))


@jit
def precondition_one_2d(r0, r1, i, pc):
    """``(I - hh D_i)^-1 r_i`` for the blocks ``pc`` of :func:`diagonal_blocks_2d`."""
    return block_solve_2x2(pc[0, i], pc[1, i], pc[1, i], pc[2, i], r0, r1)


@jit
def pcg_blocks_2d(x, rhs, ci, cj, ck, mc, nb, bxx, bxy, byy, pc, hh, work, rtol, atol, maxit):
    """:func:`pcg` for ``(I - hh J) x = rhs`` in the 2-D mean-field form of the block steppers.

    ``J`` from the diagonal blocks ``b..`` and the bulk contacts ``ci, cj, ck, mc``
    (:func:`bulk_contacts_2d`); the preconditioner is the inverse of each bubble's
    block ``I - hh D_i``, ``pc`` of :func:`diagonal_blocks_2d`.  ``work`` (4, n, 2) holds
    the residual and search vectors; ``x`` is the warm start.  Returns the
    iteration count, or -1 without convergence in ``maxit``.
    """
    r, z, p, q = work[0], work[1], work[2], work[3]
    for i in range(nb):
        q[i, 0], q[i, 1] = _diag_times_2d(x, i, bxx, bxy, byy, hh)
    _blocks_matvec_pairs_2d(x, q, ci, cj, ck, mc, hh)
    bnorm, rz, rr = 0.0, 0.0, 0.0
    for i in range(nb):
        r0, r1 = rhs[i, 0] - q[i, 0], rhs[i, 1] - q[i, 1]
        r[i, 0], r[i, 1] = r0, r1
        bnorm += rhs[i, 0] * rhs[i, 0]
        bnorm += rhs[i, 1] * rhs[i, 1]
        z0, z1 = precondition_one_2d(r0, r1, i, pc)
        p[i, 0], p[i, 1] = z0, z1
        rz += r0 * z0 + r1 * z1
        rr += r0 * r0 + r1 * r1
    stop = max(rtol * rtol * (bnorm if bnorm > 0.0 else 1.0), atol * atol)
    be = 0.0
    for it in range(maxit + 1):
        if rr <= stop:
            return it
        if it == maxit:
            break
        # p = z + be p (from the second iteration on) and q = (I - hh J) p, diagonal part in the same pass
        for i in range(nb):
            if it > 0:
                p[i, 0] = z[i, 0] + be * p[i, 0]
                p[i, 1] = z[i, 1] + be * p[i, 1]
            q[i, 0], q[i, 1] = _diag_times_2d(p, i, bxx, bxy, byy, hh)
        _blocks_matvec_pairs_2d(p, q, ci, cj, ck, mc, hh)
        pq = 0.0
        for i in range(nb):
            pq += p[i, 0] * q[i, 0] + p[i, 1] * q[i, 1]
        if pq == 0.0:
            return -1
        al = rz / pq
        rz_new, rr = 0.0, 0.0
        for i in range(nb):
            x[i, 0] += al * p[i, 0]
            x[i, 1] += al * p[i, 1]
            r0, r1 = r[i, 0] - al * q[i, 0], r[i, 1] - al * q[i, 1]
            r[i, 0], r[i, 1] = r0, r1
            z0, z1 = precondition_one_2d(r0, r1, i, pc)
            z[i, 0], z[i, 1] = z0, z1
            rz_new += r0 * z0 + r1 * z1
            rr += r0 * r0 + r1 * r1
        be = rz_new / rz
        rz = rz_new
    return -1
