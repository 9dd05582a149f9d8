"""The error-controlled steppers: Rosenbrock-W methods with PI step control (docs/numerics.md).

``rosenbrock`` is ROS2 (Verwer, Spee, Blom and Hundsdorfer, SIAM J. Sci. Comput. 20, 1456
(1999)).  For ``A dr/dt = f(r, t)`` (Eq. 3; ``f = F + beta v_aff + w``, ``A`` the drag matrix)
and ``W = A - gamma h J`` (``J`` the force Jacobian at the step's start, without the affine
term), one step is

    W k1 = f(r_n, t_n) + gamma h f_t
    W k2 = f(r_n + h k1, t_n + h) - 2 A k1 - gamma h f_t
    r_{n+1} = r_n + 3/2 h k1 + 1/2 h k2,       gamma = 1 + 1/sqrt(2)

second order for any ``W`` (a W-method, so the affine term and the list of contacts may be
frozen over the step), L-stable.  ``f_t``, the change of the forces as the walls move, makes
the step exact for a stiff mode that tracks a moving wall.  The embedded first-order solution
``r_n + h k1`` gives the estimate ``h/2 (k1 + k2)``, filtered by the block diagonal of
``W^-1 A``.  Forms: :class:`MFROS2` (2-D mean-field, the scalar pass of :mod:`.meanfield`) and
:class:`ROS2` (any dimension and drag, the general sparse pass).

``rosenbrock3`` is ROS34PW2 (Rang and Angermann, BIT 45, 761 (2005)), 2-D mean-field
(:class:`MFROS34`): four stages on the same kind of ``W``, third order for any ``W``, L-stable,
with an embedded second-order solution (an estimate of order ``h^3``).

The step control, :func:`control` (also that of ``rkc``, :mod:`.chebyshev`): a step is rejected
and shrunk when the estimate (length units, max over bubbles) exceeds ``tol`` or a stage would
move a bubble farther than the list allows (a quarter skin at most, and never beyond what the
half-skin rule leaves of the current list: :func:`simcore.cells.list_margin`), so every force
evaluation of an accepted step is on a valid list (a rejected try's are discarded with it); the
next step follows a PI controller and is shortened to fit the same limit; the list is rebuilt
when what is left of it would hold the next step back more than the quarter skin does.  Common to both Rosenbrock methods: the solves are CG with
block-Jacobi preconditioning, stopped at a residual that follows the tolerance
(:data:`SOLVE_FRACTION`), warm-started from the previous step's first stage (kept in ``vel``, so a
checkpoint holds it).
"""
from __future__ import annotations

import collections
import math

import numpy as np

from ..cells import build_pairs_2d, copy_into, list_cut, list_margin
from ..config import jit, jit_glue, rebind
from ..forces import forces
from ..solvers import bulk_contacts_2d, diagonal_blocks_2d, pcg, pcg_blocks_2d, precondition_one_2d, preconditioner
from .common import BLOWUP, RUNNING, SOLVER_FAILED, inverse_contact_distance, move, wall_observables
from .meanfield import mf_pass_2d
from .sparse import drag, pair_tables, sparse_evaluate

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
#: the solves stop at a residual of this fraction of ``tol / h`` (times the drag's smallest scale)
SOLVE_FRACTION = 0.25
#: the PI controller's exponents on ``tol / err`` and on the previous ``err / tol``, times the order of the
#: estimate (``err ~ h^k``: 0.35 and 0.2 for k = 2)
K_I, K_P = 0.7, 0.4
#: ``err / tol`` below this counts as this in the controller (an error of zero says nothing of the next step)
RATIO_FLOOR = 1e-4
#: the largest and smallest factor between two steps, and the safety factor
GROW, SHRINK, SAFETY = 5.0, 0.2, 0.9

ROS2 = collections.namedtuple("ROS2", ["f", "kb", "contact", "rhs", "dr", "vel", "drprev", "k0", "k2", "f2",
                                       "pos2", "pinv", "work", "radius", "ycut"])


def new(n, d, m, nb, vel, drprev, radius):
    """A :class:`ROS2` stepper for ``n`` bubbles (``nb`` bulk), ``m`` listed pairs; ``vel`` holds ``k1``."""
    z = lambda: np.zeros((n, d))  # noqa: E731
    return ROS2(z(), np.zeros((m, d, d)), np.zeros(m, np.bool_), z(), z(), vel, drprev, z(), z(), z(), z(),
                np.zeros((nb, d, d)), np.zeros((4, n, d)), radius, 0.0)


#: the 2-D mean-field form on the scalar pass of :mod:`.meanfield`: diagonal blocks ``b..`` and pair blocks ``kp``
#: and the solves' tables (:func:`simcore.solvers.bulk_contacts_2d`): bulk contacts ``ci, cj, ck``, blocks ``pc``
MFROS2 = collections.namedtuple("MFROS2", ["f", "dr", "drprev", "vel", "k0", "k2", "f2", "pos2", "rhs", "work",
                                           "sinv", "bxx", "bxy", "byy", "cx", "cy", "kp", "radius", "ycut",
                                           "ci", "cj", "ck", "pc"])


def new_meanfield_2d(n, nb, vel, drprev, radius):
    """A :class:`MFROS2` stepper (2-D, mean-field drag) for ``n`` bubbles, ``nb`` of them bulk."""
    z = lambda: np.zeros((n, 2))  # noqa: E731
    b = lambda: np.zeros(nb)  # noqa: E731
    e = np.zeros(0, np.int64)
    return MFROS2(z(), z(), drprev, vel, z(), z(), z(), z(), z(), np.zeros((4, n, 2)), np.zeros(0), b(), b(), b(),
                  b(), b(), np.zeros((3, 0)), radius, 0.0, e, e, np.zeros((3, 0)), np.zeros((3, nb)))


@jit
def mf_refresh(s, pos, radius, pi, pj, prm):
    m = pi.size
    return MFROS2(s.f, s.dr, s.drprev, s.vel, s.k0, s.k2, s.f2, s.pos2, s.rhs, s.work,
                  inverse_contact_distance(radius, pi, pj), s.bxx, s.bxy, s.byy, s.cx, s.cy, np.zeros((3, m)),
                  radius, list_cut(radius, prm.skin), np.zeros(m, np.int64), np.zeros(m, np.int64),
                  np.zeros((3, m)), s.pc)


@jit_glue
def mf_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    e, worst = mf_pass_2d(pos, radius, s.sinv, pi, pj, prm.L, prm.alpha, prm.nb, prm.nw, True, 0.0, s.f,
                          s.bxx, s.bxy, s.byy, s.cx, s.cy, True, s.kp)
    sig, P = wall_observables(s.f, prm.nb, prm.nw)
    return e, worst, sig, P


@jit
def _mf_rhs(f, pos, pi, pj, kp, prm, scale, rhs):
    """``rhs = F + v_aff + scale f_t`` over the bulk (``f_t,i = sum_{wall j} K_ij v_j``, 2-D mean-field)."""
    nb = prm.nb
    for i in range(nb):
        rhs[i, 0] = f[i, 0] + prm.rate * (pos[i, 1] - 0.5 * prm.H)
        rhs[i, 1] = f[i, 1]
    vw_top = 0.5 * prm.rate * prm.H
    if vw_top != 0.0 and scale != 0.0:
        for k in range(pi.size):
            j = pj[k]
            if j >= nb:
                v = scale * (-vw_top if j < nb + prm.nw else vw_top)
                rhs[pi[k], 0] -= kp[0, k] * v
                rhs[pi[k], 1] -= kp[1, k] * v


@jit
def _solve_tables(s, pi, pj, nb, hh):
    """The bulk contacts and the preconditioner's blocks of the solves of one try (``hh``: gamma h)."""
    diagonal_blocks_2d(s.bxx, s.bxy, s.byy, nb, hh, s.pc)
    return bulk_contacts_2d(pi, pj, s.kp, nb, s.ci, s.cj, s.ck)


@jit
def mf_attempt(s, pos, pi, pj, prm, h):
    """:func:`sparse_attempt` in the 2-D mean-field form (``A = I``)."""
    nb = prm.nb
    hh = GAMMA * h
    atol = SOLVE_FRACTION * prm.tol / h
    _mf_rhs(s.f, pos, pi, pj, s.kp, prm, hh, s.rhs)
    mc = _solve_tables(s, pi, pj, nb, hh)
    it1 = pcg_blocks_2d(s.vel, s.rhs, s.ci, s.cj, s.ck, mc, nb, s.bxx, s.bxy, s.byy, s.pc, hh, s.work, prm.cgtol,
                        atol, prm.cgmax)
    if it1 < 0:
        return -1, 0.0, 0.0
    big = _stage_positions(pos, s.vel, h, prm, s.pos2)
    mf_pass_2d(s.pos2, s.radius, s.sinv, pi, pj, prm.L, prm.alpha, nb, prm.nw, False, 0.0, s.f2, s.bxx, s.bxx,
               s.bxx, s.bxx, s.bxx, False, s.kp)
    _mf_rhs(s.f2, s.pos2, pi, pj, s.kp, prm, -hh, s.rhs)
    for i in range(nb):
        for a in range(2):
            s.rhs[i, a] -= 2.0 * s.vel[i, a]
            s.k2[i, a] = -s.vel[i, a]
    it2 = pcg_blocks_2d(s.k2, s.rhs, s.ci, s.cj, s.ck, mc, nb, s.bxx, s.bxy, s.byy, s.pc, hh, s.work, prm.cgtol,
                        atol, prm.cgmax)
    if it2 < 0:
        return -1, 0.0, 0.0
    err = 0.0
    for i in range(nb):
        m = 0.0
        for a in range(2):
            u = h * (1.5 * s.vel[i, a] + 0.5 * s.k2[i, a])
            s.dr[i, a] = u
            m += u * u
        big = max(big, np.sqrt(m))
        e0, e1 = precondition_one_2d(0.5 * h * (s.vel[i, 0] + s.k2[i, 0]), 0.5 * h * (s.vel[i, 1] + s.k2[i, 1]),
                                     i, s.pc)
        err = max(err, e0 * e0 + e1 * e1)
    return it1 + it2, np.sqrt(err), big


@jit
def ros2_refresh(s, pos, radius, pi, pj, prm):
    kb, contact = pair_tables(s, pi)
    ycut = list_cut(radius, prm.skin)
    return ROS2(s.f, kb, contact, s.rhs, s.dr, s.vel, s.drprev, s.k0, s.k2, s.f2, s.pos2, s.pinv, s.work, radius,
                ycut)


@jit
def _rhs(f, pos, pi, pj, contact, prm, rhs):
    """``f = F + beta v_aff + w`` over the bulk into ``rhs`` (``w``: the walls' velocities through the contacts)."""
    nb, d = prm.nb, pos.shape[1]
    lap, bet = drag(prm)
    vw_top = 0.5 * prm.rate * prm.H
    for i in range(nb):
        for a in range(d):
            rhs[i, a] = f[i, a]
        rhs[i, 0] += bet * prm.rate * (pos[i, 1] - 0.5 * prm.H)
    if lap != 0.0:
        for k in range(pi.size):
            if contact[k] and pj[k] >= nb:
                rhs[pi[k], 0] += -vw_top if pj[k] < nb + prm.nw else vw_top


@jit
def _add_forcing(kb, contact, pi, pj, prm, scale, rhs):
    """``rhs += scale f_t``: the rate of change of the forces at fixed bulk positions, from the moving walls
    (``f_t,i = -sum_{wall j} K_ij v_j``)."""
    nb, d = prm.nb, rhs.shape[1]
    vw_top = 0.5 * prm.rate * prm.H
    if vw_top == 0.0:
        return
    for k in range(pi.size):
        if contact[k] and pj[k] >= nb:
            v = -vw_top if pj[k] < nb + prm.nw else vw_top
            for a in range(d):
                rhs[pi[k], a] -= scale * kb[k, a, 0] * v


@jit
def _drag_times(k1, pi, pj, contact, prm, out):
    """``out -= 2 A k1`` (``A = I`` for the mean-field drag, ``beta I + Lap`` for the contact drag)."""
    nb, d = prm.nb, k1.shape[1]
    lap, bet = drag(prm)
    for i in range(nb):
        for a in range(d):
            out[i, a] -= 2.0 * bet * k1[i, a]
    if lap != 0.0:
        for k in range(pi.size):
            if contact[k]:
                i, j = pi[k], pj[k]
                for a in range(d):
                    t = k1[i, a] - (k1[j, a] if j < nb else 0.0)
                    out[i, a] -= 2.0 * t
                    if j < nb:
                        out[j, a] += 2.0 * t


@jit
def _stage_positions(pos, k, h, prm, out):
    """``out = pos + h k`` over the bulk, the walls where they are at ``t + h``; the largest bulk move."""
    n, d = pos.shape
    nb, nw = prm.nb, prm.nw
    big = 0.0
    for i in range(nb):
        q = 0.0
        for a in range(d):
            u = h * k[i, a]
            out[i, a] = pos[i, a] + u
            q += u * u
        big = max(big, q)
    dw = 0.5 * prm.rate * prm.H * h
    for i in range(nb, n):
        for a in range(d):
            out[i, a] = pos[i, a]
        out[i, 0] += -dw if i < nb + nw else dw
    return np.sqrt(big)


@jit
def sparse_attempt(s, pos, pi, pj, prm, h):
    """Both stages at step ``h`` into ``s.vel`` (k1) and ``s.k2``; ``(iterations, err, largest move)``, -1 on failure."""
    lap, bet = drag(prm)
    nb = prm.nb
    hh = GAMMA * h
    atol = SOLVE_FRACTION * prm.tol / h * min(1.0, bet)
    preconditioner(pi, pj, s.kb, s.contact, nb, bet, lap, hh, s.pinv)
    _rhs(s.f, pos, pi, pj, s.contact, prm, s.rhs)
    _add_forcing(s.kb, s.contact, pi, pj, prm, hh, s.rhs)
    it1 = pcg(s.vel, s.rhs, pi, pj, s.kb, s.contact, nb, bet, lap, hh, s.pinv, s.work, prm.cgtol, atol, prm.cgmax)
    if it1 < 0:
        return -1, 0.0, 0.0
    move1 = _stage_positions(pos, s.vel, h, prm, s.pos2)
    forces(s.pos2, s.radius, pi, pj, prm.L, prm.alpha, s.f2)
    _rhs(s.f2, s.pos2, pi, pj, s.contact, prm, s.rhs)
    _drag_times(s.vel, pi, pj, s.contact, prm, s.rhs)
    _add_forcing(s.kb, s.contact, pi, pj, prm, -hh, s.rhs)
    d = pos.shape[1]
    for i in range(nb):
        for a in range(d):
            s.k2[i, a] = -s.vel[i, a]
    it2 = pcg(s.k2, s.rhs, pi, pj, s.kb, s.contact, nb, bet, lap, hh, s.pinv, s.work, prm.cgtol, atol, prm.cgmax)
    if it2 < 0:
        return -1, 0.0, 0.0
    big = move1 * move1
    for i in range(nb):
        m = 0.0
        for a in range(d):
            u = h * (1.5 * s.vel[i, a] + 0.5 * s.k2[i, a])
            s.dr[i, a] = u
            s.rhs[i, a] = 0.0
            s.f2[i, a] = 0.5 * h * (s.vel[i, a] + s.k2[i, a])  # the raw estimate r_{n+1} - (r_n + h k1)
            m += u * u
        big = max(big, m)
    # the estimate filtered by the block diagonal of W^-1 A (Shampine's filter with the preconditioner's blocks):
    # the stiff components of the raw estimate are the lag of the embedded first-order solution (which is not
    # L-stable), not an error of the step
    _drag_times(s.f2, pi, pj, s.contact, prm, s.rhs)
    err = 0.0
    for i in range(nb):
        q = 0.0
        for a in range(d):
            e = 0.0
            for b in range(d):
                e -= 0.5 * s.pinv[i, a, b] * s.rhs[i, b]
            q += e * e
        err = max(err, q)
    return it1 + it2, np.sqrt(err), np.sqrt(big)


def _ros34pw2():
    """ROS34PW2 (Rang and Angermann, BIT 45, 761 (2005)) in the form ``W u_i = gamma h f(r + sum a_ij u_j)
    + gamma sum c_ij u_j + gamma gamma_i h^2 f_t``, ``W = I - gamma h J``: ``(a, c, m, e, alpha_i, gamma_i)``
    from the published ``alpha``, ``Gamma``, ``b`` and ``b_hat`` (``u = Gamma k``)."""
    g = 0.435866521508459
    al = np.zeros((4, 4))
    gm = g * np.eye(4)
    al[1, 0] = 0.87173304301691801
    al[2, 0], al[2, 1] = 0.84457060015369423, -0.11299064236484185
    al[3, 2] = 1.0
    gm[1, 0] = -0.87173304301691801
    gm[2, 0], gm[2, 1] = -0.90338057013044082, 0.054180672388095326
    gm[3, 0], gm[3, 1], gm[3, 2] = 0.24212380706095346, -1.2232505839045147, 0.54526025533510214
    b = np.array([0.24212380706095346, -1.2232505839045147, 1.5452602553351020, g])
    bh = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.21793326075422950])
    gi = np.linalg.inv(gm)
    a, c, m = al @ gi, np.diag(1.0 / np.diag(gm)) - gi, b @ gi
    return (g, tuple(map(tuple, np.tril(a, -1))), tuple(map(tuple, np.tril(c, -1))), tuple(m), tuple(m - bh @ gi),
            tuple(al.sum(axis=1)), tuple(gm.sum(axis=1)))


G3, A3, C3, M3, E3, ALPHA3, GAMMA3 = _ros34pw2()

#: ROS34PW2 in the 2-D mean-field form: the MFROS2 arrays and the four stage displacements ``u`` (4, n, 2)
MFROS34 = collections.namedtuple("MFROS34", list(MFROS2._fields) + ["u"])


def new_ros34_2d(n, nb, vel, drprev, radius):
    """A :class:`MFROS34` stepper (2-D, mean-field drag)."""
    return MFROS34(*new_meanfield_2d(n, nb, vel, drprev, radius), np.zeros((4, n, 2)))


@jit
def mf3_refresh(s, pos, radius, pi, pj, prm):
    m = pi.size
    return MFROS34(s.f, s.dr, s.drprev, s.vel, s.k0, s.k2, s.f2, s.pos2, s.rhs, s.work,
                   inverse_contact_distance(radius, pi, pj), s.bxx, s.bxy, s.byy, s.cx, s.cy, np.zeros((3, m)),
                   radius, list_cut(radius, prm.skin), np.zeros(m, np.int64), np.zeros(m, np.int64),
                   np.zeros((3, m)), s.pc, s.u)


@jit
def mf3_attempt(s, pos, pi, pj, prm, h):
    """The four stages of ROS34PW2 at step ``h`` (2-D mean-field); ``(iterations, error, largest move)``."""
    nb = prm.nb
    gh = G3 * h
    atol = SOLVE_FRACTION * prm.tol
    u = s.u
    its = 0
    big = 0.0
    mc = _solve_tables(s, pi, pj, nb, gh)
    for i in range(4):
        if i == 0:
            fi, pos_i = s.f, pos
        else:
            big = max(big, _combine(pos, u, A3[i], i, ALPHA3[i] * h, prm, s.pos2))
            mf_pass_2d(s.pos2, s.radius, s.sinv, pi, pj, prm.L, prm.alpha, nb, prm.nw, False, 0.0, s.f2, s.bxx,
                       s.bxx, s.bxx, s.bxx, s.bxx, False, s.kp)
            fi, pos_i = s.f2, s.pos2
        _mf_rhs(fi, pos_i, pi, pj, s.kp, prm, GAMMA3[i] * h, s.rhs)
        for q in range(nb):
            for a in range(2):
                r = gh * s.rhs[q, a]
                for j in range(i):
                    r += G3 * C3[i][j] * u[j, q, a]
                s.rhs[q, a] = r
                u[i, q, a] = gh * s.vel[q, a] if i == 0 else (GAMMA3[i] / G3) * u[0, q, a]
        it = pcg_blocks_2d(u[i], s.rhs, s.ci, s.cj, s.ck, mc, nb, s.bxx, s.bxy, s.byy, s.pc, gh, s.work,
                           prm.cgtol, atol, prm.cgmax)
        if it < 0:
            return -1, 0.0, 0.0
        its += it
    err = 0.0
    for q in range(nb):
        e0, e1, d0, d1 = 0.0, 0.0, 0.0, 0.0
        for i in range(4):
            e0 += E3[i] * u[i, q, 0]
            e1 += E3[i] * u[i, q, 1]
            d0 += M3[i] * u[i, q, 0]
            d1 += M3[i] * u[i, q, 1]
        s.dr[q, 0], s.dr[q, 1] = d0, d1
        s.vel[q, 0], s.vel[q, 1] = u[0, q, 0] / gh, u[0, q, 1] / gh
        big = max(big, np.sqrt(d0 * d0 + d1 * d1))
        err = max(err, e0 * e0 + e1 * e1)
    return its, np.sqrt(err), big


@jit
def _combine(pos, u, a, i, dt, prm, out):
    """``out = pos + sum_{j<i} a_j u_j`` over the bulk, the walls where they are after ``dt``; the largest move."""
    n = pos.shape[0]
    nb, nw = prm.nb, prm.nw
    big = 0.0
    for q in range(nb):
        x, y = 0.0, 0.0
        for j in range(i):
            x += a[j] * u[j, q, 0]
            y += a[j] * u[j, q, 1]
        out[q, 0] = pos[q, 0] + x
        out[q, 1] = pos[q, 1] + y
        big = max(big, x * x + y * y)
    dw = 0.5 * prm.rate * prm.H * dt
    for q in range(nb, n):
        out[q, 0] = pos[q, 0] + (-dw if q < nb + nw else dw)
        out[q, 1] = pos[q, 1]
    return np.sqrt(big)


def attempt(s, pos, pi, pj, prm, h):
    """One try of a step of size ``h``: ``(its work, CG iterations or rkc's force passes, or -1; its error;
    largest move)``; bound to a stepper's own try in each copy of :func:`control` (:func:`control_with`)."""
    raise NotImplementedError


@jit
def ros2_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """The step of ROS2 in the general sparse form (error estimate of order h^2)."""
    return _control_sparse(s, pos, ref, pi, pj, prm, st, h, clipped, 2.0)


@jit
def mf2_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """The step of ROS2 in the 2-D mean-field form (error estimate of order h^2)."""
    return _control_mf2(s, pos, ref, pi, pj, prm, st, h, clipped, 2.0)


@jit
def ros3_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """The step of ROS34PW2 (error estimate of order h^3)."""
    return _control_mf3(s, pos, ref, pi, pj, prm, st, h, clipped, 3.0)


@jit
def _move_limit(margin, quarter, prm, h, ycut):
    """How far a bubble may move in a step of size ``h`` (every stage measured from the step's start) on a list
    with ``margin`` (:func:`simcore.cells.list_margin`) left: the smaller of a quarter skin and the margin less
    the wall strain's share over the step (its growth of the rule's ``|dgamma| ycut`` and the affine part of
    the moves)."""
    return min(quarter, margin - 0.5 * prm.rate * h * (ycut + prm.H))


@jit
def _margin_step(v, margin, prm, ycut):
    """The longest step whose moves stay inside the ``margin`` left (with 10 % to spare) when the largest
    move grows as ``v h``: ``v h <= 0.9 (margin - c h)``, ``c = rate (ycut + H) / 2`` (:func:`_move_limit`);
    positive while the margin is."""
    c = 0.5 * prm.rate * (ycut + prm.H)
    return 0.9 * margin / (v + 0.9 * c) if v + c > 0.0 else np.inf


@jit
def _quarter_step(v, quarter):
    """The longest step whose largest move, growing as ``v h``, stays within 0.9 of a quarter skin."""
    return 0.9 * quarter / v if v > 0.0 else np.inf


@jit
def _fitting_step(h, v, margin, quarter, prm, ycut):
    """``h``, shortened so that a step whose largest move grows as ``v h`` moves no bubble more than 0.9 of a
    quarter skin (:func:`_quarter_step`) and stays inside the margin left (:func:`_margin_step`)."""
    return min(h, _quarter_step(v, quarter), _margin_step(v, margin, prm, ycut))


def control(s, pos, ref, pi, pj, prm, st, h, clipped, k):
    """Shrink ``h`` until the estimate meets ``prm.tol`` and no stage leaves the list's margin
    (:func:`_move_limit`), take the step, propose the next ``h`` (PI control for an estimate of order
    ``h^k``, shortened to fit the list); the rebuild verdict: rebuild when the margin left would hold the
    next step back."""
    rec = st[0]
    quarter = 0.25 * prm.skin
    margin = -1.0
    if KEEPS_MARGIN:  # the last step's margin after its move, while its list and forces are kept
        if s.cache[0] == 1.0:
            margin = s.cache[5]
    if margin < 0.0:
        margin = list_margin(pos, ref, rec.strain - rec.strain_ref, prm.H, prm.skin, s.ycut)
    if WARM_START:
        copy_into(s.k0, s.vel)
    rejected = False
    while True:
        if not (h > 0.0 and margin > 0.0):
            return SOLVER_FAILED, h, -1, False
        lim = _move_limit(margin, quarter, prm, h, s.ycut)
        it, err, big = attempt(s, pos, pi, pj, prm, h)
        if it < 0:
            return SOLVER_FAILED, h, -1, False
        rec.cg_iterations += it
        if not np.isfinite(err):
            return BLOWUP, h, -1, False
        if err <= prm.tol and big <= lim:
            break
        rec.rejected += 1
        fac = SHRINK if err == 0.0 else min(1.0, max(SHRINK, SAFETY * (prm.tol / err) ** (1.0 / k)))
        h = _fitting_step(h * fac, big / h, margin, quarter, prm, s.ycut) if big > lim else h * fac
        rec.h = h
        rejected = True
        if WARM_START:
            copy_into(s.vel, s.k0)  # the warm start of the retry
    ratio = max(err / prm.tol, RATIO_FLOOR)
    hn = rec.h
    if not clipped:
        prev = rec.err_prev if rec.err_prev > 0.0 else ratio
        fac = min(1.0 if rejected else GROW, max(SHRINK, SAFETY * ratio ** (-K_I / k) * prev ** (K_P / k)))
        hn = min(prm.hmax, h * fac)
    rec.err_prev = ratio
    status = move(pos, s.dr, s.drprev, prm, h)
    if status != RUNNING:
        return status, h, -1, False
    v = big / h
    margin = list_margin(pos, ref, rec.strain + prm.rate * h - rec.strain_ref, prm.H, prm.skin, s.ycut)
    if KEEPS_MARGIN:  # the next step's starting margin, to the bit (the loop adds the same rate h to the strain)
        s.cache[5] = margin
    due = 1 if _margin_step(v, margin, prm, s.ycut) < min(hn, _quarter_step(v, quarter)) else 0
    if not clipped:  # the next step too fits the list it will run on
        rec.h = _fitting_step(hn, v, 0.5 * prm.skin if due == 1 else margin, quarter, prm, s.ycut)
    return RUNNING, h, due, False


#: whether a stepper keeps the margin of its last step, and whether its tries start their solves from the
#: last step's solution (``s.vel``, restored after a rejection) (:func:`control_with`; rebound per stepper class)
KEEPS_MARGIN, WARM_START = False, True


def control_kernels(s, pos, prm):
    """The kernels :func:`control` calls besides the stepper's try, with arguments of the loop's types (``s``:
    the stepper, ``pos`` the positions, ``prm`` the loop's parameters), for :func:`simcore.prewarm.ahead`."""
    x = 0.1
    return [(list_margin, (pos, pos, x, x, x, x)), (_move_limit, (x, x, prm, x, x)),
            (move, (pos, s.dr, s.drprev, prm, x)), (_margin_step, (x, x, prm, x)), (_quarter_step, (x, x)),
            (_fitting_step, (x, x, x, x, prm, x))]


def control_with(try_fn, name, keeps_margin=False, warm_start=True):
    """:func:`control` with its ``attempt`` bound to the stepper's try ``try_fn``, as glue: one copy per
    stepper class, which calls its try directly.  ``keeps_margin``: the stepper's ``cache`` holds in
    ``[5]`` the list margin after each accepted step, valid while ``cache[0] == 1`` (the stepper sets that
    flag after a step that keeps its list, and its ``refresh`` clears it), so the next step starts from it
    instead of computing it again.  ``warm_start=False``: the tries solve nothing, so ``s.vel`` is neither
    saved nor restored around them (``rkc``, whose ``vel`` is its power iteration's vector)."""
    return jit_glue(rebind(control, f"control_{name}", attempt=try_fn, KEEPS_MARGIN=bool(keeps_margin),
                           WARM_START=bool(warm_start)))


_control_sparse = control_with(sparse_attempt, "ROS2")
_control_mf2 = control_with(mf_attempt, "MFROS2")
_control_mf3 = control_with(mf3_attempt, "MFROS34")


def _ahead_with(try_fn, two_d=True):
    """The ``AHEAD`` entry (:func:`simcore.prewarm.ahead`) of a class whose try is ``try_fn``: the try in the
    run's process (the loop's compilation reaches it inside the class's ``advance``); the 2-D list build in
    the second one, which the equilibration then loads and which gives the run's process the time to
    finish the try before the loop's compilation reaches it."""
    def shares(a):
        here = [(try_fn, (a.scheme, a.pos, a.pi, a.pj, a.prm, 0.1))]
        beside = [(build_pairs_2d, (a.pos, a.radius, a.prm.L, a.prm.skin, a.group))] if two_d else []
        return here, beside
    return shares


#: the list build of the 2-D mean-field classes' loops (no 3-D code); ``ROS2`` takes the general one
BUILD_PAIRS = {"MFROS2": build_pairs_2d, "MFROS34": build_pairs_2d}

AHEAD = {"ROS2": _ahead_with(sparse_attempt, two_d=False), "MFROS2": _ahead_with(mf_attempt),
         "MFROS34": _ahead_with(mf3_attempt)}

IMPL = {"ROS2": (ros2_refresh, sparse_evaluate, ros2_advance),
        "MFROS2": (mf_refresh, mf_evaluate, mf2_advance),
        "MFROS34": (mf3_refresh, mf_evaluate, ros3_advance)}
