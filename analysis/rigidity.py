"""Rigid clusters of 2-D central-force networks by the (2,3) pebble game.

Generic rigidity in the plane (Laman's theorem) is combinatorial: a set of
bonds is independent iff every subgraph on ``n'`` vertices holds at most
``2 n' - 3`` of them.  The pebble game (Jacobs & Hendrickson 1997) builds a
maximal independent set bond by bond, counts the floppy modes
``F = 2 n - rank`` exactly, and decomposes the bonds into maximal rigid
clusters.  "Generic" means: no accidental degeneracy of the positions
(parallel bonds, collinear triples); the contact network of a disordered foam
is generic, the perfect lattices are not, and the game gives their generic
counts.

Walls
-----
Each wall of the bubble model is a rigid body (its bubbles' relative positions
are frozen after wall equilibration, docs/model.md "Geometry").  The game sees a
rigid body as vertices joined by an isostatic set of auxiliary bonds: the
first two wall bubbles ``w0, w1`` are joined to each other and to every other
wall bubble (``2 m - 3`` bonds for ``m`` bubbles, a Henneberg construction;
exactly three degrees of freedom are left to the body).  Auxiliary bonds go
first, so they are all independent; contacts among wall bubbles then come out
redundant, as they should.  Three choices (``walls=``):

- ``"separate"`` (default): one rigid body per wall.  ``spanning`` says whether
  one rigid cluster holds both walls, i.e. whether the network transmits a
  static shear stress from wall to wall (rigidity percolation with rigid
  bus bars).
- ``"clamped"``: both walls form one rigid body (the step-strain protocol
  holds them fixed); ``n_floppy`` then counts the floppy modes of the bulk
  relative to the fixed walls.
- ``"none"``: wall bubbles are ordinary vertices.

Periodic boundary (x)
---------------------
``periodic="quotient"`` (default) keeps the bonds that cross the periodic
boundary as ordinary bars between the two bubbles (the game is played on the
quotient graph); ``"cut"`` drops them, which leaves an honest finite framework
(a strip with free ends), a lower bound on the rigidity of the periodic one.
The quotient treatment is an approximation: the generic rigidity of a
framework periodic with a *fixed* period is counted by Ross's
``(2, 2)``/``(2, 3)`` gain-graph sparsity, not by plain Laman counts, so a
quotient cluster that winds around the period can differ from the periodic one
by one floppy mode (and a winding cycle of three bonds is floppy although its
quotient triangle looks rigid).  This matters only for clusters of a size of
order ``L``.

References
----------
D. J. Jacobs and B. Hendrickson, "An algorithm for two-dimensional rigidity
percolation: the pebble game", J. Comput. Phys. 137, 346 (1997).
D. J. Jacobs and M. F. Thorpe, "Generic rigidity percolation: the pebble game",
Phys. Rev. Lett. 75, 4051 (1995): ``p_c = 0.6602 +- 0.0003`` for the
bond-diluted triangular lattice.
D. J. Jacobs and M. F. Thorpe, "Generic rigidity percolation in two
dimensions", Phys. Rev. E 53, 3682 (1996).
E. Ross, "Inductive constructions for frameworks on a two-dimensional fixed
torus", Discrete Comput. Geom. 54, 78 (2015).
"""
from __future__ import annotations

import numpy as np

from simcore.cells import contact_pairs

from . import _pebble, plotting
from .lattices import triangular_lattice
from .network import _validate, bond_arrays, configuration, periodic_separation

WALL_CHOICES = ("separate", "clamped", "none")
PERIODIC_CHOICES = ("quotient", "cut")

#: Published threshold of central-force rigidity percolation, bond-diluted
#: triangular lattice (Jacobs & Thorpe, PRL 75, 4051 (1995)).
P_C_TRIANGULAR = 0.6602
P_C_TRIANGULAR_ERR = 0.0003


def rigid_body_bonds(members: np.ndarray) -> np.ndarray:
    """Isostatic bonds that make ``members`` one rigid body: ``(w0, w1)`` and ``(w0, wk), (w1, wk)``.

    Parameters
    ----------
    members : (m,) int
        Vertex indices, ``m >= 2``.

    Returns
    -------
    (2 m - 3, 2) int64
    """
    w = np.asarray(members, np.int64)
    if w.size < 2:
        return np.empty((0, 2), np.int64)
    rest = w[2:]
    b = [np.array([[w[0], w[1]]], np.int64),
         np.column_stack([np.full(rest.size, w[0]), rest]),
         np.column_stack([np.full(rest.size, w[1]), rest])]
    return np.concatenate(b).astype(np.int64)


def pebble_game(n: int, pi: np.ndarray, pj: np.ndarray):
    """Independent bonds and free pebbles of a 2-D generic bar framework.

    Parameters
    ----------
    n : int
        Number of vertices (joints).
    pi, pj : (m,) int
        Bond ends.

    Returns
    -------
    independent : (m,) bool
        A maximal independent set, chosen greedily in the given order.
    n_free : int
        Free pebbles ``= 2 n - rank``: all zero-frequency motions, the three
        rigid motions of the plane included (two per isolated vertex).
    """
    pi, pj = bond_arrays(n, pi, pj)
    independent, pebbles, _ = _pebble.pebble_game(int(n), pi, pj)
    return independent, int(pebbles.sum())


class RigidClusters:
    """Rigid-cluster decomposition of a 2-D contact network (pebble game).

    Parameters
    ----------
    walls : {"separate", "clamped", "none"}
        How the wall bubbles enter (see the module docstring).
    periodic : {"quotient", "cut"}
        Treatment of bonds crossing the periodic x boundary.

    Examples
    --------
    >>> rc = RigidClusters().compute(pos, radius, role, L)      # doctest: +SKIP
    >>> rc.n_floppy, rc.spanning, rc.cluster_sizes[:5]          # doctest: +SKIP
    """

    def __init__(self, walls: str = "separate", periodic: str = "quotient"):
        if walls not in WALL_CHOICES:
            raise ValueError(f"walls must be one of {WALL_CHOICES}, got {walls!r}")
        if periodic not in PERIODIC_CHOICES:
            raise ValueError(f"periodic must be one of {PERIODIC_CHOICES}, got {periodic!r}")
        self.walls = walls
        self.periodic = periodic
        self._done = False

    # ------------------------------------------------------------------ compute
    def compute(self, pos, radius: np.ndarray | None = None, role: np.ndarray | None = None,
                L: float | None = None) -> "RigidClusters":
        """Contacts of a configuration (``simcore.cells.contact_pairs``), then :meth:`compute_bonds`.

        Parameters
        ----------
        pos : (n, 2) float64, or a configuration object given alone
            Centres, in mean radii, wrapped or not (they are wrapped into
            ``[0, L)`` along x here); or an object with ``pos``, ``radius``,
            ``role``, ``L`` such as ``avalanche.Run(...).frame(k)``
            (:func:`analysis.network.configuration`).
        radius : (n,) float64
        role : (n,) int8
            0 bulk, -1 bottom wall, +1 top wall.
        L : float
            Period along x.
        """
        pos, radius, role, L, _ = configuration(pos, radius, role, L)
        pos = np.asarray(pos, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise ValueError(f"the pebble game here is 2-D: pos must have shape (n, 2), got {pos.shape}")
        pos, radius, _ = _validate(pos, radius, role)
        pos = plotting.wrapped(pos, float(L))
        pi, pj, _ = contact_pairs(pos, radius, float(L))
        dx = pos[pi, 0] - pos[pj, 0]
        wrap = np.abs(dx) > 0.5 * L
        self.pos = pos
        self.L = float(L)
        return self.compute_bonds(pos.shape[0], pi, pj, role=role, wrap=wrap)

    def compute_bonds(self, n: int, pi: np.ndarray, pj: np.ndarray,
                      role: np.ndarray | None = None, wrap: np.ndarray | None = None) -> "RigidClusters":
        """Decompose a given bond list.

        Parameters
        ----------
        n : int
            Number of vertices.
        pi, pj : (m,) int
            Bonds (contacts).
        role : (n,) int, optional
            Vertex roles; without it there are no walls.
        wrap : (m,) bool, optional
            Bonds crossing the periodic boundary (needed for ``periodic="cut"``).
        """
        pi, pj = bond_arrays(n, pi, pj)
        m = pi.size
        role = np.zeros(n, np.int8) if role is None else np.asarray(role)
        if role.shape != (n,):
            raise ValueError(f"role must have shape ({n},), got {role.shape}")
        use = np.ones(m, bool)
        if self.periodic == "cut":
            if wrap is None:
                raise ValueError("periodic='cut' needs the wrap mask of bonds crossing the boundary")
            use &= ~np.asarray(wrap, bool)
        bottom, top = np.flatnonzero(role == -1), np.flatnonzero(role == 1)
        aux = []
        if self.walls == "separate":
            aux = [rigid_body_bonds(bottom), rigid_body_bonds(top)]
        elif self.walls == "clamped":
            aux = [rigid_body_bonds(np.concatenate([bottom, top]))]
        aux = np.concatenate(aux) if aux else np.empty((0, 2), np.int64)
        n_aux = aux.shape[0]
        ci = np.concatenate([aux[:, 0], pi[use]])
        cj = np.concatenate([aux[:, 1], pj[use]])
        independent, pebbles, out = _pebble.pebble_game(int(n), ci, cj)
        label, ncl = _pebble.rigid_cluster_labels(int(n), ci, cj, pebbles, out)
        # pebbles only move during the decomposition; their number is invariant
        self._n = int(n)
        self._pi, self._pj = pi, pj
        self._used = use
        self._n_free = int(pebbles.sum())
        self._rank = int(independent.sum())
        lab = -np.ones(m, np.int64)
        lab[use] = label[n_aux:]
        red = np.zeros(m, bool)
        red[use] = ~independent[n_aux:]
        self._aux = aux
        self._aux_label = label[:n_aux]
        # renumber clusters that hold contact bonds 0..k-1 by decreasing size
        present = lab[lab >= 0]
        ids, counts = np.unique(present, return_counts=True)
        order = np.lexsort((ids, -counts))
        remap = -np.ones(ncl + 1, np.int64)
        remap[ids[order]] = np.arange(ids.size)
        self._label = np.where(lab >= 0, remap[np.maximum(lab, 0)], -1)
        self._sizes = counts[order]
        self._redundant = red
        self._n_clusters = ids.size
        self._bottom, self._top = bottom, top
        self._wall_cluster = {}
        both = np.concatenate([bottom, top])  # clamped: one body, whose cluster holds both walls
        for name, members in (("bottom", both if self.walls == "clamped" else bottom),
                              ("top", both if self.walls == "clamped" else top)):
            c = -1
            if self.walls != "none" and members.size >= 2:
                idx = np.flatnonzero((aux[:, 0] == members[0]) & (aux[:, 1] == members[1]))
                if idx.size:
                    raw = self._aux_label[idx[0]]
                    c = int(remap[raw]) if raw in ids else -2 - int(raw)  # -2-raw: wall-only cluster
            self._wall_cluster[name] = c
        self._done = True
        return self

    # --------------------------------------------------------------- results
    def _need(self):
        if not self._done:
            raise RuntimeError("call compute(...) or compute_bonds(...) first")

    @property
    def bond_cluster(self) -> np.ndarray:
        """(m,) int64: rigid cluster of each input bond, 0 = the largest (in bonds); -1 if cut."""
        self._need()
        return self._label

    @property
    def redundant(self) -> np.ndarray:
        """(m,) bool: bonds dependent on the others (overconstrained, self-stressed regions)."""
        self._need()
        return self._redundant

    @property
    def n_clusters(self) -> int:
        """Number of rigid clusters that hold at least one contact bond (single bonds count)."""
        self._need()
        return self._n_clusters

    @property
    def cluster_sizes(self) -> np.ndarray:
        """(n_clusters,) int64: contact bonds per cluster, decreasing."""
        self._need()
        return self._sizes

    @property
    def cluster_vertices(self) -> list[np.ndarray]:
        """Vertex sets of the clusters, in the order of :attr:`cluster_sizes` (a pivot vertex is in several)."""
        self._need()
        lab = self._label
        out = []
        for c in range(self._n_clusters):
            sel = lab == c
            out.append(np.unique(np.concatenate([self._pi[sel], self._pj[sel]])))
        return out

    @property
    def rank(self) -> int:
        """Rank of the generic rigidity matrix (independent bonds, auxiliary wall bonds included)."""
        self._need()
        return self._rank

    @property
    def n_free(self) -> int:
        """Free pebbles ``2 n - rank``: every zero mode, trivial motions included."""
        self._need()
        return self._n_free

    @property
    def n_floppy(self) -> int:
        """Internal floppy modes ``2 n - rank - 3`` (the three rigid motions of the plane removed).

        With ``walls="clamped"`` these are the bulk modes relative to the fixed walls;
        with ``"separate"`` they include the relative motion of the two walls when
        these are not rigidly connected (three modes).  Rattlers contribute two each.  A graph
        with fewer than two vertices has none (its trivial motions are all its modes).
        """
        self._need()
        return max(self._n_free - 3, 0)

    @property
    def wall_cluster(self) -> dict:
        """Cluster index holding each wall body (``{"bottom": c, "top": c}``; -1 without walls; with
        ``walls="clamped"`` both walls are one body, in one cluster)."""
        self._need()
        return dict(self._wall_cluster)

    @property
    def spanning(self) -> bool:
        """Whether one rigid cluster holds both walls (``walls="separate"``; False otherwise, where the walls
        are one body or none)."""
        self._need()
        b, t = self._wall_cluster["bottom"], self._wall_cluster["top"]
        return self.walls == "separate" and b != -1 and b == t

    @property
    def spanning_cluster(self) -> int | None:
        """Index of the wall-to-wall rigid cluster, or None."""
        return self._wall_cluster["bottom"] if self.spanning else None

    def plot(self, ax=None, pos: np.ndarray | None = None, L: float | None = None, max_colors: int = 10):
        """Draw bonds coloured by rigid cluster (the largest ``max_colors`` in colour, the rest grey).

        Needs positions: those given to :meth:`compute`, or ``pos`` and ``L``.
        Draws with :func:`analysis.plotting.plot_bonds`.
        """
        self._need()
        pos = getattr(self, "pos", None) if pos is None else np.asarray(pos, float)
        L = getattr(self, "L", None) if L is None else float(L)
        if pos is None or L is None:
            raise ValueError("plot needs positions: pass pos= and L=")
        rij = periodic_separation(pos[self._pi] - pos[self._pj], L)
        return plotting.plot_bonds(pos, self._pi, self._pj, rij, self._label, L, ax=ax, max_colors=max_colors)


def rigidity_threshold_samples(nx: int, ny: int, n_samples: int,
                               rng: None | int | np.random.Generator = None,
                               periodic: bool = True) -> np.ndarray:
    """Bond concentrations at which a bond-diluted triangular lattice first rigidly connects its walls.

    The bottom and top rows are rigid bus bars (made rigid by auxiliary bonds,
    never diluted); the other bonds are added one at a time in a random order,
    and the fraction present when one rigid cluster first holds both bus bars
    is recorded (Newman–Ziff-style sweep: one game per sample gives the whole
    p axis).  The mean over samples estimates ``p_c(nx, ny)``, which tends to
    ``p_c = 0.6602`` as the size grows (Jacobs & Thorpe 1995), shifted by order
    ``size**(-1/nu)``, ``nu ~ 1.2``.

    Parameters
    ----------
    nx, ny : int
        Sites per row and rows.
    n_samples : int
    rng : None, int or numpy.random.Generator
    periodic : bool
        Periodic x (bonds across the seam kept as quotient bars); False leaves free
        left and right edges.

    Returns
    -------
    p_star : (n_samples,) float64
        NaN where the full lattice does not span (impossible for ``ny >= 2``).
    """
    gen = np.random.default_rng(rng)
    _, pi, pj, _, _, _ = triangular_lattice(nx, ny, periodic=periodic)
    row_i, row_j = pi // nx, pj // nx
    in_bar = ((row_i == 0) & (row_j == 0)) | ((row_i == ny - 1) & (row_j == ny - 1))
    pi, pj = pi[~in_bar], pj[~in_bar]
    bottom, top = np.arange(nx), (ny - 1) * nx + np.arange(nx)
    aux = np.concatenate([rigid_body_bonds(bottom), rigid_body_bonds(top)])
    m = pi.size
    out = np.empty(n_samples)
    for s in range(n_samples):
        perm = gen.permutation(m)
        ci = np.concatenate([aux[:, 0], pi[perm]])
        cj = np.concatenate([aux[:, 1], pj[perm]])
        k = _pebble.spanning_threshold(nx * ny, ci, cj, aux.shape[0],
                                       bottom[0], bottom[1], top[0], top[1])
        out[s] = k / m if k >= 0 else np.nan
    return out
