"""Neighbour search in O(N): a cell list feeding a Verlet list with a skin.

A pair (i, j) enters the list when ``|r_ij| < R_i + R_j + skin`` (a cutoff per
pair, so a list built for w = 0.75 does not carry 3.5 + skin for every pair of
small bubbles).  The list stays valid while no bubble has moved more than
``skin / 2`` since it was built: two bubbles can then have closed their gap by
at most ``skin``.  Cells have edge ``>= 2 R_max + skin``, so all partners of a
bubble lie in its own or an adjacent cell; with fewer than three cells along a
periodic axis the adjacent cells are deduplicated, so small boxes stay exact.

Periodic axes are all but axis 1 (y, between the walls).  Minimum-image
separations assume ``|dx| < 1.5 L``: positions are wrapped into ``[0, L)`` at
every rebuild and move less than ``skin / 2`` between rebuilds.
"""
from __future__ import annotations

import numpy as np

from .config import jit


@jit
def min_image(dx, L):
    """Nearest periodic image of a separation ``dx`` with ``|dx| < 1.5 L``."""
    if dx > 0.5 * L:
        return dx - L
    if dx < -0.5 * L:
        return dx + L
    return dx


@jit
def _axis_offsets(nc, periodic):
    """Distinct neighbour-cell offsets along one axis."""
    if periodic:
        if nc == 1:
            return np.array([0])
        if nc == 2:
            return np.array([0, 1])
    return np.array([-1, 0, 1])


@jit
def build_pairs(pos, radius, L, skin, exclude_group):
    """Verlet list of all pairs within ``R_i + R_j + skin``.

    Parameters
    ----------
    pos : (n, d) float64
    radius : (n,) float64
    L : float
        Period of the periodic axes (all but axis 1).
    skin : float
    exclude_group : (n,) int8
        Pairs with ``exclude_group[i] == exclude_group[j] != 0`` are left out
        (pass the roles to drop the frozen springs inside each wall, whose
        energy is constant; zeros keep every pair).

    Returns
    -------
    pi, pj : (m,) int64
        ``pi < pj``, in the order the cells are swept (deterministic).
    """
    n, d = pos.shape
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, radius[i])
    cell = 2.0 * rmax + skin
    ymin, ymax = pos[0, 1], pos[0, 1]
    for i in range(n):
        ymin = min(ymin, pos[i, 1])
        ymax = max(ymax, pos[i, 1])
    nc = np.ones(3, np.int64)
    width = np.ones(3)
    for a in range(d):
        span = (ymax - ymin) if a == 1 else L
        nc[a] = max(1, int(span / cell))
        width[a] = span / nc[a] if span > 0 else 1.0
    ncell = nc[0] * nc[1] * nc[2]
    head = -np.ones(ncell, np.int64)
    nxt = -np.ones(n, np.int64)
    cidx = np.empty((n, 3), np.int64)
    for i in range(n):
        c = np.zeros(3, np.int64)
        for a in range(d):
            if a == 1:
                u = (pos[i, 1] - ymin) / width[1]
            else:
                u = (pos[i, a] % L) / width[a]
            k = int(u)
            c[a] = min(max(k, 0), nc[a] - 1)
        cidx[i, 0], cidx[i, 1], cidx[i, 2] = c[0], c[1], c[2]
        flat = (c[0] * nc[1] + c[1]) * nc[2] + c[2]
        nxt[i] = head[flat]
        head[flat] = i
    offx = _axis_offsets(nc[0], True)
    offy = _axis_offsets(nc[1], False)
    offz = _axis_offsets(nc[2], True) if d == 3 else np.array([0])
    cap = 8 * n + 16
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    m = 0
    for i in range(n):
        for ox in offx:
            cx = (cidx[i, 0] + ox) % nc[0]
            for oy in offy:
                cy = cidx[i, 1] + oy
                if cy < 0 or cy >= nc[1]:
                    continue
                for oz in offz:
                    cz = (cidx[i, 2] + oz) % nc[2]
                    j = head[(cx * nc[1] + cy) * nc[2] + cz]
                    while j >= 0:
                        if j > i and not (exclude_group[i] != 0 and exclude_group[i] == exclude_group[j]):
                            r2 = 0.0
                            for a in range(d):
                                dx = pos[i, a] - pos[j, a]
                                if a != 1:
                                    dx -= L * np.rint(dx / L)
                                r2 += dx * dx
                            cut = radius[i] + radius[j] + skin
                            if r2 < cut * cut:
                                if m == cap:
                                    cap *= 2
                                    pi2 = np.empty(cap, np.int64)
                                    pj2 = np.empty(cap, np.int64)
                                    pi2[:m] = pi[:m]
                                    pj2[:m] = pj[:m]
                                    pi, pj = pi2, pj2
                                pi[m] = i
                                pj[m] = j
                                m += 1
                        j = nxt[j]
    return pi[:m].copy(), pj[:m].copy()


@jit
def max_displacement2(pos, ref):
    """Largest squared displacement since the list was built."""
    n, d = pos.shape
    best = 0.0
    for i in range(n):
        s = 0.0
        for a in range(d):
            u = pos[i, a] - ref[i, a]
            s += u * u
        best = max(best, s)
    return best


@jit
def wrap(pos, image, L):
    """Wrap periodic coordinates into [0, L), counting the periods in ``image``."""
    n, d = pos.shape
    for i in range(n):
        for a in range(d):
            if a == 1:
                continue
            k = np.floor(pos[i, a] / L)
            if k != 0.0:
                pos[i, a] -= k * L
                image[i, a] += int(k)


@jit
def contact_pairs(pos, radius, L):
    """All overlapping pairs ``|r_ij| < R_i + R_j`` with their overlaps.

    Returns
    -------
    pi, pj : (m,) int64, ``pi < pj``
    overlap : (m,) float64, ``xi = R_i + R_j - |r_ij| > 0``
    """
    n = pos.shape[0]
    ci, cj = build_pairs(pos, radius, L, 0.0, np.zeros(n, np.int8))
    d = pos.shape[1]
    keep = np.zeros(ci.size, np.bool_)
    xi = np.zeros(ci.size)
    for k in range(ci.size):
        i, j = ci[k], cj[k]
        r2 = 0.0
        for a in range(d):
            dx = pos[i, a] - pos[j, a]
            if a != 1:
                dx -= L * np.rint(dx / L)
            r2 += dx * dx
        s = radius[i] + radius[j]
        if r2 < s * s:
            keep[k] = True
            xi[k] = s - np.sqrt(r2)
    return ci[keep], cj[keep], xi[keep]


class NeighbourList:
    """Python owner of a Verlet list: builds, checks and counts rebuilds.

    The time loops in :mod:`simcore.integrate` run the same check inside numba;
    this class serves the minimiser set-up, analysis and tests.
    """

    def __init__(self, radius: np.ndarray, L: float, skin: float = 0.3, exclude: np.ndarray | None = None):
        self.radius = radius
        self.L = float(L)
        self.skin = float(skin)
        self.exclude = np.zeros(radius.size, np.int8) if exclude is None else exclude.astype(np.int8)
        self.rebuilds = 0
        self.ref = None
        self.pi = self.pj = None

    def update(self, pos: np.ndarray) -> bool:
        """Rebuild when some bubble moved more than skin/2; return whether it did."""
        if self.ref is not None and max_displacement2(pos, self.ref) <= (0.5 * self.skin) ** 2:
            return False
        self.pi, self.pj = build_pairs(pos, self.radius, self.L, self.skin, self.exclude)
        self.ref = pos.copy()
        self.rebuilds += 1
        return True
