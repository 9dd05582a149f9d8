"""Neighbour search in O(N): a cell list feeding a Verlet list with a skin.

A pair (i, j) enters the list when ``|r_ij| < R_i + R_j + skin`` (a cutoff per
pair, so a list built for w = 0.75 does not carry 3.5 + skin for every pair of
small bubbles).  The list stays valid while no bubble has moved more than
``skin / 2`` since it was built: two bubbles can then have closed their gap by
at most ``skin``.  Under imposed shear the time loop measures displacements in
the affine (co-moving) frame, ``u_i = dr_i - dgamma (y_i - H/2) x_hat``, and
rebuilds when ``2 max|u_i| + |dgamma| (2 R_max + skin) > skin``: the first
term bounds how much two bubbles closed their gap by their own motion, the
second how much the strain increment ``dgamma`` did for a pair whose heights
differ by less than the largest cutoff.  At zero rate this is exactly the
half-skin rule, and it spares the rebuilds that pure advection would cause
(walls of a 100 x 100 system at rate 1e-3 move a skin in a few steps).  Cells have edge ``>= 2 R_max + skin``, so all partners of a
bubble lie in its own or an adjacent cell; with fewer than three cells along a
periodic axis the adjacent cells are deduplicated, so small boxes stay exact.

Periodic axes are all but axis 1 (y, between the walls).  Minimum-image
separations assume ``|dx| < 1.5 L``: positions are wrapped into ``[0, L)`` at
every rebuild and move less than ``skin / 2`` between rebuilds.
"""
from __future__ import annotations

import collections
import importlib

import numpy as np
from numba.extending import overload

from .config import NJIT_INNER, jit, jit_glue, jit_inner

#: the scalar candidate test of the 2-D list build (:func:`_run`); ``simcore.accel.cells8.LaneCandidates``
#: is its vector twin, same pairs in the same order
Candidates = collections.namedtuple("Candidates", ["width"])


@jit
def min_image(dx, L):
    """Nearest periodic image of a separation ``dx`` with ``|dx| < 1.5 L``."""
    if dx > 0.5 * L:
        return dx - L
    if dx < -0.5 * L:
        return dx + L
    return dx


@jit
def _axis_offsets(nc, periodic, out):
    """Distinct neighbour-cell offsets along one axis, into ``out``; returns how many."""
    if periodic and nc == 1:
        out[0] = 0
        return 1
    if periodic and nc == 2:
        out[0] = 0
        out[1] = 1
        return 2
    out[0] = -1
    out[1] = 0
    out[2] = 1
    return 3


@jit
def build_pairs(pos, radius, L, skin, exclude_group):
    """Verlet list of all pairs within ``R_i + R_j + skin`` (:func:`build_pairs_with` the scalar candidate test)."""
    return build_pairs_with(Candidates(1), pos, radius, L, skin, exclude_group)


@jit
def build_pairs_2d(pos, radius, L, skin, exclude_group):
    """:func:`build_pairs` for 2-D positions: the same list, by a kernel that holds no 3-D code (the time loops
    of the 2-D steppers and the 2-D equilibration compile only this one)."""
    return pairs_2d_with(Candidates(1), pos, radius, L, skin, exclude_group)


def pairs_builder(d):
    """The compiled list build for ``d``-dimensional positions: :func:`build_pairs_2d` in 2-D, else
    :func:`build_pairs` (for Python callers; the two give the same list)."""
    return build_pairs_2d if d == 2 else build_pairs


@jit_glue
def largest(a):
    """The largest entry of the 1-D array ``a`` (a loop: ``a.max()`` compiles NumPy's generic reduction)."""
    m = a[0]
    for i in range(1, a.size):
        m = max(m, a[i])
    return m


@jit_glue
def list_cut(radius, skin):
    """``2 R_max + skin``: the farthest a listed pair may be apart at the build (the cells' edge, and the
    ``ycut`` of the co-moving rebuild rule)."""
    return 2.0 * largest(radius) + skin


@jit_glue
def _cell_grid(pos, radius, L, skin):
    """The cell grid of a list build: cells per periodic axis and along y, their widths, the lowest y."""
    n = pos.shape[0]
    cell = list_cut(radius, skin)
    ymin, ymax = pos[0, 1], pos[0, 1]
    for i in range(n):
        ymin = min(ymin, pos[i, 1])
        ymax = max(ymax, pos[i, 1])
    nc0 = max(1, int(L / cell))
    nc1 = max(1, int((ymax - ymin) / cell))
    w0 = L / nc0
    w1 = (ymax - ymin) / nc1 if ymax > ymin else 1.0
    return nc0, nc1, w0, w1, ymin, cell


@jit_inner
def pairs_2d_with(lanes, pos, radius, L, skin, exclude_group):
    """:func:`build_pairs_with` for 2-D positions (its 2-D branch, compiled without the 3-D one)."""
    nc0, nc1, w0, w1, ymin, cell = _cell_grid(pos, radius, L, skin)
    return _build_pairs_2d(pos, radius, L, skin, exclude_group, nc0, nc1, w0, w1, ymin, lanes)


@jit_inner
def build_pairs_with(lanes, pos, radius, L, skin, exclude_group):
    """Verlet list of all pairs within ``R_i + R_j + skin``.

    Parameters
    ----------
    pos : (n, d) float64
    radius : (n,) float64
    L : float
        Period of the periodic axes (all but axis 1).
    skin : float
    exclude_group : (n,) int8
        Pairs with ``exclude_group[i] != 0`` and ``exclude_group[j] != 0`` are
        left out: pass the roles to drop the frozen springs inside each wall
        (constant energy) and wall-wall contacts across the gap (rigid walls
        interact only through the bulk; such contacts occur only for n = 3 at
        overlaps beyond the blow-up bound); zeros keep every pair.

    lanes : Candidates or simcore.accel.cells8.LaneCandidates
        2-D only: test the candidates one by one (:func:`_run`) or eight at a
        time in vector lanes (``accel.cells8``); the list is the same, in the
        same order.

    Returns
    -------
    pi, pj : (m,) int64
        ``pi < pj``, sorted by ``pi`` (deterministic).
    """
    n, d = pos.shape
    if d == 2:
        return pairs_2d_with(lanes, pos, radius, L, skin, exclude_group)
    nc0, nc1, w0, w1, ymin, cell = _cell_grid(pos, radius, L, skin)
    nc2 = max(1, int(L / cell)) if d == 3 else 1
    w2 = L / nc2
    ncell = nc0 * nc1 * nc2
    head = -np.ones(ncell, np.int64)
    nxt = -np.ones(n, np.int64)
    c0 = np.empty(n, np.int64)
    c1 = np.empty(n, np.int64)
    c2 = np.zeros(n, np.int64)
    # insert in reverse so that each cell's chain runs in increasing index order
    for i in range(n - 1, -1, -1):
        k0 = min(max(int((pos[i, 0] % L) / w0), 0), nc0 - 1)
        k1 = min(max(int((pos[i, 1] - ymin) / w1), 0), nc1 - 1)
        k2 = min(max(int((pos[i, 2] % L) / w2), 0), nc2 - 1) if d == 3 else 0
        c0[i], c1[i], c2[i] = k0, k1, k2
        flat = (k0 * nc1 + k1) * nc2 + k2
        nxt[i] = head[flat]
        head[flat] = i
    offx = np.empty(3, np.int64)
    offy = np.empty(3, np.int64)
    offz = np.zeros(3, np.int64)
    nox = _axis_offsets(nc0, True, offx)
    noy = _axis_offsets(nc1, False, offy)
    noz = _axis_offsets(nc2, True, offz) if d == 3 else 1
    # Fill a buffer in a helper that never reassigns it: reassigning arrays
    # inside the sweep makes numba emit reference-count updates per visit.
    cap = 8 * n + 16
    while True:
        pi = np.empty(cap, np.int64)
        pj = np.empty(cap, np.int64)
        m = _sweep(pos, radius, L, skin, exclude_group, head, nxt, c0, c1, c2, nc0, nc1, nc2,
                   offx, offy, offz, nox, noy, noz, pi, pj)
        if m >= 0:
            return pi[:m].copy(), pj[:m].copy()
        cap *= 2


@jit_inner
def _build_pairs_2d(pos, radius, L, skin, exclude_group, nc0, nc1, w0, w1, ymin, lanes):
    """:func:`build_pairs` in 2-D: cells as contiguous runs, rows of cells as ranges, a branch-free test.

    Cells are numbered x fastest and filled by a counting sort, so the three
    cells ``k0 - 1, k0, k0 + 1`` of a row are one run of memory (two across
    the periodic seam) holding their members' coordinates, radii and roles.
    Each candidate is tested without a branch (the pair is written and the
    count advanced by the test's outcome): in the pointer-chasing version
    the unpredictable ``j > i`` and distance tests cost a mispredicted branch
    every other candidate.  Pairs come sorted by ``pi``; within one ``pi`` in
    the order of the cell runs.
    """
    n = pos.shape[0]
    ncell = nc0 * nc1
    cell = np.empty(n, np.int64)
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        k0 = min(max(int((pos[i, 0] % L) / w0), 0), nc0 - 1)
        k1 = min(max(int((pos[i, 1] - ymin) / w1), 0), nc1 - 1)
        c = k1 * nc0 + k0
        cell[i] = c
        start[c + 1] += 1
    cmax = 0
    for c in range(ncell):
        cmax = max(cmax, start[c + 1])
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    member = np.empty(n, np.int64)
    sx = np.empty(n)
    sy = np.empty(n)
    sr = np.empty(n)
    sg = np.empty(n, np.int64)
    for i in range(n):
        c = cell[i]
        k = fill[c]
        fill[c] += 1
        member[k] = i
        sx[k] = pos[i, 0]
        sy[k] = pos[i, 1]
        sr[k] = radius[i]
        sg[k] = exclude_group[i] != 0
    cap = 8 * n + 16
    while True:
        pi = np.empty(cap, np.int64)
        pj = np.empty(cap, np.int64)
        # every run writes up to 8 entries past its last accepted pair
        m = _sweep_2d(pos, radius, L, skin, exclude_group, cell, start, member, sx, sy, sr, sg, nc0, nc1,
                      9 * cmax + 8, pi, pj, lanes)
        if m >= 0:
            return pi[:m].copy(), pj[:m].copy()
        cap *= 2


@jit_glue
def _run(i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m):
    """Test the candidates ``lo:hi`` of one run against bubble ``i`` (branch-free); returns the new count.

    Inlined into the candidate test's caller (:func:`_runs`): a call per run costs more than its tests."""
    for k in range(lo, hi):
        j = member[k]
        u = xi - sx[k]
        u -= L * np.floor(u * invL + 0.5)
        v = yi - sy[k]
        cut = ri + sr[k]
        ok = (j > i) & ((gi & sg[k]) == 0) & (u * u + v * v < cut * cut)
        pi[m] = i
        pj[m] = j
        m += ok
    return m


def _runs(tester, i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m):
    """The candidate test ``tester`` names (numba only): :func:`_run`, or the ``run`` of its class's module."""
    raise NotImplementedError


@overload(_runs, jit_options=NJIT_INNER)
def _runs_impl(tester, i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m):
    cls = tester.instance_class
    fn = _run if cls is Candidates else importlib.import_module(cls.__module__).run

    def impl(tester, i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m):
        return fn(i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m)
    return impl


@jit_inner
def _sweep_2d(pos, radius, L, skin, exclude_group, cell, start, member, sx, sy, sr, sg, nc0, nc1, most, pi, pj,
              lanes):
    """The pair sweep of :func:`_build_pairs_2d`; -1 if the buffers are too small.

    ``most`` bounds what one bubble may write past its last accepted pair
    (9 cells of the fullest size, plus 8 for the vector runs): every
    candidate is written before its test decides.  ``lanes`` picks the
    candidate test (:func:`build_pairs_with`; same pairs, same order).
    """
    n = pos.shape[0]
    cap = pi.size
    invL = 1.0 / L
    m = 0
    for i in range(n):
        if m + most > cap:
            return -1
        gi = 1 if exclude_group[i] != 0 else 0
        ri = radius[i] + skin
        xi = pos[i, 0]
        yi = pos[i, 1]
        ci1 = cell[i] // nc0
        ci0 = cell[i] % nc0
        for dy in range(-1, 2):
            cy = ci1 + dy
            if cy < 0 or cy >= nc1:
                continue
            row = cy * nc0
            # the row's neighbour cells as one run of memory, or two across the periodic seam
            if nc0 <= 3:  # every cell of the row is a neighbour (each once)
                lo1, hi1, lo2, hi2 = start[row], start[row + nc0], 0, 0
            elif ci0 == 0:
                lo1, hi1, lo2, hi2 = start[row], start[row + 2], start[row + nc0 - 1], start[row + nc0]
            elif ci0 == nc0 - 1:
                lo1, hi1, lo2, hi2 = start[row], start[row + 1], start[row + nc0 - 2], start[row + nc0]
            else:
                lo1, hi1, lo2, hi2 = start[row + ci0 - 1], start[row + ci0 + 2], 0, 0
            m = _runs(lanes, i, xi, yi, ri, gi, lo1, hi1, member, sx, sy, sr, sg, L, invL, pi, pj, m)
            if hi2 > lo2:
                m = _runs(lanes, i, xi, yi, ri, gi, lo2, hi2, member, sx, sy, sr, sg, L, invL, pi, pj, m)
    return m


@jit
def _sweep(pos, radius, L, skin, exclude_group, head, nxt, c0, c1, c2, nc0, nc1, nc2,
           offx, offy, offz, nox, noy, noz, pi, pj):
    """Write the pairs into ``pi, pj``; return their number, or -1 if the buffers are too small."""
    n, d = pos.shape
    cap = pi.size
    invL = 1.0 / L
    m = 0
    for i in range(n):
        gi = exclude_group[i]
        ri = radius[i] + skin
        for a0 in range(nox):
            cx = (c0[i] + offx[a0]) % nc0
            for a1 in range(noy):
                cy = c1[i] + offy[a1]
                if cy < 0 or cy >= nc1:
                    continue
                for a2 in range(noz):
                    cz = (c2[i] + offz[a2]) % nc2
                    j = head[(cx * nc1 + cy) * nc2 + cz]
                    while j >= 0:
                        if j > i and not (gi != 0 and exclude_group[j] != 0):
                            r2 = 0.0
                            for a in range(d):
                                u = pos[i, a] - pos[j, a]
                                if a != 1:
                                    u -= L * np.floor(u * invL + 0.5)
                                r2 += u * u
                            cut = ri + radius[j]
                            if r2 < cut * cut:
                                if m == cap:
                                    return -1
                                pi[m] = i
                                pj[m] = j
                                m += 1
                        j = nxt[j]
    return m


@jit_glue
def comoving_u2(pos, ref, i, dgamma, H):
    """Squared displacement of bubble ``i`` since the build, in the affine (co-moving) frame.

    ``u_i = r_i - r_i^ref - dgamma (y_i^ref - H/2) x_hat``: under imposed shear
    the affine part moves neighbours together and does not close gaps except
    through the strain itself, which the rebuild rule counts separately.  One
    function for every caller, so that their verdicts agree to the bit.
    """
    s = 0.0
    for a in range(pos.shape[1]):
        u = pos[i, a] - ref[i, a]
        if a == 0:
            u -= dgamma * (ref[i, 1] - 0.5 * H)
        s += u * u
    return s


@jit
def comoving_displacement2(pos, ref, dgamma, H):
    """Largest :func:`comoving_u2` over the bubbles."""
    best = 0.0
    for i in range(pos.shape[0]):
        best = max(best, comoving_u2(pos, ref, i, dgamma, H))
    return best


@jit
def rebuild_threshold(dgamma, skin, ycut):
    """``(skin - |dgamma| ycut) / 2``: how far the farthest-moved bubble may have gone (co-moving) on a valid
    list (:func:`rebuild_threshold2`)."""
    return 0.5 * (skin - abs(dgamma) * ycut)


@jit
def rebuild_threshold2(dgamma, skin, ycut):
    """Squared co-moving displacement beyond which the list must be rebuilt (negative: rebuild now).

    The rule ``2 max|u_i| + |dgamma| ycut > skin`` of the module docstring in
    the form ``max |u_i|^2 > thr^2`` with ``thr = (skin - |dgamma| ycut) / 2``, so
    that an update loop can test each bubble as it moves it (no square root, no
    running maximum).
    """
    thr = rebuild_threshold(dgamma, skin, ycut)
    return thr * thr if thr > 0.0 else -1.0


@jit
def list_margin(pos, ref, dgamma, H, skin, ycut):
    """How much farther every bubble may move (co-moving, length units) before the list must be rebuilt:
    ``thr - max |u_i|`` (:func:`rebuild_threshold`; negative: rebuild now)."""
    return rebuild_threshold(dgamma, skin, ycut) - np.sqrt(comoving_displacement2(pos, ref, dgamma, H))


@jit
def rebuild_due(pos, ref, dgamma, H, skin, ycut):
    """True when some bubble's co-moving displacement since the build exceeds :func:`rebuild_threshold2`."""
    thr2 = rebuild_threshold2(dgamma, skin, ycut)
    if thr2 < 0.0:
        return True
    n = pos.shape[0]
    for i0 in range(0, n, 16):  # a test per block of bubbles, not a branch per bubble
        far = False
        for i in range(i0, min(i0 + 16, n)):
            far |= comoving_u2(pos, ref, i, dgamma, H) > thr2
        if far:
            return True
    return False


@jit
def max_displacement2(pos, ref):
    """Largest squared displacement since the list was built (the zero-shear case of the next)."""
    return comoving_displacement2(pos, ref, 0.0, 0.0)


@jit
def copy_into(dst, src):
    """``dst[:, :] = src`` for (n, d) arrays of one shape, as a loop: numba's slice assignment between arrays
    compiles its shape-mismatch error message, a formatting library that costs seconds on a first run."""
    n, d = src.shape
    for i in range(n):
        for a in range(d):
            dst[i, a] = src[i, a]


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
    n, d = pos.shape
    pos = pos.copy()
    wrap(pos, np.zeros((n, d), np.int64), L)  # so that min_image's |dx| < 1.5 L holds for any input
    ci, cj = build_pairs(pos, radius, L, 0.0, np.zeros(n, np.int8))
    keep = np.zeros(ci.size, np.bool_)
    xi = np.zeros(ci.size)
    for k in range(ci.size):
        i, j = ci[k], cj[k]
        r2 = 0.0
        for a in range(d):
            dx = pos[i, a] - pos[j, a]
            if a != 1:
                dx = min_image(dx, L)
            r2 += dx * dx
        s = radius[i] + radius[j]
        if r2 < s * s:
            keep[k] = True
            xi[k] = s - np.sqrt(r2)
    return ci[keep], cj[keep], xi[keep]


class NeighbourList:
    """Python owner of a Verlet list: builds, checks and counts rebuilds.

    The time loop (:mod:`simcore.loop`) runs the same check inside numba;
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
