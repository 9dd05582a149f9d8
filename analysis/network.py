"""The contact (compressed-spring) network of a configuration, wall stresses, periodic separations.

Contacts come from :func:`simcore.cells.contact_pairs` (minimum image along
every axis but axis 1).  For a contact of bubbles i, j with ``S = R_i + R_j``
and overlap ``xi = S - |r_ij| > 0`` (docs/model.md "Interactions", paper
Eq. 1-2), every pair quantity is evaluated by the kernels of
:mod:`simcore.forces` (``separation``, ``pair_scalars``, ``stiffness_block``),
the general form of Eq. 1 that the sparse steppers use (the 2-D mean-field
steppers evaluate the same physics in the reciprocal form
``simcore.forces.reciprocal_terms``, equal to round-off):

- spring constant ``k_ij = 1 / S`` (units ``F0 / <R>``),
- force magnitude ``f_ij = (xi / S)**(alpha - 1)`` (``= k_ij xi`` for ``alpha = 2``), units ``F0``,
- force on i, ``F_ij = f_ij r_ij / |r_ij|`` with ``r_ij = r_i - r_j`` (repulsive), on j ``-F_ij``,
- pair energy ``E_ij = S / alpha (xi / S)**alpha`` (units ``F0 <R>``),
- normal stiffness ``df_ij/dxi = (alpha - 1) / S (xi / S)**(alpha - 2)``, read off
  the stiffness block ``K_ij`` as ``-u^T K_ij u`` with ``u = r_ij / |r_ij|``.

:func:`periodic_separation` is the array form of :func:`simcore.cells.min_image`.
"""
from __future__ import annotations

import numpy as np

from simcore.cells import build_pairs, contact_pairs, min_image, wrap
from simcore.config import jit
from simcore.forces import forces, pair_scalars, separation, stiffness_block
from simcore.forces import wall_stress as _core_wall_stress

from . import plotting


def _validate(pos, radius, role=None):
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"pos must have shape (n, 2) or (n, 3), got {pos.shape}")
    if radius.shape != (pos.shape[0],):
        raise ValueError(f"radius must have shape ({pos.shape[0]},), got {radius.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError(f"pos holds {int(np.count_nonzero(~np.isfinite(pos)))} values that are not finite")
    if not np.all(np.isfinite(radius) & (radius > 0)):
        raise ValueError("radius must hold finite values > 0")
    if role is not None:
        role = np.asarray(role)
        if role.shape != (pos.shape[0],):
            raise ValueError(f"role must have shape ({pos.shape[0]},), got {role.shape}")
        role = role.astype(np.int8)
    return pos, radius, role


_CONFIG_FIELDS = ("pos", "radius", "role", "L")


def configuration(config, radius=None, role=None, L=None, H=None):
    """``(pos, radius, role, L, H)`` of a configuration given as arrays or as one object.

    ``config`` is either the positions ``(n, d)`` (then ``radius``, ``role``
    and ``L`` are the other arrays) or any object with attributes ``pos``,
    ``radius``, ``role``, ``L`` and optionally ``H``: a frame of a run file
    (``avalanche.Run.frame``) or a :class:`simcore.system.System`.  An object
    given with arrays beside it is refused.
    """
    if all(hasattr(config, a) for a in _CONFIG_FIELDS):
        if any(x is not None for x in (radius, role, L)):
            raise ValueError("pass a configuration object alone, or the arrays pos, radius, role, L")
        if H is not None and getattr(config, "H", None) is not None:
            raise ValueError("pass a configuration object alone: it carries its own H")
        return config.pos, config.radius, config.role, _period(config.L), getattr(config, "H", H)
    missing = [name for name, x in (("radius", radius), ("role", role), ("L", L)) if x is None]
    if missing:
        raise TypeError(f"missing {', '.join(missing)}: pass arrays pos, radius, role, L, "
                        "or one object with those attributes (e.g. avalanche.Run(...).frame(k))")
    return pos_array(config), radius, role, _period(L), H


def _period(L) -> float:
    """``L`` as a float, refused unless finite and > 0."""
    L = float(L)
    if not (np.isfinite(L) and L > 0):
        raise ValueError(f"L (the period) must be a finite number > 0, got {L}")
    return L


def bond_arrays(n, pi, pj):
    """``pi, pj`` as int64 arrays, refused unless of equal length, in ``[0, n)`` and without self-bonds."""
    pi = np.ascontiguousarray(pi, dtype=np.int64).ravel()
    pj = np.ascontiguousarray(pj, dtype=np.int64).ravel()
    if pi.shape != pj.shape:
        raise ValueError(f"pi and pj must have the same length, got {pi.size} and {pj.size}")
    if pi.size and (min(pi.min(), pj.min()) < 0 or max(pi.max(), pj.max()) >= n):
        raise ValueError(f"bond ends must lie in [0, {n}), got range [{min(pi.min(), pj.min())}, {max(pi.max(), pj.max())}]")
    if np.any(pi == pj):
        raise ValueError("self-bonds (pi == pj) are not allowed")
    return pi, pj


def pos_array(x):
    """The positions of ``x``: its ``pos`` attribute when it has one, else ``x`` itself."""
    return getattr(x, "pos", x)


@jit
def _periodic_rows(d, L, out):
    """``out = d`` with :func:`simcore.cells.min_image` applied to every column but 1 (after ``fmod`` by L)."""
    m, dim = d.shape
    for k in range(m):
        for a in range(dim):
            u = d[k, a]
            if a != 1:
                u = min_image(np.fmod(u, L), L)
            out[k, a] = u


def periodic_separation(d: np.ndarray, L: float) -> np.ndarray:
    """Nearest periodic images of separations ``d`` (..., dim) along every axis but axis 1 (a copy).

    The array form of :func:`simcore.cells.min_image`: each periodic component
    is first reduced by ``fmod(d, L)`` (exact, into ``(-L, L)``, so any
    magnitude is allowed) and then passed to ``min_image``.  Results lie in
    ``[-L/2, L/2]``; ``+-L/2`` stays as it is, as in ``min_image``.  For
    ``|d| < 1.5 L`` (``min_image``'s domain) the result equals ``min_image(d, L)``
    bit for bit.  Axis 1 (the wall-normal axis) is copied unchanged.
    """
    d = np.asarray(d, dtype=np.float64)
    if d.ndim == 0:
        raise ValueError("d must have a last axis of components (shape (..., dim))")
    flat = np.ascontiguousarray(d.reshape(-1, d.shape[-1]))
    out = np.empty_like(flat)
    _periodic_rows(flat, float(L), out)
    return out.reshape(d.shape)


@jit
def _pair_terms(pos, radius, pi, pj, L, alpha, rij, fvec, terms):
    """Per pair, from simcore.forces: ``rij``, force on i ``fvec``, ``terms = (xi, f, df/dxi, E)`` (NaN if apart)."""
    d = pos.shape[1]
    K = np.empty((d, d))
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        S = radius[i] + radius[j]
        r2 = separation(pos, i, j, L, rij[k])
        if not r2 < S * S:
            terms[k, :] = np.nan
            continue
        r, xi, p, e = pair_scalars(r2, S, alpha)
        terms[k, 0] = xi
        terms[k, 1] = p
        terms[k, 3] = e
        if r == 0.0:  # coincident centres: no direction
            fvec[k, :] = 0.0
            terms[k, 2] = np.nan
            continue
        g = p / r
        for a in range(d):
            fvec[k, a] = g * rij[k, a]
        stiffness_block(rij[k], r, S, xi, p, alpha, K)
        uku = 0.0
        for a in range(d):
            for b in range(d):
                uku += rij[k, a] * K[a, b] * rij[k, b]
        terms[k, 2] = -uku / r2


def contact_forces(pos: np.ndarray, radius: np.ndarray, L: float, alpha: float = 2.0) -> dict:
    """Every contact with its overlap, spring constant, force and bond vector.

    The contacts are those of :func:`simcore.cells.contact_pairs`; the pair
    quantities come from :mod:`simcore.forces` on positions wrapped into one
    period along the periodic axes (see the module docstring).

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
        periodic boundary.  A pair with coincident centres has no direction:
        its ``force_vector`` is zero and its ``stiffness`` NaN.
    """
    pos, radius, _ = _validate(pos, radius)
    L, alpha = _period(L), float(alpha)
    pw = pos.copy()
    wrap(pw, np.zeros(pw.shape, np.int64), L)
    pi, pj, _ = contact_pairs(pw, radius, L)
    rij = np.zeros((pi.size, pos.shape[1]))
    fvec = np.zeros_like(rij)
    terms = np.zeros((pi.size, 4))
    _pair_terms(pw, radius, pi, pj, L, alpha, rij, fvec, terms)
    keep = np.isfinite(terms[:, 0])
    pi, pj, rij, fvec, terms = pi[keep], pj[keep], rij[keep], fvec[keep], terms[keep]
    wrapped = np.any(np.abs(pw[pi] - pw[pj] - rij) > 0.5 * L, axis=1)  # in the box, the pair's image is across
    return dict(pi=pi, pj=pj, overlap=terms[:, 0], k=1.0 / (radius[pi] + radius[pj]), force=terms[:, 1],
                stiffness=terms[:, 2], energy=terms[:, 3], rij=rij, force_vector=fvec, wrap=wrapped)


def wall_stress(pos: np.ndarray, radius: np.ndarray, role: np.ndarray, L: float, alpha: float = 2.0):
    """Shear stress and pressure on the walls, per wall bubble (docs/model.md "Observables").

    ``sigma = (-F_x^top + F_x^bottom) / (2 n_wall)`` and
    ``P = (F_y^top - F_y^bottom) / (2 n_wall)``, where ``F^top`` is the total
    force the bulk exerts on the top wall's bubbles (wall-wall springs are
    internal to a rigid wall and left out).  Positive sigma resists a positive
    strain (top wall moving +x); positive P pushes the walls apart.  The forces
    are those of :func:`simcore.forces.forces` over ``build_pairs(..., role)``
    and the sums those of :func:`simcore.forces.wall_stress`.

    Returns
    -------
    sigma, P : float
        In units of ``F0``.
    """
    pos, radius, role = _validate(pos, radius, role)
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

    def compute(self, pos, radius: np.ndarray | None = None, role: np.ndarray | None = None,
                L: float | None = None, H: float | None = None) -> "ContactNetwork":
        """Find the contacts and build the graph.

        Parameters
        ----------
        pos : (n, d) float64, or a configuration object
            The positions, or an object with ``pos``, ``radius``, ``role``, ``L``
            (and ``H``) attributes such as ``avalanche.Run(...).frame(k)``
            (:func:`configuration`), given alone.
        radius : (n,) float64
        role : (n,) int8
        L : float
            Period along the periodic axes.
        H : float, optional
            Wall separation, kept for :meth:`plot`.
        """
        import networkx as nx

        pos, radius, role, L, H = configuration(pos, radius, role, L, H)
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
        """Total elastic energy ``sum E_ij`` over all contacts, wall springs included (units ``F0 <R>``)."""
        self._need()
        return float(self._arrays["energy"].sum())

    def plot(self, ax=None, **kwargs):
        """The packing and its spring network (paper Fig. 2): :func:`analysis.plotting.plot_packing` of its arrays."""
        self._need()
        c = self._arrays
        return plotting.plot_packing(self.pos, self.radius, self.role, self.L, self.H, ax=ax, alpha=self.alpha,
                                     pi=c["pi"], pj=c["pj"], rij=c["rij"], force=c["force"], **kwargs)
