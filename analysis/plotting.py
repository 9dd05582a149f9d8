"""Pictures of packings (paper Figs. 1, 2, 3 and 8), drawn from plain arrays.

Every function takes NumPy arrays (positions, radii, roles, box sizes, pair
lists, separations, segment vectors, cluster labels), an optional ``ax``, and
returns the axes it drew on.  The module imports nothing from the
``analysis`` package: the analysis classes' ``plot`` methods pass their
arrays here.  matplotlib is imported inside each function, never at import
time.  Lengths are in mean radii; x is periodic with period ``L`` (shown on
``[0, L)``), walls at ``y = 0`` and ``y = H``.  Positions may be wrapped or
unwrapped (a run file's frames are stored unwrapped): every function wraps
the periodic coordinates into ``[0, L)`` before drawing.

Two functions fall back on ``simcore`` when the caller gives no pair data:
:func:`plot_packing` without contact arrays finds the contacts with
``simcore.cells.contact_pairs`` and their forces with
``simcore.forces.separation`` / ``pair_scalars``, and :func:`plot_event` joins
frames with ``simcore.cells.min_image``.
"""
from __future__ import annotations

import numpy as np

_ROLE_COLOR = {0: "0.35", -1: "tab:blue", 1: "tab:red"}


def wrapped(pos: np.ndarray, L: float) -> np.ndarray:
    """A copy of ``pos`` (n, d) with every axis but 1 (the wall normal) wrapped into ``[0, L)``."""
    out = np.array(pos, dtype=np.float64)
    for a in range(out.shape[-1]):
        if a != 1:
            x = np.mod(out[..., a], float(L))
            out[..., a] = np.where(x < L, x, 0.0)  # np.mod of a tiny negative number rounds to L
    return out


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


def bond_segments(pos: np.ndarray, pi: np.ndarray, pj: np.ndarray, rij: np.ndarray, L: float):
    """Line segments of bonds ``(pi, pj)``, drawn to both images when a bond crosses the boundary.

    Parameters
    ----------
    pos : (n, d) float64
    pi, pj : (m,) int
    rij : (m, d) float64
        Minimum-image ``r_i - r_j`` of each bond.
    L : float

    Returns
    -------
    segments : (k, 2, d) float64
        ``[r_i, r_i - r_ij]`` for every bond, then ``[r_j, r_j + r_ij]`` for
        the bonds whose raw separation differs from ``rij`` by more than ``L/2``.
    bond : (k,) int64
        The bond each segment draws.
    """
    pos = np.asarray(pos, float)
    pi = np.asarray(pi, np.int64)
    pj = np.asarray(pj, np.int64)
    rij = np.asarray(rij, float).reshape(pi.size, pos.shape[1])
    a, b = pos[pi], pos[pj]
    wrap = np.flatnonzero(np.any(np.abs(a - b - rij) > 0.5 * L, axis=1))
    segs = np.concatenate([np.stack([a, a - rij], axis=1), np.stack([b[wrap], b[wrap] + rij[wrap]], axis=1)])
    return segs, np.concatenate([np.arange(pi.size), wrap]).astype(np.int64)


def _simcore_contacts(pos, radius, L, alpha):
    """Contacts, minimum-image ``r_i - r_j`` and force magnitudes from simcore's kernels."""
    from simcore.cells import contact_pairs, wrap
    from simcore.forces import pair_scalars, separation

    pw = np.array(pos, dtype=np.float64, order="C")
    wrap(pw, np.zeros(pw.shape, np.int64), float(L))
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    pi, pj, _ = contact_pairs(pw, radius, float(L))
    rij = np.zeros((pi.size, pw.shape[1]))
    force = np.zeros(pi.size)
    for k in range(pi.size):
        r2 = separation(pw, pi[k], pj[k], float(L), rij[k])
        force[k] = pair_scalars(r2, radius[pi[k]] + radius[pj[k]], float(alpha))[2]
    return pi, pj, rij, force


def plot_packing(pos: np.ndarray, radius: np.ndarray, role: np.ndarray, L: float, H: float | None = None,
                 ax=None, alpha: float = 2.0, network: bool = True, force_width: bool = True,
                 max_width: float = 3.0, *, pi: np.ndarray | None = None, pj: np.ndarray | None = None,
                 rij: np.ndarray | None = None, force: np.ndarray | None = None):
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
        Force-law exponent (for line widths when the contacts are not given).
    network : bool
        Draw a segment between the centres of every contact; contacts across
        the periodic boundary are drawn to both images.
    force_width : bool
        Line width proportional to the contact force (largest = ``max_width``).
    pi, pj, rij, force : arrays, optional
        The contacts ``(m,)``, their minimum-image ``r_i - r_j`` ``(m, d)`` and
        force magnitudes ``(m,)``, e.g. from ``analysis.contact_forces``; all
        four or none (then simcore's kernels find them).
    """
    from matplotlib.collections import LineCollection

    ax = _axes(ax)
    pos = wrapped(pos, L)
    radius = np.asarray(radius, float)
    _circles(ax, pos, radius, role, L, linestyle=":")
    if network:
        given = [x is not None for x in (pi, pj, rij, force)]
        if any(given) and not all(given):
            raise ValueError("pass all of pi, pj, rij and force, or none")
        if not all(given):
            pi, pj, rij, force = _simcore_contacts(pos, radius, L, alpha)
        force = np.asarray(force, float)
        segs, bond = bond_segments(pos, pi, pj, rij, L)
        fmax = float(force.max()) if force.size else 1.0
        widths = max_width * force[bond] / fmax if force_width and fmax > 0 else np.ones(bond.size)
        ax.add_collection(LineCollection(list(segs), colors="k", linewidths=widths))
    _frame(ax, L, H, pos, radius)
    return ax


def plot_bonds(pos: np.ndarray, pi: np.ndarray, pj: np.ndarray, rij: np.ndarray, label: np.ndarray,
               L: float, ax=None, max_colors: int = 10):
    """Bonds coloured by cluster label: the labels ``0 .. max_colors-1`` in colour, larger ones grey.

    Parameters
    ----------
    pos : (n, 2) float64
    pi, pj : (m,) int
    rij : (m, 2) float64
        Minimum-image ``r_i - r_j``.
    label : (m,) int
        Cluster of each bond; bonds with a negative label are not drawn.
    L : float
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    ax = _axes(ax)
    label = np.asarray(label, np.int64)
    keep = np.flatnonzero(label >= 0)
    rij = np.asarray(rij, float)
    segs, bond = bond_segments(wrapped(pos, L), np.asarray(pi)[keep], np.asarray(pj)[keep], rij[keep], L)
    cmap = plt.get_cmap("tab10")
    c = label[keep][bond]
    cols = [cmap(x % 10) if x < max_colors else (0.7, 0.7, 0.7, 1.0) for x in c.tolist()]
    ax.add_collection(LineCollection(list(segs), colors=cols, linewidths=1.5))
    ax.set_xlim(0, L)
    ax.autoscale_view(scalex=False)
    ax.set_aspect("equal")
    return ax


def plot_segments(centres: np.ndarray, vectors: np.ndarray, role: np.ndarray, L: float, H: float,
                  radius: np.ndarray | None = None, ax=None, scale: float | None = None):
    """Line segments along ``vectors`` through ``centres`` (paper Fig. 3: motion after a step strain).

    Parameters
    ----------
    centres : (n, 2) float64
        Segment midpoints (the reference positions).
    vectors : (n, 2) float64
        Segment directions and relative lengths (non-finite rows are skipped).
    role : (n,) int8
        Wall bubbles' segments take the wall colours, bulk ones black.
    L, H : float
    radius : (n,) float64, optional
        Draws the bubbles (dotted) when given.
    scale : float, optional
        Segment length multiplier; the default makes the mean segment half the
        mean bubble diameter (2 without ``radius``).
    """
    from matplotlib.collections import LineCollection

    ax = _axes(ax)
    centres = wrapped(centres, L)
    v = np.asarray(vectors, float)
    mean_d = 2.0 * float(np.mean(radius)) if radius is not None else 2.0
    length = np.linalg.norm(v, axis=1)
    if scale is None:
        ml = float(np.nanmean(length)) if np.any(length > 0) else 1.0
        scale = 0.5 * mean_d / ml if ml > 0 else 1.0
    if radius is not None:
        _circles(ax, centres, np.asarray(radius, float), role, L, linestyle=":", lw=0.5)
    half = 0.5 * scale * v
    ok = np.all(np.isfinite(half), axis=1)
    segs = [[c - h, c + h] for c, h in zip(centres[ok], half[ok])]
    cols = [_ROLE_COLOR.get(int(r), "k") if r != 0 else "k" for r in np.asarray(role)[ok]]
    ax.add_collection(LineCollection(segs, colors=cols, linewidths=1.2))
    _frame(ax, L, H, centres, np.asarray(radius, float) if radius is not None else np.ones(1))
    return ax


def plot_event(trajectory: np.ndarray, radius: np.ndarray, L: float, H: float | None = None,
               role: np.ndarray | None = None, ax=None):
    """A rearrangement: bubbles before (dotted) and after (solid), centre trajectories between (paper Fig. 8).

    Parameters
    ----------
    trajectory : (n_frames, n, 2) float64
        Centres at successive times (wrapped or not: consecutive frames are
        joined by ``simcore.cells.min_image`` steps along x, so frames must be
        closer than ``L/2``).
    radius : (n,) float64
    L : float
    H : float, optional
    role : (n,) int8, optional
    """
    from matplotlib.collections import LineCollection

    from simcore.cells import min_image

    ax = _axes(ax)
    tr = np.asarray(trajectory, float)
    if tr.ndim != 3 or tr.shape[2] != 2:
        raise ValueError(f"trajectory must have shape (n_frames, n, 2), got {tr.shape}")
    radius = np.asarray(radius, float)
    role = np.zeros(tr.shape[1], np.int8) if role is None else np.asarray(role)
    steps = np.diff(tr, axis=0)
    steps[..., 0] = np.vectorize(min_image, otypes=[np.float64])(steps[..., 0], float(L))
    path = tr[0][None] + np.concatenate([np.zeros((1,) + tr.shape[1:]), np.cumsum(steps, axis=0)])
    _circles(ax, wrapped(tr[0], L), radius, role, L, linestyle=":")
    end = path[-1].copy()
    end[:, 0] %= L
    _circles(ax, end, radius, role, L, linestyle="-")
    segs = []
    for i in range(tr.shape[1]):
        p = path[:, i, :]
        shift = np.floor(p[0, 0] / L) * L
        segs.append(p - [shift, 0.0])
    ax.add_collection(LineCollection(segs, colors="tab:green", linewidths=1.0))
    _frame(ax, L, H, wrapped(tr[0], L), radius)
    return ax


def plot_contact_histogram(z: np.ndarray, bulk: np.ndarray, rattler: np.ndarray, ax=None, bins=None):
    """Histogram of contacts per bulk bubble, rattlers hatched.

    Parameters
    ----------
    z : (n,) int
        Contacts of each bubble.
    bulk, rattler : (n,) bool
        Which bubbles enter, and which of them rattle.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots()
    z = np.asarray(z)
    bulk = np.asarray(bulk, bool)
    rattler = np.asarray(rattler, bool)
    bins = np.arange(-0.5, z.max() + 1.5) if bins is None else bins
    ax.hist(z[bulk & ~rattler], bins=bins, label="non-rattlers", alpha=0.7)
    ax.hist(z[bulk & rattler], bins=bins, label="rattlers", hatch="//", alpha=0.7)
    ax.set_xlabel("contacts z")
    ax.set_ylabel("bulk bubbles")
    ax.legend()
    return ax


def plot_relaxation(t: np.ndarray, E: np.ndarray, sigma: np.ndarray, gamma: float, E_inf: float,
                    G: float | None = None, ax=None):
    """Paper Fig. 1: ``(E - E_inf) / (E_0 - E_inf)`` and ``sigma / gamma`` against t (log t).

    Parameters
    ----------
    t, E, sigma : (k,) float64
        Times since the step, energy and shear stress records.
    gamma, E_inf : float
        Step strain and the energy's asymptote.
    G : float, optional
        Draws the modulus as a dotted line on the stress panel.
    ax : one or two matplotlib Axes, optional
        With one, only the energy panel.

    Returns
    -------
    ndarray of Axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(2, 1, sharex=True)
    ax = np.atleast_1d(ax)
    t, E, sigma = (np.asarray(x, float) for x in (t, E, sigma))
    late = t > 0
    ex = (E - E_inf) / (E[0] - E_inf)
    ax[0].loglog(t[late], np.abs(ex[late]))
    ax[0].set_ylabel(r"$(E - E_\infty)/(E_0 - E_\infty)$")
    if ax.size > 1:
        ax[1].semilogx(t[late], sigma[late] / gamma)
        if G is not None:
            ax[1].axhline(G, ls=":", color="k")
        ax[1].set_ylabel(r"$\sigma/\gamma$")
    ax[-1].set_xlabel(r"$t / \tau_d$")
    return ax
