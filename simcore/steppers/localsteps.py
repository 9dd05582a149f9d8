"""``rkc`` with local substeps (``IntegratorSettings(local_steps=True)``): the step of :mod:`.chebyshev` for the
quiet foam, short substeps for the few bubbles that rearrange.

A try takes the global RKC step of size ``H`` first.  Where only a few bulk bubbles miss the tolerance (the
:data:`K_TARGET`-th largest error is within ``tol``), those above :data:`THETA` ``tol`` and their contact
partners (the refined set, at most :data:`K_MAX` bubbles) are integrated again over ``[0, H]`` by RKC substeps
of at most :data:`SUB_MAX` under their own error control, their forces from the pairs that touch them; every
other bubble follows the cubic Hermite curve of the global step (its positions and velocities at both ends).
The step control holds the :data:`K_TARGET`-th largest error to ``tol`` (the error of a refined try is the
larger of that and the largest error outside the refined set), so the global step grows until about that
many bubbles need refining.

The events are drops of the whole foam's energy, so the record needs it within the long step too
(``docs/numerics.md``, "Sampling the energy").  Each substep's end gives one sample: the refined pairs' energy
exactly, the rest's share on the cubic Hermite curve of its values and rates ``-sum F.v`` at the step's ends.
That interpolation is good to about 1e-6 in E, which is not enough (a wiggle above the round-off floor
counts as an event), so each sample that is an extremum of the interpolated series, its neighbours and those
next to an increment below ten times the largest interpolation error seen in the step take the exact
energy of the whole foam at that time (one force pass each), and only those are recorded (through the loop's
``inner`` hook, :func:`local_inner`).  The curves of these exact states take their end velocities from the
forces after the refinement, the next step's start.  A wiggle of the exact series smaller than the
interpolation error, in a step whose interpolated series has no extremum, is not seen (up to 2e-7 in E at
12 x 12, tol 1e-5).

A step that cannot be refined (too many bubbles, a substep budget or the sample buffer exceeded) is rejected
as the global step would be.  Everything of a try lives within the try, so the record and a resumed run do
not depend on how the run is chunked.  :mod:`simcore.accel.localsteps` binds the vector pass in place of
the scalar one for the global step and the exact energies; the substeps use the scalar pass on their pairs.
"""
from __future__ import annotations

import collections

import numpy as np

from ..cells import build_pairs_2d, min_image
from ..config import jit, jit_glue, rebind
from ..recorder import MAX_INNER, record
from . import chebyshev as ch
from .common import wall_observables
from .meanfield import mf_pass_2d
from .rosenbrock import control_kernels, control_with

#: the global step's force pass and evaluation (:mod:`simcore.accel.localsteps` binds the vector ones)
force_pass, base_evaluate, base_advance = ch.force_pass, ch.rkc_evaluate, None

#: bubbles whose error exceeds this fraction of ``tol`` are refined, with their contact partners
THETA = 0.2
#: the step control holds this many bubbles' errors within ``tol`` (the K-th largest error)
K_TARGET = 12
#: most bubbles in a refined set (a try that needs more is rejected)
K_MAX = 120
#: the longest substep (tau_d): the record's resolution within a long step where the foam rearranges
SUB_MAX = 0.5
#: most tries of substeps in one step
MAX_SUBTRIES = 400
#: the longest global step (tau_d): a slow rearrangement whose errors stay below THETA tol is refined nowhere,
#: and its drop is seen only at the steps' ends (docs/numerics.md, "Local substeps")
H_MAX = 5.0

LocalRKC = collections.namedtuple("LocalRKC", list(ch.MFRKC._fields) + ["inner"])


def new_inner():
    """The samples of one try (:data:`MAX_INNER` + 2, 4): row 0 the count and the step's start (E, sigma, P),
    rows 1.. time, E, sigma, P; the last row the refined pairs' values at the start and the rest's rate there."""
    return np.zeros((MAX_INNER + 2, 4))


def new(n, nb, vel, drprev, radius):
    """A :class:`LocalRKC` for ``n`` bubbles (``nb`` bulk)."""
    return LocalRKC(*ch.new(n, nb, vel, drprev, radius), new_inner())


@jit
def local_refresh(s, pos, radius, pi, pj, prm):
    """:func:`.chebyshev.rkc_refresh` for a :class:`LocalRKC`."""
    return LocalRKC(*ch.refreshed(s, radius, pi, pj, prm), s.inner)


@jit_glue
def local_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h):
    """:func:`.chebyshev.rkc_evaluate`, keeping the step's start observables for the samples within it."""
    e, worst, sig, P = base_evaluate(s, pos, posb, ref, radius, pi, pj, prm, st, h)
    q = s.inner
    q[0, 1], q[0, 2], q[0, 3] = e, sig, P
    return e, worst, sig, P


@jit_glue
def local_inner(s, st, prm, grid, rec_step, rec_val, counts, t, strain, step):
    """Record the samples the last step kept within it, in order, as steps ``step + 1, ...``; how many."""
    q = s.inner
    nk = int(q[0, 0])
    if nk == 0:
        return 0
    q[0, 0] = 0.0
    r = st[0]
    for k in range(nk):
        r.step = step + 1 + k
        r.t = t + q[k + 1, 0]
        r.strain = strain + prm.rate * q[k + 1, 0]
        record(st, prm, grid, rec_step, rec_val, counts, q[k + 1, 1] + prm.e_wall, q[k + 1, 2], q[k + 1, 3], False)
    return nk


@jit
def errors_squared(w, b, g0, forces, pos2, prm, H):
    """Each bulk bubble's squared error estimate of the step ``w[b]`` (:func:`.chebyshev.error2`)."""
    e2 = np.empty(prm.nb)
    for i in range(prm.nb):
        v0, v1 = ch._bulk_velocity(forces, pos2, i, prm)
        e2[i] = ch.error2(w[b, i, 0], w[b, i, 1], g0[i, 0], g0[i, 1], v0, v1, H)
    return e2


@jit
def refined_set(e2, pos, radius, pi, pj, prm):
    """The bubbles above ``THETA tol`` and their contact partners at the step's start (a mask over all
    bubbles), and the largest error outside them."""
    n, nb = pos.shape[0], prm.nb
    thr = (THETA * prm.tol) ** 2
    seed = np.zeros(n, np.bool_)
    for i in range(nb):
        seed[i] = e2[i] > thr
    inA = seed.copy()
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        if seed[i] == seed[j]:
            continue
        dx = min_image(pos[i, 0] - pos[j, 0], prm.L)
        dy = pos[i, 1] - pos[j, 1]
        S = radius[i] + radius[j]
        if dx * dx + dy * dy < S * S:
            if i < nb:
                inA[i] = True
            if j < nb:
                inA[j] = True
    out = 0.0
    for i in range(nb):
        if not inA[i]:
            out = max(out, e2[i])
    return inA, np.sqrt(out)


@jit
def sub_list(inA, pi, pj, sinv, n):
    """The listed pairs that touch the refined set (indices, ``1/S``), the refined bubbles and the halo (their
    partners outside it), in index order."""
    nsub = 0
    for k in range(pi.size):
        if inA[pi[k]] or inA[pj[k]]:
            nsub += 1
    spi, spj, ssinv = np.empty(nsub, np.int64), np.empty(nsub, np.int64), np.empty(nsub)
    inh = np.zeros(n, np.bool_)
    q = 0
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        if inA[i] or inA[j]:
            spi[q], spj[q], ssinv[q] = i, j, sinv[k]
            q += 1
            if not inA[i]:
                inh[i] = True
            if not inA[j]:
                inh[j] = True
    return spi, spj, ssinv, np.nonzero(inA)[0], np.nonzero(inh)[0]


@jit_glue
def hermite(th):
    """The cubic Hermite weights ``(h01, h10, h11)`` at the fraction ``th`` of a step: a curve through ``r0`` and
    ``r0 + D`` with velocities ``v0`` and ``v1`` at its ends is ``r0 + D h01 + H (v0 h10 + v1 h11)``."""
    t2 = th * th
    t3 = t2 * th
    return 3.0 * t2 - 2.0 * t3, th - 2.0 * t2 + t3, t3 - t2


@jit_glue
def end_velocity(fend, pos2, i, prm):
    """Row ``i`` of ``g`` at the step's end (:func:`.chebyshev._velocity`)."""
    if i < prm.nb:
        return ch._bulk_velocity(fend, pos2, i, prm)
    return ch._wall_velocity(i, prm)


@jit
def on_curve(px, pos, pos2, g0, v1, i, th, H):
    """Row ``i`` of ``px``: bubble ``i`` on the cubic Hermite curve of the step (``v1``: its end velocity)."""
    a, b, c = hermite(th)
    px[i, 0] = pos[i, 0] + (pos2[i, 0] - pos[i, 0]) * a + H * (g0[i, 0] * b + v1[0] * c)
    px[i, 1] = pos[i, 1] + (pos2[i, 1] - pos[i, 1]) * a + H * (g0[i, 1] * b + v1[1] * c)


@jit
def stage_times(m, out):
    """The times ``c_j`` (j = 0 .. m, fractions of the step) of an ``m``-stage RKC step: ``c_1 = b_1 w1``,
    ``c_j = w1 T_j''(w0) / T_j'(w0)``, ``c_m = 1`` (:func:`.chebyshev.stage_coefficients`)."""
    w0, w1 = ch.damped_arguments(m)
    out[0] = 0.0
    out[1] = w1 / (4.0 * w0 * w0)
    zjm1, zjm2, dzjm1, dzjm2, d2zjm1, d2zjm2 = w0, 1.0, 1.0, 0.0, 0.0, 0.0
    for j in range(2, m + 1):
        zj = 2.0 * w0 * zjm1 - zjm2
        dzj = 2.0 * w0 * dzjm1 - dzjm2 + 2.0 * zjm1
        d2zj = 2.0 * w0 * d2zjm1 - d2zjm2 + 4.0 * dzjm1
        out[j] = w1 * d2zj / dzj
        zjm2, zjm1, dzjm2, dzjm1, d2zjm2, d2zjm1 = zjm1, zj, dzjm1, dzj, d2zjm1, d2zj
    out[m] = 1.0


@jit
def sub_pass(p3, s, spi, spj, ssinv, prm, fs):
    """The refined pairs' energy and forces (into ``fs``, zero elsewhere) at ``p3``."""
    return mf_pass_2d(p3, s.radius, ssinv, spi, spj, prm.L, prm.alpha, prm.nb, prm.nw, False, 0.0, fs,
                      s.cx, s.cx, s.cx, s.cx, s.cx, False, s.kp)[0]


@jit
def substeps(s, pos, pos2, g0, fend, prm, H, aidx, hidx, spi, spj, ssinv, q):
    """RKC substeps of the refined bubbles ``aidx`` over ``[0, H]`` with the halo ``hidx`` on its curves.

    ``q`` receives one row per substep (its end time, the refined pairs' E, sigma and P there) and, in its last
    row, the rest's rate of energy ``-sum (F - F_sub) . g`` and the refined pairs' E, sigma, P at the start.
    ``fend``: the global step's end forces (the halo's end velocities).  Returns ``(ok, samples, largest move,
    the refined positions per sample, the refined pairs' forces at the end)``."""
    n, na, nh = pos.shape[0], aidx.size, hidx.size
    tol, rho = prm.tol, s.rho[0]
    v1 = np.empty((nh, 2))
    for k in range(nh):
        v1[k, 0], v1[k, 1] = end_velocity(fend, pos2, hidx[k], prm)
    p3, fs = pos.copy(), np.zeros((n, 2))
    z = q.shape[0] - 1
    q[z, 1] = sub_pass(pos, s, spi, spj, ssinv, prm, fs)
    q[z, 2], q[z, 3] = wall_observables(fs, prm.nb, prm.nw)
    d0 = 0.0
    for i in range(n):
        d0 -= (s.f[i, 0] - fs[i, 0]) * g0[i, 0] + (s.f[i, 1] - fs[i, 1]) * g0[i, 1]
    q[z, 0] = d0
    y, ga, g1, wk = np.empty((na, 2)), np.empty((na, 2)), np.empty((na, 2)), np.zeros((3, na, 2))
    ya = np.empty((MAX_INNER + 1, na, 2))
    for k in range(na):
        y[k, 0], y[k, 1] = pos[aidx[k], 0], pos[aidx[k], 1]
        ga[k, 0], ga[k, 1] = g0[aidx[k], 0], g0[aidx[k], 1]
    cf, ct = np.zeros((4, ch.MAX_STAGES + 1)), np.zeros(ch.MAX_STAGES + 1)
    t, hs, nk, big = 0.0, min(0.25 * H, SUB_MAX), 0, 0.0
    for _ in range(MAX_SUBTRIES):
        if t >= H:
            return True, nk, np.sqrt(big), ya, fs
        hs = min(hs, H - t)
        if H - t - hs < 1e-3 * hs:
            hs = H - t
        m = min(ch.MAX_STAGES, ch._stages_for(hs * rho))
        ch.stage_coefficients(m, cf)
        stage_times(m, ct)
        b_, esub = _one_substep(pos, pos2, g0, prm, H, aidx, hidx, v1, p3, fs, y, ga, wk, cf, ct, m, t, hs, s, spi,
                                spj, ssinv)
        err, moved = _substep_error(pos, p3, fs, wk, b_, ga, g1, aidx, hidx, prm, hs)
        big = max(big, moved)
        if err <= tol:
            t += hs
            nk += 1
            if nk > MAX_INNER:
                return False, nk, np.sqrt(big), ya, fs
            q[nk, 0], q[nk, 1] = t, esub
            q[nk, 2], q[nk, 3] = wall_observables(fs, prm.nb, prm.nw)
            for k in range(na):
                y[k, 0] += wk[b_, k, 0]
                y[k, 1] += wk[b_, k, 1]
                ya[nk, k, 0], ya[nk, k, 1] = y[k, 0], y[k, 1]
                ga[k, 0], ga[k, 1] = g1[k, 0], g1[k, 1]
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * (tol / err) ** (1.0 / 3.0)))
        hs = min(hs * fac, SUB_MAX)
    return t >= H, nk, np.sqrt(big), ya, fs


@jit
def _one_substep(pos, pos2, g0, prm, H, aidx, hidx, v1, p3, fs, y, ga, wk, cf, ct, m, t, hs, s, spi, spj, ssinv):
    """The stages of one substep of size ``hs`` from ``t``: the displacements rotate through ``wk``; returns the
    slot of ``D_m`` and the refined pairs' energy at its end (``p3``, ``fs``: positions and forces there)."""
    na, nh = aidx.size, hidx.size
    a_, b_, c_ = 0, 1, 2
    for k in range(na):
        wk[a_, k, 0], wk[a_, k, 1] = 0.0, 0.0
        wk[b_, k, 0], wk[b_, k, 1] = hs * cf[2, 1] * ga[k, 0], hs * cf[2, 1] * ga[k, 1]
    esub = 0.0
    for j in range(2, m + 2):
        th = (t + ct[j - 1] * hs) / H  # stage j - 1's time
        for k in range(nh):
            on_curve(p3, pos, pos2, g0, v1[k], hidx[k], th, H)
        for k in range(na):
            p3[aidx[k], 0], p3[aidx[k], 1] = y[k, 0] + wk[b_, k, 0], y[k, 1] + wk[b_, k, 1]
        esub = sub_pass(p3, s, spi, spj, ssinv, prm, fs)
        if j == m + 1:
            break
        mu, nu, hm, ajm1 = cf[0, j], cf[1, j], hs * cf[2, j], cf[3, j]
        for k in range(na):
            v0, vv = ch._bulk_velocity(fs, p3, aidx[k], prm)
            wk[c_, k, 0] = mu * wk[b_, k, 0] + nu * wk[a_, k, 0] + hm * (v0 - ajm1 * ga[k, 0])
            wk[c_, k, 1] = mu * wk[b_, k, 1] + nu * wk[a_, k, 1] + hm * (vv - ajm1 * ga[k, 1])
        a_, b_, c_ = b_, c_, a_
    return b_, esub


@jit
def _substep_error(pos, p3, fs, wk, b_, ga, g1, aidx, hidx, prm, hs):
    """The substep's error estimate over the refined bubbles (their end velocities into ``g1``) and the largest
    move from ``pos`` of the refined and halo bubbles at its end."""
    err, big = 0.0, 0.0
    for k in range(aidx.size):
        i = aidx[k]
        v0, v1 = ch._bulk_velocity(fs, p3, i, prm)
        g1[k, 0], g1[k, 1] = v0, v1
        err = max(err, ch.error2(wk[b_, k, 0], wk[b_, k, 1], ga[k, 0], ga[k, 1], v0, v1, hs))
        big = max(big, (p3[i, 0] - pos[i, 0]) ** 2 + (p3[i, 1] - pos[i, 1]) ** 2)
    for k in range(hidx.size):
        i = hidx[k]
        if i < prm.nb:
            big = max(big, (p3[i, 0] - pos[i, 0]) ** 2 + (p3[i, 1] - pos[i, 1]) ** 2)
    return np.sqrt(err), big


@jit
def rest_rate(forces, fsub, fend, pos2, prm):
    """The rate of the energy of the pairs outside the refined set at the step's end, ``-sum (F - F_sub) . v``
    (``v``: the velocities from the forces ``fend``)."""
    d = 0.0
    for i in range(pos2.shape[0]):
        u0, u1 = end_velocity(fend, pos2, i, prm)
        d -= (forces[i, 0] - fsub[i, 0]) * u0 + (forces[i, 1] - fsub[i, 1]) * u1
    return d


@jit
def interpolate_samples(q, nk, e1, s1, p1, d1, H):
    """Rows 1..nk of ``q`` (the refined pairs' values) to the whole foam's: the rest's energy on the cubic Hermite
    curve of its values and rates at both ends, its sigma and P on the straight line."""
    z = q.shape[0] - 1
    r0 = (q[0, 1] - q[z, 1], q[0, 2] - q[z, 2], q[0, 3] - q[z, 3])
    r1 = (e1 - q[nk, 1], s1 - q[nk, 2], p1 - q[nk, 3])
    d0 = q[z, 0]
    for k in range(1, nk + 1):
        th = q[k, 0] / H
        a, b, c = hermite(th)
        q[k, 1] += r0[0] + (r1[0] - r0[0]) * a + H * (d0 * b + d1 * c)
        q[k, 2] += r0[1] * (1.0 - th) + r1[1] * th
        q[k, 3] += r0[2] * (1.0 - th) + r1[2] * th


@jit
def mark_samples(q, nk, e1, thr, mark):
    """Mark the samples 1..nk of ``q`` that are extrema of its energies (between the step's start ``q[0, 1]`` and
    its end ``e1``), their neighbours, and those next to an increment below ``thr``."""
    prev = q[0, 1]
    for k in range(1, nk + 1):
        nxt = q[k + 1, 1] if k < nk else e1
        a, b = q[k, 1] - prev, nxt - q[k, 1]
        if a * b <= 0.0:
            mark[k - 1] = True
            mark[k] = True
            mark[k + 1] = True
        if abs(a) < thr or abs(b) < thr:
            mark[k] = True
        prev = q[k, 1]


@jit
def state_at(px, pos, pos2, g0, fend, prm, inA, yk, th, H):
    """The whole foam at the fraction ``th`` of a refined step: the refined bubbles at ``yk`` (in index order),
    the others on their curves."""
    k = 0
    v = np.empty(2)
    for i in range(pos.shape[0]):
        if inA[i]:
            px[i, 0], px[i, 1] = yk[k, 0], yk[k, 1]
            k += 1
            continue
        v[0], v[1] = end_velocity(fend, pos2, i, prm)
        on_curve(px, pos, pos2, g0, v, i, th, H)


@jit
def refine(s, pos, pi, pj, prm, h, w, b, g0, forces, pos2):
    """The refinement of a try whose largest error exceeds ``tol`` (module docstring), up to the exact energies:
    ``(ok, error for the step control, largest move, samples, refined mask, refined positions)``;
    with ``ok`` the refined bubbles' step is in ``w[b]``, ``s.dr`` and ``pos2``, and ``s.inner`` holds the
    interpolated samples once :func:`interpolate_samples` has run."""
    nb, n = prm.nb, pos.shape[0]
    none = np.empty((0, 0, 2))
    e2 = errors_squared(w, b, g0, forces, pos2, prm, h)
    kth = np.sqrt(np.partition(e2, nb - K_TARGET)[nb - K_TARGET]) if nb > K_TARGET else np.inf
    if not kth <= prm.tol:
        return False, kth, 0.0, 0, np.zeros(0, np.bool_), none
    inA, out = refined_set(e2, pos, s.radius, pi, pj, prm)
    spi, spj, ssinv, aidx, hidx = sub_list(inA, pi, pj, s.sinv, n)
    if aidx.size > K_MAX:
        return False, kth, 0.0, 0, inA, none
    ok, nk, big, ya, fsub = substeps(s, pos, pos2, g0, forces, prm, h, aidx, hidx, spi, spj, ssinv, s.inner)
    if not ok:
        return False, max(kth, out), 0.0, 0, inA, none
    dr = s.dr
    for k in range(aidx.size):
        i = aidx[k]
        y0, y1 = ya[nk, k, 0], ya[nk, k, 1]
        w[b, i, 0], w[b, i, 1] = y0 - pos[i, 0], y1 - pos[i, 1]
        dr[i, 0], dr[i, 1] = w[b, i, 0], w[b, i, 1]
        # as steppers.common.move will move it, so that the end's forces are those at the new positions, to the bit
        pos2[i, 0], pos2[i, 1] = pos[i, 0] + dr[i, 0], pos[i, 1] + dr[i, 1]
    ch.copy_rows2(s.k0, fsub)
    return True, max(kth, out), big, nk, inA, ya


@jit_glue
def local_after_try(s, pos, pi, pj, prm, h, w, b, g0, forces, pos2, tabs, f2, e, worst, err, big, m):
    """:func:`.chebyshev.after_try` of :class:`LocalRKC`: refine a try that misses ``tol`` (module docstring).
    Returns the try's ``(E, worst overlap, error, largest move, force passes)`` at its end."""
    q = s.inner
    q[0, 0] = 0.0
    if not err > prm.tol:
        return e, worst, err, big, m
    ok, ectl, moved, nk, inA, ya = refine(s, pos, pi, pj, prm, h, w, b, g0, forces, pos2)
    if not ok:
        return e, worst, max(err, ectl), big, m
    e, worst, forces = force_pass(tabs, pos2, pi, pj, prm, f2)
    s1, p1 = wall_observables(forces, prm.nb, prm.nw)
    interpolate_samples(q, nk, e, s1, p1, rest_rate(forces, s.k0, forces, pos2, prm), h)
    fkeep = np.empty((pos.shape[0], 2))
    ch.copy_rows2(fkeep, forces)
    n_exact = _exact_samples(s, pos, pi, pj, prm, h, g0, fkeep, pos2, tabs, f2, inA, ya, nk, e)
    ch.copy_rows2(forces, fkeep)
    return e, worst, ectl, max(big, moved), m + 1 + n_exact


@jit_glue
def _exact_samples(s, pos, pi, pj, prm, h, g0, fend, pos2, tabs, f2, inA, ya, nk, e1):
    """Replace the interpolated samples of ``s.inner`` by the exact energies of the whole foam where the record
    needs them (module docstring), keeping only those; returns the force passes it took."""
    q = s.inner
    orig = q[:nk + 2, :].copy()
    mark, done, ex = np.zeros(nk + 2, np.bool_), np.zeros(nk + 2, np.bool_), np.zeros((nk + 2, 3))
    px = np.empty((pos.shape[0], 2))
    dmax, passes = 0.0, 0
    ns = nk - 1  # the last sample is the step's end, which the loop records
    for rnd in range(2):
        mark_samples(orig, ns, e1, 10.0 * dmax if rnd == 1 else 0.0, mark)
        for k in range(1, ns + 1):
            if mark[k] and not done[k]:
                state_at(px, pos, pos2, g0, fend, prm, inA, ya[k], orig[k, 0] / h, h)
                ek, _, fk = force_pass(tabs, px, pi, pj, prm, f2)
                ex[k, 0] = ek
                ex[k, 1], ex[k, 2] = wall_observables(fk, prm.nb, prm.nw)
                done[k] = True
                dmax = max(dmax, abs(ek - orig[k, 1]))
                passes += 1
    keep = 0
    for k in range(1, ns + 1):
        if done[k]:
            keep += 1
            q[keep, 0], q[keep, 1], q[keep, 2], q[keep, 3] = orig[k, 0], ex[k, 0], ex[k, 1], ex[k, 2]
    q[0, 0] = keep
    return passes


local_attempt = jit(rebind(ch.rkc_attempt.py_func, "local_attempt", after_try=local_after_try))
_advance = jit_glue(rebind(ch.rkc_advance.py_func, "local_rkc_advance",
                           _control=control_with(local_attempt, "LocalRKC", keeps_margin=True, warm_start=False)))


@jit_glue
def local_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped):
    """:func:`.chebyshev.rkc_advance` with its steps no longer than :data:`H_MAX`."""
    if h > H_MAX:
        h = H_MAX
        clipped = False
    status, h, due, swapped = base_advance(s, pos, posb, ref, pi, pj, prm, st, h, clipped)
    st[0].h = min(st[0].h, H_MAX)
    return status, h, due, swapped

base_advance = _advance

IMPL = {"LocalRKC": (local_refresh, local_evaluate, local_advance, local_inner)}


def ahead(a):
    """:func:`.chebyshev.ahead` with this stepper's try."""
    s, prm = a.scheme, a.prm
    return [(local_attempt, (s, a.pos, a.pi, a.pj, prm, 0.1)), (ch.copy_rows2, (s.f, s.f2)),
            (wall_observables, (s.f, prm.nb, prm.nw))] + control_kernels(s, a.pos, prm), []


AHEAD = {"LocalRKC": ahead}

#: the list build of this stepper's loop (2-D only)
BUILD_PAIRS = build_pairs_2d
