"""``avalanche melt``: the melting transition of paper Sec. IV B (Figs. 1, 4, 5).

For each width (default w = 0.75 and 0.10) and each phi of a grid across the transition, a
new realisation of N x N bubbles (its own seed) is equilibrated, given a step strain
gamma = 1e-5 and relaxed to ``--t-end``.  Each run gives G (late sigma / gamma), P, Z with and
without rattlers, tau_r with its error and whether a rigid cluster (pebble game) joins the
walls.  Then, per width: phi_c and theta of G = A (phi - phi_c)^theta, P = c Z (phi - phi_c),
G = s (Z - Z_c), each with 95 % bootstrap-over-points intervals, and the phi at which a rigid
cluster first spans.  Optionally (``--fractal-n``) cluster-size distributions and the
mass-radius dimension of the largest rigid cluster near phi_c at a larger N.

Example::

    avalanche melt                         # N = 20, 2 widths x 15 phi (its wall time: data/results/)
    avalanche melt --seeds 3 --t-end 3e4   # three realisations per point, longer relaxation
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
import pandas as pd

from simcore.settings import StepDrive

from .cli import UsageError, add_overwrite_argument, check_output_dir, check_outputs, check_scheduler
from .numfmt import fmt_pm
from .progress import note

__all__ = ["register", "run", "fractal_near_transition"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "melt", help="reproduce the melting transition (Figs. 1, 4, 5): G, P, Z, tau_r vs phi",
        description="Step-strain runs across the melting transition for two size "
                    "distributions; G, P, Z, tau_r and rigid clusters per run; fits of phi_c, "
                    "theta, P ~ Z (phi - phi_c) and G ~ Z - Z_c (docs/reproduction.md).")
    p.add_argument("--n", type=int, default=20, help="bubbles per side (default 20, as the paper)")
    p.add_argument("--widths", type=float, nargs="+", default=[0.75, 0.10], metavar="W",
                   help="size-distribution widths (default 0.75 0.10)")
    p.add_argument("--phi", type=float, nargs="+", default=None, metavar="PHI",
                   help="gas fractions (default 15 points 0.80..1.00, denser near 0.84)")
    p.add_argument("--seeds", type=int, default=1, metavar="K",
                   help="realisations per (w, phi), each a new seed (default 1)")
    p.add_argument("--seed0", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--gamma", type=float, default=1e-5, help="step strain (default 1e-5)")
    p.add_argument("--t-end", type=float, default=1e4, help="relaxation time in tau_d (default 1e4)")
    p.add_argument("--runs-dir", default=os.path.join("data", "results", "runs"),
                   help="where run files live (default data/results/runs)")
    p.add_argument("--out-dir", default=os.path.join("data", "results"),
                   help="where melt.csv, melt_fits.csv and the figures go (default data/results)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, or 'serial' (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--bootstrap", type=int, default=500, metavar="B",
                   help="bootstrap-over-points replicates of the fit intervals (default 500)")
    p.add_argument("--seed", type=int, default=12345, help="seed of the bootstraps")
    p.add_argument("--fractal-n", type=int, default=0, metavar="N",
                   help="also equilibrate N x N packings near phi_c and analyse their rigid "
                        "clusters (default 0: off)")
    p.add_argument("--no-figures", action="store_true", help="skip fig1/fig4/fig5.png")
    add_overwrite_argument(p)
    p.set_defaults(func=run)


def outputs(args) -> list[str]:
    """The files the command writes into ``--out-dir``."""
    names = ["melt.csv", "melt_fits.csv"] + ([] if args.no_figures else ["fig1.png", "fig4.png", "fig5.png"])
    return names + (["melt_fractal.csv"] if args.fractal_n else [])


def _check(args):
    if args.n < 3:
        raise UsageError("--n must be >= 3")
    if args.seeds < 1:
        raise UsageError("--seeds must be >= 1")
    if not args.t_end > 0.1:
        raise UsageError("--t-end must exceed 0.1 tau_d")
    try:
        StepDrive(gamma=args.gamma, t_end=args.t_end)
    except ValueError as exc:
        raise UsageError(f"--gamma/--t-end: {exc}") from None
    from simcore.system import PHI_MAX

    if args.phi is not None and any(not 0 < p <= PHI_MAX for p in args.phi):
        raise UsageError(f"--phi values must lie in (0, {PHI_MAX:g}]")
    if args.phi is not None and len(args.phi) < 1:
        raise UsageError("--phi needs at least one value")
    if any(not 0 <= w < 1 for w in args.widths):
        raise UsageError("--widths must lie in [0, 1)")
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be >= 1")
    if args.fractal_n < 0:
        raise UsageError("--fractal-n must be >= 0")
    check_output_dir(args.out_dir)
    check_outputs(args.out_dir, outputs(args), args.overwrite)
    check_output_dir(args.runs_dir, "runs directory")
    check_scheduler(args.scheduler)


def _fits(df: pd.DataFrame, n_boot: int, rng) -> dict:
    from . import reproduce as rp
    from .progress import Progress

    out = {}
    bar = Progress(5 * df["w"].nunique(), "melt fits")
    for w, d in df.groupby("w"):
        f = {}
        # G ~ Z - Z_c holds for the rigid points: those with a wall-to-wall rigid cluster
        rig = d[d["spanning"].astype(bool)]
        for key, fn in (("G", lambda: rp.fit_modulus(d["phi"], d["G"], n_boot=n_boot, rng=rng)),
                        ("P", lambda: rp.fit_pressure(d["phi"], d["Z"], d["P"], n_boot=n_boot, rng=rng)),
                        ("GZ", lambda: rp.fit_modulus_vs_z(rig["Z"], rig["G"], n_boot=n_boot, rng=rng)),
                        ("GZnr", lambda: rp.fit_modulus_vs_z(rig["Z_nr"], rig["G"], n_boot=n_boot, rng=rng)),
                        ("span", lambda: rp.spanning_threshold(d["phi"], d["spanning"]))):
            bar(bar.done, f"w = {w:g}: {key} ({n_boot} bootstrap replicates)")
            bar.done += 1
            try:
                f[key] = fn()
            except (ValueError, RuntimeError) as exc:
                f[key] = {"error": str(exc)}
        # Z at phi_c: interpolate Z(phi) of the points at the fitted phi_c
        g = f.get("G", {})
        if "phi_c" in g:
            o = d.sort_values("phi")
            f["Z_at_phi_c"] = float(np.interp(g["phi_c"], o["phi"], o["Z"]))
        out[float(w)] = {k: v for k, v in f.items() if not (isinstance(v, dict) and "error" in v)}
        out[float(w)]["errors"] = {k: v["error"] for k, v in f.items() if isinstance(v, dict) and "error" in v}
    bar.close()
    return out


def _fits_table(fits: dict) -> pd.DataFrame:
    rows = []
    for w, f in fits.items():
        r = {"w": w}
        for key, pre in (("G", "G_"), ("P", "P_"), ("GZ", "GZ_"), ("GZnr", "GZnr_"), ("span", "")):
            for k, v in f.get(key, {}).items():
                r[pre + k] = v
        r["Z_at_phi_c"] = f.get("Z_at_phi_c", np.nan)
        rows.append(r)
    return pd.DataFrame(rows)


def _print_fits(fits: dict) -> None:
    from . import reproduce as rp

    ref = rp.read_reference("melting")
    print("\nMelting transition: ours (95% bootstrap-over-points intervals) beside Durian (1997)")
    for w, f in fits.items():
        rr = ref[np.isclose(ref["w"], w)]
        paper = (lambda q: fmt_pm(rr[q].iloc[0], rr[q + '_err'].iloc[0])) if len(rr) else (lambda q: "-")
        print(f"  w = {w:g}:")
        g = f.get("G")
        if g:
            print(f"    G ~ (phi - phi_c)^theta: phi_c = {rp.fmt_interval(g, 'phi_c')}  (paper {paper('phi_c')}), "
                  f"theta = {rp.fmt_interval(g, 'theta', 2)}  (paper {paper('theta')})")
        if "Z_at_phi_c" in f:
            print(f"    Z at phi_c (interpolated): {f['Z_at_phi_c']:.2f}  (paper {paper('z_c')})")
        p = f.get("P")
        if p:
            print(f"    P = c Z (phi - phi_c): c = {rp.fmt_interval(p, 'slope', 3)}, "
                  f"phi_c = {rp.fmt_interval(p, 'phi_c')}")
        for key, lab in (("GZ", "Z"), ("GZnr", "Z without rattlers")):
            gz = f.get(key)
            if gz:
                print(f"    G = s ({lab} - Z_c): Z_c = {rp.fmt_interval(gz, 'Z_c', 2)}, "
                      f"s = {rp.fmt_interval(gz, 'slope', 3)} ({gz['n_points']} rigid points)")
        sp = f.get("span")
        if sp:
            print("    " + _span_line(sp))
        for k, e in f.get("errors", {}).items():
            print(f"    {k} fit: {e}")


def _span_line(sp: dict) -> str:
    """Where a rigid cluster first joins the walls, in words that fit a grid on one side of it."""
    first, last = sp["phi_span_first"], sp["phi_nonspan_last"]
    if not np.isfinite(last):
        return f"every point of the grid spans; the threshold is below phi = {first:.4f}"
    if not np.isfinite(first):
        return f"no point of the grid spans; the threshold is above phi = {last:.4f}"
    return (f"rigid cluster spans the walls from phi = {sp['phi_span']:.4f} (between {sp['phi_span_lo']:.4f} "
            f"and {sp['phi_span_hi']:.4f}; first spanning {first:.4f}, last non-spanning {last:.4f}, "
            f"{sp['errors']} misclassified)")


def _tau_text(row) -> str:
    """tau_r with its error, or as a lower bound where the run did not relax (t_end <= 5 tau_r)."""
    tau, err = row["tau_r"], row["tau_r_err"]
    if not np.isfinite(tau):
        return "-"
    if not bool(row.get("relaxed", True)):
        return f">= {tau:.4g} (not relaxed)"
    return fmt_pm(tau, err)


def fractal_near_transition(n: int, w: float, phis, seed0: int = 10_000) -> pd.DataFrame:
    """Rigid clusters of equilibrated n x n packings at the given phi (one realisation each).

    Contacts are overlaps above :data:`avalanche.reproduce.OVERLAP_CUT`.  Per packing: number
    of rigid clusters, the largest (bonds), whether it spans, the
    cluster-size distribution exponent (least squares of log n_s vs log s over s >= 2) and the
    mass-radius dimension of the largest cluster (from 2 to a quarter of L).
    """
    from analysis.fractal import cluster_size_distribution, mass_radius_dimension, unwrap_cluster
    from analysis.rigidity import RigidClusters
    from simcore.cells import contact_pairs
    from simcore.protocols import prepare
    from simcore.system import SystemParams

    from .reproduce import OVERLAP_CUT

    rows = []
    for k, phi in enumerate(phis):
        params = SystemParams(n=int(n), phi=float(phi), w=float(w), seed=int(seed0 + k))
        system, _, _ = prepare(params)
        pos, radius, role, L = system.pos, system.radius, system.role, params.L
        # contacts with the equilibration's residual overlaps (<~1e-11) are not bonds
        pi, pj, xi = contact_pairs(np.ascontiguousarray(pos), np.ascontiguousarray(radius), L)
        keep = xi > OVERLAP_CUT
        pi, pj = pi[keep], pj[keep]
        rc = RigidClusters().compute_bonds(pos.shape[0], pi, pj, role=role)
        sizes = rc.cluster_sizes
        s, ns = cluster_size_distribution(sizes, normalise_by=n * n)
        sel = s >= 2
        tau_s = float(-np.polyfit(np.log(s[sel]), np.log(ns[sel]), 1)[0]) if sel.sum() >= 3 else np.nan
        D = D_err = np.nan
        if sizes.size and sizes[0] >= 20:
            lab = rc.bond_cluster
            v = rc.cluster_vertices[0]
            _, pts = unwrap_cluster(pos, pi[lab == 0], pj[lab == 0], L, vertices=v)
            try:
                D, D_err, _, _ = mass_radius_dimension(pts, 2.0, 0.25 * L)
            except ValueError:
                pass
        rows.append({"n": n, "w": w, "phi": phi, "seed": seed0 + k, "n_clusters": rc.n_clusters,
                     "largest": int(sizes[0]) if sizes.size else 0, "spanning": rc.spanning,
                     "size_exponent": tau_s, "D_mass_radius": D, "D_err": D_err})
    return pd.DataFrame(rows)


def run(args: argparse.Namespace) -> int:
    from . import reproduce as rp
    from .sweep import run_sweep, summarize

    _check(args)
    phis = tuple(args.phi) if args.phi else rp.MELT_PHI
    tasks = rp.step_strain_tasks(args.runs_dir, n=args.n, widths=args.widths, phis=phis, seeds=args.seeds,
                                 seed0=args.seed0, gamma=args.gamma, t_end=args.t_end)
    t0 = time.perf_counter()
    print(f"melt: {len(tasks)} step-strain runs (N = {args.n}, w = {', '.join(f'{w:g}' for w in args.widths)}, "
          f"{len(phis)} phi x {args.seeds} realisation(s), gamma = {args.gamma:g}, t_end = {args.t_end:g})",
          flush=True)
    results = run_sweep(tasks, scheduler=args.scheduler, workers=args.workers)
    print(f"{summarize(results)}; {time.perf_counter() - t0:.1f} s wall", flush=True)
    rows = []
    for r in results:
        if r.status == "failed":
            print(f"FAILED {r.name}: {r.error}")
            continue
        d = dict(r.analysis)
        d["status"], d["wall_s"] = r.status, r.wall_s
        rows.append(d)
    if not rows:
        raise UsageError("every run failed; nothing to analyse")
    df = pd.DataFrame(rows).sort_values(["w", "phi", "seed"], ascending=[False, True, True])
    os.makedirs(args.out_dir, exist_ok=True)
    out = os.path.join(args.out_dir, "melt.csv")
    df.to_csv(out, index=False)
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        shown = df.assign(tau_r=[_tau_text(r) for _, r in df.iterrows()])
        print(shown[["w", "phi", "seed", "G", "P", "Z", "Z_nr", "tau_r", "spanning",
                     "wall_s"]].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    rng = np.random.default_rng(args.seed)
    fits = _fits(df, args.bootstrap, rng)
    _fits_table(fits).to_csv(os.path.join(args.out_dir, "melt_fits.csv"), index=False)
    _print_fits(fits)
    if not args.no_figures:
        note("melt: drawing fig1, fig4, fig5")
        sel = {}
        for w in args.widths:
            d = df[np.isclose(df["w"], w)]
            if not len(d):
                continue
            for target in (1.0, 0.84):
                i = (d["phi"] - target).abs().idxmin()
                lab = f"phi = {d.loc[i, 'phi']:g}, w = {w:g}"
                path = rp.step_run_path(args.runs_dir, args.n, w, float(d.loc[i, "phi"]), int(d.loc[i, "seed"]),
                                        args.gamma, args.t_end)
                sel[lab] = path
        rp.plot_fig1(sel, os.path.join(args.out_dir, "fig1.png"))
        rp.plot_fig4(df, fits, os.path.join(args.out_dir, "fig4.png"))
        rp.plot_fig5(df, fits, os.path.join(args.out_dir, "fig5.png"))
        print(f"figures: {', '.join(os.path.join(args.out_dir, f) for f in ('fig1.png', 'fig4.png', 'fig5.png'))}")
    if args.fractal_n:
        note(f"melt: rigid clusters of {args.fractal_n} x {args.fractal_n} packings near phi_c")
        frames = []
        for w in args.widths:
            pc = fits.get(float(w), {}).get("G", {}).get("phi_c", 0.84)
            frames.append(fractal_near_transition(args.fractal_n, w, [pc + dp for dp in (0.0, 0.01, 0.02, 0.05)]))
        fr = pd.concat(frames, ignore_index=True)
        fr.to_csv(os.path.join(args.out_dir, "melt_fractal.csv"), index=False)
        print("\nRigid clusters near phi_c at N = %d:" % args.fractal_n)
        print(fr.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print(f"table: {out}; total {time.perf_counter() - t0:.1f} s wall")
    return 1 if any(r.status == "failed" for r in results) else 0
