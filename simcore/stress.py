"""Constant-stress protocols (paper Sec. V): the stress ramp of Fig. 6 and the flow of Eq. 6-7.

Both apply a shear stress ``sigma`` to the walls (an x-force ``+sigma`` on every top-wall
bubble, ``-sigma`` on every bottom-wall bubble: the same force per wall bubble as the
measured wall stress) and move

* the bulk by Eq. 3 with ``<v_j> = 0``: ``v_i = F_i`` (units ``b = F0 = <R> = 1``);
* each wall as a rigid unit along x (and z) under the applied force and the springs of its
  bulk neighbours, with the drag of its ``m`` members: its velocity is the mean force per
  member.

The stepper is :func:`simcore.minimize.relax` (its copy ``relax_2d`` in 2-D).  Its method ``overdamped`` (the default here,
the paper's dynamics) is explicit Euler of exactly these equations at the step
``FireSettings.dt0``; ``fire`` (FIRE 2.0) reaches static states of the same forces by an
inertial path, faster, but it can carry a packing through a slip that the overdamped
dynamics stops at (docs/rheology.md compares both).

:func:`stress_ramp` raises ``sigma`` in steps and records each static state; after each it
*releases* the stress (a copy relaxes at ``sigma = 0``) and records the strain that
remains, which is zero (to the relaxation's tolerance) while the response is reversible.
:func:`stress_flow` holds one ``sigma`` for a time ``t_end`` and records the strain against
time; its slope is the strain rate of Eq. 7.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import runfile
from .cells import pairs_builder, wrap
from .forces import forces, wall_stress
from .interrupt import DeferredInterrupt
from .minimize import FireSettings, run_relax, wall_groups
from .settings import RampDrive
from .system import SystemParams

__all__ = ["RAMP_SERIES", "FLOW_SERIES", "RampSettings", "stress_ramp", "stress_flow", "ramp_points"]

RAMP_SERIES = ("applied_stress", "strain", "elastic_energy", "shear_stress", "pressure", "residual_force",
               "iterations", "slip", "branch", "released_strain")
FLOW_SERIES = ("strain", "elastic_energy", "shear_stress", "pressure")

#: a release that leaves less strain than this is reversible (static states are resolved to
#: ``ftol = 1e-10``, which fixes the strain to about 1e-9; a rearrangement leaves >~ 1e-3)
REVERSIBLE_STRAIN = 1e-5
#: the stress of each branch's linear-response probe: G = sigma / gamma at this stress is the
#: limit sigma -> 0 (the strain, about 1e-5, is far inside the linear regime)
LINEAR_PROBE = 1e-6


@dataclasses.dataclass(frozen=True)
class RampSettings:
    """The relaxation of each stress level.

    ``method`` 'overdamped' (the paper's dynamics) or 'fire'; ``dt`` the step
    (tau_d for 'overdamped'; FIRE's initial step); a level is static when the
    largest force on a bulk bubble and the mean force per wall bubble are below
    ``ftol``; ``max_iter`` steps without that end the ramp as 'unresolved'.
    """

    method: str = "overdamped"
    ftol: float = 1e-10
    max_iter: int = 2_000_000
    dt: float = 0.1

    def __post_init__(self):
        self.fire()  # the method, ftol, max_iter and dt, checked by the minimiser's settings

    def fire(self) -> FireSettings:
        return FireSettings(method=self.method, ftol=self.ftol, max_iter=self.max_iter, dt0=self.dt)


def _applied(sigma: float, d: int) -> np.ndarray:
    a = np.zeros((2, d))
    a[0, 0], a[1, 0] = -sigma, sigma
    return a


def _relax(system, pos, sigma, rs: RampSettings, strain_limit=math.inf):
    """Relax ``pos`` in place at the wall stress ``sigma``; returns (report, strain increment)."""
    p = system.params
    rep = run_relax(pos, system.radius, p.L, p.H, p.alpha, system.role, wall_groups(p), np.ones(p.dim, bool),
                    _applied(sigma, p.dim), rs.fire(), "stress", strain_limit=strain_limit)
    return rep, (rep.shift[1, 0] - rep.shift[0, 0]) / p.H


def _frame(pos, L):
    """``pos`` wrapped into the box, in place (the next relaxation starts by the same wrap), as a frame."""
    wrap(pos, np.zeros(pos.shape, np.int64), L)
    return pos[None].copy()


def _measure(system, pos, e_wall):
    """E (with the walls' own springs), the measured wall stress and P of a configuration."""
    p = system.params
    pi, pj = pairs_builder(pos.shape[1])(pos, system.radius, p.L, 0.3, system.role)
    f = np.zeros_like(pos)
    e = forces(pos, system.radius, pi, pj, p.L, p.alpha, f) + e_wall
    s, P, _, _ = wall_stress(f, system.role)
    return e, s, P


def _create(path, params, system, e_wall, protocol, series, overwrite, rs, **attrs):
    """A new run file for a constant-stress protocol: its frames are wrapped into the box (:func:`_frame`).

    Its parameters name the relaxation as the integrator ('euler' at ``ramp_dt`` for the overdamped
    dynamics, 'fire' for FIRE) and hold none of the time loop's settings, which these protocols do not use.
    """
    from .protocols import system_parameters

    relax = {"integrator": "euler" if rs.method == "overdamped" else rs.method, "dt": rs.dt, "drag": "mean-field"}
    runfile.create(path, parameters=system_parameters(params, protocol, e_wall=e_wall, **relax, **attrs),
                   radius=system.radius, role=system.role, L=params.L, H=params.H, dim=params.dim,
                   observables=series, frames=True, overwrite=overwrite, equilibrium_position=system.pos,
                   frames_wrapped=True)
    return runfile.Writer(path, series, frames=True)


@dataclasses.dataclass
class _Branch:
    """Where one direction of a ramp stands: the configuration and its bookkeeping."""

    sign: float
    pos: np.ndarray
    gamma: float = 0.0
    k: int = 0
    G0: float | None = None
    last_static: float = 0.0
    irreversible: int = 0


def stress_ramp(path, params: SystemParams, settings: RampSettings | None = None, *,
                stress_step=RampDrive.stress_step, strain_limit=RampDrive.strain_limit,
                max_points=RampDrive.max_points, signs=(1.0, -1.0), release=True, slip_factor=3.0,
                fire: FireSettings | None = None, overwrite=False, progress=None, resume=False):
    """Static strain under a stepwise raised wall stress (paper Fig. 6); one run file.

    For each sign in ``signs`` the ramp starts from the equilibrium: ``sigma = sign k
    stress_step`` for k = 1, 2, ...; each level relaxes (:func:`_relax`) from the previous
    static state until static, and its strain, energy, measured wall stress, pressure and
    positions are recorded.  A point is a *slip* when its strain increment exceeds
    ``slip_factor`` times the linear one, ``stress_step / G`` (G from the first point).
    With ``release``, a copy of each static state relaxes at ``sigma = 0`` and the strain
    that remains is recorded (``released_strain``; NaN where not released); releases
    stop after the third irreversible one.  A level whose relaxation carries the walls
    farther than ``strain_limit`` (the sample flows) or finds no static state within
    ``settings.max_iter`` steps ends the branch: the yield stress lies between the last
    static level and that one (attributes ``yield_stress_<positive|negative>_<low|high>``
    and ``_stop`` = 'flow' or 'unresolved').

    Before each branch, a copy of the equilibrium relaxes at ``sign * LINEAR_PROBE``:
    ``G_linear_<positive|negative>`` is that stress over its strain, the linear modulus.

    ``resume=True`` continues an interrupted file from its last static point (the same
    bits as an uninterrupted run); without a usable file it starts afresh.
    """
    from .protocols import prepare, _relax_attrs

    drive = RampDrive(stress_step, strain_limit, max_points)
    if not signs or any(s not in (1.0, -1.0) for s in signs):
        raise ValueError(f"signs must list +1 and/or -1 (the ramp's directions), got {signs!r}")
    rs = settings or RampSettings()
    system, reports, e_wall = prepare(params, fire)
    branches = _resumed(path, system, stress_step) if resume else None
    if branches is None:
        writer = _create(path, params, system, e_wall, "stress-ramp", RAMP_SERIES, overwrite or resume, rs,
                         stress_step=stress_step, strain_limit=strain_limit, max_points=max_points,
                         slip_factor=slip_factor, release=release, signs=np.asarray(signs, float),
                         minimiser=rs.method, ramp_ftol=rs.ftol, ramp_dt=rs.dt, ramp_max_iter=rs.max_iter,
                         reversible_strain=REVERSIBLE_STRAIN, **_relax_attrs(reports))
        branches, index = {}, 0
    else:
        writer = runfile.Writer(path, RAMP_SERIES, frames=True)
        index = sum(b.k for b in branches.values())
    done = runfile.read_parameters(path)
    with DeferredInterrupt() as stop:
        _branches(system, e_wall, writer, signs, branches, index, done, rs, drive, slip_factor, release, progress, stop)
    writer.finish()
    return path


def _branches(system, e_wall, writer, signs, branches, index, done, rs, drive, slip_factor, release, progress, stop):
    """The ramp's branches in turn; each one's yield bracket goes to the file as it ends."""
    for sign in signs:
        if f"yield_stress_{_key(sign)}_stop" in done:
            continue  # finished before an interruption
        k = _key(sign)
        if f"G_linear_{k}" not in done:
            rep, dg = _relax(system, system.pos.copy(), sign * LINEAR_PROBE, rs)
            writer.annotate({f"G_linear_{k}": sign * LINEAR_PROBE / dg if rep.status == 0 else math.nan})
        b = branches.get(sign) or _Branch(sign, system.pos.copy())
        (low, high, why), index = _ramp_branch(system, e_wall, writer, b, index, rs, drive, slip_factor, release,
                                               progress, stop)
        writer.annotate({f"yield_stress_{k}_low": low, f"yield_stress_{k}_high": high, f"yield_stress_{k}_stop": why})


def _key(sign) -> str:
    return "positive" if sign > 0 else "negative"


def _ramp_branch(system, e_wall, writer, b: _Branch, index, rs, drive, slip_factor, release, progress, stop):
    """Raise the stress of one branch until it flows; returns ((low, high, why), next index).
    A Ctrl-C (``stop``, :class:`simcore.interrupt.DeferredInterrupt`) takes effect after the level in hand."""
    while b.k < drive.max_points:
        sigma = b.sign * (b.k + 1) * drive.stress_step
        rep, dg = _relax(system, b.pos, sigma, rs, drive.strain_limit)
        if rep.status in (1, 2):  # 2: the strain ran past the limit (flow); 1: no static state (creep)
            return (abs(b.last_static), abs(sigma), "flow" if rep.status == 2 else "unresolved"), index
        b.k += 1
        b.gamma += dg
        if b.G0 is None:
            b.G0 = sigma / b.gamma if b.gamma != 0 else math.inf
        slip = abs(dg) > slip_factor * drive.stress_step / abs(b.G0)
        released = math.nan
        if release and b.irreversible < 3:
            q = b.pos.copy()
            rep0, dg0 = _relax(system, q, 0.0, rs, drive.strain_limit)
            if rep0.status == 0:
                released = b.gamma + dg0
                b.irreversible += abs(released) > REVERSIBLE_STRAIN
        e, s_meas, P = _measure(system, b.pos, e_wall)
        vals = {"applied_stress": sigma, "strain": b.gamma, "elastic_energy": e, "shear_stress": s_meas,
                "pressure": P, "residual_force": rep.residual, "iterations": float(rep.iterations),
                "slip": float(slip), "branch": b.sign, "released_strain": released}
        writer.append([index], [float(index)], {k: [v] for k, v in vals.items()},
                      ([index], [float(index)], _frame(b.pos, system.params.L)))
        index += 1
        b.last_static = sigma
        if progress is not None:
            progress({"sigma": sigma, "strain": b.gamma, "slip": slip, "points": index, "released": released})
        stop.check()
    return (abs(b.last_static), math.nan, "max_points"), index


def _resumed(path, system, stress_step):
    """The branches of an interrupted ramp file, or None when there is nothing to continue."""
    try:
        attrs = runfile.read_parameters(path)
        obs = runfile.read_observables(path, RAMP_SERIES)
        _, _, frames = runfile.read_frames(path)
    except (OSError, KeyError, ValueError):
        return None
    n = len(obs["step"])
    if attrs.get("complete") or n == 0 or len(frames) != n or float(attrs["stress_step"]) != stress_step:
        return None
    branches = {}
    for sign in np.unique(obs["branch"]):
        rows = np.flatnonzero(obs["branch"] == sign)
        first, last = rows[0], rows[-1]
        rel = obs["released_strain"][rows]
        branches[float(sign)] = _Branch(
            float(sign), np.ascontiguousarray(frames[last], dtype=np.float64), float(obs["strain"][last]),
            len(rows), obs["applied_stress"][first] / obs["strain"][first], float(obs["applied_stress"][last]),
            int(np.sum(np.abs(rel[np.isfinite(rel)]) > REVERSIBLE_STRAIN)))
    return branches


def ramp_points(path) -> dict:
    """The static points of a ramp file: ``{sign: DataFrame-ready dict of arrays}`` per branch."""
    obs = runfile.read_observables(path, RAMP_SERIES)
    return {float(s): {k: v[obs["branch"] == s] for k, v in obs.items()} for s in np.unique(obs["branch"])}


def stress_flow(path, params: SystemParams, settings: RampSettings | None = None, *, stress: float, t_end: float,
                samples: int = 2000, strain_max: float = math.inf, fire: FireSettings | None = None,
                overwrite=False, progress=None):
    """Constant applied stress ``stress`` for a time ``t_end`` (paper Eq. 6-7); one run file.

    From the equilibrium the walls carry ``+-stress`` and the packing moves by the
    overdamped dynamics (``settings.method`` must be 'overdamped': FIRE has no physical
    time) for ``t_end`` tau_d, or until the strain passes ``strain_max``, or until it is
    static (residual below ``settings.ftol``: the stress is below yield).  The strain,
    E, the measured wall stress and P are recorded about ``samples`` times, equally
    spaced in time; the last positions as a frame (the first are ``equilibrium_position``).  Attributes: ``static``
    (True when it stopped), ``t_final``, ``strain_final``.
    """
    from .protocols import prepare, _relax_attrs

    rs = settings or RampSettings()
    if rs.method != "overdamped":
        raise ValueError("stress_flow follows the overdamped dynamics in time; method must be 'overdamped'")
    if not (math.isfinite(stress) and math.isfinite(t_end) and t_end > 0 and samples >= 1):
        raise ValueError("stress must be finite, t_end > 0 and samples >= 1")
    if not strain_max > 0:  # inf (no limit) passes, NaN does not
        raise ValueError(f"strain_max must be > 0 (inf: no limit), got {strain_max!r}")
    system, reports, e_wall = prepare(params, fire)
    writer = _create(path, params, system, e_wall, "stress-flow", FLOW_SERIES, overwrite, rs, stress=stress,
                     t_end=t_end, samples=samples, strain_max=strain_max, minimiser=rs.method, ramp_ftol=rs.ftol,
                     ramp_dt=rs.dt, **_relax_attrs(reports))
    pos = system.pos.copy()
    n_steps = max(1, int(round(t_end / rs.dt)))
    chunk = max(1, n_steps // samples)
    step, gamma, static = 0, 0.0, False
    buf = [_flow_sample(system, pos, e_wall, 0, 0.0, 0.0)]
    while step < n_steps and not static and abs(gamma) <= strain_max:
        m = min(chunk, n_steps - step)
        rep, dg = _relax(system, pos, stress, dataclasses.replace(rs, max_iter=m))
        static = rep.status == 0
        step += rep.iterations
        gamma += dg
        buf.append(_flow_sample(system, pos, e_wall, step, step * rs.dt, gamma))
        if len(buf) >= 200:
            _write_flow(writer, buf)
            if progress is not None:
                progress({"t": step * rs.dt, "t_end": t_end, "strain": gamma})
    _write_flow(writer, buf, (step, step * rs.dt, pos), params.L)
    writer.finish({"static": static, "t_final": step * rs.dt, "strain_final": gamma})
    return path


def _flow_sample(system, pos, e_wall, step, t, gamma):
    e, s, P = _measure(system, pos, e_wall)
    return step, t, gamma, e, s, P


def _write_flow(writer, buf, last_frame=None, L=None):
    """Append the buffered samples (and a frame) and empty the buffer."""
    if buf:
        a = np.array(buf)
        vals = dict(zip(FLOW_SERIES, a[:, 2:].T))
        writer.append(a[:, 0].astype(np.int64), a[:, 1], vals)
    if last_frame is not None:
        step, t, pos = last_frame
        writer.append([], [], {k: [] for k in FLOW_SERIES}, ([step], [t], _frame(pos, L)))
    buf.clear()
