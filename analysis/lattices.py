"""Hand-made configurations: triangular and square lattices, bond dilution.

They serve the analytic tests (Z = 6 of the triangular lattice, the floppy
modes of the square lattice) and the rigidity-percolation benchmark of the
pebble game.

Index layout of :func:`lattice_packing` follows the project (``simcore.system``):
bulk first, then the bottom wall row, then the top wall row; roles 0, -1, +1;
x periodic with period ``L``, walls on the lines ``y = 0`` and ``y = H``.
"""
from __future__ import annotations

import math

import numpy as np

ROLE_BULK, ROLE_BOTTOM, ROLE_TOP = 0, -1, 1


def _check(nx: int, ny: int, periodic: bool) -> None:
    if ny < 2 or nx < 2:
        raise ValueError(f"need nx >= 2 and ny >= 2, got nx={nx}, ny={ny}")
    if periodic and nx < 3:
        raise ValueError(f"a periodic lattice needs nx >= 3 (else bonds double up), got nx={nx}")


def triangular_lattice(nx: int, ny: int, a: float = 1.0, periodic: bool = True):
    """Sites and nearest-neighbour bonds of a triangular lattice of ``nx x ny`` sites.

    Site ``(i, j)`` (column i, row j) has index ``j * nx + i`` and sits at
    ``x = (i + (j % 2) / 2) a``, ``y = j a sqrt(3) / 2``.  Rows are horizontal,
    so the lattice is the paper's initial bulk arrangement.

    Parameters
    ----------
    nx, ny : int
        Sites per row, number of rows.
    a : float
        Lattice spacing (nearest-neighbour distance).
    periodic : bool
        Periodic along x with period ``L = nx a`` (then ``nx >= 3``).

    Returns
    -------
    pos : (nx*ny, 2) float64
    pi, pj : (m,) int64
        Bonds with ``pi < pj``.
    wrap : (m,) bool
        Bonds that cross the periodic boundary (their minimum image differs
        from the plain difference of coordinates).
    L, H : float
        Period ``nx a`` and height of the top row ``(ny - 1) a sqrt(3) / 2``.
    """
    _check(nx, ny, periodic)
    h = a * math.sqrt(3.0) / 2.0
    j, i = np.divmod(np.arange(nx * ny), nx)
    pos = np.column_stack([(i + 0.5 * (j % 2)) * a, j * h]).astype(np.float64)
    bonds, wraps = [], []

    def add(i0, j0, i1, j1):
        if j1 >= ny:
            return
        crosses = i1 < 0 or i1 >= nx
        if crosses and not periodic:
            return
        bonds.append((j0 * nx + i0, j1 * nx + (i1 % nx)))
        wraps.append(crosses)

    for jj in range(ny):
        for ii in range(nx):
            add(ii, jj, ii + 1, jj)
            if jj % 2 == 0:
                add(ii, jj, ii - 1, jj + 1)
                add(ii, jj, ii, jj + 1)
            else:
                add(ii, jj, ii, jj + 1)
                add(ii, jj, ii + 1, jj + 1)
    b = np.array(bonds, np.int64).reshape(-1, 2)
    pi, pj = np.minimum(b[:, 0], b[:, 1]), np.maximum(b[:, 0], b[:, 1])
    return pos, pi, pj, np.array(wraps, bool), nx * a, (ny - 1) * h


def square_lattice(nx: int, ny: int, a: float = 1.0, periodic: bool = False):
    """Sites and nearest-neighbour bonds of a square lattice; same returns as :func:`triangular_lattice`.

    Site ``(i, j)`` has index ``j * nx + i`` at ``(i a, j a)``; ``H = (ny - 1) a``.
    """
    _check(nx, ny, periodic)
    j, i = np.divmod(np.arange(nx * ny), nx)
    pos = np.column_stack([i * a, j * a]).astype(np.float64)
    bonds, wraps = [], []
    for jj in range(ny):
        for ii in range(nx):
            if ii + 1 < nx or periodic:
                bonds.append((jj * nx + ii, jj * nx + (ii + 1) % nx))
                wraps.append(ii + 1 >= nx)
            if jj + 1 < ny:
                bonds.append((jj * nx + ii, (jj + 1) * nx + ii))
                wraps.append(False)
    b = np.array(bonds, np.int64).reshape(-1, 2)
    pi, pj = np.minimum(b[:, 0], b[:, 1]), np.maximum(b[:, 0], b[:, 1])
    return pos, pi, pj, np.array(wraps, bool), nx * a, (ny - 1) * a


def lattice_packing(nx: int, ny: int, kind: str = "triangular", a: float = 1.0,
                    overlap: float = 0.05, jitter: float = 0.0,
                    rng: None | int | np.random.Generator = None):
    """A jammed lattice packing in the project's layout (bulk, bottom wall, top wall).

    Every nearest-neighbour pair overlaps by ``overlap * a`` (radii
    ``a (1 + overlap) / 2``); next-nearest pairs do not touch for
    ``overlap < sqrt(3) - 1`` (triangular) or ``sqrt(2) - 1`` (square).
    Row 0 becomes the bottom wall, row ``ny - 1`` the top wall.

    Parameters
    ----------
    nx, ny : int
        Bubbles per row (``nx >= 3``), rows (``ny >= 3``).
    kind : {"triangular", "square"}
    a : float
        Lattice spacing (length units; the radii follow from it and ``overlap``).
    overlap : float
        Relative overlap of nearest neighbours.
    jitter : float
        Standard deviation of a random displacement of bulk bubbles, in units of ``a``
        (keep it well below ``overlap / 2`` to keep the contact network).
    rng : None, int or numpy.random.Generator

    Returns
    -------
    pos : (n, 2) float64
        Centres, x wrapped into ``[0, L)``.
    radius : (n,) float64
    role : (n,) int8
    L, H : float
    """
    if ny < 3:
        raise ValueError(f"need ny >= 3 (two wall rows and one bulk row), got {ny}")
    maker = {"triangular": triangular_lattice, "square": square_lattice}.get(kind)
    if maker is None:
        raise ValueError(f"kind must be 'triangular' or 'square', got {kind!r}")
    pos, _, _, _, L, H = maker(nx, ny, a=a, periodic=True)
    row = np.arange(nx * ny) // nx
    order = np.concatenate([np.flatnonzero((row > 0) & (row < ny - 1)),
                            np.flatnonzero(row == 0), np.flatnonzero(row == ny - 1)])
    pos = pos[order].copy()
    role = np.where(row[order] == 0, ROLE_BOTTOM, np.where(row[order] == ny - 1, ROLE_TOP, ROLE_BULK)).astype(np.int8)
    if jitter:
        gen = np.random.default_rng(rng)
        bulk = role == ROLE_BULK
        pos[bulk] += jitter * a * gen.standard_normal((int(bulk.sum()), 2))
    pos[:, 0] %= L
    radius = np.full(pos.shape[0], 0.5 * a * (1.0 + overlap))
    return pos, radius, role, L, H


def dilute_bonds(m: int, p: float, rng: None | int | np.random.Generator = None) -> np.ndarray:
    """Boolean mask keeping each of ``m`` bonds independently with probability ``p``."""
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must lie in [0, 1], got {p}")
    return np.random.default_rng(rng).random(m) < p
