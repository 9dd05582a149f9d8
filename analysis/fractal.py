"""Size and fractal analysis of clusters (rigid clusters near phi_c, paper Sec. IV B).

The paper expects the spring networks to "become increasingly fractal on
approach to the melting transition".  Tools:

- :func:`cluster_size_distribution`: the number ``n_s`` of clusters of each size ``s``;
- :func:`unwrap_cluster`: positions of a cluster made continuous across the periodic boundary;
- :func:`mass_radius_dimension`: ``M(r) ~ r**D_f`` about the centre of mass;
- :func:`box_counting_dimension`: ``N(eps) ~ eps**(-D_f)`` over box edges.

Both dimensions are least-squares slopes in log-log coordinates over the
given range of scales; with a few hundred points expect +- 0.1.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from .network import periodic_separation


def cluster_size_distribution(sizes: np.ndarray, normalise_by: float | None = None):
    """Histogram of cluster sizes.

    Parameters
    ----------
    sizes : (k,) int
        Size of each cluster (bonds or bubbles).
    normalise_by : float, optional
        Divide counts by this (e.g. the number of bubbles, giving ``n_s`` per site).

    Returns
    -------
    s : (j,) int64
        Distinct sizes, increasing.
    n_s : (j,) float64
        Clusters of each size (normalised if asked).
    """
    s, c = np.unique(np.asarray(sizes, np.int64), return_counts=True)
    c = c.astype(np.float64)
    if normalise_by:
        c /= float(normalise_by)
    return s, c


def unwrap_cluster(pos: np.ndarray, pi: np.ndarray, pj: np.ndarray, L: float, vertices: np.ndarray | None = None):
    """Continuous positions of a connected cluster across the periodic axes.

    Breadth-first walk over the bonds, adding minimum-image bond vectors.

    Parameters
    ----------
    pos : (n, d) float64
    pi, pj : (m,) int
        Bonds of the cluster (or of the whole network).
    L : float
    vertices : (k,) int, optional
        Vertices to return (default: all touched by the bonds).

    Returns
    -------
    idx : (k,) int64
        Vertex indices.
    xy : (k, d) float64
        Unwrapped positions (the first vertex keeps its coordinates).
    """
    pos = np.asarray(pos, float)
    pi = np.asarray(pi, np.int64)
    pj = np.asarray(pj, np.int64)
    verts = np.unique(np.concatenate([pi, pj])) if vertices is None else np.asarray(vertices, np.int64)
    adj = {int(v): [] for v in verts}
    for a, b in zip(pi.tolist(), pj.tolist()):
        if a in adj and b in adj:
            adj[a].append(b)
            adj[b].append(a)
    out = {}
    for root in adj:
        if root in out:
            continue
        out[root] = pos[root].copy()
        q = deque([root])
        while q:
            a = q.popleft()
            for b in adj[a]:
                if b not in out:
                    out[b] = out[a] + periodic_separation(pos[b] - pos[a], L)
                    q.append(b)
    idx = np.array(sorted(out), np.int64)
    return idx, np.array([out[i] for i in idx.tolist()]).reshape(idx.size, pos.shape[1])


def _slope(x, y):
    A = np.vstack([x, np.ones_like(x)]).T
    (k, c), res, *_ = np.linalg.lstsq(A, y, rcond=None)
    if x.size > 2:
        s2 = float(np.sum((y - A @ np.array([k, c])) ** 2) / (x.size - 2))
        err = float(np.sqrt(s2 / np.sum((x - x.mean()) ** 2)))
    else:
        err = float("nan")
    return float(k), err


def mass_radius_dimension(points: np.ndarray, r_min: float, r_max: float, n_r: int = 12,
                          center: np.ndarray | None = None):
    """Fractal dimension from ``M(r) ~ r**D`` (points within r of the centre).

    Parameters
    ----------
    points : (k, d) float64
        Unwrapped positions (see :func:`unwrap_cluster`).
    r_min, r_max : float
        Range of radii (units of mean radii); keep ``r_max`` inside the cluster.
    n_r : int
        Logarithmically spaced radii.
    center : (d,), optional
        Default: the centre of mass.

    Returns
    -------
    D, D_err : float
        Slope of ``log M`` vs ``log r`` and its standard error.
    r, M : (n_r,) float64
    """
    p = np.asarray(points, float)
    c = p.mean(axis=0) if center is None else np.asarray(center, float)
    dist = np.sort(np.linalg.norm(p - c, axis=1))
    r = np.geomspace(r_min, r_max, n_r)
    M = np.searchsorted(dist, r, side="right").astype(float)
    ok = M > 0
    if ok.sum() < 2:
        raise ValueError("fewer than two radii hold any point; widen [r_min, r_max]")
    D, err = _slope(np.log(r[ok]), np.log(M[ok]))
    return D, err, r, M


def box_counting_dimension(points: np.ndarray, eps_min: float, eps_max: float, n_eps: int = 10):
    """Fractal dimension from the number of occupied boxes, ``N(eps) ~ eps**(-D)``.

    Boxes are aligned at the minimum corner of the points.

    Returns
    -------
    D, D_err : float
    eps, N : (n_eps,) float64
    """
    p = np.asarray(points, float)
    p = p - p.min(axis=0)
    eps = np.geomspace(eps_min, eps_max, n_eps)
    N = np.array([np.unique(np.floor(p / e).astype(np.int64), axis=0).shape[0] for e in eps], float)
    D, err = _slope(np.log(1.0 / eps), np.log(N))
    return D, err, eps, N
