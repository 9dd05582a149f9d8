"""``rkc``: the second-order Runge-Kutta-Chebyshev method with error control (2-D mean-field drag).

RKC (Sommeijer, Shampine and Verwer, J. Comput. Appl. Math. 88, 315 (1998)) is explicit: a step
of size ``h`` takes ``m`` force evaluations, with ``m`` chosen so that the step's stability
interval, about ``0.65 m^2``, covers ``h rho`` (``rho``: the spectral radius of the velocity
Jacobian).  The stable step grows as ``m^2`` and its cost as ``m``, so where the foam loads
elastically between rearrangements the step is limited by accuracy, not by the stiffest contact,
and costs about ``sqrt(1.54 rho / h)`` force evaluations per unit time instead of Euler's ``rho / 2``.  For
``dr/dt = g(r)`` (``g = F + v_aff`` over the bulk, the walls' prescribed velocities on the walls),
with Chebyshev polynomials ``T_j``, ``w0 = 1 + eps / m^2`` (damping ``eps = 2/13``),
``w1 = T_m'(w0) / T_m''(w0)``, ``b_j = T_j''(w0) / T_j'(w0)^2`` (``b_0 = b_1 = b_2``),
``a_j = 1 - b_j T_j(w0)``, the stages in displacements ``D_j = Y_j - r_n`` are

    D_0 = 0,    D_1 = b_1 w1 h g(r_n)
    D_j = mu_j D_{j-1} + nu_j D_{j-2} + mut_j h (g(r_n + D_{j-1}) - a_{j-1} g(r_n)),   j = 2 .. m
    mu_j = 2 w0 b_j / b_{j-1},   nu_j = -b_j / b_{j-2},   mut_j = mu_j w1 / w0

and ``r_{n+1} = r_n + D_m``: second order for every ``m``.  The error estimate of the published
code, ``0.8 (r_n - r_{n+1}) + 0.4 h (g(r_n) + g(r_{n+1}))`` (order ``h^3``), is taken as the
largest bubble's length and held to ``tol`` by the step control of
:func:`simcore.steppers.rosenbrock.control` (rejections, PI control, the limit on every stage's
move that keeps it on a valid list, the rebuild when the list is used up).  ``g(r_{n+1})`` is
the next step's ``g(r_n)``: the forces of an accepted step are kept and the next evaluation
reuses them, so a step costs ``m`` force passes; so is the list margin after its move the next
step's starting margin (``cache``: the kept flag, energy, overlap, stress, pressure, margin).

``rho`` is estimated once per Verlet list (after each build, and at each chunk's start) at the
positions of the build (``ref``, which a checkpoint holds), so a run's bits do not depend on how
it is chunked: power iteration on the bulk stiffness, warm-started from the previous list's
vector (``vel``, which a checkpoint also holds; :func:`current_rho`), times :data:`RHO_SAFETY` for the
contacts that close while the list lives, and never above the Gershgorin bound of the same
matrix times that factor; a list on which no bubble touches yet takes what its first contact
would give (:func:`_first_contact`).  The forces come from the scalar pass of :mod:`.meanfield`
(:func:`force_pass`); :mod:`simcore.accel.chebyshev` makes copies of this stepper's functions with the
vector pass in its place.
"""
from __future__ import annotations

import collections

import numpy as np

from ..cells import build_pairs_2d, copy_into, list_cut
from ..config import jit, jit_glue
from .common import RUNNING, inverse_contact_distance, wall_observables
from .meanfield import mf_pass_2d
from .rosenbrock import control_kernels, control_with

#: the damping of the Chebyshev polynomial (the published code's)
EPS = 2.0 / 13.0
#: most stages in a step (the step is shortened to fit)
MAX_STAGES = 200
#: the estimated spectral radius is multiplied by this: contacts close while a list lives
RHO_SAFETY = 1.25
#: power iterations for a fresh estimate, and warm-started from the previous list's vector
POWER_FRESH, POWER_WARM = 40, 12

MFRKC = collections.namedtuple("MFRKC", ["f", "f2", "g0", "dr", "drprev", "vel", "k0", "work", "pos2", "sinv",
                                         "bxx", "bxy", "byy", "cx", "cy", "kp", "radius", "ycut", "cache", "rho", "coef",
                                         "pvec"])


def new(n, nb, vel, drprev, radius):
    """An :class:`MFRKC` stepper for ``n`` bubbles (``nb`` bulk); ``vel`` holds the power-iteration vector."""
    z = lambda: np.zeros((n, 2))  # noqa: E731
    b = lambda: np.zeros(nb)  # noqa: E731
    return MFRKC(z(), z(), z(), z(), drprev, vel, z(), np.zeros((3, n, 2)), z(), np.zeros(0), b(), b(), b(), b(),
                 b(), np.zeros((3, 0)), radius, 0.0, np.zeros(6), np.array([0.0, 0.0, -1.0]),
                 np.zeros((4, MAX_STAGES + 1)), z())


@jit
def _stages_for(h_rho):
    """The number of stages whose stability interval covers ``h rho`` (the published code's rule)."""
    return max(2, 1 + int(np.sqrt(1.0 + 1.54 * h_rho)))


@jit
def rkc_refresh(s, pos, radius, pi, pj, prm):
    """New tables for the list; the kept forces and the spectral radius are stale."""
    return MFRKC(*refreshed(s, radius, pi, pj, prm))


@jit_glue
def refreshed(s, radius, pi, pj, prm):
    """The fields of an :class:`MFRKC` for a new list (the spectral radius marked stale), in order."""
    s.rho[1] = 0.0
    return (s.f, s.f2, s.g0, s.dr, s.drprev, s.vel, s.k0, s.work, s.pos2, inverse_contact_distance(radius, pi, pj),
            s.bxx, s.bxy, s.byy, s.cx, s.cy, np.zeros((3, pi.size)), radius, list_cut(radius, prm.skin),
            np.zeros(6), s.rho, s.coef, s.pvec)


@jit_glue
def force_tables(s):
    """The arrays :func:`force_pass` reads, as a tuple (read from the stepper once per try, not per stage)."""
    return s.radius, s.sinv, s.bxx, s.kp


@jit_glue
def force_pass(t, pos, pi, pj, prm, out):
    """The forces at ``pos`` by the scalar pass of :mod:`.meanfield` (``t``: :func:`force_tables`), into ``out``:
    ``(E, largest relative overlap, the array that holds them)``.  :mod:`simcore.accel.chebyshev` binds its
    vector pass and its tables in their place."""
    radius, sinv, bxx, kp = t
    e, worst = mf_pass_2d(pos, radius, sinv, pi, pj, prm.L, prm.alpha, prm.nb, prm.nw, False, 0.0, out,
                          bxx, bxx, bxx, bxx, bxx, False, kp)
    return e, worst, out


@jit_glue
def end_forces(s):
    """The array that holds the forces at a try's end: ``f2`` (:func:`force_pass` wrote them there)."""
    return s.f2


@jit_glue
def rkc_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    """The forces at ``pos``: the accepted step's last pass when it is kept, else a new pass.  The spectral
    radius of a new list is estimated here, before the loop may end its chunk on this step."""
    if s.rho[1] == 0.0:
        current_rho(s, ref, pi, pj, prm, st[0].rebuilds)
    c = s.cache
    if c[0] == 1.0:
        return c[1], c[2], c[3], c[4]
    f = s.f
    e, worst, forces = force_pass(force_tables(s), pos, pi, pj, prm, f)
    copy_rows2(f, forces)
    sig, P = wall_observables(f, prm.nb, prm.nw)
    return e, worst, sig, P


@jit
def copy_rows2(dst, src):
    """``dst[:, :2] = src[:, :2]``."""
    for i in range(dst.shape[0]):
        dst[i, 0] = src[i, 0]
        dst[i, 1] = src[i, 1]


@jit
def _stiffness_times(x, y, pi, pj, kp, bxx, bxy, byy, nb):
    """``y = J x`` over the bulk (``J = D - O``, the force Jacobian with the walls held; :func:`._jacobi_sweep`)."""
    for i in range(nb):
        y[i, 0] = bxx[i] * x[i, 0] + bxy[i] * x[i, 1]
        y[i, 1] = bxy[i] * x[i, 0] + byy[i] * x[i, 1]
    for k in range(pi.size):
        j = pj[k]
        if j >= nb:
            continue
        i = pi[k]
        kxx, kxy, kyy = kp[0, k], kp[1, k], kp[2, k]
        y[i, 0] -= kxx * x[j, 0] + kxy * x[j, 1]
        y[i, 1] -= kxy * x[j, 0] + kyy * x[j, 1]
        y[j, 0] -= kxx * x[i, 0] + kxy * x[i, 1]
        y[j, 1] -= kxy * x[i, 0] + kyy * x[i, 1]


@jit
def _gershgorin(pi, pj, kp, bxx, bxy, byy, nb, out):
    """The Gershgorin bound of ``|J|`` by 2 x 2 blocks: ``max_i (|D_i| + sum_j |K_ij|)`` (spectral norms)."""
    for i in range(nb):
        out[i] = _sym_norm(bxx[i], bxy[i], byy[i])
    for k in range(pi.size):
        j = pj[k]
        if j >= nb:
            continue
        q = _sym_norm(kp[0, k], kp[1, k], kp[2, k])
        out[pi[k]] += q
        out[j] += q
    g = 0.0
    for i in range(nb):
        g = max(g, out[i])
    return g


@jit
def _sym_norm(a, b, c):
    """Spectral norm of the symmetric block ``[[a, b], [b, c]]``."""
    m = 0.5 * (a + c)
    r = np.sqrt(0.25 * (a - c) * (a - c) + b * b)
    return abs(m) + r


@jit
def spectral_radius(s, ref, pi, pj, prm):
    """``rho`` of the bulk force Jacobian at the list's build positions ``ref``: power iteration from ``s.vel``
    (left as it is) into ``s.pvec`` (see the module docstring)."""
    nb = prm.nb
    mf_pass_2d(ref, s.radius, s.sinv, pi, pj, prm.L, prm.alpha, nb, prm.nw, True, 0.0, s.f2, s.bxx, s.bxy, s.byy,
               s.cx, s.cy, True, s.kp)
    x, y = s.pvec, s.k0
    nrm = 0.0
    for i in range(nb):
        x[i, 0] = s.vel[i, 0]
        x[i, 1] = s.vel[i, 1]
        nrm += x[i, 0] * x[i, 0] + x[i, 1] * x[i, 1]
    its = POWER_WARM
    if not (nrm > 0.0) or not np.isfinite(nrm):
        its = POWER_FRESH
        nrm = 0.0
        for i in range(nb):  # a fixed start that is not orthogonal to any mode, in practice
            x[i, 0] = np.sin(1.0 + 2.3 * i)
            x[i, 1] = np.cos(0.7 + 1.9 * i)
            nrm += x[i, 0] * x[i, 0] + x[i, 1] * x[i, 1]
    lam = 0.0
    for it in range(its):
        inv = 1.0 / np.sqrt(nrm)
        for i in range(nb):
            x[i, 0] *= inv
            x[i, 1] *= inv
        _stiffness_times(x, y, pi, pj, s.kp, s.bxx, s.bxy, s.byy, nb)
        lam = 0.0
        nrm = 0.0
        for i in range(nb):
            lam += x[i, 0] * y[i, 0] + x[i, 1] * y[i, 1]
            nrm += y[i, 0] * y[i, 0] + y[i, 1] * y[i, 1]
        if nrm == 0.0:  # no contacts among the bulk
            break
        for i in range(nb):
            x[i, 0] = y[i, 0]
            x[i, 1] = y[i, 1]
    if nrm > 0.0:
        inv = 1.0 / np.sqrt(nrm)
        for i in range(nb):
            x[i, 0] *= inv
            x[i, 1] *= inv
    g = _gershgorin(pi, pj, s.kp, s.bxx, s.bxy, s.byy, nb, s.cx)
    lam = min(abs(lam), g)
    if lam == 0.0:  # no bubble touches yet: what the first listed contact would give
        lam = _first_contact(s.sinv, pi, pj, nb)
    return RHO_SAFETY * lam


@jit
def _first_contact(sinv, pi, pj, nb):
    """The largest eigenvalue that one listed pair gives when it first touches (the harmonic stiffness
    ``1 / (R_i + R_j)`` at zero overlap): ``2 / (R_i + R_j)`` for two bulk bubbles, ``1 / (R_i + R_j)`` for a bulk
    bubble on a held wall bubble, 0 with no such pair."""
    best = 0.0
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        if i < nb and j < nb:
            best = max(best, 2.0 * sinv[k])
        elif i < nb or j < nb:
            best = max(best, sinv[k])
    return best


@jit
def current_rho(s, ref, pi, pj, prm, rebuilds):
    """The spectral radius of the current list, estimated when stale (``s.rho[1] == 0``; the glue tests that
    before it calls, so a step with a current estimate makes no call).

    The estimate starts from ``s.vel``, which changes only when a new list is estimated (it then takes
    the last estimate's vector ``s.pvec``), so a re-estimate at a chunk's start, or after a resume from
    a checkpoint (which holds ``vel`` and ``ref``), gives the same bits.  ``s.rho``: the value, whether
    it is current, and the list (build count) it belongs to (-1: none in this process).
    """
    r = s.rho
    if r[1] == 0.0:
        if r[2] >= 0.0 and r[2] != rebuilds:
            copy_into(s.vel, s.pvec)
        r[0] = spectral_radius(s, ref, pi, pj, prm)
        r[1] = 1.0
        r[2] = rebuilds
    return r[0]


@jit_glue
def _velocity(f, pos, i, prm):
    """Row ``i`` of ``g``: ``F + v_aff`` for a bulk bubble, the prescribed velocity for a wall bubble."""
    if i < prm.nb:
        return _bulk_velocity(f, pos, i, prm)
    return _wall_velocity(i, prm)


@jit_glue
def _bulk_velocity(f, pos, i, prm):
    """Row ``i < nb`` of ``g``: ``F + v_aff``."""
    return f[i, 0] + prm.rate * (pos[i, 1] - 0.5 * prm.H), f[i, 1]


@jit_glue
def _wall_velocity(i, prm):
    """Row ``i >= nb`` of ``g``: the wall's prescribed velocity."""
    return (-0.5 if i < prm.nb + prm.nw else 0.5) * prm.rate * prm.H, 0.0


@jit_glue
def damped_arguments(m):
    """``(w0, w1)`` of the damped Chebyshev polynomial of an ``m``-stage step: ``w0 = 1 + EPS / m^2`` and
    ``w1 = T_m'(w0) / T_m''(w0)``."""
    w0 = 1.0 + EPS / (m * m)
    t1 = w0 * w0 - 1.0
    t2 = np.sqrt(t1)
    arg = m * np.log(w0 + t2)
    return w0, np.sinh(arg) * t1 / (np.cosh(arg) * m * t2 - w0 * np.sinh(arg))


@jit
def stage_coefficients(m, out):
    """The coefficients of an ``m``-stage step into ``out`` (4, m + 1): rows ``mu, nu, mut, a_{j-1}`` of stage
    ``j`` (column ``j``, from 2), and ``mut_1 = b_1 w1`` in ``out[2, 1]``."""
    w0, w1 = damped_arguments(m)
    bjm1 = 1.0 / (4.0 * w0 * w0)
    bjm2 = bjm1
    out[2, 1] = w1 * bjm1
    zjm1, zjm2, dzjm1, dzjm2, d2zjm1, d2zjm2 = w0, 1.0, 1.0, 0.0, 0.0, 0.0
    for j in range(2, m + 1):
        zj = 2.0 * w0 * zjm1 - zjm2
        dzj = 2.0 * w0 * dzjm1 - dzjm2 + 2.0 * zjm1
        d2zj = 2.0 * w0 * d2zjm1 - d2zjm2 + 4.0 * dzjm1
        bj = d2zj / (dzj * dzj)
        out[0, j] = 2.0 * w0 * bj / bjm1
        out[1, j] = -bj / bjm2
        out[2, j] = out[0, j] * w1 / w0
        out[3, j] = 1.0 - zjm1 * bjm1
        zjm2, zjm1, dzjm2, dzjm1, d2zjm2, d2zjm1 = zjm1, zj, dzjm1, dzj, d2zjm1, d2zj
        bjm2, bjm1 = bjm1, bj


@jit
def rkc_attempt(s, pos, pi, pj, prm, h):
    """One try of a step of size ``h``: ``(stages, error, largest move)``; ``s.dr`` the step, its end's forces in
    :func:`end_forces` (``s.f2``, or the vector copy's ``acc``).

    The stepper's arrays are read from its named tuple once, before the stages (numba counts a reference
    for each read), and handed to the glue one by one; the forces come from :func:`force_pass`, the array it
    returns holding them."""
    f, f2, pos2, tabs = s.f, s.f2, s.pos2, force_tables(s)
    m = min(MAX_STAGES, _stages_for(h * s.rho[0]))
    cf = s.coef
    stage_coefficients(m, cf)
    g0, w = s.g0, s.work
    # the rotating displacements D_{j-2}, D_{j-1}, D_j
    a, b, c = 0, 1, 2
    big = _first_stage(f, pos, w, a, b, g0, pos2, prm, h * cf[2, 1])
    dr = s.dr
    for j in range(2, m + 1):
        forces = force_pass(tabs, pos2, pi, pj, prm, f2)[2]
        big = max(big, _stage(pos, w, a, b, c, forces, g0, pos2, prm, cf[0, j], cf[1, j], h * cf[2, j], cf[3, j],
                              dr, h, j == m))
        a, b, c = b, c, a
    e, worst, forces = force_pass(tabs, pos2, pi, pj, prm, f2)
    err = _error(w, b, g0, forces, pos2, prm, h)
    e, worst, err, big, m = after_try(s, pos, pi, pj, prm, h, w, b, g0, forces, pos2, tabs, f2, e, worst, err, big, m)
    s.cache[1] = e
    s.cache[2] = worst
    return m, err, big


@jit_glue
def after_try(s, pos, pi, pj, prm, h, w, b, g0, forces, pos2, tabs, f2, e, worst, err, big, m):
    """What a try does after its step (``w[b]``) and error: nothing here; :mod:`.localsteps` binds its refinement
    in its place.  Returns ``(E, worst overlap, error, largest move, force passes)``."""
    return e, worst, err, big, m


@jit
def _first_stage(f, pos, w, a, b, g0, pos2, prm, hm):
    """``g0 = g(r_n)`` from the kept forces ``f``, ``D_0 = w[a] = 0``, ``D_1 = w[b] = hm g0`` (``hm = h mut_1``) and
    ``pos2 = pos + D_1`` in one sweep (the bulk, then the walls); returns the largest bulk move of ``D_1``."""
    n, nb = pos.shape[0], prm.nb
    big = 0.0
    for i in range(nb):
        v0, v1 = _bulk_velocity(f, pos, i, prm)
        big = max(big, _first_row(pos, w, a, b, g0, pos2, hm, i, v0, v1))
    for i in range(nb, n):
        v0, v1 = _wall_velocity(i, prm)
        _first_row(pos, w, a, b, g0, pos2, hm, i, v0, v1)
    return np.sqrt(big)


@jit_glue
def _first_row(pos, w, a, b, g0, pos2, hm, i, v0, v1):
    """Row ``i`` of :func:`_first_stage` from its velocity ``(v0, v1)``; returns its squared move."""
    g0[i, 0] = v0
    g0[i, 1] = v1
    d0 = hm * v0
    d1 = hm * v1
    w[a, i, 0] = 0.0
    w[a, i, 1] = 0.0
    w[b, i, 0] = d0
    w[b, i, 1] = d1
    pos2[i, 0] = pos[i, 0] + d0
    pos2[i, 1] = pos[i, 1] + d1
    return d0 * d0 + d1 * d1


@jit
def _stage(pos, w, a, b, c, forces, g0, pos2, prm, mu, nu, hm, ajm1, dr, h, last):
    """Stage ``j``: ``D_j = w[c]`` from ``D_{j-1} = w[b]``, ``D_{j-2} = w[a]`` and the forces at ``pos2 = pos + D_{j-1}``
    (module docstring), then ``pos2 = pos + D_j``, the next stage's positions, in the same sweep; returns the largest
    bulk move of ``D_j``.  The last stage (``last``) also writes the step ``dr = D_m`` of the bulk, and puts the
    walls at the step's end exactly as :func:`.common.move` moves them."""
    n, nb, nw = pos.shape[0], prm.nb, prm.nw
    dw = 0.5 * prm.rate * prm.H * h
    big = 0.0
    for i in range(n):
        v0, v1 = _velocity(forces, pos2, i, prm)
        d0, d1 = _stage_row(pos, w, a, b, c, g0, pos2, mu, nu, hm, ajm1, i, v0, v1)
        if i < nb:
            big = max(big, d0 * d0 + d1 * d1)
            if last:
                dr[i, 0] = d0
                dr[i, 1] = d1
        elif last:
            pos2[i, 0] = pos[i, 0] - dw if i < nb + nw else pos[i, 0] + dw
            pos2[i, 1] = pos[i, 1]
    return np.sqrt(big)


@jit_glue
def _stage_row(pos, w, a, b, c, g0, pos2, mu, nu, hm, ajm1, i, v0, v1):
    """Row ``i`` of :func:`_stage` from its velocity ``(v0, v1)`` at ``pos2``: ``D_j`` into ``w[c]`` and ``pos2``;
    returns it."""
    d0 = mu * w[b, i, 0] + nu * w[a, i, 0] + hm * (v0 - ajm1 * g0[i, 0])
    d1 = mu * w[b, i, 1] + nu * w[a, i, 1] + hm * (v1 - ajm1 * g0[i, 1])
    w[c, i, 0] = d0
    w[c, i, 1] = d1
    pos2[i, 0] = pos[i, 0] + d0
    pos2[i, 1] = pos[i, 1] + d1
    return d0, d1


@jit_glue
def error2(dx, dy, gx, gy, vx, vy, h):
    """One bubble's squared error estimate (module docstring) of a step ``(dx, dy)`` of size ``h`` from its
    velocities at the step's start ``(gx, gy)`` and end ``(vx, vy)``."""
    e0 = -0.8 * dx + 0.4 * h * (gx + vx)
    e1 = -0.8 * dy + 0.4 * h * (gy + vy)
    return e0 * e0 + e1 * e1


@jit_glue
def _error(w, k, g0, forces, pos2, prm, h):
    """The error estimate of the step ``w[k]`` from the velocities at its start ``g0`` and the forces at its end:
    the largest bulk bubble's."""
    err = 0.0
    for i in range(prm.nb):
        v0, v1 = _bulk_velocity(forces, pos2, i, prm)
        err = max(err, error2(w[k, i, 0], w[k, i, 1], g0[i, 0], g0[i, 1], v0, v1, h))
    return np.sqrt(err)


@jit_glue
def rkc_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """The spectral radius when stale, the step by :func:`.rosenbrock.control`, the accepted step's forces kept."""
    rec = st[0]
    r = s.rho
    rho = r[0] if r[1] == 1.0 else current_rho(s, ref, pi, pj, prm, rec.rebuilds)
    hcap = ((MAX_STAGES - 1.0) ** 2 - 1.0) / (1.54 * rho) if rho > 0.0 else np.inf
    if h > hcap:
        h = hcap
        clipped = False
    status, h, due, swapped = _control(s, pos, ref, pi, pj, prm, st, h, clipped, 3.0)
    if status == RUNNING:
        f = s.f
        copy_rows2(f, end_forces(s))
        sig, P = wall_observables(f, prm.nb, prm.nw)
        s.cache[3] = sig
        s.cache[4] = P
        s.cache[0] = 1.0 if due == 0 else 0.0
        rec.h = min(rec.h, hcap)
    return status, h, due, swapped


_control = control_with(rkc_attempt, "MFRKC", keeps_margin=True, warm_start=False)

IMPL = {"MFRKC": (rkc_refresh, rkc_evaluate, rkc_advance)}


def ahead(a):
    """The shares of this stepper's loop that a first run's two processes compile first (``a``: the loop's
    arguments; :func:`simcore.prewarm.ahead`): the run's process the try (with the force pass in it), the
    observables and the step control's kernels, which the loop's compilation reaches after the spectral
    radius; the second process nothing before the loop."""
    s, prm = a.scheme, a.prm
    return [(rkc_attempt, (s, a.pos, a.pi, a.pj, prm, 0.1)), (copy_rows2, (s.f, s.f2)),
            (wall_observables, (s.f, prm.nb, prm.nw))] + control_kernels(s, a.pos, prm), []


AHEAD = {"MFRKC": ahead}

#: the list build of this stepper's loop (2-D only: compiles no 3-D code)
BUILD_PAIRS = build_pairs_2d
