"""Nonaffine displacement fields between a reference and a current configuration.

Simple shear along x with gradient along y, walls at ``y = 0`` and ``y = H``.
The project's affine map is ``x -> x + gamma (y - H/2)`` (docs/model.md
"Geometry": the walls move by ``-+gamma H / 2``), so the affine displacement
of a bubble at reference height ``y`` is ``u_aff = gamma (y - H/2) x_hat``.

Displacements are minimum images along the periodic axes (every axis but
axis 1; :func:`analysis.network.periodic_separation`, the array form of
``simcore.cells.min_image``).  The minimum image is taken of the *nonaffine*
residual ``r - r_ref - u_aff``, so any strain is allowed as long as no bubble
strays more than ``L/2`` from its affine position; the raw displacement is then
``u = u_aff + u_na``.

The paper's Fig. 3 draws ``(r_i - r_i^e) / (gamma y_i)`` with the map
``x -> x + gamma y`` (bottom wall at rest).  The two maps differ by the uniform
translation ``gamma H / 2 x_hat``; :attr:`NonaffineField.segments` adds it
back before dividing, so for positions in this project's convention (the walls
at ``-+ gamma H / 2``, as the run files store them) an affine region has
segments exactly ``x_hat``.  A bubble at ``y = 0`` (the bottom
wall line) is at rest in the paper's frame and gets the affine limit ``x_hat``.

D2_min (Falk & Langer, Phys. Rev. E 57, 7192 (1998)): for bubble i with
neighbours j, reference bonds ``d0_ij = r0_j - r0_i`` and current bonds
``d_ij = r_j - r_i`` (minimum images), the best local deformation gradient is
``J = X Y^-1`` with ``X = sum_j d_ij (x) d0_ij``, ``Y = sum_j d0_ij (x) d0_ij``,
and ``D2_min = sum_j |d_ij - J d0_ij|**2`` (units ``<R>**2``).  Neighbourhood:
the contacts of the reference configuration (default: the spring network that
carries the stress), or all bubbles within a cutoff distance ``r_cut``.
Bubbles with fewer than ``d`` neighbours, or a singular ``Y``, get NaN.
"""
from __future__ import annotations

import numpy as np

from simcore.cells import build_pairs, contact_pairs

from . import plotting
from .network import _validate, configuration, periodic_separation, pos_array


def affine_displacement(pos_ref: np.ndarray, gamma: float, H: float) -> np.ndarray:
    """``u_aff = gamma (y - H/2) x_hat`` at the reference positions, shape (n, d)."""
    pos_ref = np.asarray(pos_ref, dtype=np.float64)
    u = np.zeros_like(pos_ref)
    u[:, 0] = gamma * (pos_ref[:, 1] - 0.5 * H)
    return u


def nonaffine_displacement(pos_ref: np.ndarray, pos: np.ndarray, L: float, H: float, gamma: float):
    """Raw and nonaffine displacements, ``u = r - r_ref`` and ``u_na = u - u_aff``.

    Parameters
    ----------
    pos_ref, pos : (n, d) float64
        Reference and current centres (periodic coordinates may be wrapped).
    L, H : float
        Period and wall separation.
    gamma : float
        Strain between the two configurations.

    Returns
    -------
    u, u_na : (n, d) float64
        Units of mean radii.
    """
    pos_ref = np.asarray(pos_ref, dtype=np.float64)
    pos = np.asarray(pos, dtype=np.float64)
    if pos.shape != pos_ref.shape:
        raise ValueError(f"pos and pos_ref differ in shape: {pos.shape} vs {pos_ref.shape}")
    u_aff = affine_displacement(pos_ref, gamma, H)
    u_na = periodic_separation(pos - pos_ref - u_aff, L)
    return u_aff + u_na, u_na


def paper_segments(pos_ref: np.ndarray, u: np.ndarray, gamma: float, H: float) -> np.ndarray:
    """The paper's Fig. 3 segments ``(r - r_e) / (gamma y)`` in the frame where the bottom wall rests.

    Parameters
    ----------
    pos_ref : (n, d) float64
    u : (n, d) float64
        Raw displacement in the project's convention (affine part ``gamma (y - H/2)``).
    gamma, H : float

    Returns
    -------
    (n, d) float64
        Dimensionless; ``x_hat`` for affine motion; ``x_hat`` at ``y = 0``.
    """
    if gamma == 0:
        raise ValueError("segments are normalised by gamma: need gamma != 0")
    y = np.asarray(pos_ref, float)[:, 1]
    u_paper = np.array(u, dtype=np.float64, copy=True)
    u_paper[:, 0] += 0.5 * gamma * H
    seg = np.zeros_like(u_paper)
    seg[:, 0] = 1.0
    ok = y > 1e-12 * max(H, 1.0)
    seg[ok] = u_paper[ok] / (gamma * y[ok, None])
    return seg


def neighbour_pairs(pos_ref: np.ndarray, radius: np.ndarray, L: float, r_cut: float | None = None):
    """Neighbour pairs of the reference: contacts (``r_cut=None``) or centres closer than ``r_cut``.

    Returns
    -------
    pi, pj : (m,) int64, ``pi < pj``
    """
    pos_ref, radius, _ = _validate(pos_ref, radius)
    if r_cut is None:
        pi, pj, _ = contact_pairs(pos_ref, radius, float(L))
        return pi, pj
    skin = max(float(r_cut) - 2.0 * float(radius.min()), 0.0)
    pi, pj = build_pairs(pos_ref, radius, float(L), skin, np.zeros(radius.size, np.int8))
    d = periodic_separation(pos_ref[pi] - pos_ref[pj], L)
    keep = np.einsum("ij,ij->i", d, d) < r_cut * r_cut
    return pi[keep], pj[keep]


def d2min(pos_ref: np.ndarray, pos: np.ndarray, pi: np.ndarray, pj: np.ndarray, L: float):
    """Falk–Langer D2_min of every bubble over the neighbour pairs ``(pi, pj)``.

    Parameters
    ----------
    pos_ref, pos : (n, d) float64
    pi, pj : (m,) int
        Neighbour pairs (each counts for both ends).
    L : float

    Returns
    -------
    D2 : (n,) float64
        ``min_J sum_j |d_ij - J d0_ij|**2`` (units ``<R>**2``); NaN if undetermined.
    J : (n, d, d) float64
        Best local deformation gradient (identity plus strain for affine shear).
    n_neighbours : (n,) int64
    """
    pos_ref = np.asarray(pos_ref, dtype=np.float64)
    pos = np.asarray(pos, dtype=np.float64)
    n, d = pos.shape
    pi = np.asarray(pi, np.int64)
    pj = np.asarray(pj, np.int64)
    d0 = periodic_separation(pos_ref[pj] - pos_ref[pi], L)
    d1 = periodic_separation(pos[pj] - pos[pi], L)
    # each pair seen from both ends: bonds from j are the negatives, outer products equal
    ends = np.concatenate([pi, pj])
    D0 = np.concatenate([d0, -d0])
    D1 = np.concatenate([d1, -d1])
    X = np.zeros((n, d, d))
    Y = np.zeros((n, d, d))
    np.add.at(X, ends, D1[:, :, None] * D0[:, None, :])
    np.add.at(Y, ends, D0[:, :, None] * D0[:, None, :])
    nn = np.bincount(ends, minlength=n)
    J = np.full((n, d, d), np.nan)
    ok = nn >= d
    with np.errstate(invalid="ignore"):
        ok &= np.abs(np.linalg.det(np.where(ok[:, None, None], Y, np.eye(d)))) > 1e-12 * np.maximum(
            np.einsum("nii->n", Y), 1e-300) ** d
    J[ok] = X[ok] @ np.linalg.inv(Y[ok])
    res = D1 - np.einsum("kab,kb->ka", J[ends], D0)
    D2 = np.zeros(n)
    np.add.at(D2, ends, np.einsum("ka,ka->k", res, res))
    D2[~ok] = np.nan
    return D2, J, nn


class NonaffineField:
    """Nonaffine displacement field, D2_min and a global nonaffinity.

    Parameters
    ----------
    r_cut : float or None
        D2_min neighbourhood: None (default) uses the reference contacts,
        a number uses all centres closer than ``r_cut`` (in mean radii).

    Attributes (after :meth:`compute`)
    ----------------------------------
    displacement, nonaffine : (n, d)
        ``u`` and ``u_na``.
    segments : (n, d)
        Paper Fig. 3 segments.
    d2min : (n,)
    nonaffinity : float
        ``sum_bulk |u_na|**2 / sum_bulk |u_aff|**2``: 0 for an affine map, of
        order 1 when nonaffine and affine motions are alike (dimensionless).
    nonaffine_msd : float
        ``<|u_na|**2>_bulk / gamma**2`` (units ``<R>**2``), the usual
        nonaffinity parameter (finite as gamma -> 0 in linear response).
    """

    def __init__(self, r_cut: float | None = None):
        if r_cut is not None and not r_cut > 0:
            raise ValueError(f"r_cut must be positive or None, got {r_cut}")
        self.r_cut = r_cut
        self._done = False

    def compute(self, pos_ref, pos, radius: np.ndarray | None = None, role: np.ndarray | None = None,
                L: float | None = None, H: float | None = None, gamma: float | None = None) -> "NonaffineField":
        """Compare ``pos`` (after strain ``gamma``) to ``pos_ref``.

        Parameters
        ----------
        pos_ref, pos : (n, d) float64, or configuration objects
            Arrays, or objects with ``pos``, ``radius``, ``role``, ``L``, ``H``
            (and ``strain``) attributes such as ``avalanche.Run(...).frame(k)``
            and ``.reference()``.  When ``pos`` is such an object, ``radius``,
            ``role``, ``L`` and ``H`` come from it, and ``gamma`` defaults to
            ``pos.strain - pos_ref.strain``.
        radius : (n,) float64
        role : (n,) int8
            Bulk (0) bubbles enter the global measures.
        L, H, gamma : float
        """
        if gamma is None:
            if not (hasattr(pos, "strain") and hasattr(pos_ref, "strain")):
                raise TypeError("gamma is needed unless pos_ref and pos are frames that carry their strain")
            gamma = float(pos.strain) - float(pos_ref.strain)
        pos, radius, role, L, H = configuration(pos, radius, role, L, H)
        if H is None:
            raise TypeError("missing H (the wall separation)")
        pos_ref, radius, role = _validate(pos_array(pos_ref), radius, role)
        pos = np.asarray(pos, dtype=np.float64)
        u, u_na = nonaffine_displacement(pos_ref, pos, L, H, gamma)
        pi, pj = neighbour_pairs(pos_ref, radius, L, self.r_cut)
        D2, J, nn = d2min(pos_ref, pos, pi, pj, L)
        bulk = role == 0
        u_aff = u - u_na
        aff2 = float(np.sum(u_aff[bulk] ** 2))
        na2 = float(np.sum(u_na[bulk] ** 2))
        self.pos_ref, self.pos, self.radius, self.role = pos_ref, pos, radius, role
        self.L, self.H, self.gamma = float(L), float(H), float(gamma)
        self._u, self._u_na, self._d2, self._J, self._nn = u, u_na, D2, J, nn
        self._nonaffinity = na2 / aff2 if aff2 > 0 else float("nan")
        self._msd = na2 / max(int(bulk.sum()), 1) / gamma**2 if gamma != 0 else float("nan")
        self._done = True
        return self

    def _need(self):
        if not self._done:
            raise RuntimeError("call compute(...) first")

    @property
    def displacement(self) -> np.ndarray:
        self._need()
        return self._u

    @property
    def nonaffine(self) -> np.ndarray:
        self._need()
        return self._u_na

    @property
    def segments(self) -> np.ndarray:
        self._need()
        return paper_segments(self.pos_ref, self._u, self.gamma, self.H)

    @property
    def d2min(self) -> np.ndarray:
        self._need()
        return self._d2

    @property
    def local_gradient(self) -> np.ndarray:
        """(n, d, d) best local deformation gradient J of each bubble."""
        self._need()
        return self._J

    @property
    def n_neighbours(self) -> np.ndarray:
        self._need()
        return self._nn

    @property
    def nonaffinity(self) -> float:
        self._need()
        return self._nonaffinity

    @property
    def nonaffine_msd(self) -> float:
        self._need()
        return self._msd

    def plot(self, ax=None, kind: str = "segments", **kwargs):
        """Paper Fig. 3: :func:`analysis.plotting.plot_segments` of the ``kind`` vectors at the reference centres."""
        self._need()
        return plotting.plot_segments(self.pos_ref, self._vectors(kind), self.role, self.L, self.H,
                                      radius=self.radius, ax=ax, **kwargs)

    def _vectors(self, kind: str = "segments") -> np.ndarray:
        """``"segments"``: :attr:`segments`; ``"nonaffine"``: :attr:`nonaffine`."""
        self._need()
        if kind == "segments":
            return self.segments
        if kind == "nonaffine":
            return self._u_na
        raise ValueError(f"kind must be 'segments' or 'nonaffine', got {kind!r}")


def plot_nonaffine(pos_ref: np.ndarray, pos: np.ndarray, role: np.ndarray, L: float, H: float, gamma: float,
                   radius: np.ndarray | None = None, ax=None, scale: float | None = None,
                   kind: str = "segments"):
    """Line segments through bubble centres showing the motion after a step strain (paper Fig. 3).

    Computes the displacements of :func:`nonaffine_displacement` and draws them
    with :func:`analysis.plotting.plot_segments`.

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
    pos_ref = np.asarray(pos_ref, float)
    u, u_na = nonaffine_displacement(pos_ref, pos, L, H, gamma)
    if kind == "segments":
        v = paper_segments(pos_ref, u, gamma, H)
    elif kind == "nonaffine":
        v = u_na
    else:
        raise ValueError(f"kind must be 'segments' or 'nonaffine', got {kind!r}")
    return plotting.plot_segments(pos_ref, v, role, L, H, radius=radius, ax=ax, scale=scale)
