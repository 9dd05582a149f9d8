"""The contact (compressed-spring) network of a configuration, and wall stresses.

Contacts come from :func:`simcore.cells.contact_pairs` (minimum image along
every axis but axis 1).  For a contact of bubbles i, j with ``S = R_i + R_j``
and overlap ``xi = S - |r_ij| > 0`` (MODEL.md "Interactions", paper Eq. 1-2):

- spring constant ``k_ij = 1 / S`` (units ``F0 / <R>``),
- force magnitude ``f_ij = (xi / S)**(alpha - 1)`` (``= k_ij xi`` for ``alpha = 2``), units ``F0``,
- force on i, ``F_ij = f_ij r_ij / |r_ij|`` with ``r_ij = r_i - r_j`` (repulsive), on j ``-F_ij``,
- pair energy ``E_ij = S / alpha (xi / S)**alpha`` (units ``F0 <R>``).
"""
from __future__ import annotations

import numpy as np

from simcore.cells import contact_pairs


def _validate(pos, radius, role=None):
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"pos must have shape (n, 2) or (n, 3), got {pos.shape}")
    if radius.shape != (pos.shape[0],):
        raise ValueError(f"radius must have shape ({pos.shape[0]},), got {radius.shape}")
    if role is not None:
        role = np.asarray(role)
        if role.shape != (pos.shape[0],):
            raise ValueError(f"role must have shape ({pos.shape[0]},), got {role.shape}")
        role = role.astype(np.int8)
    return pos, radius, role


def min_image(d: np.ndarray, L: float) -> np.ndarray:
    """Minimum image of separations ``d`` (..., dim) along every axis but axis 1 (a copy)."""
    d = np.array(d, dtype=np.float64, copy=True)
    for a in range(d.shape[-1]):
        if a != 1:
            d[..., a] -= L * np.rint(d[..., a] / L)
    return d


def contact_forces(pos: np.ndarray, radius: np.ndarray, L: float, alpha: float = 2.0) -> dict:
    """Every contact with its overlap, spring constant, force and bond vector.

    Parameters
    ----------
    pos : (n, d) float64
        Centres, in mean radii.
    radius : (n,) float64
    L : float
        Period of the periodic axes.
    alpha : float
        Exponent of the repulsion (2: harmonic).

    Returns
    -------
    dict of arrays, ``m`` contacts:
        ``pi, pj`` (m,) int64 with ``pi < pj``; ``overlap`` (m,) xi;
        ``k`` (m,) ``1/S``; ``force`` (m,) ``f_ij``; ``stiffness`` (m,)
        ``df/dxi = (alpha-1)/S (xi/S)**(alpha-2)``; ``energy`` (m,) ``E_ij``;
        ``rij`` (m, d) minimum-image ``r_i - r_j``; ``force_vector`` (m, d)
        force on ``pi`` from ``pj``; ``wrap`` (m,) bool, contact crosses the
        periodic boundary.
    """
    pos, radius, _ = _validate(pos, radius)
    pi, pj, xi = contact_pairs(pos, radius, float(L))
    raw = pos[pi] - pos[pj]
    rij = min_image(raw, L)
    wrap = np.any(np.abs(raw - rij) > 0.5 * L, axis=1) if pi.size else np.zeros(0, bool)
    S = radius[pi] + radius[pj]
    x = xi / S
    force = x ** (alpha - 1.0)
    dist = np.linalg.norm(rij, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(dist[:, None] > 0, rij / dist[:, None], 0.0)
    return dict(pi=pi, pj=pj, overlap=xi, k=1.0 / S, force=force,
                stiffness=(alpha - 1.0) / S * x ** (alpha - 2.0),
                energy=S / alpha * x**alpha, rij=rij, force_vector=force[:, None] * unit, wrap=wrap)


def wall_stress(pos: np.ndarray, radius: np.ndarray, role: np.ndarray, L: float, alpha: float = 2.0):
    """Shear stress and pressure on the walls, per wall bubble (MODEL.md "Observables").

    ``sigma = (-F_x^top + F_x^bottom) / (2 n_wall)`` and
    ``P = (F_y^top - F_y^bottom) / (2 n_wall)``, where ``F^top`` is the total
    force the bulk exerts on the top wall's bubbles (wall-wall springs are
    internal to a rigid wall and left out).  Positive sigma resists a positive
    strain (top wall moving +x); positive P pushes the walls apart.

    Returns
    -------
    sigma, P : float
        In units of ``F0``.
    """
    pos, radius, role = _validate(pos, radius, role)
    from simcore.cells import build_pairs
    from simcore.forces import forces, wall_stress as _core_wall_stress

    # the list built with the roles leaves wall-wall pairs out: only bulk-on-wall forces remain
    pi, pj = build_pairs(pos, radius, float(L), 0.0, role.astype(np.int8))
    f = np.zeros_like(pos)
    forces(pos, radius, pi, pj, float(L), float(alpha), f)
    sigma, P, _, _ = _core_wall_stress(f, role)
    return float(sigma), float(P)


class ContactNetwork:
    """Contact network of a configuration as a :class:`networkx.Graph`.

    Parameters
    ----------
    alpha : float
        Exponent of the repulsion (forces ``(xi/S)**(alpha-1)``).
    merge_walls : bool
        If True, every bubble of the bottom (top) wall becomes the single node
        ``"bottom"`` (``"top"``) and the graph is a :class:`networkx.MultiGraph`
        with one edge per contact (so degrees still count contacts); springs
        inside a wall are dropped (they are internal to a rigid body).

    Notes
    -----
    Node attributes: ``pos`` (d,) array, ``radius``, ``role``; merged wall
    nodes carry ``members`` (indices), ``role`` and ``pos`` (mean position).
    Edge attributes: ``overlap``, ``k``, ``force``, ``stiffness``, ``energy``,
    ``force_vector`` (force on the smaller original index from the other),
    ``rij`` (its minimum-image separation), ``wrap``, ``pair`` (original
    ``(i, j)``).

    Examples
    --------
    >>> net = ContactNetwork().compute(pos, radius, role, L)   # doctest: +SKIP
    >>> net.graph.degree[0], net.n_contacts                      # doctest: +SKIP
    """

    def __init__(self, alpha: float = 2.0, merge_walls: bool = False):
        if not alpha > 1:
            raise ValueError(f"alpha must be > 1, got {alpha}")
        self.alpha = float(alpha)
        self.merge_walls = bool(merge_walls)
        self._graph = None

    def compute(self, pos: np.ndarray, radius: np.ndarray, role: np.ndarray, L: float,
                H: float | None = None) -> "ContactNetwork":
        """Find the contacts and build the graph.

        Parameters
        ----------
        pos : (n, d) float64
        radius : (n,) float64
        role : (n,) int8
        L : float
            Period along the periodic axes.
        H : float, optional
            Wall separation, kept for :meth:`plot`.
        """
        import networkx as nx

        pos, radius, role = _validate(pos, radius, role)
        c = contact_forces(pos, radius, L, self.alpha)
        self.pos, self.radius, self.role, self.L, self.H = pos, radius, role, float(L), H
        self._arrays = c
        if self.merge_walls:
            g = nx.MultiGraph()
            name = {-1: "bottom", 1: "top"}
            node = [name.get(int(r), i) for i, r in enumerate(role)]
            for i in np.flatnonzero(role == 0):
                g.add_node(int(i), pos=pos[i].copy(), radius=float(radius[i]), role=0)
            for w, label in name.items():
                members = np.flatnonzero(role == w)
                if members.size:
                    g.add_node(label, pos=pos[members].mean(axis=0), role=w, members=members,
                               radius=radius[members].copy())
        else:
            g = nx.Graph()
            node = list(range(pos.shape[0]))
            for i in range(pos.shape[0]):
                g.add_node(i, pos=pos[i].copy(), radius=float(radius[i]), role=int(role[i]))
        for e in range(c["pi"].size):
            i, j = int(c["pi"][e]), int(c["pj"][e])
            a, b = node[i], node[j]
            if a == b and self.merge_walls:
                continue
            g.add_edge(a, b, overlap=float(c["overlap"][e]), k=float(c["k"][e]), force=float(c["force"][e]),
                       stiffness=float(c["stiffness"][e]), energy=float(c["energy"][e]),
                       force_vector=c["force_vector"][e].copy(), rij=c["rij"][e].copy(),
                       wrap=bool(c["wrap"][e]), pair=(i, j))
        self._graph = g
        return self

    def _need(self):
        if self._graph is None:
            raise RuntimeError("call compute(...) first")

    @property
    def graph(self):
        """The :class:`networkx.Graph` (or MultiGraph with ``merge_walls``)."""
        self._need()
        return self._graph

    @property
    def arrays(self) -> dict:
        """The contact arrays of :func:`contact_forces` (all contacts, walls unmerged)."""
        self._need()
        return self._arrays

    @property
    def n_contacts(self) -> int:
        """Number of overlapping pairs, wall-wall pairs included."""
        self._need()
        return int(self._arrays["pi"].size)

    @property
    def energy(self) -> float:
        """Total elastic energy ``sum E_ij`` over all contacts (units ``F0 <R>``; MODEL.md includes wall springs)."""
        self._need()
        return float(self._arrays["energy"].sum())

    def plot(self, ax=None, **kwargs):
        """The packing with its compressed-spring network (paper Fig. 2); see :func:`analysis.plotting.plot_packing`."""
        self._need()
        from .plotting import plot_packing

        return plot_packing(self.pos, self.radius, self.role, self.L, self.H, ax=ax, alpha=self.alpha, **kwargs)
