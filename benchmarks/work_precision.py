"""Work-precision diagrams: wall time against error for every integrator, with SciPy's stiff solvers as anchors.

Scenes (w = 0.75, seed 0, equilibrated with ``simcore.minimize.equilibrate``):

``step``  20 x 20 foam at phi = 0.88 (``--phi`` sets the list), affine step
          gamma = 1e-3, then relaxation with the walls fixed to t = 1e4.
          Errors: sigma at t = 1e4 (relative), E(t) on a log grid from t = 1
          to 1e4 (largest relative error, of E and of the excess energy
          E(t) - E_0 over the unstrained packing), sigma at t = 1, 10, 100.
``slow``  12 x 12, phi = 1, rate 1e-5 to strain 0.3.  Errors: the largest
          bulk position error at t_pos = 0.8 t_first (t_first: the first
          energy drop), and the event statistics against the reference (the
          number of energy drops, ``avalanche.events.detect_events``, and a
          two-sample KS test of their sizes dE).
``fast``  12 x 12, phi = 1, rate 1e-2 to strain 0.5.  Errors: the time-averaged
          wall stress (relative; the runner's over every step, SciPy's over
          its dense output) and the final bulk positions (largest).

Schemes: ``simcore.runner.Runner`` with every integrator of
``simcore.settings.INTEGRATORS`` (fixed steps ``dt`` or tolerances ``tol``;
the fixed-step schemes run with ``stability='watch'``, so no bound is
computed inside the timed region, each only at steps below its stability
bound for the starting packing, ``simcore.runner.stable_step``), and
``scipy.integrate.solve_ivp`` with BDF and Radau given the sparse Jacobian
of ``simcore.forces.jacobian_sparse`` (the same matrix assembled with array
operations, :func:`bulk_jacobian`, checked against it) and LSODA given its
dense form, rtol from 1e-3 down, ``atol = ATOL_FACTOR * rtol`` (length
units); the BLAS runs on one thread.  On the step scenes, where the walls are held
and the mean-field drag has no affine flow to drag against, LAMMPS' explicit Euler
(``lammps-euler``, ``fix brownian ... rng none`` with one atom type per bubble,
``bench_lammps.lammps_relaxation``; the ``bench`` extra, left out when it is not
installed) runs the same physics; each of its rows at a step where ``euler`` also ran
notes its largest position difference from it.  The sheared scenes
have no LAMMPS rows: LAMMPS has no drag against the affine flow.  The runner is
timed over its ``advance`` calls after a warm-up run of the same scheme; the
solvers over their ``solve_ivp`` calls, LAMMPS over its ``run`` commands (each one's setup, about
a millisecond, included).  Runs under ``REPEAT_BELOW`` seconds
are timed three times (median).  All values of a run are taken at its
output times: the runner stops there (``advance(until=t)``), ``solve_ivp``
interpolates there (dense output) or restarts there (slow shear's t_pos).

The reference of each scene is its most accurate run (Radau at the smallest
rtol); the row ``reference-check`` gives the difference between the two best
references, i.e. how far the reference itself is converged.

Writes ``benchmarks/results/work_precision_<scene>.csv`` (first line the CPU,
second the scene's facts) and ``docs/figures/work_precision_<scene>.png``
(``--quick``: ``..._quick.csv`` / ``.png``; ``--results-dir`` and
``--figures-dir`` put them elsewhere).

Usage:  python benchmarks/work_precision.py [--scene step|slow|fast|all] [--quick] [--phi 0.88 0.84 1.0]
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import os
import statistics
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread for every solver: small dense solves oversubscribe shared cores

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)
from bench_step import cpu_model  # noqa: E402

from simcore import protocols  # noqa: E402
from simcore.cells import build_pairs  # noqa: E402
from simcore.forces import forces, forces_and_stiffness, jacobian_sparse, wall_stress  # noqa: E402
from simcore.minimize import equilibrate  # noqa: E402
from simcore.runner import BlowUpError, Runner, stable_step  # noqa: E402
from simcore.settings import (ADAPTIVE_INTEGRATORS, BOUNDED_INTEGRATORS, DEFAULT_DT_MAX,  # noqa: E402
                              IntegratorSettings)
from simcore.stability import UnstableStepError  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

#: SciPy's absolute tolerance relative to its rtol (positions are O(10) <R>, so rtol |y| dominates)
ATOL_FACTOR = 1e-2
#: runs shorter than this (s) are timed three times, the median kept
REPEAT_BELOW = 2.0
#: the Verlet skin of the SciPy right-hand side; its list is rebuilt when a bubble moved skin / 2
SCIPY_SKIN = 1.0
#: output grid of the step-strain scene: 5 points per decade from t = 1 to t_end
GRID_PER_DECADE = 5
#: the times at which the step-strain scene reports sigma besides t_end
SIGMA_TIMES = (1.0, 10.0, 100.0)
#: uniform samples of the SciPy dense output for the fast scene's time average of sigma
AVERAGE_SAMPLES = 10_001
#: t_pos of the slow-shear scene as a fraction of the first drop's start
BEFORE_FIRST = 0.8


@dataclasses.dataclass(frozen=True)
class Scene:
    """One benchmark scene: the system, the drive and the schemes to run."""

    name: str
    kind: str  # "step", "slow" or "fast"
    n: int
    phi: float
    rate: float
    t_end: float
    gamma: float = 0.0
    plan: tuple = ()  # (scheme, parameter) pairs
    references: tuple = ()  # the two best references, best first


def scheme_plan(kind, quick):
    """The (scheme, parameter) pairs of a scene: dt for the fixed-step schemes, tol / rtol for the others."""
    if kind == "step":
        fixed = [1.0, 0.5, 0.25, 0.1, 0.05] if not quick else [1.0, 0.25]
        plan = [("euler", dt) for dt in [0.5, 0.25, 0.1, 0.05][: 2 if quick else 4]]
        plan += [(s, dt) for s in ("trapezoid-block", "trapezoid-jacobi") for dt in fixed]
        plan += [("trapezoid", dt) for dt in ([1.0, 0.3, 0.1] if not quick else [1.0])]
        plan += [("lammps-euler", dt) for dt in ([0.4, 0.25, 0.1] if not quick else [0.25])]
    else:
        fixed = [0.4, 0.2, 0.1, 0.05, 0.025] if not quick else [0.2, 0.1]
        plan = [(s, dt) for s in ("euler", "trapezoid-block", "trapezoid-jacobi") for dt in fixed]
        plan += [("trapezoid", dt) for dt in ([1.0, 0.3, 0.1] if not quick else [0.3])]
    plan += [("adaptive", tol) for tol in ([1e-5, 1e-6, 1e-7, 1e-8, 1e-9] if not quick else [1e-5, 1e-7])]
    rtols = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9] if kind != "slow" else [1e-3, 1e-5, 1e-6, 1e-7, 1e-9]
    rtols = rtols if not quick else [1e-4, 1e-6]
    plan += [(m, rt) for m in ("scipy-BDF", "scipy-Radau", "scipy-LSODA") for rt in rtols]
    ros = [1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6, 1e-7] if not quick else [1e-4, 1e-6]
    plan += [("rosenbrock", tol) for tol in ros]
    ros3 = ros + ([3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10] if kind == "step" and not quick else [])
    plan += [("rosenbrock3", tol) for tol in ros3]
    if kind != "step":
        plan += [("rkc", tol) for tol in ros]
    return tuple(plan)


def make_scenes(quick, phis):
    """The scenes of the benchmark (``quick``: smaller plans and looser references, for development)."""
    ref_rt = 1e-9 if quick else 1e-11
    refs = (("scipy-Radau", ref_rt), ("scipy-BDF", ref_rt))
    scenes = [Scene(f"step_phi{phi:g}", "step", 20, phi, 0.0, 1e4, 1e-3, scheme_plan("step", quick), refs)
              for phi in phis]
    scenes.append(Scene("slow", "slow", 12, 1.0, 1e-5, 0.3 / 1e-5, 0.0, scheme_plan("slow", quick), refs))
    scenes.append(Scene("fast", "fast", 12, 1.0, 1e-2, 0.5 / 1e-2, 0.0, scheme_plan("fast", quick), refs))
    return scenes


# -- the system -------------------------------------------------------------------------------------------

def prepare(scene):
    """The equilibrated system of ``scene`` (stepped for the step strain), its wall energy and E_0."""
    system = build_system(SystemParams(n=scene.n, phi=scene.phi, w=0.75, seed=0))
    equilibrate(system)
    e_wall = protocols.wall_energy(system)
    e0 = Field(system, 0.0).observe(0.0, system.pos[:system.n_bulk].ravel())[0] + e_wall
    if scene.gamma:
        system.pos[:, 0] += scene.gamma * (system.pos[:, 1] - 0.5 * system.H)
    return system, e_wall, e0


class Field:
    """The mean-field velocities of the bulk, ``v_i = F_i + rate (y_i - H/2) x_hat``, for SciPy.

    The state is the flattened bulk positions (unwrapped); the walls sit at
    their start ``-+ rate H / 2 t``.  Forces come from
    ``simcore.forces.forces`` on a Verlet list (skin ``SCIPY_SKIN``) rebuilt
    whenever a bubble moved more than half the skin from the last build.
    """

    def __init__(self, system, rate):
        self.system, self.rate = system, float(rate)
        self.pos0 = np.ascontiguousarray(system.pos, dtype=np.float64).copy()
        self.nb, self.L, self.H = system.n_bulk, system.L, system.H
        self.group = system.role.astype(np.int8)
        self.wall_v = 0.5 * self.rate * self.H * system.role.astype(np.float64)
        self.f = np.zeros_like(self.pos0)
        self.ref = None
        self.rebuilds = 0

    def positions(self, t, y):
        """All positions at time ``t`` for bulk state ``y``."""
        pos = self.pos0.copy()
        pos[:, 0] += self.wall_v * t
        pos[: self.nb] = y.reshape(self.nb, 2)
        return pos

    def pairs(self, pos):
        """The Verlet list, rebuilt when a bubble moved more than half the skin since the last build."""
        if self.ref is None or np.max(np.abs(pos - self.ref)) > 0.5 * SCIPY_SKIN:
            wrapped = pos.copy()
            wrapped[:, 0] %= self.L
            self.pi, self.pj = build_pairs(wrapped, self.system.radius, self.L, SCIPY_SKIN, self.group)
            self.ref = pos
            self.rebuilds += 1
        return self.pi, self.pj

    def __call__(self, t, y):
        pos = self.positions(t, y)
        pi, pj = self.pairs(pos)
        forces(pos, self.system.radius, pi, pj, self.L, 2.0, self.f)
        v = self.f[: self.nb].copy()
        v[:, 0] += self.rate * (pos[: self.nb, 1] - 0.5 * self.H)
        return v.ravel()

    def jac(self, t, y):
        """The sparse Jacobian of the bulk velocities (affine term included; :func:`bulk_jacobian`)."""
        pos = self.positions(t, y)
        pi, pj = self.pairs(pos)
        return bulk_jacobian(pos, self.system.radius, pi, pj, self.L, self.rate, self.nb)

    def jac_dense(self, t, y):
        return self.jac(t, y).toarray()

    def observe(self, t, y):
        """``(E without the wall springs, sigma)`` at ``(t, y)``."""
        pos = self.positions(t, y)
        pi, pj = self.pairs(pos)
        e = forces(pos, self.system.radius, pi, pj, self.L, 2.0, self.f)
        return e, wall_stress(self.f, self.system.role)[0]


def bulk_jacobian(pos, radius, pi, pj, L, rate, nb):
    """``simcore.forces.jacobian_sparse(..., rate, dofs=range(nb))`` assembled with array operations.

    The same matrix (the stiffness blocks of ``forces_and_stiffness``, the
    affine ``d v_x / d y = rate``) without the per-contact Python loop, so that
    the SciPy anchors are not charged for the assembly; :func:`check_jacobian`
    compares the two.
    """
    import scipy.sparse as sp

    m = pi.size
    kb, contact = np.zeros((m, 2, 2)), np.zeros(m, np.bool_)
    forces_and_stiffness(pos, radius, pi, pj, L, 2.0, np.zeros(pos.shape), kb, contact)
    i, j, kb = pi[contact], pj[contact], kb[contact].reshape(-1, 4)
    a, b = np.repeat(np.arange(2), 2), np.tile(np.arange(2), 2)
    p = np.concatenate([i, j, i, j])[:, None]
    q = np.concatenate([i, j, j, i])[:, None]
    v = np.concatenate([kb, kb, -kb, -kb])
    keep = ((p < nb) & (q < nb)).ravel()
    rows, cols = (2 * p + a)[keep].ravel(), (2 * q + b)[keep].ravel()
    vals = v[keep].ravel()
    if rate:
        rows = np.concatenate([rows, 2 * np.arange(nb)])
        cols = np.concatenate([cols, 2 * np.arange(nb) + 1])
        vals = np.concatenate([vals, np.full(nb, float(rate))])
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * nb, 2 * nb))


def check_jacobian(system, rate):
    """The largest difference between :func:`bulk_jacobian` and ``jacobian_sparse`` at the starting packing."""
    pos, nb = system.pos, system.n_bulk
    pi, pj = build_pairs(pos, system.radius, system.L, SCIPY_SKIN, system.role.astype(np.int8))
    mine = bulk_jacobian(pos, system.radius, pi, pj, system.L, rate, nb)
    ref = jacobian_sparse(pos, system.radius, pi, pj, system.L, 2.0, rate, dofs=np.arange(nb))
    return float(abs(mine - ref).max())


# -- one run ----------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Run:
    """What one run gives: its outputs, wall time, step count and a note of its counters."""

    scheme: str
    param: float
    wall: float = math.nan
    steps: int = 0
    extra: str = ""
    out: dict = dataclasses.field(default_factory=dict)
    failed: str = ""


def output_times(scene, t_pos=None):
    """The times at which a run of ``scene`` stops (or is interpolated): grid, t_pos or the end."""
    if scene.kind == "step":
        k = int(round(GRID_PER_DECADE * math.log10(scene.t_end)))
        return np.unique(np.concatenate([np.logspace(0, math.log10(scene.t_end), k + 1), SIGMA_TIMES]))
    if scene.kind == "slow":
        return np.array([t_pos, scene.t_end])
    return np.array([scene.t_end])


def settings_for(scheme, param, scene=None):
    """``IntegratorSettings`` of a runner scheme: ``param`` is dt (fixed step) or tol (first step 1e-3, the
    longest step the scene's protocol's, ``simcore.settings.DEFAULT_DT_MAX``)."""
    if scheme in ADAPTIVE_INTEGRATORS:
        protocol = "step-strain" if scene is not None and scene.kind == "step" else "steady-shear"
        return IntegratorSettings(integrator=scheme, tol=param, dt=1e-3, dt_max=DEFAULT_DT_MAX[protocol])
    return IntegratorSettings(integrator=scheme, dt=param, stability="watch")


def recording(scene):
    """``(stride, extrema)`` of the runner: every step for the fast scene's average, extrema for events."""
    return {"step": (0, False), "slow": (0, True), "fast": (1, True)}[scene.kind]


def runner_once(scene, system, e_wall, scheme, param, times):
    """One timed runner run; returns (wall, runner, per-output samples, bulk positions at each output)."""
    stride, extrema = recording(scene)
    r = Runner(system, settings_for(scheme, param, scene), rate=scene.rate, e_wall=e_wall, strain0=scene.gamma,
               stride=stride, extrema=extrema, guard=False)
    nb, chunks, snaps = system.n_bulk, [], []
    t0 = time.perf_counter()
    for t in times:
        chunks.append(r.advance(until=float(t)))
        snaps.append(r.unwrapped()[:nb].copy())
    return time.perf_counter() - t0, r, chunks, snaps


def runner_outputs(chunks, snaps):
    """The values at the output times, the whole recorded series and the positions."""
    series = {k: np.concatenate([c[k] for c in chunks]) for k in ("time", "energy", "stress", "step")}
    at = {k: np.array([c[k][-1] for c in chunks]) for k in ("time", "energy", "stress")}
    return {"series": series, "at": at, "positions": snaps}


def timed(once):
    """Call ``once()`` (which returns ``(wall, *outputs)``) once, or three times when it is under
    :data:`REPEAT_BELOW` seconds; returns the median wall time and the last call's outputs."""
    walls = []
    while True:
        wall, *out = once()
        walls.append(wall)
        if len(walls) == 3 or walls[0] >= REPEAT_BELOW:
            return statistics.median(walls), out


def run_runner(scene, system, e_wall, scheme, param, times):
    """A runner scheme at ``param``: timed (median of three when short), with its outputs."""
    try:
        wall, (r, chunks, snaps) = timed(lambda: runner_once(scene, system, e_wall, scheme, param, times))
    except (BlowUpError, UnstableStepError) as exc:
        return Run(scheme, param, failed=type(exc).__name__ + ": " + str(exc).split(";")[0][:120])
    st = r.state
    extra = f"rejected={int(st['rejected'][0])};cg={int(st['cg_iterations'][0])};rebuilds={r.rebuilds}"
    return Run(scheme, param, wall, r.step, extra, runner_outputs(chunks, snaps))


def scipy_once(scene, system, method, rtol, times):
    """One timed ``solve_ivp`` run; returns (wall, list of solutions, field)."""
    from scipy.integrate import solve_ivp

    field = Field(system, scene.rate)
    kw = dict(method=method, rtol=rtol, atol=ATOL_FACTOR * rtol,
              jac=field.jac_dense if method == "LSODA" else field.jac)
    y0 = system.pos[: system.n_bulk].ravel().copy()
    t0 = time.perf_counter()
    if scene.kind == "slow":  # every step is kept (events); the run restarts at t_pos
        sols, start = [], 0.0
        for t in times:
            sols.append(solve_ivp(field, (start, float(t)), y0, **kw))
            start, y0 = float(t), sols[-1].y[:, -1].copy()
    else:  # the grid (step strain) or the average (fast shear) is read from the dense output
        sols = [solve_ivp(field, (0.0, scene.t_end), y0, dense_output=True, **kw)]
    wall = time.perf_counter() - t0
    return wall, sols, field


def scipy_outputs(scene, sols, field, e_wall, times):
    """The values at the output times, the series and the positions, from the solutions.

    Slow shear: the series at every step (its events).  Step strain: the
    dense output on the grid.  Fast shear: the dense output on
    ``AVERAGE_SAMPLES`` uniform times (the time average of sigma).
    """
    nb = field.nb
    if scene.kind == "slow":
        ts = np.concatenate([sols[0].t, sols[1].t[1:]])
        ys = np.concatenate([sols[0].y.T, sols[1].y.T[1:]])
    else:
        ts = times if scene.kind == "step" else np.linspace(0.0, scene.t_end, AVERAGE_SAMPLES)
        ys = sols[0].sol(ts).T
    obs = np.array([field.observe(t, y) for t, y in zip(ts, ys)])
    series = {"time": ts, "energy": obs[:, 0] + e_wall, "stress": obs[:, 1]}
    ends = np.searchsorted(ts, times)
    at = {k: v[ends] for k, v in series.items()}
    return {"series": series, "at": at, "positions": [ys[i].reshape(nb, 2) for i in ends]}


def run_scipy(scene, system, e_wall, method, rtol, times):
    """A SciPy method at ``rtol``: timed (median of three when short), with its outputs and counters."""
    wall, (sols, field) = timed(lambda: scipy_once(scene, system, method, rtol, times))
    if not all(s.success for s in sols):
        return Run("scipy-" + method, rtol, failed=sols[-1].message[:120])
    steps = sum(int(s.t.size) - 1 for s in sols)
    nfev, njev, nlu = (sum(int(getattr(s, k)) for s in sols) for k in ("nfev", "njev", "nlu"))
    extra = f"nfev={nfev};njev={njev};nlu={nlu};rebuilds={field.rebuilds}"
    return Run("scipy-" + method, rtol, wall, steps, extra,
               scipy_outputs(scene, sols, field, e_wall, times))


def lammps_module():
    """LAMMPS' Python module (the ``bench`` extra), or None when it is not installed."""
    try:
        from bench_lammps import load_lammps

        return load_lammps()
    except ImportError:
        return None


def run_lammps(system, e_wall, dt, times):
    """LAMMPS' explicit Euler at ``dt`` on the step-strain relaxation (``bench_lammps.lammps_relaxation``):
    timed over its ``run`` commands (median of three when short), the observables at the output times
    evaluated by :meth:`Field.observe` outside the timing."""
    from bench_lammps import lammps_relaxation

    lammps = lammps_module()
    wall, (steps, snaps) = timed(lambda: lammps_relaxation(lammps, system, dt, times))
    field = Field(system, 0.0)
    obs = np.array([field.observe(t, y.ravel()) for t, y in zip(times, snaps)])
    at = {"time": np.asarray(times, float), "energy": obs[:, 0] + e_wall, "stress": obs[:, 1]}
    return Run("lammps-euler", dt, wall, steps, "", {"series": at, "at": at, "positions": snaps})


def run_scheme(scene, system, e_wall, scheme, param, times):
    """Run ``scheme`` (a runner integrator or ``scipy-<method>``) at ``param``."""
    if scheme.startswith("scipy-"):
        return run_scipy(scene, system, e_wall, scheme[len("scipy-"):], param, times)
    if scheme == "lammps-euler":
        return run_lammps(system, e_wall, param, times)
    return run_runner(scene, system, e_wall, scheme, param, times)


def warm_up(scene, system, e_wall, plan):
    """Compile every runner scheme of ``plan`` on a short run (the time loops are cached per stepper)."""
    for scheme in dict.fromkeys(s for s, _ in plan if not s.startswith(("scipy-", "lammps-"))):
        r = Runner(system, settings_for(scheme, 0.05 if scheme not in ADAPTIVE_INTEGRATORS else 1e-5, scene),
                   rate=scene.rate, e_wall=e_wall, strain0=scene.gamma, stride=1, guard=False)
        r.advance(until=2.0)


# -- errors -----------------------------------------------------------------------------------------------

def drops(run, n):
    """The energy drops of a run's series (``avalanche.events.detect_events``, uncensored): sizes dE."""
    from avalanche.events import detect_events

    s = run.out["series"]
    ev = detect_events({"time": s["time"], "energy": s["energy"], "stress": s["stress"]}, n=n)
    return ev


def first_drop(scene, system, e_wall):
    """The start time of the first energy drop under slow shear (trapezoid-jacobi dt = 0.05, until one shows)."""
    r = Runner(system, settings_for("trapezoid-jacobi", 0.05), rate=scene.rate, e_wall=e_wall, stride=0,
               guard=False)
    parts, t = [], 0.0
    while t < scene.t_end:
        t = min(t + 0.02 * scene.t_end, scene.t_end)
        parts.append(r.advance(until=t))
        ev = drops(Run("", 0.0, out={"series": {k: np.concatenate([p[k] for p in parts])
                                                for k in ("time", "energy", "stress")}}), scene.n)
        if len(ev):
            return float(ev["time_start"].iloc[0])
    raise RuntimeError("no energy drop in the slow-shear scene")


def rel(a, b):
    """Largest relative difference of ``a`` against ``b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def step_errors(run, ref, e0, times):
    """Step strain: sigma at the end, E(t) and E(t) - E_0 over the grid, sigma at SIGMA_TIMES (all relative)."""
    a, b = run.out["at"], ref.out["at"]
    cols = {"err_sigma_final": rel(a["stress"][-1], b["stress"][-1]),
            "err_E_grid": rel(a["energy"], b["energy"]),
            "err_dE_grid": rel(a["energy"] - e0, b["energy"] - e0)}
    for t in SIGMA_TIMES:
        k = int(np.argmin(np.abs(times - t)))
        cols[f"err_sigma_t{t:g}"] = rel(a["stress"][k], b["stress"][k])
    cols["err_sigma_t1_10_100"] = max(cols[f"err_sigma_t{t:g}"] for t in SIGMA_TIMES)
    return cols


def slow_errors(run, ref, n):
    """Slow shear: bulk positions at t_pos (largest, <R>), and the drops against the reference's."""
    from scipy.stats import ks_2samp

    mine, theirs = drops(run, n), drops(ref, n)
    ks = ks_2samp(mine["dE"], theirs["dE"]) if len(mine) and len(theirs) else None
    return {"err_pos_tpos": float(np.max(np.abs(run.out["positions"][0] - ref.out["positions"][0]))),
            "n_drops": len(mine), "n_drops_ref": len(theirs),
            "ks_stat": float(ks.statistic) if ks else math.nan, "ks_p": float(ks.pvalue) if ks else math.nan}


def time_average(series):
    """The time average of sigma over the recorded series (trapezoid rule on the recorded times)."""
    t, s = series["time"], series["stress"]
    return float(np.trapezoid(s, t) / (t[-1] - t[0]))


def fast_errors(run, ref):
    """Fast shear: the time-averaged stress (relative) and the final bulk positions (largest, <R>)."""
    return {"err_mean_stress": rel(time_average(run.out["series"]), time_average(ref.out["series"])),
            "err_pos_final": float(np.max(np.abs(run.out["positions"][-1] - ref.out["positions"][-1])))}


def errors(scene, run, ref, ctx):
    """The error columns of ``run`` against ``ref``."""
    if run.failed:
        return {}
    if scene.kind == "step":
        return step_errors(run, ref, ctx["e0"], ctx["times"])
    if scene.kind == "slow":
        return slow_errors(run, ref, scene.n)
    return fast_errors(run, ref)


# -- a scene ----------------------------------------------------------------------------------------------

def stepper_hash():
    """A short hash of the rosenbrock stepper's source (it is being tuned: the CSV says which version ran)."""
    path = os.path.join(ROOT, "simcore", "steppers", "rosenbrock.py")
    with open(path, "rb") as fh:
        return hashlib.sha1(fh.read()).hexdigest()[:10]


def bounds(system):
    """The stability bound of each fixed-step scheme for the scene's starting packing."""
    pi, pj = build_pairs(system.pos, system.radius, system.L, 0.3, system.role.astype(np.int8))
    return {s: stable_step(system.pos, system.radius, pi, pj, system.L, 2.0, system.n_bulk, s)
            for s in BOUNDED_INTEGRATORS}


def context(scene):
    """The system and what the errors need: wall energy, E_0, output times, Euler's bound, t_pos."""
    system, e_wall, e0 = prepare(scene)
    ctx = {"system": system, "e_wall": e_wall, "e0": e0, "bounds": bounds(system),
           "jacobian_check": check_jacobian(system, scene.rate)}
    if scene.kind == "slow":
        ctx["t_first"] = first_drop(scene, system, e_wall)
    ctx["times"] = output_times(scene, BEFORE_FIRST * ctx.get("t_first", 0.0))
    return ctx


def runs_of(scene, ctx, log):
    """Run the references and the plan of ``scene``; returns (references, runs)."""
    system, e_wall, times = ctx["system"], ctx["e_wall"], ctx["times"]
    plan = [(s, p) for s, p in scene.plan if p < ctx["bounds"].get("euler" if s == "lammps-euler" else s, math.inf)]
    if any(s == "lammps-euler" for s, _ in plan) and lammps_module() is None:
        print("  lammps-euler: LAMMPS is not installed (the bench extra), left out", flush=True)
        plan = [(s, p) for s, p in plan if s != "lammps-euler"]
    warm_up(scene, system, e_wall, plan + list(scene.references))
    refs = []
    for scheme, p in scene.references:
        refs.append(run_scheme(scene, system, e_wall, scheme, p, times))
        log(refs[-1], None)
    runs = []
    for scheme, p in plan:
        runs.append(run_scheme(scene, system, e_wall, scheme, p, times))
        log(runs[-1], refs[0])
    check_lammps(runs, system.L)
    return refs, runs


def check_lammps(runs, L):
    """Note in each LAMMPS run's ``extra`` the largest bulk position difference, over its output times, from
    this project's 'euler' at the same step (the same step, so rounding apart the same trajectory)."""
    euler = {r.param: r for r in runs if r.scheme == "euler" and not r.failed}
    for r in runs:
        ours = euler.get(r.param)
        if r.scheme != "lammps-euler" or r.failed or ours is None:
            continue
        diff = 0.0
        for a, b in zip(r.out["positions"], ours.out["positions"]):
            d = a - b
            d[:, 0] -= L * np.round(d[:, 0] / L)
            diff = max(diff, float(np.abs(d).max()))
        r.extra = f"vs_euler_positions={diff:.2g};euler_steps={ours.steps}"


def rows_of(scene, ctx, refs, runs):
    """CSV rows: the reference, the reference check (second-best against best), then every run."""
    rows = [dict(scheme="reference:" + refs[0].scheme, parameter=refs[0].param, wall_s=refs[0].wall,
                 steps=refs[0].steps, extra=refs[0].extra)]
    chk = refs[1]
    rows.append(dict(scheme="reference-check:" + chk.scheme, parameter=chk.param, wall_s=chk.wall,
                     steps=chk.steps, extra=(chk.extra or chk.failed).replace(",", ";"), **errors(scene, chk, refs[0], ctx)))
    for run in runs:  # a failure's message may hold commas: the CSV's cells have none
        rows.append(dict(scheme=run.scheme, parameter=run.param, wall_s=run.wall, steps=run.steps,
                         extra=(run.extra or run.failed).replace(",", ";"), **errors(scene, run, refs[0], ctx)))
    if scene.kind == "slow":
        ev = drops(refs[0], scene.n)
        rows[0].update(n_drops=len(ev))
        ctx["ref_t_first"] = float(ev["time_start"].iloc[0]) if len(ev) else math.nan
    return rows


def write_csv(path, scene, ctx, rows):
    """One CSV per scene: the CPU line, a line of the scene's facts, then the rows."""
    cols = ["scheme", "parameter", "wall_s", "steps"]
    cols += [k for k in dict.fromkeys(k for r in rows[1:] + rows[:1] for k in r) if k not in cols + ["extra"]]
    cols += ["extra"]
    facts = f"scene={scene.name};n={scene.n};phi={scene.phi};rate={scene.rate};t_end={scene.t_end:g}"
    facts += f";gamma={scene.gamma:g};dt_max={settings_for('rosenbrock3', 1e-6, scene).dt_max:g}"
    facts += f";rosenbrock_sha={stepper_hash()};stability_bounds="
    facts += "/".join(f"{k}:{v:.4g}" for k, v in ctx["bounds"].items())
    facts += f";scipy_atol=rtol*{ATOL_FACTOR:g};jacobian_vs_jacobian_sparse={ctx['jacobian_check']:.2g}"
    if "t_first" in ctx:
        facts += f";t_first={ctx['t_first']:.6g};reference_t_first={ctx['ref_t_first']:.6g};t_pos={ctx['times'][0]:.6g}"
    with open(path, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}\n# {facts}\n" + ",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join(_fmt(r.get(c, "")) for c in cols) + "\n")


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


#: the error columns each scene's figure plots, one panel each
PANELS = {"step": ("err_sigma_final", "err_E_grid", "err_dE_grid", "err_sigma_t1_10_100"),
          "slow": ("err_pos_tpos", "ks_stat"), "fast": ("err_mean_stress", "err_pos_final")}


def plot(path, scene, rows):
    """Log-log error against wall time, one line per scheme, one panel per error of the scene."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = PANELS[scene.kind]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.4), squeeze=False)
    schemes = list(dict.fromkeys(r["scheme"] for r in rows if not r["scheme"].startswith("reference")))
    for ax, col in zip(axes[0], panels):
        for k, s in enumerate(schemes):
            pts = [(r["wall_s"], r[col]) for r in rows if r["scheme"] == s and r.get(col, 0) > 0]
            if pts:
                ax.plot(*zip(*pts), marker="os^vD<>ph*XP"[k % 12], color=plt.get_cmap("tab20")(k % 20),
                        ls="--" if s.startswith(("scipy", "lammps")) else "-", label=s)
        ax.set(xscale="log", yscale="log", xlabel="wall time (s)", ylabel=col, title=f"{scene.name}: {col}")
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def log_line(run, ref):
    """A progress line for one run."""
    if run.failed:
        print(f"  {run.scheme:>17} {run.param:<8.3g} FAILED {run.failed}", flush=True)
        return
    print(f"  {run.scheme:>17} {run.param:<8.3g} wall {run.wall:8.3f} s  steps {run.steps:8d}  {run.extra}",
          flush=True)


#: where the CSVs and the figures go unless --results-dir and --figures-dir say otherwise
RESULTS_DIR, FIGURES_DIR = os.path.join(HERE, "results"), os.path.join(ROOT, "docs", "figures")


def run_scene(scene, quick, schemes=None, results_dir=RESULTS_DIR, figures_dir=FIGURES_DIR):
    """Run one scene and write its CSV and figure (``schemes``: only these, beside the references, into files
    named after them)."""
    t0 = time.perf_counter()
    print(f"[{scene.name}] preparing", flush=True)
    ctx = context(scene)
    refs, runs = runs_of(scene, ctx, log_line)
    rows = rows_of(scene, ctx, refs, runs)
    suffix = ("_quick" if quick else "") + ("_" + "-".join(schemes) if schemes else "")
    csv = os.path.join(results_dir, f"work_precision_{scene.name}{suffix}.csv")
    png = os.path.join(figures_dir, f"work_precision_{scene.name}{suffix}.png")
    os.makedirs(os.path.dirname(os.path.abspath(csv)), exist_ok=True)
    os.makedirs(os.path.dirname(os.path.abspath(png)), exist_ok=True)
    write_csv(csv, scene, ctx, rows)
    plot(png, scene, rows)
    print(f"[{scene.name}] wrote {csv} and {png} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return rows


#: the final-stress errors at which ``--frontier`` compares the fastest runs
FRONTIER_ERRORS = (1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7, 3e-8, 1e-8, 3e-9, 1e-9)


def _fastest(rows, err):
    """The fastest of ``rows`` (scheme, parameter, wall, error) whose final-stress error is at most ``err``."""
    ok = [r for r in rows if r[3] <= err]
    return min(ok, key=lambda r: r[2]) if ok else None


def read_results(path):
    """A CSV of this script: ``(its two comment lines, the rows as dicts of strings)``."""
    with open(path) as fh:
        head = [fh.readline(), fh.readline()]
        cols = fh.readline().strip().split(",")
        return head, [dict(zip(cols, line.rstrip("\n").split(","))) for line in fh]


def frontier(paths, out):
    """From step-strain CSVs: at each error of :data:`FRONTIER_ERRORS`, the fastest run of this package and
    the fastest of SciPy's solvers that reach it (final stress), their ratio, whether the references
    resolve that error (it is at least the reference check's own error), and the fastest LAMMPS run that
    reaches it; written to ``out``."""
    lines, cpus = [], []
    for path in paths:
        head, data = read_results(path)
        cols = list(data[0]) if data else []
        cpus.append(head[0].split(":", 1)[1].strip() if head[0].lower().startswith("# cpu:") else "unknown")
        checks = [float(r["err_sigma_final"]) for r in data
                  if r["scheme"].startswith("reference-check") and r.get("err_sigma_final")]
        if "phi=" not in head[1] or "err_sigma_final" not in cols or not checks:
            raise SystemExit(f"{path}: not a step-strain CSV of this script (no phi, final-stress errors or "
                             "reference check)")
        phi, check = float(head[1].split("phi=")[1].split(";")[0]), checks[0]
        runs = [(r["scheme"], float(r["parameter"]), float(r["wall_s"]), float(r["err_sigma_final"]))
                for r in data if not r["scheme"].startswith("reference") and r.get("err_sigma_final")]
        ours = [r for r in runs if not r[0].startswith(("scipy-", "lammps-"))]
        scipy = [r for r in runs if r[0].startswith("scipy-")]
        lammps = [r for r in runs if r[0].startswith("lammps-")]
        for err in FRONTIER_ERRORS:
            a, b, c = _fastest(ours, err), _fastest(scipy, err), _fastest(lammps, err)
            ratio = b[2] / a[2] if a and b else math.nan
            cell = lambda r: f"{r[0]},{r[1]:g},{r[2]:.4g}" if r else ",,"  # noqa: E731
            lines.append(f"{phi:g},{err:g},{cell(a)},{cell(b)},{ratio:.3g},{int(err >= check)},{check:.3g},"
                         f"{cell(c)}")
    with open(out, "w") as fh:
        fh.write(f"# CPU: {'; '.join(sorted(set(cpus)))} (the CSVs': {', '.join(os.path.basename(p) for p in paths)})\n")
        fh.write("phi,err_sigma_final,ours,ours_parameter,ours_wall_s,scipy,scipy_parameter,scipy_wall_s,"
                 "scipy_over_ours,resolved,reference_check_err,lammps,lammps_parameter,lammps_wall_s\n")
        fh.write("\n".join(lines) + "\n")
    print(open(out).read())


def replot(paths, figures_dir=FIGURES_DIR):
    """Draw the figure of each of this script's CSVs again (no runs), beside the figures it writes."""
    for path in paths:
        (_, facts), rows = read_results(path)
        name = facts.split("scene=")[1].split(";")[0]
        rows = [{k: (v if k in ("scheme", "extra") else float(v)) for k, v in r.items() if v} for r in rows]
        scene = Scene(name, name.split("_")[0], 0, 0.0, 0.0, 0.0)
        stem = os.path.splitext(os.path.basename(path))[0]
        png = os.path.join(figures_dir, stem + ".png")
        plot(png, scene, rows)
        print(f"wrote {png}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("step", "slow", "fast", "all"), default="all")
    ap.add_argument("--quick", action="store_true", help="fewer points and looser references (development)")
    ap.add_argument("--phi", type=float, nargs="+", default=[0.88], help="gas fractions of the step scene")
    ap.add_argument("--schemes", nargs="+", default=None, metavar="NAME",
                    help="run only these schemes of each plan (the references always), into "
                         "work_precision_<scene>_<names>.csv")
    ap.add_argument("--frontier", nargs="+", metavar="CSV", default=None,
                    help="no runs: from these step-strain CSVs, the fastest of ours, of SciPy and of LAMMPS at each "
                         "final-stress error, into results/work_precision_frontier.csv")
    ap.add_argument("--results-dir", default=RESULTS_DIR, help="where the CSVs go (default benchmarks/results)")
    ap.add_argument("--figures-dir", default=FIGURES_DIR, help="where the figures go (default docs/figures)")
    ap.add_argument("--replot", nargs="+", metavar="CSV", default=None,
                    help="no runs: draw the figures of these CSVs again, into docs/figures/<CSV name>.png")
    args = ap.parse_args(argv)
    if args.replot:
        replot(args.replot, args.figures_dir)
        return
    if args.frontier:
        frontier(args.frontier, os.path.join(args.results_dir, "work_precision_frontier.csv"))
        return
    for scene in make_scenes(args.quick, args.phi):
        if args.scene in ("all", scene.kind):
            if args.schemes:
                scene = dataclasses.replace(scene, plan=tuple(x for x in scene.plan if x[0] in args.schemes))
            run_scene(scene, args.quick, args.schemes, args.results_dir, args.figures_dir)


if __name__ == "__main__":
    main()
