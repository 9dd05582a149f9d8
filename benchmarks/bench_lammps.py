"""Side-by-side with LAMMPS: ns per particle-step of the same overdamped harmonic step.

LAMMPS (serial, ``pair_style harmonic/cut``, ``fix brownian ... rng none``:
r += dt F / gamma with the noise switched off, the overdamped harmonic step;
this LAMMPS refuses temperature 0, and ``rng none`` is its noiseless form) on 900
monodisperse discs (R = 1) in a periodic 2-D box at phi = 0.9, against this
project's explicit Euler, the paper's block trapezoid (both with the vector
and the scalar force kernel) and the fixed-step 'trapezoid-jacobi' on a 30 x 30
system at phi = 0.9 (w = 0.75, walls, equilibrated).  Runs alternate (LAMMPS,
ours, ours, ..., LAMMPS, ...) so that all see the same machine load; figures
are medians of 5.

Needs the ``bench`` extra (``pip install -e .[bench]``).  LAMMPS' pip wheel
links the MPICH library shipped in the virtual environment's ``lib/``; it is
loaded here first so that no LD_LIBRARY_PATH is needed.

``--table1``: Table I's time to solution.  ``avalanche table1`` (the project's default
integrator at the paper's rate, two Dask workers, kernels compiled beforehand) is timed, and
LAMMPS' explicit Euler at ``--dt`` (0.2 tau_d) is costed on each size's own equilibrated
packing (:func:`lammps_scene`: the same positions and walls, radii in eight classes) per
particle-step, times the particles and the steps of the paper's strain; the LAMMPS total is
given serial and on two cores (the four runs placed longest first), beside this project's wall.

Usage:  python benchmarks/bench_lammps.py [--steps 20000] [-o benchmarks/results/lammps.csv]
        python benchmarks/bench_lammps.py --table1 --repeats 1 [--strain-scale 1]
"""
from __future__ import annotations

import argparse
import ctypes
import glob
import math
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


DEFAULT_OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "lammps.csv")


def load_lammps():
    for lib in glob.glob(os.path.join(sys.prefix, "lib", "libmpi.so*")):
        try:
            ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
            break
        except OSError:
            pass
    import lammps

    return lammps


def lammps_run(lammps, n, phi, steps, dt):
    L = math.sqrt(math.pi * n / phi)
    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    lmp.commands_string(f"""
units lj
dimension 2
atom_style atomic
boundary p p p
region box block 0 {L} 0 {L} -0.5 0.5
create_box 1 box
create_atoms 1 random {n} 4821 box overlap 1.6
mass 1 1.0
pair_style harmonic/cut
pair_coeff 1 1 0.25 2.0
neighbor 0.3 bin
neigh_modify every 1 delay 0 check yes
fix 1 all brownian 1.0 1234 gamma_t 1.0 rng none
fix 2 all enforce2d
""")
    return _ns_per_particle_step(lmp, steps, n, dt)


def _ns_per_particle_step(lmp, steps, n, dt):
    """Run 200 steps of ``dt`` to warm up, then time ``steps`` of them: ns per particle-step (closes ``lmp``)."""
    lmp.commands_string(f"timestep {dt}\nthermo 0\nrun 200\n")
    t0 = time.perf_counter()
    lmp.command(f"run {steps}")
    wall = time.perf_counter() - t0
    lmp.close()
    return wall / steps / n * 1e9


def _lammps_system(lammps, system, cls, rc):
    """A LAMMPS instance holding ``system``: the same positions in the same box (x periodic, y bounded), atom
    ``k`` of type ``cls[k] + 1``, each pair of types with cutoff ``rc[a] + rc[b]`` and ``harmonic/cut``
    ``k = 1 / (2 (rc_a + rc_b))`` (the force ``xi / (R_a + R_b)`` of Eq. 1); the groups ``bulk``, ``bottom``,
    ``top`` and ``walls``, the wall-wall pairs excluded (the model's list has none: their springs move
    with the walls, a constant energy)."""
    pos, R, nb, nw = system.pos, system.radius, system.n_bulk, system.n_wall
    L, H = system.L, system.H
    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    lmp.commands_string(f"""
units lj
dimension 2
atom_style atomic
atom_modify map array
boundary p f p
region box block 0 {L} {-3.0} {H + 3.0} -0.5 0.5
create_box {rc.size} box
mass * 1.0
pair_style harmonic/cut
""")
    lmp.commands_list([f"pair_coeff {a + 1} {b + 1} {0.5 / (rc[a] + rc[b])} {rc[a] + rc[b]}"
                       for a in range(rc.size) for b in range(a, rc.size)])
    x = np.zeros((R.size, 3))
    x[:, 0] = np.mod(pos[:, 0], L)
    x[:, 1] = pos[:, 1]
    lmp.create_atoms(R.size, list(range(1, R.size + 1)), [int(c) + 1 for c in cls], x.ravel().tolist())
    lmp.commands_string(f"""
neighbor 0.3 bin
neigh_modify every 1 delay 0 check yes
group bulk id 1:{nb}
group bottom id {nb + 1}:{nb + nw}
group top id {nb + nw + 1}:{nb + 2 * nw}
group walls union bottom top
neigh_modify exclude group walls walls
fix 1 bulk brownian 1.0 1234 gamma_t 1.0 rng none
""")
    return lmp


def lammps_scene(lammps, system, steps, dt, rate, types=8):
    """LAMMPS ns per particle-step on one of this project's equilibrated systems.

    :func:`_lammps_system` with the radii in ``types`` classes of equal count (each class's mean radius),
    the bulk stepped by ``fix brownian ... rng none`` (``r += dt F``), the walls moved by ``fix move`` at
    ``-+ rate H / 2``.  LAMMPS has no mean-field drag against the affine flow, so the bulk follows the
    walls only through the contacts: the cost of a step is the same, the trajectory is not.
    """
    R = system.radius
    order = np.argsort(R, kind="stable")
    cls = np.empty(R.size, np.int64)
    cls[order] = np.arange(R.size) * types // R.size
    rc = np.array([R[cls == a].mean() for a in range(types)])
    lmp = _lammps_system(lammps, system, cls, rc)
    v = 0.5 * rate * system.H
    lmp.commands_string(f"""
fix 2 bottom move linear {-v} 0 0
fix 3 top move linear {v} 0 0
fix 4 all enforce2d
""")
    return _ns_per_particle_step(lmp, steps, R.size, dt)


def lammps_relaxation(lammps, system, dt, times):
    """LAMMPS' explicit Euler on a relaxation with the walls held: the bulk positions at each of ``times``.

    At rate 0 the mean-field drag has no affine flow to drag against, so ``fix brownian ... rng none``
    on the bulk (``r += dt F``) is this project's 'euler' step: one atom type per bubble
    (:func:`_lammps_system` with the exact radii), the walls not integrated.  Each output time is reached
    by the steps ``simcore.runner.Runner.advance(until=t)`` takes: steps of ``dt`` while the sum of the
    steps stays at or below it, then one step of what is left, if anything (the same floating-point
    sums).  Returns (wall seconds of LAMMPS' ``run`` commands, each one's setup included, steps, the bulk
    positions (nb, 2) at each time, wrapped into the box).
    """
    nb = system.n_bulk
    lmp = _lammps_system(lammps, system, np.arange(system.radius.size), system.radius)
    lmp.commands_string(f"fix 4 all enforce2d\nthermo 0\ntimestep {dt}\n")
    wall, steps, t, out = 0.0, 0, 0.0, []
    for target in times:
        full = 0
        while t + dt <= target:  # the runner's clock: t + h, the last step clipped to land on the target
            t += dt
            full += 1
        rest = target - t
        cmds = ([f"run {full} post no"] if full > 0 else [])
        cmds += [f"timestep {rest}", "run 1 post no", f"timestep {dt}"] if rest > 0.0 else []
        t0 = time.perf_counter()
        for c in cmds:
            lmp.command(c)
        wall += time.perf_counter() - t0
        steps += full + (1 if rest > 0.0 else 0)
        t = float(target)
        x = np.ctypeslib.as_array(lmp.gather_atoms("x", 1, 3)).reshape(-1, 3)
        out.append(x[:nb, :2].copy())
    lmp.close()
    return wall, steps, out


def table1(args, lammps):
    """Table I's time to solution: ``avalanche table1`` (this project's default at the paper's rate) timed,
    against LAMMPS' Euler at ``--dt`` costed per particle-step on each size's own packing in the same run."""
    import subprocess
    import tempfile

    from avalanche.reproduce import PAPER_STRAINS
    from simcore.minimize import equilibrate
    from simcore.system import SystemParams, build_system

    from bench_step import cpu_model

    rate = 1e-5
    systems = {}
    for n in PAPER_STRAINS:
        systems[n] = build_system(SystemParams(n=n, phi=1.0, w=0.75, seed=0))
        equilibrate(systems[n])
    cli = [sys.executable, "-m", "avalanche.cli", "table1", "--no-figure", "--strain-scale", str(args.strain_scale)]
    with tempfile.TemporaryDirectory() as tmp:
        # compile outside the timing (a tiny run of every size fills the cache)
        subprocess.run(cli[:-1] + ["0.002", "--runs-dir", f"{tmp}/warm", "--out-dir", f"{tmp}/warm"], check=True,
                       capture_output=True)
        ns = {n: [] for n in systems}
        ours = []
        for _ in range(args.repeats):
            for n, s in systems.items():
                ns[n].append(lammps_scene(lammps, s, args.steps, args.dt, rate))
            t0 = time.perf_counter()
            subprocess.run(cli + ["--runs-dir", f"{tmp}/runs{len(ours)}", "--out-dir", f"{tmp}/out{len(ours)}"],
                           check=True, capture_output=True)
            ours.append(time.perf_counter() - t0)
    rows = []
    for n, s in systems.items():
        steps = PAPER_STRAINS[n] * args.strain_scale / rate / args.dt
        med = statistics.median(ns[n])
        rows.append((n, s.radius.size, med, steps, med * 1e-9 * s.radius.size * steps))
    serial = sum(r[4] for r in rows)
    two = _makespan([r[4] for r in rows], 2)
    med_ours = statistics.median(ours)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; Table I at strain scale {args.strain_scale:g}, rate {rate:g}: LAMMPS Euler "
                 f"at dt {args.dt:g} costed per particle-step (medians of {args.repeats}, {args.steps} steps) "
                 f"against 'avalanche table1' (its default integrator, two workers, compiled beforehand)\n")
        fh.write("n,particles,lammps_ns_per_particle_step,lammps_steps,lammps_s\n")
        for r in rows:
            fh.write(f"{r[0]},{r[1]},{r[2]:.2f},{r[3]:.0f},{r[4]:.1f}\n")
        fh.write(f"# LAMMPS serial {serial:.1f} s, on two cores (longest first) {two:.1f} s; "
                 f"avalanche table1 {med_ours:.1f} s (runs {', '.join(f'{t:.1f}' for t in ours)}); "
                 f"LAMMPS on two cores / this = {two / med_ours:.2f}\n")
    print(open(args.output).read())


def _makespan(jobs, workers):
    """The wall time of ``jobs`` (seconds) on ``workers`` cores, longest first to the least loaded."""
    load = [0.0] * workers
    for j in sorted(jobs, reverse=True):
        load[load.index(min(load))] += j
    return max(load)


def ours_run(system, integrator, steps, dt, kernel="auto"):
    from simcore.integrate import IntegratorSettings, Runner

    r = Runner(system, IntegratorSettings(integrator=integrator, dt=dt, kernel=kernel), rate=1e-4, stride=0)
    r.advance(steps=10)
    t0 = time.perf_counter()
    r.advance(steps=steps)
    wall = time.perf_counter() - t0
    return wall / steps / system.pos.shape[0] * 1e9


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("-o", "--output", default=DEFAULT_OUT)
    ap.add_argument("--table1", action="store_true",
                    help="Table I's time to solution instead (writes benchmarks/results/lammps_table1.csv)")
    ap.add_argument("--dt", type=float, default=0.2, help="LAMMPS' step for --table1")
    ap.add_argument("--strain-scale", type=float, default=1.0, help="of the paper's strains, for --table1")
    args = ap.parse_args(argv)
    if args.table1:
        if args.output == DEFAULT_OUT:
            args.output = os.path.join(os.path.dirname(DEFAULT_OUT), "lammps_table1.csv")
        return table1(args, load_lammps())
    from simcore.minimize import FireSettings, equilibrate
    from simcore.system import SystemParams, build_system

    lammps = load_lammps()
    system = build_system(SystemParams(n=30, phi=0.9, w=0.75, seed=1))
    equilibrate(system, FireSettings(ftol=1e-9))
    ours = [("euler", "vector"), ("euler", "scalar"), ("trapezoid-block", "vector"), ("trapezoid-block", "scalar"),
            ("trapezoid-jacobi", "vector")]
    res = {"lammps brownian (N=900, periodic)": []}
    for integ, kern in ours:
        res[f"ours {integ} {kern} (30x30)"] = []
    for _ in range(args.repeats):
        res["lammps brownian (N=900, periodic)"].append(lammps_run(lammps, 900, 0.9, args.steps, 0.1))
        for integ, kern in ours:
            res[f"ours {integ} {kern} (30x30)"].append(ours_run(system, integ, args.steps, 0.1, kern))
    base = statistics.median(res["lammps brownian (N=900, periodic)"])
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        from bench_step import cpu_model

        fh.write(f"# CPU: {cpu_model()}\n")
        fh.write("engine,ns_per_particle_step_median,min,max,speedup_vs_lammps\n")
        for k, v in res.items():
            med = statistics.median(v)
            print(f"{k:>34}: {med:7.1f} ns/particle-step (min {min(v):.1f}, max {max(v):.1f}); "
                  f"LAMMPS / this = {base / med:.2f}")
            fh.write(f"{k},{med:.2f},{min(v):.2f},{max(v):.2f},{base / med:.3f}\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
