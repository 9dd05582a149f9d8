"""Mechanical equilibrium: FIRE and the paper's own dynamics (docs/model.md "Equilibration").

The kernel :func:`relax` moves two kinds of degrees of freedom:

* single bubbles (``group[i] == -1``) along the axes allowed by ``free_axes``;
* rigid groups (``group[i] == g >= 0``, the walls) that slide together along
  the periodic axes (never in y) with the summed force of their members plus
  an applied force.  A group of ``m`` bubbles has ``m`` times a bubble's drag,
  so its velocity follows the *mean* force per member.

Convergence: the largest force on a single bubble and the largest mean force
per member of a group both fall below ``ftol`` (units of F0).

Methods
-------
``fire``
    FIRE 2.0 (Bitzek et al., PRL 97, 170201 (2006); Guenole et al., Comput.
    Mater. Sci. 175, 109584 (2020)) with semi-implicit Euler steps and the
    half-step backtrack on uphill moves.  Tuned on 20 x 20 packings
    (w = 0.75 and 0.10, phi = 1.0, 0.9, 0.85; ``benchmarks/bench_minimize.py``,
    results in docs/performance.md): ``dt0 = 0.1``, ``dt_max = 0.5`` (MD time,
    unit masses), ``N_delay = 5``, ``f_inc = 1.1``, ``f_dec = 0.5``,
    ``alpha0 = 0.1``, ``f_alpha = 0.99``.  Of the settings compared in
    ``benchmarks/results/minimize.csv`` (where the paper's dynamics is timed
    too), ``alpha0 = 0.25`` and ``N_delay = 20`` take fewer iterations near
    jamming; the default stays, because every recorded packing of the
    reproductions was equilibrated with it (another minimiser path gives other
    bits).
``overdamped``
    The paper's procedure: explicit Euler steps of Eq. 3 with ``<v_j> = 0``,
    ``r += dt F`` at ``dt = dt0``.  Slow near the jamming point, where the
    relaxation time diverges; kept so the paper's route can be compared.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .cells import build_pairs, build_pairs_2d, copy_into, max_displacement2, wrap
from .config import jit, rebind
from .system import outside_walls
from .forces import forces, energy

FIRE, OVERDAMPED = 0, 1
METHODS = {"fire": FIRE, "overdamped": OVERDAMPED}


@jit
def _effective(pos, f, group, ngroups, gsize, free_axes, applied, fg):
    """Mask single-bubble forces, sum group forces; return the residual."""
    n, d = pos.shape
    fg[:] = 0.0
    res = 0.0
    for i in range(n):
        g = group[i]
        if g >= 0:
            for a in range(d):
                if a != 1:
                    fg[g, a] += f[i, a]
        else:
            s = 0.0
            for a in range(d):
                if not free_axes[a]:
                    f[i, a] = 0.0
                s += f[i, a] * f[i, a]
            res = max(res, s)
    for g in range(ngroups):
        s = 0.0
        for a in range(d):
            if a != 1:
                fg[g, a] = (fg[g, a] + applied[g, a] * gsize[g]) / gsize[g]
                s += fg[g, a] * fg[g, a]
        res = max(res, s)
    return np.sqrt(res)


def relax(pos, radius, L, alpha, skin, exclude, group, free_axes, applied,
          ftol, max_iter, method, dt0, dt_max, n_delay, f_inc, f_dec, alpha0, f_alpha,
          strain_limit, H):
    """Relax ``pos`` in place to a force residual below ``ftol``.

    ``applied[g]`` is the force per member applied to group g (the stress
    ramp's wall forces).  When the strain ``(shift_1 - shift_0) / H`` of two
    groups (the walls; for one group its own shift / H) exceeds
    ``strain_limit``, the run stops (the sample flows; status 2).

    Periodic coordinates are wrapped into ``[0, L)`` at every list rebuild.

    Returns
    -------
    iters, residual, energy, rebuilds, status, shift
        status 0 converged, 1 ran out of iterations, 2 hit the strain limit,
        3 a non-finite force; ``shift[g]`` is how far group g moved.
    """
    n, d = pos.shape
    ngroups = applied.shape[0]
    gsize = np.zeros(max(ngroups, 1))
    for i in range(n):
        if group[i] >= 0:
            gsize[group[i]] += 1.0
    f = np.zeros((n, d))
    fg = np.zeros((max(ngroups, 1), d))
    v = np.zeros((n, d))
    vg = np.zeros((max(ngroups, 1), d))
    gshift = np.zeros((max(ngroups, 1), d))
    image = np.zeros((n, d), np.int64)
    wrap(pos, image, L)
    pi, pj = build_pairs(pos, radius, L, skin, exclude)
    ref = pos.copy()
    rebuilds = 1
    dt = dt0
    a_mix = alpha0
    n_pos = 0
    status = 1
    res = np.inf
    it = 0
    for it in range(max_iter + 1):
        if max_displacement2(pos, ref) > 0.25 * skin * skin:
            wrap(pos, image, L)
            pi, pj = build_pairs(pos, radius, L, skin, exclude)
            copy_into(ref, pos)
            rebuilds += 1
        forces(pos, radius, pi, pj, L, alpha, f)
        res = _effective(pos, f, group, ngroups, gsize, free_axes, applied, fg)
        if not np.isfinite(res):
            status = 3
            break
        if res < ftol:
            status = 0
            break
        if it == max_iter:
            break
        if method == 1:  # overdamped Euler of Eq. 3
            for i in range(n):
                g = group[i]
                for a in range(d):
                    if g >= 0:
                        pos[i, a] += dt0 * fg[g, a]
                    else:
                        pos[i, a] += dt0 * f[i, a]
            for g in range(ngroups):
                for a in range(d):
                    gshift[g, a] += dt0 * fg[g, a]
        else:
            # FIRE 2.0: power with each group weighted by its size.
            P = 0.0
            for i in range(n):
                if group[i] < 0:
                    for a in range(d):
                        P += f[i, a] * v[i, a]
            for g in range(ngroups):
                for a in range(d):
                    P += gsize[g] * fg[g, a] * vg[g, a]
            if P > 0.0:
                n_pos += 1
                if n_pos > n_delay:
                    dt = min(dt * f_inc, dt_max)
                    a_mix *= f_alpha
            else:
                n_pos = 0
                dt = max(dt * f_dec, 1e-3 * dt0)
                a_mix = alpha0
                for i in range(n):
                    g = group[i]
                    for a in range(d):
                        pos[i, a] -= 0.5 * dt * (vg[g, a] if g >= 0 else v[i, a])
                for g in range(ngroups):
                    for a in range(d):
                        gshift[g, a] -= 0.5 * dt * vg[g, a]
                v[:] = 0.0
                vg[:] = 0.0
            # semi-implicit Euler: kick, mix, drift
            vn = 0.0
            fn = 0.0
            for i in range(n):
                if group[i] < 0:
                    for a in range(d):
                        v[i, a] += dt * f[i, a]
                        vn += v[i, a] * v[i, a]
                        fn += f[i, a] * f[i, a]
            for g in range(ngroups):
                for a in range(d):
                    vg[g, a] += dt * fg[g, a]
                    vn += gsize[g] * vg[g, a] * vg[g, a]
                    fn += gsize[g] * fg[g, a] * fg[g, a]
            scale = a_mix * np.sqrt(vn / fn) if fn > 0 else 0.0
            for i in range(n):
                g = group[i]
                if g < 0:
                    for a in range(d):
                        v[i, a] = (1.0 - a_mix) * v[i, a] + scale * f[i, a]
                        pos[i, a] += dt * v[i, a]
            for g in range(ngroups):
                for a in range(d):
                    vg[g, a] = (1.0 - a_mix) * vg[g, a] + scale * fg[g, a]
                    gshift[g, a] += dt * vg[g, a]
            for i in range(n):
                g = group[i]
                if g >= 0:
                    for a in range(d):
                        pos[i, a] += dt * vg[g, a]
        if ngroups >= 2:
            moved = abs(gshift[1, 0] - gshift[0, 0])
        elif ngroups == 1:
            moved = abs(gshift[0, 0])
        else:
            moved = 0.0
        if moved > strain_limit * H:
            status = 2
            break
    e = energy(pos, radius, pi, pj, L, alpha)
    return it, res, e, rebuilds, status, gshift


#: :func:`relax` for 2-D positions, its lists by :func:`simcore.cells.build_pairs_2d` (no 3-D code compiled)
relax_2d = jit(rebind(relax, "relax_2d", build_pairs=build_pairs_2d))
relax = jit(relax)


@dataclasses.dataclass(frozen=True)
class FireSettings:
    """Settings of :func:`relax` (defaults are the tuned FIRE values, see module doc)."""

    method: str = "fire"
    ftol: float = 1e-12
    max_iter: int = 2_000_000
    dt0: float = 0.1
    dt_max: float = 0.5
    n_delay: int = 5
    f_inc: float = 1.1
    f_dec: float = 0.5
    alpha0: float = 0.1
    f_alpha: float = 0.99
    skin: float = 0.3

    def __post_init__(self):
        from .settings import check_count, check_positive

        if self.method not in METHODS:
            raise ValueError(f"minimiser method must be one of {sorted(METHODS)}, got {self.method!r}")
        for name in ("ftol", "dt0", "dt_max", "f_inc", "f_dec", "alpha0", "f_alpha", "skin"):
            check_positive(name, getattr(self, name))
        check_count("max_iter", self.max_iter, 1)
        check_count("n_delay", self.n_delay, 1)


@dataclasses.dataclass
class RelaxReport:
    """What a relaxation reached: iterations, the residual force and the energy."""

    stage: str
    iterations: int
    residual: float
    energy: float
    rebuilds: int
    status: int
    shift: np.ndarray | None = None

    @property
    def converged(self) -> bool:
        return self.status == 0


def run_relax(pos, radius, L, H, alpha, exclude, group, free_axes, applied, settings: FireSettings,
              stage: str, strain_limit: float = math.inf) -> RelaxReport:
    s = settings
    fire = relax_2d if pos.shape[1] == 2 else relax
    it, res, e, nb, status, shift = fire(pos, radius, float(L), float(alpha), s.skin, exclude.astype(np.int8),
                                   group.astype(np.int64), np.asarray(free_axes, np.bool_),
                                   np.asarray(applied, np.float64), s.ftol, s.max_iter, METHODS[s.method],
                                   s.dt0, s.dt_max, s.n_delay, s.f_inc, s.f_dec, s.alpha0, s.f_alpha,
                                   float(strain_limit), float(H))
    if status == 3:
        raise FloatingPointError(f"{stage}: non-finite force after {it} iterations of {s.method}")
    return RelaxReport(stage, int(it), float(res), float(e), int(nb), int(status), shift.copy())


def wall_groups(params) -> np.ndarray:
    """The rigid groups of :func:`relax` for a built system: -1 for a bulk bubble, 0 for the bottom
    wall, 1 for the top (the order of ``simcore.system.build_system``: bulk, bottom, top)."""
    group = np.full(params.n_total, -1, np.int64)
    group[params.n_bulk:params.n_bulk + params.n_wall] = 0
    group[params.n_bulk + params.n_wall:] = 1
    return group


def equilibrate(system, settings: FireSettings | None = None, require: bool = True):
    """The paper's two-stage equilibration, in place (docs/model.md "Equilibration").

    1. Each wall relaxes along its line (plane) under its own springs only,
       then its relative positions are frozen.
    2. The bulk relaxes against itself and the walls while each wall slides
       rigidly along the periodic axes with the mean x (and z) force that the
       bulk exerts on its members.  No applied force, ``<v_j> = 0``.

    Returns
    -------
    list of RelaxReport
        One per wall, then the bulk stage.  With ``require=True`` an
        unconverged stage raises ``RuntimeError``.
    """
    s = settings or FireSettings()
    p = system.params
    d, nb, nw = p.dim, p.n_bulk, p.n_wall
    free = np.array([a != 1 for a in range(d)])
    reports = []
    for name, lo in (("bottom wall", nb), ("top wall", nb + nw)):
        sub = np.ascontiguousarray(system.pos[lo:lo + nw])
        r = system.radius[lo:lo + nw]
        rep = run_relax(sub, r, p.L, p.H, p.alpha, np.zeros(nw, np.int8), -np.ones(nw, np.int64), free,
                        np.zeros((0, d)), s, name)
        system.pos[lo:lo + nw] = sub
        reports.append(rep)
    rep = run_relax(system.pos, system.radius, p.L, p.H, p.alpha, system.role, wall_groups(p), np.ones(d, np.bool_),
                    np.zeros((2, d)), s, "bulk")
    reports.append(rep)
    out = outside_walls(system.pos, nb, nw)
    if out:  # a channel too narrow for its bulk (h_over_l): the relaxation pushed bubbles through a wall
        raise ValueError(f"{out} of the {nb} bulk bubbles left the channel while the packing relaxed: the walls "
                         f"(H = {p.H:.4g}) are too close for n = {p.n} at phi = {p.phi:g}; raise h_over_l")
    if require:
        for r in reports:
            if not r.converged:
                raise RuntimeError(f"equilibration stage '{r.stage}' did not reach ftol={s.ftol:g}: "
                                   f"residual {r.residual:.3g} after {r.iterations} iterations")
    return reports
