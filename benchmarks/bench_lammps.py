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

Usage:  python benchmarks/bench_lammps.py [--steps 20000] [-o benchmarks/results/lammps.csv]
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

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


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
timestep {dt}
thermo 0
run 200
""")
    t0 = time.perf_counter()
    lmp.command(f"run {steps}")
    wall = time.perf_counter() - t0
    lmp.close()
    return wall / steps / n * 1e9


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
    ap.add_argument("-o", "--output", default=os.path.join(os.path.dirname(__file__), "results", "lammps.csv"))
    args = ap.parse_args(argv)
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
    os.makedirs(os.path.dirname(args.output), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write("engine,ns_per_particle_step_median,min,max,speedup_vs_lammps\n")
        for k, v in res.items():
            med = statistics.median(v)
            print(f"{k:>34}: {med:7.1f} ns/particle-step (min {min(v):.1f}, max {max(v):.1f}); "
                  f"LAMMPS / this = {base / med:.2f}")
            fh.write(f"{k},{med:.2f},{min(v):.2f},{max(v):.2f},{base / med:.3f}\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
