"""What every scalar stepper shares: the wall observables and the move of a step."""
from __future__ import annotations

import numpy as np

from ..config import jit, jit_glue

# status codes (the same as simcore.loop's)
RUNNING, BLOWUP, SOLVER_FAILED = 0, 3, 4


@jit
def wall_observables(f, nb, nw):
    """Shear stress and pressure per wall bubble from the forces on the walls."""
    n = f.shape[0]
    sig = 0.0
    P = 0.0
    for i in range(nb, nb + nw):
        sig += f[i, 0]
        P -= f[i, 1]
    for i in range(nb + nw, n):
        sig -= f[i, 0]
        P += f[i, 1]
    if nw == 0:
        return 0.0, 0.0
    return sig / (2 * nw), P / (2 * nw)


@jit
def inverse_contact_distance(radius, pi, pj):
    """``1 / (R_i + R_j)`` for every listed pair (computed once per rebuild)."""
    out = np.empty(pi.size)
    for k in range(pi.size):
        out[k] = 1.0 / (radius[pi[k]] + radius[pj[k]])
    return out


@jit_glue
def all_finite(a, nb):
    """Whether the first ``nb`` rows of ``a`` are finite: a sum of ``|a|`` is NaN or inf iff some entry is,
    taken as four partial sums so that the test is not one chain of dependent additions."""
    d = a.shape[1]
    t0, t1, t2, t3 = 0.0, 0.0, 0.0, 0.0
    i = 0
    while i + 4 <= nb:
        for k in range(d):
            t0 += abs(a[i, k])
            t1 += abs(a[i + 1, k])
            t2 += abs(a[i + 2, k])
            t3 += abs(a[i + 3, k])
        i += 4
    for j in range(i, nb):
        for k in range(d):
            t0 += abs(a[j, k])
    return np.isfinite(t0 + t1 + t2 + t3)


@jit
def move(pos, dr, drprev, prm, h):
    """``pos += dr`` for the bulk (kept in ``drprev``), the walls at ``-+ rate H / 2``; BLOWUP if ``dr`` is not finite.

    One pass over ``dr`` tests it (:func:`all_finite`), then the update.
    """
    n, d = pos.shape
    nb, nw = prm.nb, prm.nw
    if not all_finite(dr, nb):
        return BLOWUP
    for i in range(nb):
        for a in range(d):
            pos[i, a] += dr[i, a]
            drprev[i, a] = dr[i, a]
    dw = 0.5 * prm.rate * prm.H * h
    for i in range(nb, nb + nw):
        pos[i, 0] -= dw
    for i in range(nb + nw, n):
        pos[i, 0] += dw
    return RUNNING
