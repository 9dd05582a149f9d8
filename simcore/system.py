"""Building a system of bubbles and walls (paper Sec. III, docs/model.md "Geometry", "Radii").

Index layout of every array in the project: the ``n_bulk`` bulk bubbles come
first, then the ``n_wall`` bubbles of the bottom wall, then the ``n_wall`` of
the top wall.  Roles are 0 (bulk), -1 (bottom wall), +1 (top wall).

Axis 1 (y) is the gradient direction, bounded by the walls at ``y = 0`` and
``y = H``; every other axis (x, and z in 3-D) is periodic with period ``L``.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

ROLE_BULK, ROLE_BOTTOM, ROLE_TOP = 0, -1, 1

#: Largest relative deviation of a group's realised radius spread from w/sqrt(6).
WIDTH_TOLERANCE = 1e-3
#: The densest gas fraction accepted: beyond about 1.8 the equilibrated overlaps pass the time loop's
#: limit (simcore.forces.MAX_RELATIVE_OVERLAP, half of R_i + R_j) and every run stops at step 0.
PHI_MAX = 1.5


@dataclasses.dataclass(frozen=True)
class SystemParams:
    """Everything that defines a realisation of bubbles (it travels into run files).

    Parameters
    ----------
    n : int
        Bubbles per side: ``n**dim`` bubbles in all, ``n**(dim-1)`` in each wall.
    phi : float
        Gas (area or volume) fraction, ``0 < phi <= PHI_MAX``; values above 1
        are allowed (the bubble model has no dry limit), up to :data:`PHI_MAX`.
    w : float
        Half-width of the triangular radius distribution, ``0 <= w < 1``.
    dim : int
        2 or 3.
    alpha : float
        Exponent of the repulsion, ``E_ij = S/alpha (xi/S)**alpha`` with ``S = R_i + R_j``.
    seed : int
        Fixes every radius, and so every bit of the built system.
    h_over_l : float or None
        Wall separation ``H`` over the box height ``L / aspect``; None gives the project's
        ``(n - 1) / n``.
    aspect : int
        Wall length in units of the square's (2-D): each wall holds ``aspect * n`` bubbles and
        the bulk ``aspect * n * (n - 2)``, in a box ``L = aspect * L_square`` wide and
        ``L_square`` high at the same phi (the paper's "large aspect ratio" for a steadier
        constant-stress flow, Sec. V).  Default 1: the paper's N x N.
    """

    n: int = 12
    phi: float = 1.0
    w: float = 0.75
    dim: int = 2
    alpha: float = 2.0
    seed: int = 0
    h_over_l: float | None = None
    aspect: int = 1

    def __post_init__(self):
        for name in ("phi", "w", "alpha"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))  # float64 whatever number type it came as
        for name in ("n", "dim", "seed", "aspect"):
            if isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be an integer, got {getattr(self, name)!r}")
        if not isinstance(self.dim, (int, np.integer)) or self.dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {self.dim!r}")
        if not isinstance(self.n, (int, np.integer)) or self.n < 3:
            raise ValueError(f"n must be an integer >= 3 (two wall rows and one bulk row), got {self.n!r}")
        if not 0 < self.phi <= PHI_MAX:
            raise ValueError(f"phi must lie in (0, {PHI_MAX:g}], got {self.phi} (denser packings overlap by more "
                             "than half the sum of two radii, where the model's blow-up check stops every run)")
        if not 0 <= self.w < 1:
            raise ValueError(f"w must lie in [0, 1), got {self.w}")
        if self.alpha <= 1:
            raise ValueError(f"alpha must be > 1 for a repulsive force that vanishes at contact, got {self.alpha}")
        if self.h_over_l is not None and not (0 < self.h_over_l <= 1):
            raise ValueError(f"h_over_l must lie in (0, 1], got {self.h_over_l}")
        if not isinstance(self.aspect, (int, np.integer)) or self.aspect < 1 or (self.aspect > 1 and self.dim != 2):
            raise ValueError(f"aspect must be an integer >= 1 (and 1 in 3-D), got {self.aspect!r}")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")

    @property
    def n_wall(self) -> int:
        return self.aspect * self.n ** (self.dim - 1)

    @property
    def n_bulk(self) -> int:
        return self.n_total - 2 * self.n_wall

    @property
    def n_total(self) -> int:
        return self.aspect * self.n**self.dim

    @property
    def L(self) -> float:
        """Periodic length: ``phi = n**d <v_d R**d> / L**d`` (docs/model.md "Geometry"), times ``aspect``."""
        return self.aspect * box_length(self.n, self.phi, self.w, self.dim)

    @property
    def H(self) -> float:
        ratio = (self.n - 1) / self.n if self.h_over_l is None else self.h_over_l
        return self.L / self.aspect * ratio


def outside_walls(pos, n_bulk: int, n_wall: int) -> int:
    """How many of the ``n_bulk`` bulk bubbles (listed first, then the bottom wall's ``n_wall``, then the
    top's) lie below the lowest bottom-wall centre or above the highest top-wall centre."""
    if not n_wall:
        return 0
    y = np.asarray(pos)[:, 1]
    lo, hi = y[n_bulk:n_bulk + n_wall].min(), y[n_bulk + n_wall:].max()
    return int(np.count_nonzero((y[:n_bulk] < lo) | (y[:n_bulk] > hi)))


def radius_moment(w: float, dim: int) -> float:
    """``<R**dim>`` of the triangular distribution on [1-w, 1+w] peaked at 1.

    With ``R = 1 + u``, u symmetric with ``<u**2> = w**2/6``: ``<R**2> = 1 + w**2/6``,
    ``<R**3> = 1 + w**2/2``.
    """
    return 1.0 + w * w / 6.0 if dim == 2 else 1.0 + w * w / 2.0


def sphere_volume(dim: int) -> float:
    """Volume of the unit d-ball: pi (d = 2), 4 pi / 3 (d = 3)."""
    return math.pi if dim == 2 else 4.0 * math.pi / 3.0


def box_length(n: int, phi: float, w: float, dim: int) -> float:
    """Edge ``L`` of the square (cube) holding ``n**dim`` bubbles at gas fraction ``phi``."""
    return (sphere_volume(dim) * n**dim * radius_moment(w, dim) / phi) ** (1.0 / dim)


def draw_group_radii(m: int, w: float, dim: int, rng: np.random.Generator,
                     batch: int = 256, max_batches: int = 100_000) -> np.ndarray:
    """Radii of one group (a wall or the bulk) with the paper's exact-phi rule.

    All radii but the last are drawn from the triangular distribution; the last
    is chosen so that ``sum R**dim = m <R**dim>`` exactly (the group's share of
    phi).  The whole group is redrawn when that radius falls outside
    ``[1-w, 1+w]`` or when the realised spread ``std(R)`` (population std)
    differs from ``w / sqrt(6)`` by more than 0.1 % (paper Sec. III).  Candidate
    groups are drawn ``batch`` at a time and the first acceptable one is used,
    so the result depends on the seed only.
    """
    target = m * radius_moment(w, dim)
    if w < 1e-9:
        # below this the triangular distribution is a point to double precision (and
        # numpy's sampler refuses it); the group is monodisperse
        return np.ones(m)
    expected_std = w / math.sqrt(6.0)
    for _ in range(max_batches):
        head = rng.triangular(1.0 - w, 1.0, 1.0 + w, size=(batch, m - 1))
        rest = target - np.sum(head**dim, axis=1)
        with np.errstate(invalid="ignore"):
            last = np.where(rest > 0, rest, np.nan) ** (1.0 / dim)
        ok = (last >= 1.0 - w) & (last <= 1.0 + w)
        radii = np.concatenate([head, last[:, None]], axis=1)
        with np.errstate(invalid="ignore"):
            spread = np.std(radii, axis=1) / expected_std
        ok &= np.abs(spread - 1.0) <= WIDTH_TOLERANCE
        hits = np.flatnonzero(ok)
        if hits.size:
            return radii[hits[0]].copy()
    raise RuntimeError(f"no acceptable radii for a group of {m} at w={w} after {batch * max_batches} draws")


@dataclasses.dataclass
class System:
    """A realisation: positions, radii and roles, with its box.

    Attributes
    ----------
    params : SystemParams
    pos : ndarray, shape (n_total, dim)
        Centres, periodic coordinates wrapped into ``[0, L)``.
    radius : ndarray, shape (n_total,)
    role : ndarray of int8, shape (n_total,)
    """

    params: SystemParams
    pos: np.ndarray
    radius: np.ndarray
    role: np.ndarray

    @property
    def L(self) -> float:
        return self.params.L

    @property
    def H(self) -> float:
        return self.params.H

    @property
    def dim(self) -> int:
        return self.params.dim

    @property
    def n_bulk(self) -> int:
        return self.params.n_bulk

    @property
    def n_wall(self) -> int:
        return self.params.n_wall

    def copy(self) -> "System":
        return System(self.params, self.pos.copy(), self.radius.copy(), self.role.copy())

    def gas_fraction(self) -> float:
        """``phi`` realised by the radii: ``v_d sum R**d / L**d``."""
        d = self.dim
        return sphere_volume(d) * float(np.sum(self.radius**d)) / (self.L**d / self.params.aspect)


def _lattice(n: int, dim: int, L: float, shift: float) -> np.ndarray:
    """Points ``(k + 0.5 + shift) L / n`` of an n**(dim-1) grid in the periodic axes."""
    ticks = (np.arange(n) + 0.5 + shift) * (L / n) % L
    if dim == 2:
        return ticks[:, None]
    gx, gz = np.meshgrid(ticks, ticks, indexing="ij")
    return np.column_stack([gx.ravel(), gz.ravel()])


def _place(periodic: np.ndarray, y: float, dim: int) -> np.ndarray:
    out = np.empty((periodic.shape[0], dim))
    out[:, 0] = periodic[:, 0]
    out[:, 1] = y
    if dim == 3:
        out[:, 2] = periodic[:, 1]
    return out


def build_system(params: SystemParams) -> System:
    """Radii and initial (unrelaxed) positions of a realisation.

    Walls are spread evenly on the lines (planes) ``y = 0`` and ``y = H``; the
    ``n - 2`` bulk rows (layers) sit on a triangular (stacked, shifted) lattice
    between them, row ``j`` at ``y = j H / (n - 1)`` shifted by half a spacing
    on odd rows.  Equilibrate with :func:`simcore.minimize.equilibrate`.
    """
    p = params
    rng = np.random.default_rng(p.seed)
    n_wall, n_bulk, d, L, H = p.n_wall, p.n_bulk, p.dim, p.L, p.H
    bottom = draw_group_radii(n_wall, p.w, d, rng)
    top = draw_group_radii(n_wall, p.w, d, rng)
    bulk = draw_group_radii(n_bulk, p.w, d, rng)
    nx = p.aspect * p.n
    rows = [_place(_lattice(nx, d, L, 0.5 * (j % 2)), j * H / (p.n - 1), d) for j in range(1, p.n - 1)]
    pos = np.concatenate(rows + [_place(_lattice(nx, d, L, 0.0), 0.0, d),
                                 _place(_lattice(nx, d, L, 0.0), H, d)])
    radius = np.concatenate([bulk, bottom, top])
    role = np.concatenate([np.zeros(n_bulk), -np.ones(n_wall), np.ones(n_wall)]).astype(np.int8)
    return System(p, np.ascontiguousarray(pos), radius, role)
