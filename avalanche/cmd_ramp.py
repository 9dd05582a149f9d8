"""``avalanche ramp``: the constant-stress ramp of paper Sec. V (Fig. 6).

For each realisation (``--seeds K``) and each direction, the packing is equilibrated and the
wall stress raised in steps of ``--stress-step``; each level relaxes by the paper's overdamped
dynamics (``--method fire``: FIRE) until static, and is released once to measure the strain
that remains.  A step-strain run of the same packing gives G for comparison.  Per branch:
G, where reversibility ends, the slips, the largest static strain and the yield-stress
bracket; over the realisations their spread.

Example::

    avalanche ramp                      # 12 x 12, phi = 1, w = 0.75, seed 0, both directions
    avalanche ramp --seeds 4 --json     # four realisations, summary as JSON
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time

import numpy as np
import pandas as pd

from .cli import UsageError, add_sweep_arguments, check_outputs, check_sweep

__all__ = ["register", "run", "ramp_tasks", "analyse_ramp"]

PAPER = {"yield_stress": "slightly below 0.013", "largest_static_strain": "1 to 1.5", "reversible_up_to": 0.03}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ramp", help="reproduce the stress ramp (Fig. 6): static strain vs stress, G, reversibility, yield stress",
        description="Constant-stress ramps in both directions for one or more packings, with the "
                    "paper's overdamped dynamics (docs/rheology.md).")
    add_sweep_arguments(p, "fig6.png")
    p.add_argument("--seeds", type=int, default=1, metavar="K", help="realisations (default 1)")
    p.add_argument("--seed0", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--stress-step", type=float, default=2e-4, help="stress increment (default 2e-4)")
    p.add_argument("--strain-limit", type=float, default=10.0,
                   help="a level flowing farther than this strain ends the ramp (default 10, as the paper)")
    p.add_argument("--method", default="overdamped", choices=["overdamped", "fire"],
                   help="relaxation of each level (default overdamped: the paper's Eq. 3)")
    p.add_argument("--no-release", action="store_true", help="skip the release of each level")
    p.set_defaults(func=run)


def _check(args):
    if args.seeds < 1:
        raise UsageError("--seeds must be >= 1")
    if not (args.stress_step > 0 and args.strain_limit > 0):
        raise UsageError("--stress-step and --strain-limit must be positive")
    check_sweep(args)
    check_outputs(args.out_dir, outputs(args), args.overwrite)


def outputs(args) -> list[str]:
    """The files the command writes into ``--out-dir``."""
    return ["ramp.csv", "ramp_points.csv"] + ([] if args.no_figures else ["fig6.png"])


def ramp_tasks(runs_dir, *, n, phi, w, seeds, seed0, stress_step, strain_limit, method, release=True):
    """Per seed: a ramp task per direction and a step-strain task (G of the same packing)."""
    from simcore.stress import RampSettings
    from simcore.system import SystemParams

    from .reproduce import analyse_step_strain, step_run_path
    from .sweep import Task

    tasks = []
    for seed in range(seed0, seed0 + seeds):
        p = SystemParams(n=n, phi=phi, w=w, seed=seed)
        d = os.path.join(os.fspath(runs_dir), "ramp", f"N{n:02d}", f"w{w:g}")
        for sign, key in ((1.0, "pos"), (-1.0, "neg")):
            tasks.append(Task(name=f"seed{seed}-{key}", protocol="stress-ramp", params=p,
                              path=os.path.join(d, f"phi{phi:.4f}_seed{seed}_{key}_step{stress_step:g}_{method}"
                                                   f"{'' if release else '_norelease'}.h5"),
                              settings=RampSettings(method=method),
                              options=(("stress_step", stress_step), ("strain_limit", strain_limit),
                                       ("signs", (sign,)), ("release", release)),
                              analyse=analyse_ramp))
        tasks.append(Task(name=f"seed{seed}-step", protocol="step-strain", params=p,
                          path=step_run_path(runs_dir, n, w, phi, seed, 1e-5, 1e4),
                          options=(("gamma", 1e-5), ("t_end", 1e4)), analyse=analyse_step_strain))
    return tasks


def analyse_ramp(path) -> dict:
    """The summary of a one-branch ramp file (run in the worker)."""
    from simcore import runfile
    from simcore.stress import ramp_points

    from .rheology import ramp_summary

    attrs = runfile.read_parameters(path)
    (sign, pts), = ramp_points(path).items()
    return {"seed": int(attrs["seed"]), **ramp_summary(pts, attrs, sign)}


def _tables(tasks, results):
    from simcore.stress import ramp_points

    rows, points, g_step = [], [], {}
    for t, r in zip(tasks, results):
        if r.status == "failed":
            print(f"FAILED {r.name}: {r.error}")
        elif t.protocol == "step-strain":
            g_step[t.params.seed] = r.analysis["G"]
        else:
            rows.append({**r.analysis, "wall_s": r.run_wall_s, "path": t.path})
            for sign, pts in ramp_points(t.path).items():
                points.append(pd.DataFrame({"seed": t.params.seed, **pts}))
    df = pd.DataFrame(rows)
    if len(df):
        df["G_step_strain"] = df["seed"].map(g_step)
    return df, (pd.concat(points, ignore_index=True) if points else pd.DataFrame())


def _spread(df) -> dict:
    """Mean and standard deviation over realisations and directions."""
    out = {}
    for k in ("G", "reversible_up_to", "largest_static_strain", "yield_stress_low", "yield_stress_high"):
        x = df[k].to_numpy(float)
        x = x[np.isfinite(x)]
        out[k] = {"mean": float(x.mean()) if x.size else float("nan"),
                  "sd": float(x.std(ddof=1)) if x.size > 1 else float("nan"), "branches": int(x.size)}
    return out


def run(args: argparse.Namespace) -> int:
    """The command; with ``--json`` the tables and progress go to stderr and only the JSON to stdout."""
    if not args.json:
        return _run(args)[0]
    with contextlib.redirect_stdout(sys.stderr):
        code, summary = _run(args)
    print(json.dumps(summary, default=float))
    return code


def _run(args):
    from .sweep import run_sweep, summarize

    _check(args)
    tasks = ramp_tasks(args.runs_dir, n=args.n, phi=args.phi, w=args.w, seeds=args.seeds, seed0=args.seed0,
                       stress_step=args.stress_step, strain_limit=args.strain_limit, method=args.method,
                       release=not args.no_release)
    t0 = time.perf_counter()
    print(f"ramp: {args.seeds} realisation(s) x 2 directions of N = {args.n}, phi = {args.phi:g}, w = {args.w:g} "
          f"({args.method}, stress step {args.stress_step:g}), and a step strain each", flush=True)
    results = run_sweep(tasks, scheduler=args.scheduler, workers=args.workers)
    print(f"{summarize(results)}; {time.perf_counter() - t0:.1f} s wall", flush=True)
    df, points = _tables(tasks, results)
    if not len(df):
        raise UsageError("every ramp failed; nothing to analyse")
    os.makedirs(args.out_dir, exist_ok=True)
    df.drop(columns="path").to_csv(os.path.join(args.out_dir, "ramp.csv"), index=False)
    points.to_csv(os.path.join(args.out_dir, "ramp_points.csv"), index=False)
    cols = ["seed", "direction", "G", "G_step_strain", "reversible_up_to", "largest_static_strain", "slips",
            "yield_stress_low", "yield_stress_high", "stop", "wall_s"]
    print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    spread = _spread(df)
    for k, v in spread.items():
        print(f"{k}: {v['mean']:.4g} (sd {v['sd']:.2g} over {v['branches']} branches)"
              + (f"; paper: {PAPER[k.replace('_low', '').replace('_high', '')]}"
                 if k.replace('_low', '').replace('_high', '') in PAPER else ""))
    if not args.no_figures:
        from simcore.stress import ramp_points

        from .rheology_plots import plot_fig6

        first = df[df["seed"] == args.seed0]
        branches = {f"seed {args.seed0}, {row.direction}": next(iter(ramp_points(row.path).values()))
                    for row in first.itertuples()}
        fig = os.path.join(args.out_dir, "fig6.png")
        plot_fig6(branches, fig)
        print(f"figure: {fig}")
    code = 1 if any(r.status == "failed" for r in results) else 0
    summary = {"branches": df.drop(columns="path").to_dict("records"), "spread": spread, "paper": PAPER,
               "wall_s": time.perf_counter() - t0}
    return code, summary
