"""What every scalar stepper shares: the wall observables and the move of a step."""
from __future__ import annotations

import numpy as np

from ..config import jit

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


@jit
def move(pos, dr, drprev, prm, h):
    """``pos += dr`` for the bulk (kept in ``drprev``), the walls at ``-+ rate H / 2``; BLOWUP if ``dr`` is not finite.

    One pass over ``dr`` tests it (the sum of ``|dr|`` is NaN or inf iff some entry is), then the update.
    """
    n, d = pos.shape
    nb, nw = prm.nb, prm.nw
    tot = 0.0
    for i in range(nb):
        for a in range(d):
            tot += abs(dr[i, a])
    if not np.isfinite(tot):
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
