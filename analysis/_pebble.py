"""Numba kernels of the 2-D (2,3) pebble game (Jacobs & Hendrickson 1997).

Private module: pure ``@jit`` functions over arrays, no classes, no I/O.  The
public layer is :mod:`analysis.rigidity`.

State of a game on ``n`` vertices
---------------------------------
``pebbles[v]``  free pebbles on vertex v (0, 1 or 2);
``out[v, :]``   heads of the (at most two) independent bonds directed out of v,
                ``-1`` for an empty slot.  The invariant ``pebbles[v] + outdeg(v) == 2``
                holds at every step, so two slots are enough: that is why the
                directed graph is a dense ``(n, 2)`` array instead of lists.

A search for a free pebble walks along directed bonds from its start; when it
finds a vertex with a pebble it reverses the path, which moves the pebble to
the start and keeps the invariant.  ``seen[v] == stamp`` marks visited vertices
(a new stamp per search avoids clearing the array), blocked vertices are
marked before the search starts, so their pebbles stay where they are pinned.

References
----------
D. J. Jacobs and B. Hendrickson, J. Comput. Phys. 137, 346 (1997).
D. J. Jacobs and M. F. Thorpe, Phys. Rev. Lett. 75, 4051 (1995).
"""
from __future__ import annotations

import numpy as np

from simcore.config import jit


@jit
def _search(start, b1, b2, pebbles, out, seen, stamp, parent, stack, visited):
    """Move one free pebble to ``start``, not touching ``b1``, ``b2`` (-1: none).

    Returns
    -------
    found : bool
    nvis : int
        Number of vertices visited (listed in ``visited[:nvis]``, start first).
        When the search fails, every visited vertex can reach no free pebble.
    """
    seen[start] = stamp
    if b1 >= 0:
        seen[b1] = stamp
    if b2 >= 0:
        seen[b2] = stamp
    visited[0] = start
    nvis = 1
    stack[0] = start
    sp = 1
    while sp > 0:
        sp -= 1
        x = stack[sp]
        for s in range(2):
            y = out[x, s]
            if y < 0 or seen[y] == stamp:
                continue
            seen[y] = stamp
            parent[y] = x
            visited[nvis] = y
            nvis += 1
            if pebbles[y] > 0:
                pebbles[y] -= 1
                z = y
                while z != start:
                    p = parent[z]
                    if out[p, 0] == z:
                        out[p, 0] = -1
                    else:
                        out[p, 1] = -1
                    if out[z, 0] < 0:
                        out[z, 0] = p
                    else:
                        out[z, 1] = p
                    z = p
                pebbles[start] += 1
                return True, nvis
            stack[sp] = y
            sp += 1
    return False, nvis


@jit
def _gather(u, v, target_u, target_total, pebbles, out, seen, stamp, parent, stack, visited):
    """Gather pebbles on ``u`` (up to ``target_u``, v blocked), then on ``v`` (u blocked).

    Stops when ``pebbles[u] + pebbles[v] == target_total`` or nothing more can
    be found.  Returns the updated stamp.
    """
    while pebbles[u] < target_u:
        stamp += 1
        found, _ = _search(u, v, -1, pebbles, out, seen, stamp, parent, stack, visited)
        if not found:
            break
    while pebbles[u] + pebbles[v] < target_total and pebbles[v] < 2:
        stamp += 1
        found, _ = _search(v, u, -1, pebbles, out, seen, stamp, parent, stack, visited)
        if not found:
            break
    return stamp


@jit
def _new_state(n):
    pebbles = np.full(n, 2, np.int64)
    out = -np.ones((n, 2), np.int64)
    seen = np.zeros(n, np.int64)
    parent = -np.ones(n, np.int64)
    stack = np.empty(n, np.int64)
    visited = np.empty(n, np.int64)
    return pebbles, out, seen, parent, stack, visited


@jit
def _insert(u, v, pebbles, out, seen, stamp, parent, stack, visited):
    """Test bond (u, v); insert it if independent.  Returns (independent, stamp).

    The bond is independent of those already inserted iff four pebbles can be
    gathered on its two ends (Laman count 2n' - 3 on every subgraph).
    """
    stamp = _gather(u, v, 2, 4, pebbles, out, seen, stamp, parent, stack, visited)
    if pebbles[u] + pebbles[v] == 4:
        pebbles[u] -= 1
        if out[u, 0] < 0:
            out[u, 0] = v
        else:
            out[u, 1] = v
        return True, stamp
    return False, stamp


@jit
def pebble_game(n, pi, pj):
    """Play the (2,3) pebble game on bonds ``(pi[e], pj[e])`` in the given order.

    Parameters
    ----------
    n : int
        Number of vertices.
    pi, pj : (m,) int64
        Bond ends, ``pi[e] != pj[e]``.

    Returns
    -------
    independent : (m,) bool
        Bonds that form a maximal independent set (rank of the generic
        rigidity matrix = ``independent.sum()``).
    pebbles, out : the final game state (see module docstring).
    """
    m = pi.size
    pebbles, out, seen, parent, stack, visited = _new_state(n)
    independent = np.zeros(m, np.bool_)
    stamp = 0
    for e in range(m):
        ok, stamp = _insert(pi[e], pj[e], pebbles, out, seen, stamp, parent, stack, visited)
        independent[e] = ok
    return independent, pebbles, out


@jit
def _csr(n, pi, pj):
    """Undirected adjacency: for vertex x, ``nbr[indptr[x]:indptr[x+1]]`` and bond ids ``eid``."""
    m = pi.size
    deg = np.zeros(n + 1, np.int64)
    for e in range(m):
        deg[pi[e] + 1] += 1
        deg[pj[e] + 1] += 1
    indptr = np.cumsum(deg)
    fill = indptr[:-1].copy()
    nbr = np.empty(2 * m, np.int64)
    eid = np.empty(2 * m, np.int64)
    for e in range(m):
        a, b = pi[e], pj[e]
        nbr[fill[a]] = b
        eid[fill[a]] = e
        fill[a] += 1
        nbr[fill[b]] = a
        eid[fill[b]] = e
        fill[b] += 1
    return indptr, nbr, eid


@jit
def rigid_cluster_labels(n, pi, pj, pebbles, out):
    """Decompose all bonds into maximal rigid clusters (Jacobs & Hendrickson, Sec. 5).

    For each bond not yet labelled: pin three pebbles on its ends; a vertex w
    belongs to the bond's rigid cluster iff no free pebble can be drawn to w.
    A failed search proves every vertex it visited rigid as well (they reach a
    subset of what w reaches), which keeps the decomposition near O(n) away
    from the transition.  The candidates are the graph neighbours of vertices
    already in the cluster (a rigid cluster is connected).

    Parameters
    ----------
    n : int
    pi, pj : (m,) int64
        All bonds, independent and redundant.
    pebbles, out : the state returned by :func:`pebble_game` (modified: pebbles move).

    Returns
    -------
    label : (m,) int64
        Cluster index of each bond, ``0 .. n_clusters-1`` in order of the first bond.
    n_clusters : int
    """
    m = pi.size
    indptr, nbr, eid = _csr(n, pi, pj)
    _, _, seen, parent, stack, visited = _new_state(n)
    label = -np.ones(m, np.int64)
    rig = np.zeros(n, np.int64)
    tested = np.zeros(n, np.int64)
    queue = np.empty(n, np.int64)
    stamp = 0
    ncl = 0
    for e in range(m):
        if label[e] >= 0:
            continue
        u, v = pi[e], pj[e]
        stamp = _gather(u, v, 2, 3, pebbles, out, seen, stamp, parent, stack, visited)
        c = ncl
        ncl += 1
        cs = c + 1
        rig[u] = cs
        rig[v] = cs
        tested[u] = cs
        tested[v] = cs
        queue[0] = u
        queue[1] = v
        head, tail = 0, 2
        while head < tail:
            x = queue[head]
            head += 1
            for k in range(indptr[x], indptr[x + 1]):
                w = nbr[k]
                if tested[w] == cs:
                    continue
                tested[w] = cs
                if pebbles[w] > 0:
                    continue  # a free pebble on w: w can move relative to (u, v)
                stamp += 1
                found, nvis = _search(w, u, v, pebbles, out, seen, stamp, parent, stack, visited)
                if found:
                    continue
                for q in range(nvis):
                    y = visited[q]
                    if rig[y] != cs:
                        rig[y] = cs
                        tested[y] = cs
                        queue[tail] = y
                        tail += 1
        for q in range(tail):
            x = queue[q]
            for k in range(indptr[x], indptr[x + 1]):
                if rig[nbr[k]] == cs:
                    label[eid[k]] = c
    return label, ncl


@jit
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@jit
def spanning_threshold(n, pi, pj, n_fixed, b0, b1, t0, t1):
    """Number of bonds at which two rigid bodies first become mutually rigid.

    Bonds are added in the given order; the first ``n_fixed`` are the bonds
    that make the two bodies rigid (always present, not counted).  After each
    independent bond that joins the bodies' connected components, three
    pebbles are pinned on the bottom pair ``(b0, b1)`` and a pebble is sought
    on ``t0`` and ``t1`` of the top body: both searches failing means both are
    rigid with the bottom body, and since ``t0, t1`` are two points of the
    rigid top body, the bodies share one rigid cluster.

    Returns
    -------
    k : int
        Number of counted bonds (after the fixed ones) present when the bodies
        first become rigidly connected, or -1 if they never do.
    """
    m = pi.size
    pebbles, out, seen, parent, stack, visited = _new_state(n)
    uf = np.arange(n)
    stamp = 0
    for e in range(m):
        ok, stamp = _insert(pi[e], pj[e], pebbles, out, seen, stamp, parent, stack, visited)
        ra, rb = _find(uf, pi[e]), _find(uf, pj[e])
        if ra != rb:
            uf[ra] = rb
        if e < n_fixed or not ok:
            continue
        if _find(uf, b0) != _find(uf, t0):
            continue
        stamp = _gather(b0, b1, 2, 3, pebbles, out, seen, stamp, parent, stack, visited)
        if pebbles[t0] > 0 or pebbles[t1] > 0:
            continue
        stamp += 1
        f0, _ = _search(t0, b0, b1, pebbles, out, seen, stamp, parent, stack, visited)
        if f0:
            continue
        stamp += 1
        f1, _ = _search(t1, b0, b1, pebbles, out, seen, stamp, parent, stack, visited)
        if not f1:
            return e + 1 - n_fixed
    return -1
