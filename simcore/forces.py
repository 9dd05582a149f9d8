"""Pair kernels of the bubble model (paper Eq. 1, docs/model.md "Interactions").

For a pair with centre separation ``r_ij`` (minimum image along the periodic
axes, every axis but 1), ``S = R_i + R_j`` and overlap ``xi = S - |r_ij| > 0``:

* energy   ``E_ij = S / alpha * (xi / S)**alpha``  (alpha = 2: ``k xi**2 / 2``, ``k = 1/S``);
* force on i ``F_ij = (xi / S)**(alpha - 1) r_ij / |r_ij|``  (alpha = 2: ``(1/r - 1/S) r_ij``, Eq. 1);
* stiffness block ``K_ij = dF_ij / dr_i`` (d x d): with ``u = r_ij / r`` and
  ``p = (xi/S)**(alpha-1)``, ``K = (p / r)(I - u u^T) - (alpha - 1)/S (xi/S)**(alpha-2) u u^T``
  (alpha = 2: ``(1/r - 1/S) I - r_ij r_ij^T / r**3``).

Eq. 1 is written in two forms: :func:`pair_scalars` (``r``, ``xi``, ``(xi/S)**(alpha-1)``;
the sparse steppers, minimisers and analysis) and :func:`reciprocal_terms` (``1/r`` from one
square root and one division, ``1/S`` kept per pair; the 2-D mean-field scalar pass, whose
vector twin is ``simcore.accel.pairpass``).  They differ only in the order of operations
(equal to round-off, tested); both stay because each is what the recorded runs of its steppers
were made with, to the bit.

Units: F0 = 1, <R> = 1 (docs/model.md).  Every kernel takes the Verlet list
``(pi, pj)`` and ignores listed pairs that do not overlap (strictly repulsive).
Forces are accumulated in list order, so results are bit-reproducible.
"""
from __future__ import annotations

import numpy as np

from .cells import min_image
from .config import jit

#: blow-up bound: an overlap beyond this fraction of R_i + R_j is not a foam any more
MAX_RELATIVE_OVERLAP = 0.5


@jit
def separation(pos, i, j, L, dx):
    """Fill ``dx`` with the minimum-image ``r_i - r_j``; return ``|r_ij|**2``."""
    d = pos.shape[1]
    r2 = 0.0
    for a in range(d):
        u = pos[i, a] - pos[j, a]
        if a != 1:
            u = min_image(u, L)
        dx[a] = u
        r2 += u * u
    return r2


@jit
def pair_scalars(r2, S, alpha):
    """``(r, xi, p, e)`` for one overlapping pair: distance, overlap, force magnitude, energy."""
    r = np.sqrt(r2)
    xi = S - r
    if alpha == 2.0:
        return r, xi, xi / S, 0.5 * xi * xi / S
    q = xi / S
    p = q ** (alpha - 1.0)
    return r, xi, p, S * p * q / alpha


@jit
def reciprocal_terms(r2, S, iS, alpha):
    """``(1/r, q, g, e)`` for one overlapping pair from ``r^2`` and ``1/S``: Eq. 1 in the form of the 2-D
    mean-field pass, one square root and one division per contact (``q = xi / S``, force ``g r_ij``).

    The same physics as :func:`pair_scalars` in another order of operations; each scalar stepper keeps the
    form its recorded runs were made with (the two agree to round-off, ``tests/test_kernels.py``).
    """
    ir = 1.0 / np.sqrt(r2)
    xi = S - r2 * ir
    q = xi * iS
    if alpha == 2.0:
        return ir, q, ir - iS, 0.5 * xi * q
    p = q ** (alpha - 1.0)
    return ir, q, p * ir, S * p * q / alpha


@jit
def reciprocal_block_2d(dx, dy, ir, iS, q, g, alpha):
    """``(kxx, kxy, kyy)`` of the 2-D stiffness block :func:`stiffness_block` from :func:`reciprocal_terms`."""
    if alpha == 2.0:
        c = ir * ir * ir
    else:
        c = (g + (alpha - 1.0) * iS * q ** (alpha - 2.0)) * ir * ir
    return g - c * dx * dx, -c * dx * dy, g - c * dy * dy


@jit
def energy(pos, radius, pi, pj, L, alpha):
    """Elastic energy of the listed pairs, ``sum E_ij``."""
    d = pos.shape[1]
    dx = np.empty(d)
    e = 0.0
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        S = radius[i] + radius[j]
        r2 = separation(pos, i, j, L, dx)
        if r2 < S * S:
            e += pair_scalars(r2, S, alpha)[3]
    return e


@jit
def forces(pos, radius, pi, pj, L, alpha, f):
    """Spring forces ``f_i = sum_j F_ij`` (overwrites ``f``); returns the energy."""
    d = pos.shape[1]
    f[:] = 0.0
    dx = np.empty(d)
    e = 0.0
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        S = radius[i] + radius[j]
        r2 = separation(pos, i, j, L, dx)
        if r2 < S * S:
            r, xi, p, eij = pair_scalars(r2, S, alpha)
            e += eij
            g = p / r
            for a in range(d):
                fa = g * dx[a]
                f[i, a] += fa
                f[j, a] -= fa
    return e


@jit
def stiffness_block(dx, r, S, xi, p, alpha, K):
    """Fill ``K = dF_ij/dr_i`` (d x d) for one overlapping pair."""
    d = dx.size
    if alpha == 2.0:
        g = 1.0 / r - 1.0 / S
        c = 1.0 / (r * r * r)
        for a in range(d):
            for b in range(d):
                K[a, b] = -c * dx[a] * dx[b]
            K[a, a] += g
        return
    q = xi / S
    t = p / r
    s = (alpha - 1.0) / S * q ** (alpha - 2.0)
    for a in range(d):
        for b in range(d):
            uu = dx[a] * dx[b] / (r * r)
            K[a, b] = -t * uu - s * uu
        K[a, a] += t


@jit
def forces_and_stiffness(pos, radius, pi, pj, L, alpha, f, kblocks, contact):
    """Forces (into ``f``), the stiffness block of every listed pair and contact flags.

    Parameters
    ----------
    kblocks : (m, d, d) float64, out
        ``K_ij`` for overlapping pairs, zero otherwise.  The Jacobian of the
        forces is ``dF_i/dr_i = sum_j K_ij`` and ``dF_i/dr_j = -K_ij``.
    contact : (m,) bool, out

    Returns
    -------
    e : float
        Energy of the listed pairs.
    max_strain : float
        Largest relative overlap ``xi / S`` (the blow-up detector reads it).
    """
    d = pos.shape[1]
    f[:] = 0.0
    dx = np.empty(d)
    e = 0.0
    worst = 0.0
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        S = radius[i] + radius[j]
        r2 = separation(pos, i, j, L, dx)
        if r2 < S * S:
            contact[k] = True
            r, xi, p, eij = pair_scalars(r2, S, alpha)
            e += eij
            worst = max(worst, xi / S)
            g = p / r
            for a in range(d):
                fa = g * dx[a]
                f[i, a] += fa
                f[j, a] -= fa
            stiffness_block(dx, r, S, xi, p, alpha, kblocks[k])
        else:
            contact[k] = False
            kblocks[k, :, :] = 0.0
    return e, worst


@jit
def diagonal_blocks(pi, pj, kblocks, contact, n, blocks):
    """Per-bubble blocks ``dF_i/dr_i = sum_j K_ij`` (overwrites ``blocks``, shape (n, d, d))."""
    blocks[:] = 0.0
    for k in range(pi.size):
        if contact[k]:
            blocks[pi[k]] += kblocks[k]
            blocks[pj[k]] += kblocks[k]


def wall_stress(f, role):
    """Shear stress and pressure on the walls, per wall bubble (docs/model.md "Observables").

    ``f`` holds the forces that the bulk exerts on the wall bubbles (computed
    from a list that excludes wall-wall pairs, e.g. ``build_pairs(..., role)``;
    the frozen springs inside a wall cancel within it anyway), ``role`` marks
    the walls (-1 bottom, +1 top), in any index order.
    ``sigma = (F_bottom,x - F_top,x) / (2 n_wall)`` is positive when the top wall
    has been moved in +x; ``P = (F_top,y - F_bottom,y) / (2 n_wall)``.

    Returns
    -------
    sigma, P, f_bottom, f_top : float, float, (d,), (d,)
    """
    fb = f[role == -1].sum(axis=0)
    ft = f[role == 1].sum(axis=0)
    n_wall = max(int(np.sum(role == 1)), 1)
    return (fb[0] - ft[0]) / (2 * n_wall), (ft[1] - fb[1]) / (2 * n_wall), fb, ft


def jacobian_sparse(pos, radius, pi, pj, L, alpha, rate=0.0, dofs=None):
    """The full Jacobian of the mean-field velocities as a scipy CSR matrix.

    ``J = d v / d r`` with ``v_i = F_i + rate (y_i - H/2) x_hat`` (paper Eq. 3,
    b = 1), over the flattened coordinates ``r[dofs].ravel()`` (default: all
    bubbles).  Includes the affine term's ``d v_x / d y = rate``.
    """
    import scipy.sparse as sp

    n, d = pos.shape
    m = pi.size
    f = np.zeros((n, d))
    kb = np.zeros((m, d, d))
    contact = np.zeros(m, np.bool_)
    forces_and_stiffness(pos, radius, pi, pj, L, alpha, f, kb, contact)
    rows, cols, vals = [], [], []
    a_idx, b_idx = np.meshgrid(np.arange(d), np.arange(d), indexing="ij")
    for k in np.flatnonzero(contact):
        i, j = pi[k], pj[k]
        for (p, q, s) in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
            rows.append(p * d + a_idx.ravel())
            cols.append(q * d + b_idx.ravel())
            vals.append(s * kb[k].ravel())
    if rate:
        rows.append(np.arange(n) * d)
        cols.append(np.arange(n) * d + 1)
        vals.append(np.full(n, float(rate)))
    J = sp.csr_matrix((np.concatenate(vals) if vals else np.zeros(0),
                       (np.concatenate(rows) if rows else np.zeros(0, int),
                        np.concatenate(cols) if cols else np.zeros(0, int))), shape=(n * d, n * d))
    if dofs is not None:
        idx = (np.asarray(dofs)[:, None] * d + np.arange(d)).ravel()
        J = J[idx][:, idx]
    return J
