"""``avalanche table1``: the paper's Table I and Fig. 9 from steady-shear runs.

Runs (or reuses) one steady-shear run per N and seed at rate 1e-5, phi = 1, w = 0.75 to the
paper's total strains times ``--strain-scale``, through a Dask LocalCluster (one
single-threaded worker process per core), an existing scheduler (``--scheduler ADDRESS``) or
in this process (``--scheduler serial``).  Then per N (seeds pooled): the Table I row with
block-bootstrap errors, printed beside the paper's with the difference in units of our
error; the Fig. 9 density; the power law with exponential cutoff fitted per N and pooled,
with parametric-bootstrap intervals.

Example::

    avalanche table1 --strain-scale 0.1                 # a tenth of the paper's strains
    avalanche table1                                    # the paper's strains (wall times: data/results/)
    avalanche table1 --sizes 6 12 --seeds 4 --strain-scale 0.25
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from simcore.settings import DEFAULT_DT, INTEGRATORS, LOCAL_STEPS_MIN_BUBBLES, SLOW_RATE, ShearDrive, check_positive

from .cli import UsageError, add_overwrite_argument, check_output_dir, check_outputs, check_scheduler
from .progress import note

__all__ = ["register", "run", "TABLE1_TOL"]

#: the tolerance of an error-controlled integrator in Table I's runs when ``--tol`` is not given (the
#: steady-shear default is ``simcore.settings.DEFAULT_TOL``): the loosest tried at which ``rkc`` follows the
#: fixed step's trajectory up to N = 18 as closely as at tighter ones, on three seeds (docs/numerics.md,
#: "Table I with rkc")
TABLE1_TOL = 2e-5


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "table1", help="reproduce Table I and Fig. 9 (avalanche statistics at steady shear)",
        description="Steady-shear runs at rate 1e-5, phi = 1, w = 0.75 for N = 6, 12, 18, 30, "
                    "their event statistics with bootstrap errors beside the paper's Table I, "
                    "the Fig. 9 density and the cutoff power-law fits (docs/reproduction.md).")
    p.add_argument("--sizes", type=int, nargs="+", default=[6, 12, 18, 30], metavar="N",
                   help="system sizes N (default 6 12 18 30)")
    p.add_argument("--seeds", type=int, default=1, metavar="K",
                   help="realisations per N, seeds SEED0 .. SEED0+K-1, pooled (default 1)")
    p.add_argument("--seed0", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--strain-scale", type=float, default=1.0, metavar="F",
                   help="multiply the paper's total strains (116, 40, 22.8, 11.2) by F (default 1)")
    p.add_argument("--rate", type=float, default=1e-5, help="strain rate (default 1e-5)")
    p.add_argument("--integrator", default=None, choices=list(INTEGRATORS),
                   help=f"default: the steady-shear default at --rate (rkc at tol {TABLE1_TOL:g} for rates "
                        f"<= {SLOW_RATE:g}, trapezoid-jacobi at dt {DEFAULT_DT['steady-shear']} above; docs/numerics.md)")
    p.add_argument("--dt", type=float, default=None,
                   help=f"step of a fixed-step --integrator (tau_d; default {DEFAULT_DT['steady-shear']}); each run's "
                        "stability guard refuses a step above its bound before the run starts")
    p.add_argument("--local-steps", action=argparse.BooleanOptionalAction, default=None,
                   help="rkc with local substeps (docs/numerics.md, 'Local substeps'); default: local steps for "
                        f"N >= 24 ({LOCAL_STEPS_MIN_BUBBLES} or more bulk bubbles: N = 30 of the paper's), one global step below")
    p.add_argument("--tol", type=float, default=None,
                   help=f"tolerance of an error-controlled --integrator (rkc, rosenbrock, rosenbrock3; default {TABLE1_TOL:g})")
    p.add_argument("--skip-strain", type=float, default=0.0, metavar="S",
                   help="discard the first S of strain of every run (default 0, as the paper)")
    p.add_argument("--runs-dir", default=os.path.join("data", "results", "runs"),
                   help="where run files live (default data/results/runs)")
    p.add_argument("--out-dir", default=os.path.join("data", "results"),
                   help="where table1.csv, table1_fits.csv, fig9.png go (default data/results)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, or 'serial' to run here without Dask "
                        "(default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="B",
                   help="block-bootstrap replicates of the table errors (default 1000)")
    p.add_argument("--blocks", type=int, default=40, help="strain blocks of the bootstrap (default 40)")
    p.add_argument("--fit-bootstrap", type=int, default=200, metavar="B",
                   help="parametric-bootstrap replicates of the tau, x_c intervals (default 200)")
    p.add_argument("--seed", type=int, default=12345, help="seed of the bootstraps")
    p.add_argument("--no-figure", action="store_true", help="skip fig9.png")
    add_overwrite_argument(p)
    p.set_defaults(func=run)


def outputs(args) -> list[str]:
    """The files the command writes into ``--out-dir``."""
    return ["table1.csv", "table1_fits.csv"] + ([] if args.no_figure else ["fig9.png"])


def _check(args):
    """Refuse bad options before any work; the integrator settings of each size N."""
    from simcore.system import SystemParams

    if not args.sizes or any(n < 3 for n in args.sizes):
        raise UsageError("--sizes must list N >= 3")
    if len(set(args.sizes)) != len(args.sizes):
        raise UsageError("--sizes lists an N twice")
    if args.seeds < 1:
        raise UsageError("--seeds must be >= 1")
    if not (args.strain_scale > 0 and np.isfinite(args.strain_scale)):
        raise UsageError("--strain-scale must be > 0")
    try:
        ShearDrive(rate=args.rate)
    except ValueError as exc:
        raise UsageError(f"--rate: {exc}") from None
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be >= 1")
    if args.bootstrap < 0 or args.fit_bootstrap < 0:
        raise UsageError("bootstrap replicates must be >= 0")
    check_positive("--skip-strain", args.skip_strain, allow_zero=True)
    settings = {n: _settings(args, SystemParams(n=n).n_bulk) for n in args.sizes}  # local steps by size
    check_output_dir(args.out_dir)
    check_outputs(args.out_dir, outputs(args), args.overwrite)
    check_output_dir(args.runs_dir, "runs directory")
    check_scheduler(args.scheduler)
    return settings


class _Analyse:
    """The sweep's progress callback: prints each finished run and hands a size to the :class:`Table1Builder`
    once all of its runs are written and a core is free (fewer runs going on than this machine's cores; at
    once with ``--scheduler serial`` or a scheduler address, whose workers are not this machine's cores), so
    the analysis of the small sizes overlaps the largest run.  An analysis that fails during the sweep stops
    the analyses there, not the sweep: its size is analysed again by :meth:`rest`, after every run, where the
    error is raised as before."""

    def __init__(self, tasks, builder, scheduler, workers):
        self.builder, self.sizes = builder, {}
        for t in tasks:
            self.sizes.setdefault(t.params.n, []).append(t.path)
        self.left = {n: len(v) for n, v in self.sizes.items()}
        self.failed: set[int] = set()
        self.done: set[int] = set()
        self.n_of = {t.path: t.params.n for t in tasks}
        self.cpus = os.cpu_count() or 1
        self.workers = (workers or self.cpus) if scheduler is None else None
        self.stopped = False

    def __call__(self, k, total, res):
        from .sweep import _print_progress

        _print_progress(k, total, res)
        n = self.n_of[res.path]
        self.left[n] -= 1
        if res.status == "failed":
            self.failed.add(n)
        going = min(total - k, self.workers) if self.workers is not None else 0
        if self.stopped or going >= self.cpus:
            return
        for m in sorted(self.left):
            if self.left[m] == 0 and m not in self.failed and m not in self.done:
                try:
                    self._add(m, self.sizes[m])
                except Exception:  # raised again by rest(), once every run is written
                    self.stopped = True
                    return

    def _add(self, n, paths):
        note(f"table1: N = {n}: events, bootstrap and fit")
        self.builder.add(n, paths)
        self.done.add(n)

    def rest(self, paths: dict):
        """Every size of ``paths`` (its runs that did not fail) not handed over yet."""
        for n in sorted(paths):
            if n not in self.done:
                self._add(n, paths[n])


def _settings(args, bubbles=None):
    """The integrator settings of a run of ``bubbles`` bulk bubbles, checked before any work: the steady-shear
    default at ``--rate``, its error-controlled schemes at :data:`TABLE1_TOL` unless ``--tol`` is given."""
    from simcore.settings import TOLERANCE_INTEGRATORS, default_settings

    try:
        st = default_settings(2, protocol="steady-shear", rate=args.rate, integrator=args.integrator, tol=args.tol,
                              dt=args.dt, local_steps=getattr(args, "local_steps", None), bubbles=bubbles)
        if getattr(args, "local_steps", None) is False and st.integrator != "rkc":
            raise ValueError(f"--no-local-steps does not apply to integrator {st.integrator!r} (only to rkc)")
        if args.tol is None and st.integrator in TOLERANCE_INTEGRATORS:
            st = dataclasses.replace(st, tol=TABLE1_TOL)
        return st
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from . import reproduce as rp
    from .sweep import run_sweep, summarize

    settings = _check(args)
    seeds = list(range(args.seed0, args.seed0 + args.seeds))
    tasks = [dataclasses.replace(t, settings=settings[t.params.n])
             for t in rp.shear_tasks(args.runs_dir, args.sizes, seeds=seeds, strain_scale=args.strain_scale,
                                     rate=args.rate)]
    t0 = time.perf_counter()
    print(f"table1: {len(tasks)} steady-shear runs (N = {', '.join(map(str, sorted(args.sizes)))}; "
          f"seeds {seeds[0]}..{seeds[-1]}; strain scale {args.strain_scale:g}) in {args.runs_dir}",
          flush=True)
    note(f"table1: per N, its events, block bootstrap ({args.bootstrap} replicates) and fit "
         f"({args.fit_bootstrap} replicates) once its runs are written and a core is free")
    builder = rp.Table1Builder(skip_strain=args.skip_strain, n_boot=args.bootstrap, n_blocks=args.blocks,
                               fit_boot=args.fit_bootstrap, rng=args.seed)
    analyse = _Analyse(tasks, builder, args.scheduler, args.workers)
    results = run_sweep(tasks, scheduler=args.scheduler, workers=args.workers, progress=analyse)
    wall = time.perf_counter() - t0
    print(f"{summarize(results)}; {wall:.1f} s wall (with the analyses done meanwhile)", flush=True)
    failed = [r for r in results if r.status == "failed"]
    for r in failed:
        print(f"FAILED {r.name}: {r.error}")
    paths: dict[int, list[str]] = {}
    for t, r in zip(tasks, results):
        if r.status != "failed":
            paths.setdefault(t.params.n, []).append(t.path)
    if not paths:
        raise UsageError("every run failed; nothing to tabulate")
    analyse.rest(paths)
    if len(paths) > 1:
        note("table1: the pooled fit")
    rows, fits, groups, summaries = builder.result()
    cpu = {}  # the wall time of the runs that wrote the files, skipped ones included (stored in each file)
    for t, r in zip(tasks, results):
        if r.status != "failed":
            cpu[t.params.n] = cpu.get(t.params.n, 0.0) + r.run_wall_s
    rows["rate_param"] = args.rate
    rows["strain_scale"] = args.strain_scale
    rows["run_wall_s"] = [cpu.get(int(n), np.nan) for n in rows["n"]]
    os.makedirs(args.out_dir, exist_ok=True)
    out = os.path.join(args.out_dir, "table1.csv")
    rows.to_csv(out, index=False)
    fits.to_csv(os.path.join(args.out_dir, "table1_fits.csv"), index=False)
    ref = rp.read_reference("table1")
    cmp = rp.compare_table(rows, ref)
    print("\nTable I: ours (block-bootstrap standard error) beside Durian (1997)")
    print(rp.format_comparison(cmp))
    if len(fits):
        print("\nP(dE/E_b) ~ x^-tau exp(-x/x_c) on the whole range (95% parametric-bootstrap intervals);"
              "\npaper: tau = 0.70 +- 0.05 below the mean, exp(-0.2 x) above (x_c = 5)")
        for _, f in fits.iterrows():
            if "tau" not in f or not np.isfinite(f.get("tau", np.nan)):
                print(f"  {f['label']}: {int(f['n_events'])} events, too few to fit")
                continue
            print(f"  {f['label']:>8}: {int(f['n_events']):5d} events  tau = {f['tau']:.3f} "
                  f"[{f['tau_lo']:.3f}, {f['tau_hi']:.3f}]  x_c = {f['x_c']:.3g} "
                  f"[{f['x_c_lo']:.3g}, {f['x_c_hi']:.3g}]  CSN alpha = {f['alpha_csn']:.3f}"
                  f"  lambda(above mean) = {f['lam_above_mean']:.3f}")
    if not args.no_figure and summaries:
        from .cmd_fit import save_figure

        fig = os.path.join(args.out_dir, "fig9.png")
        note("table1: drawing fig9")
        save_figure(fig, groups, summaries)
        print(f"figure: {fig}")
    print(f"table: {out}; total {time.perf_counter() - t0:.1f} s wall")
    return 1 if failed else 0
