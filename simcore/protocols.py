"""The paper's experiments as protocols that write one run file each.

``steady_shear``  walls driven at a constant strain rate (paper Sec. VI)
``step_strain``   an affine step, then relaxation with the walls fixed (Sec. IV)
``stress_ramp``   static strain under a stepwise raised wall stress, both signs (Sec. V;
                  :mod:`simcore.stress`, with the constant-stress flow of Eq. 6-7)

Every protocol builds and equilibrates its system from :class:`SystemParams`
(so a seed fixes every bit), records only what it needs (see each function),
and writes through :mod:`simcore.runfile`.  ``steady_shear`` and
``step_strain`` checkpoint after every chunk and continue bit for bit with
:func:`resume`; ``stress_ramp`` writes each static point as it is reached and
continues an interrupted file from its last one (``resume=True``).
A steady-shear or step-strain run is written beside its target and moved onto
it at its first checkpoint (:func:`simcore.runfile.staging_path`): one that
fails before then leaves an existing target untouched and no file behind.
Ctrl-C in the time loop stops a run after the chunk in hand and its
checkpoint (:mod:`simcore.interrupt`).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time as _time

import numpy as np

from . import config, prewarm, runfile
from .cells import pairs_builder
from .forces import energy as _energy, forces, wall_stress
from .interrupt import DeferredInterrupt
from .runner import BlowUpError, Runner
from .settings import IntegratorSettings, RampDrive, ShearDrive, StepDrive, check_count, default_settings, run_attributes
from .state import checkpoint_fields, from_checkpoint
from .minimize import FireSettings, equilibrate, run_relax
from .system import SystemParams, build_system
from .stress import RAMP_SERIES, stress_ramp  # noqa: F401  (the constant-stress protocols live in simcore.stress)

SERIES = ("elastic_energy", "shear_stress", "pressure", "strain")
PROTOCOLS = ("steady-shear", "step-strain", "stress-ramp")


@dataclasses.dataclass(frozen=True)
class Recording:
    """What a run stores.

    Parameters
    ----------
    stride : int
        Keep every ``stride``-th step besides the extrema of E and sigma (0: extrema only).
    frame_every : int
        Store positions every this many steps (0: only first and last).
    points_per_decade : int
        Log-spaced sampling of step-strain relaxations (from t = 0.01).
    """

    stride: int = 1000
    frame_every: int = 0
    points_per_decade: int = 20

    def __post_init__(self):
        check_count("stride", self.stride)
        check_count("frame_every", self.frame_every)
        check_count("points_per_decade", self.points_per_decade, 1)


def wall_energy(system) -> float:
    """Energy of the frozen springs inside each wall (constant during shear; part of E)."""
    p = system.params
    e = 0.0
    for lo in (p.n_bulk, p.n_bulk + p.n_wall):
        sub = np.ascontiguousarray(system.pos[lo:lo + p.n_wall])
        r = system.radius[lo:lo + p.n_wall]
        pi, pj = pairs_builder(sub.shape[1])(sub, r, p.L, 0.0, np.zeros(p.n_wall, np.int8))
        e += _energy(sub, r, pi, pj, p.L, p.alpha)
    return float(e)


def prepare(params: SystemParams, fire: FireSettings | None = None):
    """Build and equilibrate; returns (system, reports, wall energy)."""
    with config.compiling(prewarm.EQUILIBRATION):
        system = build_system(params)
        reports = equilibrate(system, fire)
        e_wall = wall_energy(system)
    return system, reports, e_wall


def system_parameters(params, protocol, **extra):
    """The run file's parameters of the system and the protocol (every protocol's file holds them)."""
    d = dataclasses.asdict(params)
    d["h_over_l"] = params.h_over_l if params.h_over_l is not None else "default"
    d.update(dim=params.dim, L=params.L, H=params.H, protocol=protocol)
    d.update(extra)
    return d


def _parameters(params, settings, protocol, **extra):
    """:func:`system_parameters` and the time loop's settings."""
    d = system_parameters(params, protocol)
    d.update(run_attributes(settings))
    d.update(extra)
    return d


def _relax_attrs(reports):
    return {f"equilibration_{r.stage.replace(' ', '_')}": json.dumps(
        {"iterations": r.iterations, "residual": r.residual, "energy": r.energy}) for r in reports}


class _Driver:
    """Runs a Runner to ``t_end`` in chunks of about ``chunk_seconds``, appending each."""

    def __init__(self, runner, writer, t_end, progress=None, chunk_seconds=1.0, extra=None):
        self.runner, self.writer, self.t_end = runner, writer, t_end
        self.progress, self.chunk_seconds, self.extra = progress, chunk_seconds, extra or {}

    def checkpoint(self):
        return checkpoint_fields(self.runner)

    def run(self):
        """Advance to ``t_end``; a Ctrl-C stops it after the chunk in hand is written with its
        checkpoint (:class:`simcore.interrupt.DeferredInterrupt`), raising ``KeyboardInterrupt``."""
        with DeferredInterrupt() as interrupt:
            return self._run(interrupt)

    def _run(self, interrupt):
        r = self.runner
        steps = 200
        while r.time < self.t_end:
            t0 = _time.perf_counter()
            try:
                out = r.advance(steps=steps, until=self.t_end, final=False)
            except BlowUpError as err:
                if err.partial is not None:
                    self._write(err.partial)  # keep everything recorded before the failing step
                    # its checkpoint holds the failed step's state: the file says so, and a resume refuses it
                    runfile.annotate(self.writer.path, {"stopped": f"{err}; its series are valid before step {err.valid_until}"})
                raise
            self._write(out)
            dt = _time.perf_counter() - t0
            steps = int(min(max(steps * min(4.0, self.chunk_seconds / max(dt, 1e-6)), 100), 10**8))
            if self.progress is not None:
                self.progress(r)
            interrupt.check()
        return r

    def _write(self, out):
        values = {"elastic_energy": out["energy"], "shear_stress": out["stress"], "pressure": out["pressure"],
                  "strain": out["strain"]}
        frames = (out["frame_step"], out["frame_time"], out["frames"]) if self.writer.frames else None
        self.writer.append(out["step"], out["time"], values, frames, self.checkpoint(), self.extra)


def _runner_protocol(path, params, settings, protocol, rate, t_end, strain0, record, overwrite, progress, fire,
                     grid=None, shift=None, extra_attrs=None, extrema=True):
    settings.check_dim(params.dim)
    runfile.check_target(path, overwrite)
    with prewarm.beside(params, settings):  # a first run: the time loop compiles beside the equilibration
        system, reports, e_wall = prepare(params, fire)
    before = system.pos.copy()
    if shift is not None:
        shift(system)
    frame_every = record.frame_every
    runner = Runner(system, settings, rate=rate, e_wall=e_wall, strain0=strain0, stride=record.stride,
                    frame_every=frame_every if frame_every else 10**18, grid=grid, extrema=extrema)
    attrs = dict(stepper=runner.stepper, stable_step=runner.guard.bound, dt_start=float(runner.state["h"][0]),
                 extrema=extrema, rate=rate, t_end=t_end, strain0=strain0, stride=record.stride, frame_every=frame_every,
                 e_wall=e_wall, minimiser=(fire or FireSettings()).method,
                 minimiser_ftol=(fire or FireSettings()).ftol, **(extra_attrs or {}))
    attrs.update(_relax_attrs(reports))
    # written beside ``path`` and moved onto it at the first checkpoint (runfile.staging_path)
    staged = runfile.staging_path(path)
    try:
        runfile.create(staged, parameters=_parameters(params, settings, protocol, **attrs), radius=system.radius,
                       role=system.role, L=params.L, H=params.H, dim=params.dim, observables=SERIES, frames=True,
                       overwrite=True, equilibrium_position=before)
        writer = runfile.Writer(staged, SERIES, frames=True, publish_to=path)
        _Driver(runner, writer, t_end, progress).run()
        writer.finish(_totals(runner))
    finally:
        runfile.discard_staged(staged)
    return path


def _totals(runner):
    """The run's totals, for the file's parameters."""
    st = runner.state
    return {"steps": runner.step, "rebuilds": runner.rebuilds, "rejected_steps": int(st["rejected"][0]),
            "cg_iterations": int(st["cg_iterations"][0]), "stepper": runner.stepper}


def steady_shear(path, params: SystemParams, settings: IntegratorSettings | None = None, *, rate=ShearDrive.rate, strain=ShearDrive.strain,
                 record: Recording | None = None, overwrite=False, progress=None, fire: FireSettings | None = None):
    """Walls driven at ``+-rate H/2`` to total strain ``strain`` (paper Sec. VI).

    Records E, sigma, P and strain at every extremum of E or sigma and every
    ``record.stride``-th step: the events of the stored series are exactly
    those of the full-resolution series.
    """
    ShearDrive(rate, strain)
    record = record or Recording()
    settings = settings or default_settings(params.dim, rate=rate, bubbles=params.n_bulk, frames=record.frame_every > 0)
    return _runner_protocol(path, params, settings, "steady-shear", rate, strain / rate, 0.0, record, overwrite,
                            progress, fire, extra_attrs={"strain_total": strain})


def step_strain(path, params: SystemParams, settings: IntegratorSettings | None = None, *, gamma=StepDrive.gamma, t_end=StepDrive.t_end,
                record: Recording | None = None, overwrite=False, progress=None, fire: FireSettings | None = None):
    """Affine step ``x -> x + gamma (y - H/2)`` of every bubble, then relaxation with walls fixed (Sec. IV).

    Records on a log-spaced time grid from 0.01 to ``t_end``
    (``record.points_per_decade``; no extrema: those of a relaxation's tail are
    round-off), the equilibrium positions before the step and the positions
    right after it and at the end.
    """
    StepDrive(gamma, t_end)  # first: the default settings' tolerance scales with gamma
    settings = settings or default_settings(params.dim, protocol="step-strain", gamma=gamma)
    record = record or Recording(stride=0)
    grid = log_grid(t_end, record.points_per_decade)

    def shift(system):
        system.pos[:, 0] += gamma * (system.pos[:, 1] - 0.5 * system.H)

    return _runner_protocol(path, params, settings, "step-strain", 0.0, t_end, gamma, record, overwrite, progress,
                            fire, grid=grid, shift=shift, extrema=False,
                            extra_attrs={"gamma": gamma, "points_per_decade": record.points_per_decade})


def resume(path, progress=None):
    """Continue an interrupted steady-shear or step-strain run to its planned end, bit for bit.

    Bit for bit with the same version of the code: a file written before the
    ``kernel`` setting existed (and before the 2-D list order and the vector
    pass) continues with ``kernel='auto'`` from its checkpoint, on the same
    physics but with other summation orders.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path} does not exist")
    params_attrs = runfile.read_parameters(path)
    version, fields, counts, extra = runfile.read_checkpoint(path)
    protocol = params_attrs.get("protocol")
    if protocol not in ("steady-shear", "step-strain"):
        raise runfile.RunFileError(f"{path}: protocol {protocol!r} cannot be resumed")
    if params_attrs.get("complete"):
        raise runfile.RunFileError(f"{path} is already complete")
    if params_attrs.get("stopped"):
        raise runfile.RunFileError(f"{path} stopped at a failed step and cannot be resumed ({params_attrs['stopped']})")
    hol = params_attrs["h_over_l"]
    params = SystemParams(n=int(params_attrs["n"]), phi=float(params_attrs["phi"]), w=float(params_attrs["w"]),
                          dim=int(params_attrs["dim"]), alpha=float(params_attrs["alpha"]),
                          seed=int(params_attrs["seed"]), h_over_l=None if hol == "default" else float(hol),
                          aspect=int(params_attrs.get("aspect", 1)))
    settings = IntegratorSettings(integrator=params_attrs["integrator"], dt=float(params_attrs["dt"]),
                                  tol=float(params_attrs.get("tolerance", IntegratorSettings.tol)),
                                  dt_max=float(params_attrs.get("dt_max", IntegratorSettings.dt_max)),
                                  drag=params_attrs["drag"], beta=float(params_attrs.get("beta", IntegratorSettings.beta)),
                                  skin=float(params_attrs["skin"]), sweeps=int(params_attrs.get("sweeps", 2)),
                                  kernel=str(params_attrs.get("kernel", "auto")),
                                  stability=str(params_attrs.get("stability", "check")),
                                  allow_deep_overlaps=bool(params_attrs.get("allow_deep_overlaps", False)),
                                  local_steps=bool(params_attrs.get("local_steps", False)))
    runfile.truncate_to_checkpoint(path, counts, SERIES, frames=True)
    system = build_system(params)
    t_end = float(params_attrs["t_end"])
    fe = int(params_attrs["frame_every"])
    runner = Runner(system, settings, rate=float(params_attrs["rate"]), e_wall=float(params_attrs["e_wall"]),
                    strain0=float(params_attrs["strain0"]), stride=int(params_attrs["stride"]),
                    frame_every=fe if fe else 10**18, grid=_grid_of(params_attrs),
                    extrema=bool(params_attrs.get("extrema", True)), guard=False)
    runner.restore(*from_checkpoint(version, fields))
    made_by = params_attrs.get("stepper")
    if made_by and made_by != runner.stepper:
        print(f"warning: {path} was run with the stepper {made_by}; it continues with {runner.stepper} "
              "(same physics, not the same bits)", file=sys.stderr)
    writer = runfile.Writer(path, SERIES, frames=True)
    _Driver(runner, writer, t_end, progress).run()
    writer.finish(_totals(runner))
    return path


def log_grid(t_end, points_per_decade):
    """Sample times of a relaxation: log-spaced from 0.01 to ``t_end``."""
    ppd = max(1, int(points_per_decade))
    if t_end <= 0.01:
        return None
    return np.logspace(-2, math.log10(t_end), int(ppd * (math.log10(t_end) + 2)) + 1)


def _grid_of(attrs):
    if attrs.get("protocol") != "step-strain":
        return None
    return log_grid(float(attrs["t_end"]), int(attrs["points_per_decade"]))
