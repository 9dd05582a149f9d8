"""Pictures of packings (paper Figs. 2, 3 and 8), from arrays.

matplotlib is imported inside each function, never at import time.  Every
function takes an optional ``ax`` and returns the axes it drew on.  Lengths
are in mean radii; x is periodic with period ``L`` (shown on ``[0, L)``),
walls at ``y = 0`` and ``y = H``.
"""
from __future__ import annotations

import numpy as np

from .network import contact_forces, min_image

_ROLE_COLOR = {0: "0.35", -1: "tab:blue", 1: "tab:red"}


def _axes(ax):
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 6))
    return ax


def _circles(ax, pos, radius, role, L, linestyle, lw=0.8, periodic_copies=True):
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    patches, colors = [], []
    for p, r, ro in zip(pos, radius, role):
        shifts = [0.0]
        if periodic_copies:
            if p[0] - r < 0:
                shifts.append(L)
            if p[0] + r > L:
                shifts.append(-L)
        for s in shifts:
            patches.append(Circle((p[0] + s, p[1]), r))
            colors.append(_ROLE_COLOR.get(int(ro), "0.35"))
    ax.add_collection(PatchCollection(patches, facecolors="none", edgecolors=colors,
                                      linestyles=linestyle, linewidths=lw))


def _frame(ax, L, H, pos, radius):
    pad = float(np.max(radius)) if len(radius) else 1.0
    ax.set_xlim(0, L)
    lo = min(0.0, float(np.min(pos[:, 1]))) - pad
    hi = max(H if H is not None else 0.0, float(np.max(pos[:, 1]))) + pad
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    if H is not None:
        for y in (0.0, H):
            ax.axhline(y, color="k", lw=0.5, ls="-")


def plot_packing(pos: np.ndarray, radius: np.ndarray, role: np.ndarray, L: float, H: float | None = None,
                 ax=None, alpha: float = 2.0, network: bool = True, force_width: bool = True,
                 max_width: float = 3.0):
    """Bubbles as dotted circles and the compressed-spring network as solid lines (paper Fig. 2).

    Parameters
    ----------
    pos : (n, 2) float64
    radius : (n,) float64
    role : (n,) int8
    L : float
    H : float, optional
        Wall separation (draws the wall lines).
    ax : matplotlib Axes, optional
    alpha : float
        Force-law exponent (for line widths).
    network : bool
        Draw a segment between the centres of every overlapping pair; pairs
        across the periodic boundary are drawn to both images.
    force_width : bool
        Line width proportional to the contact force (largest = ``max_width``).
    """
    from matplotlib.collections import LineCollection

    ax = _axes(ax)
    pos = np.asarray(pos, float)
    radius = np.asarray(radius, float)
    _circles(ax, pos, radius, role, L, linestyle=":")
    if network:
        c = contact_forces(pos, radius, L, alpha)
        segs, widths = [], []
        fmax = float(c["force"].max()) if c["force"].size else 1.0
        for e in range(c["pi"].size):
            a, b = pos[c["pi"][e]], pos[c["pj"][e]]
            d = -c["rij"][e]  # r_j - r_i, minimum image
            w = max_width * c["force"][e] / fmax if force_width and fmax > 0 else 1.0
            segs.append([a, a + d])
            widths.append(w)
            if c["wrap"][e]:
                segs.append([b, b - d])
                widths.append(w)
        ax.add_collection(LineCollection(segs, colors="k", linewidths=widths))
    _frame(ax, L, H, pos, radius)
    return ax


def plot_nonaffine(pos_ref: np.ndarray, pos: np.ndarray, role: np.ndarray, L: float, H: float, gamma: float,
                   radius: np.ndarray | None = None, ax=None, scale: float | None = None,
                   kind: str = "segments"):
    """Line segments through bubble centres showing the motion after a step strain (paper Fig. 3).

    Parameters
    ----------
    pos_ref, pos : (n, 2) float64
        Equilibrium before the strain and relaxed after it.
    role : (n,) int8
    L, H, gamma : float
    radius : (n,) float64, optional
        Draws the bubbles (dotted) when given.
    scale : float, optional
        Segment length multiplier; default makes the mean segment half the mean
        bubble diameter (the paper: "smaller than the average bubble diameter").
    kind : {"segments", "nonaffine"}
        ``"segments"``: the paper's ``(r - r_e) / (gamma y)`` (affine motion draws
        equal horizontal segments); ``"nonaffine"``: ``u - u_aff``.
    """
    from matplotlib.collections import LineCollection

    from .nonaffine import nonaffine_displacement, paper_segments

    ax = _axes(ax)
    pos_ref = np.asarray(pos_ref, float)
    u, u_na = nonaffine_displacement(pos_ref, pos, L, H, gamma)
    if kind == "segments":
        v = paper_segments(pos_ref, u, gamma, H)
    elif kind == "nonaffine":
        v = u_na
    else:
        raise ValueError(f"kind must be 'segments' or 'nonaffine', got {kind!r}")
    mean_d = 2.0 * float(np.mean(radius)) if radius is not None else 2.0
    length = np.linalg.norm(v, axis=1)
    if scale is None:
        ml = float(np.nanmean(length)) if np.any(length > 0) else 1.0
        scale = 0.5 * mean_d / ml if ml > 0 else 1.0
    if radius is not None:
        _circles(ax, pos_ref, np.asarray(radius, float), role, L, linestyle=":", lw=0.5)
    half = 0.5 * scale * v
    segs = [[c - h, c + h] for c, h in zip(pos_ref, half) if np.all(np.isfinite(h))]
    cols = [_ROLE_COLOR.get(int(r), "k") if r != 0 else "k" for r, h in zip(role, half) if np.all(np.isfinite(h))]
    ax.add_collection(LineCollection(segs, colors=cols, linewidths=1.2))
    _frame(ax, L, H, pos_ref, np.asarray(radius, float) if radius is not None else np.ones(1))
    return ax


def plot_event(trajectory: np.ndarray, radius: np.ndarray, L: float, H: float | None = None,
               role: np.ndarray | None = None, ax=None):
    """A rearrangement: bubbles before (dotted) and after (solid), centre trajectories between (paper Fig. 8).

    Parameters
    ----------
    trajectory : (n_frames, n, 2) float64
        Centres at successive times (wrapped or not: consecutive frames are
        joined by minimum-image steps, so frames must be closer than ``L/2``).
    radius : (n,) float64
    L : float
    H : float, optional
    role : (n,) int8, optional
    """
    from matplotlib.collections import LineCollection

    ax = _axes(ax)
    tr = np.asarray(trajectory, float)
    if tr.ndim != 3 or tr.shape[2] != 2:
        raise ValueError(f"trajectory must have shape (n_frames, n, 2), got {tr.shape}")
    radius = np.asarray(radius, float)
    role = np.zeros(tr.shape[1], np.int8) if role is None else np.asarray(role)
    steps = min_image(np.diff(tr, axis=0), L)
    path = tr[0][None] + np.concatenate([np.zeros((1,) + tr.shape[1:]), np.cumsum(steps, axis=0)])
    _circles(ax, tr[0], radius, role, L, linestyle=":")
    end = path[-1].copy()
    end[:, 0] %= L
    _circles(ax, end, radius, role, L, linestyle="-")
    segs = []
    for i in range(tr.shape[1]):
        p = path[:, i, :]
        shift = np.floor(p[0, 0] / L) * L
        segs.append(p - [shift, 0.0])
    ax.add_collection(LineCollection(segs, colors="tab:green", linewidths=1.0))
    _frame(ax, L, H, tr[0], radius)
    return ax
