"""The paper's Table I / Fig. 9 and Figs. 1, 4, 5 from sweeps of run files.

Two halves, used by ``avalanche table1`` and ``avalanche melt``:

Table I (steady shear, Sec. VI)
    :func:`shear_tasks` builds the runs, :func:`load_shear_run` detects each run's events,
    :func:`pool_runs` joins the runs of one N into one long record, :func:`table1` computes
    the rows (``avalanche.stats.table_row``, block bootstrap over strain) and
    :func:`compare_table` sets them beside the paper's numbers.

Melting (step strain, Sec. IV)
    :func:`step_strain_tasks` builds one run per (w, phi, realisation);
    :func:`analyse_step_strain` (run in the worker) reads G, P, Z, tau_r and the rigid
    clusters off each; :func:`fit_modulus`, :func:`fit_pressure`, :func:`fit_modulus_vs_z`
    and :func:`spanning_threshold` fit the transition, each with a bootstrap over points
    (realisations are independent, so resampling points is the honest error).

Every bootstrap takes ``rng``.  Figures are drawn on bare :class:`matplotlib.figure.Figure`
objects (no pyplot, no global backend).
"""
from __future__ import annotations

import math
import os
import warnings

import numpy as np
import pandas as pd

from simcore.system import SystemParams

from .sweep import Task

__all__ = [
    "PAPER_STRAINS", "TABLE1_SIZES", "reference_path", "read_reference",
    "shear_run_path", "shear_tasks", "load_shear_run", "pool_runs", "table1", "Table1Builder", "compare_table",
    "MELT_PHI", "step_run_path", "step_strain_tasks", "analyse_step_strain",
    "fit_modulus", "fit_pressure", "fit_modulus_vs_z", "spanning_threshold",
    "plot_fig1", "plot_fig4", "plot_fig5",
]

#: Table I of the paper: N -> total strain gamma_m of the run.
PAPER_STRAINS = {6: 116.0, 12: 40.0, 18: 22.8, 30: 11.2}
TABLE1_SIZES = (6, 12, 18, 30)
#: Default phi grid of the melting sweep: 0.80 .. 1.00, denser near phi_c ~ 0.84.
MELT_PHI = (0.80, 0.82, 0.83, 0.835, 0.84, 0.845, 0.85, 0.86, 0.87, 0.88, 0.90, 0.92, 0.94, 0.97,
            1.00)

_REF_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data",
                        "reference")


def reference_path(name: str) -> str:
    """Path of a reference CSV (``table1`` or ``melting``) in ``data/reference``."""
    files = {"table1": "table1_durian1997.csv", "melting": "melting_durian1997.csv"}
    return os.path.join(_REF_DIR, files[name])


def read_reference(name: str) -> pd.DataFrame:
    """The paper's numbers as transcribed in ``data/reference`` (see the files' comments)."""
    return pd.read_csv(reference_path(name), comment="#")


# ============================================================================ Table I
def shear_run_path(runs_dir, n: int, seed: int, strain: float, phi: float = 1.0, w: float = 0.75,
                   rate: float = 1e-5) -> str:
    """Run-file name of one steady-shear run; every input that changes the run is in it."""
    tag = "" if (phi, w, rate) == (1.0, 0.75, 1e-5) else f"_phi{phi:g}_w{w:g}_rate{rate:g}"
    return os.path.join(os.fspath(runs_dir), "table1", f"N{n:02d}_seed{seed}_strain{strain:g}{tag}.h5")


def shear_tasks(runs_dir, sizes=TABLE1_SIZES, *, seeds=(0,), strain_scale: float = 1.0,
                rate: float = 1e-5, phi: float = 1.0, w: float = 0.75, settings=None) -> list[Task]:
    """The steady-shear runs of Table I, largest N first (the longest tasks start first).

    Parameters
    ----------
    runs_dir : path
    sizes : sequence of int
        N; the paper's strains for 6, 12, 18, 30, else the strain of the nearest listed N
        scaled by ``(N_listed / N)**2`` (about equal work per run, as in the paper).
    seeds : sequence of int
    strain_scale : float
        Multiplies the paper's total strains.
    settings : IntegratorSettings or None
        None: the protocol's default for each size (``simcore.settings.default_settings``, local substeps
        from ``LOCAL_STEPS_MIN_BUBBLES`` on); settings given serve every size as they are.
    """
    tasks = []
    for n in sorted(sizes, reverse=True):
        strain = paper_strain(n) * strain_scale
        for s in seeds:
            tasks.append(Task(
                name=f"N{n}-seed{s}", path=shear_run_path(runs_dir, n, s, strain, phi, w, rate),
                protocol="steady-shear", params=SystemParams(n=int(n), phi=phi, w=w, seed=int(s)),
                settings=settings, options=(("rate", rate), ("strain", strain))))
    return tasks


def paper_strain(n: int) -> float:
    """The paper's gamma_m for N, or a work-matched one for an N not in Table I."""
    if n in PAPER_STRAINS:
        return PAPER_STRAINS[n]
    ref = min(PAPER_STRAINS, key=lambda k: abs(k - n))
    return float(f"{PAPER_STRAINS[ref] * (ref / n) ** 2:.3g}")


def load_shear_run(path, *, skip_strain: float = 0.0, threshold_factor: float | None = None):
    """Series window and events of one steady-shear run.

    Returns
    -------
    params : dict
    window : DataFrame
        ``read_series`` rows with ``strain >= strain[0] + skip_strain``.
    events : DataFrame
        From :func:`avalanche.events.detect_events` on the window.
    """
    from .events import DEFAULT_THRESHOLD_FACTOR, detect_events
    from .runio import read_parameters, read_series

    params = read_parameters(path)
    n = int(params["n"])
    s = read_series(path)
    if skip_strain > 0:
        g = s["strain"].to_numpy()
        s = s.loc[g >= g[0] + skip_strain].reset_index(drop=True)
    if len(s) < 2:
        raise ValueError(f"{os.fspath(path)}: fewer than two samples after skipping "
                         f"{skip_strain} of strain")
    tf = DEFAULT_THRESHOLD_FACTOR if threshold_factor is None else threshold_factor
    ev = detect_events(s, n=n, threshold_factor=tf, dim=int(params.get("dim", 2)))
    return params, s, ev


def pool_runs(runs) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Join several runs of one N into one record, as if run one after the other.

    Each run's strain and time are shifted to start where the previous ended (the junction
    segment has zero length, so it adds nothing to the time integral of E), events are
    detected per run (none spans a junction) and shifted likewise.  The block bootstrap of
    :func:`avalanche.stats.table_row` on the joined record then resamples strain blocks from
    all runs.

    Parameters
    ----------
    runs : sequence of (series, events)

    Returns
    -------
    series, events : DataFrame
    """
    ss, es = [], []
    g_off = t_off = 0.0
    row_off = 0
    for s, e in runs:
        s = s.copy()
        e = e.copy()
        dg = g_off - float(s["strain"].iloc[0])
        dt = t_off - float(s["time"].iloc[0])
        s["strain"] += dg
        s["time"] += dt
        for c in ("strain_start", "strain_end"):
            e[c] += dg
        for c in ("time_start", "time_end"):
            e[c] += dt
        e["start"] += row_off
        e["end"] += row_off
        g_off = float(s["strain"].iloc[-1])
        t_off = float(s["time"].iloc[-1])
        row_off += len(s)
        ss.append(s)
        es.append(e)
    return pd.concat(ss, ignore_index=True), pd.concat(es, ignore_index=True)


def table1(paths_by_n: dict, *, skip_strain: float = 0.0, n_boot: int = 1000, n_blocks: int = 40,
           fit_boot: int = 200, rng=None, threshold_factor: float | None = None):
    """Table I rows (with block-bootstrap errors) and the truncated-power-law fits.

    Parameters
    ----------
    paths_by_n : mapping N -> list of run files
    skip_strain : float
        Start-up strain discarded from each run (the paper keeps it: 0).
    n_boot, n_blocks : int
        Block bootstrap of :func:`avalanche.stats.table_row`.
    fit_boot : int
        Parametric-bootstrap replicates for the tau, x_c intervals (0: none).
    rng : None, int or Generator
        The seed of the bootstraps: each size and the pooled fit draw from streams of their own
        (:class:`Table1Builder`), so a size's errors do not depend on the other sizes.

    Returns
    -------
    rows : DataFrame
        One row per N: ``n, runs, strain, n_events, rate, mean, std, median, e_b`` with
        ``*_err``, and ``tau, tau_lo, tau_hi, x_c, x_c_lo, x_c_hi`` (95 % intervals).
    fits : DataFrame
        ``label`` (``N = 6`` ..., ``pooled``), ``n_events``, the cutoff-law fit with intervals,
        the CSN power-law exponent of the small events and the exponential rate above the mean.
    groups : list of (label, x)
        Event sizes x = dE/E_b per N (for the figure).
    summaries : list of dict
        :func:`avalanche.cmd_fit.fit_summary` per group, pooled last when several.
    """
    builder = Table1Builder(skip_strain=skip_strain, n_boot=n_boot, n_blocks=n_blocks, fit_boot=fit_boot,
                            rng=rng, threshold_factor=threshold_factor)
    for n in sorted(paths_by_n):
        builder.add(n, paths_by_n[n])
    return builder.result()


class Table1Builder:
    """:func:`table1` one size at a time: :meth:`add` analyses a size as soon as its runs are written (the
    command line does so while the other sizes still run), :meth:`result` adds the pooled fit and
    assembles the tables, sizes in increasing order whatever the order of the calls.

    The bootstraps of size N draw from ``SeedSequence(seed, spawn_key=(N, k))`` (``k = 0``: the block
    bootstrap, 1: the fit's), the pooled fit's from ``spawn_key=(0, 1)``, so the results do not depend on
    the order in which the sizes are added; ``seed`` is the integer ``rng``, or drawn once from a
    Generator, or fresh entropy for None.
    """

    def __init__(self, *, skip_strain: float = 0.0, n_boot: int = 1000, n_blocks: int = 40, fit_boot: int = 200,
                 rng=None, threshold_factor: float | None = None):
        if isinstance(rng, np.random.Generator):
            rng = int(rng.integers(2 ** 63))
        self.entropy = np.random.SeedSequence(rng).entropy
        self.kw = dict(skip_strain=skip_strain, threshold_factor=threshold_factor)
        self.n_boot, self.n_blocks, self.fit_boot = n_boot, n_blocks, fit_boot
        self.sizes: dict[int, tuple] = {}

    def _rng(self, n: int, k: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(self.entropy, spawn_key=(int(n), k)))

    def add(self, n: int, paths) -> None:
        """Size ``n``'s row, event sizes and fit, from its run files ``paths``."""
        from .stats import table_row

        n = int(n)
        if n in self.sizes:
            raise ValueError(f"size N = {n} was added twice")
        runs = [load_shear_run(p, **self.kw)[1:] for p in paths]
        s, e = pool_runs(runs)
        r = table_row(s, e, n=n, n_boot=self.n_boot, n_blocks=self.n_blocks, rng=self._rng(n, 0))
        d = {k: (np.nan if v is None else v) for k, v in r.to_dict().items()}
        d["runs"] = len(runs)
        x = e["x"].to_numpy(np.float64)
        self.sizes[n] = (d, x, _fit_record(f"N = {n}", x, self.fit_boot, self._rng(n, 1)))

    def result(self):
        """``(rows, fits, groups, summaries)`` of :func:`table1`."""
        order = sorted(self.sizes)
        groups = [(f"N = {n}", self.sizes[n][1]) for n in order]
        done = [self.sizes[n][2] for n in order]
        if len(groups) > 1:
            done.append(_fit_record("pooled", np.concatenate([x for _, x in groups]), self.fit_boot,
                                    self._rng(0, 1)))
        fits = [rec for rec, _ in done]
        summaries = [summary for _, summary in done if summary is not None]
        fit_cols = ["label", "n_events", "tau", "tau_lo", "tau_hi", "x_c", "x_c_lo", "x_c_hi", "xmin",
                    "alpha_csn", "alpha_csn_se", "xmin_csn", "lam_above_mean", "lam_above_mean_se"]
        fits = pd.DataFrame(fits).reindex(columns=fit_cols)
        cols = ["n", "runs", "strain", "n_events", "rate", "rate_err", "mean", "mean_err", "std", "std_err",
                "median", "median_err", "e_b", "e_b_err"]
        rows = pd.DataFrame([self.sizes[n][0] for n in order])[cols]
        if len(fits):
            per_n = fits[fits["label"] != "pooled"].copy()
            per_n["n"] = [int(lbl.split("=")[1]) for lbl in per_n["label"]]
            keep = ["n", "tau", "tau_lo", "tau_hi", "x_c", "x_c_lo", "x_c_hi"]
            rows = rows.merge(per_n[keep], on="n", how="left")
        return rows, fits, groups, summaries


def _fit_record(label: str, x: np.ndarray, fit_boot: int, rng):
    """One row of the fits table and the :func:`avalanche.cmd_fit.fit_summary` behind it
    (None under 10 events)."""
    from .cmd_fit import fit_summary

    x = x[np.isfinite(x) & (x > 0)]
    rec = {"label": label, "n_events": int(x.size)}
    if x.size < 10:
        return rec, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        s = fit_summary(x, n_boot=fit_boot, n_gof=0, rng=rng)
    s["label"] = label
    t = s["truncated_power_law"]
    rec.update(tau=t["tau"], x_c=t["x_c"], xmin=t["xmin"])
    lo_hi = t.get("tau_ci", (np.nan, np.nan)), t.get("x_c_ci", (np.nan, np.nan))
    rec.update(tau_lo=lo_hi[0][0], tau_hi=lo_hi[0][1], x_c_lo=lo_hi[1][0], x_c_hi=lo_hi[1][1])
    pl = s["power_law_csn"]
    rec.update(alpha_csn=pl.get("alpha", np.nan), alpha_csn_se=pl.get("alpha_se", np.nan),
               xmin_csn=pl.get("xmin", np.nan))
    ex = s["exponential_above_mean"]
    rec.update(lam_above_mean=ex.get("lam", np.nan), lam_above_mean_se=ex.get("lam_se", np.nan))
    return rec, s


def compare_table(rows: pd.DataFrame, ref: pd.DataFrame | None = None) -> pd.DataFrame:
    """Long table: per N and quantity, ours, our error, the paper's and ``(ours - paper) / err``."""
    ref = read_reference("table1") if ref is None else ref
    out = []
    for _, r in rows.iterrows():
        p = ref[ref["n"] == int(r["n"])]
        for q in ("strain", "n_events", "rate", "mean", "std", "median"):
            ours = float(r[q])
            err = float(r.get(f"{q}_err", np.nan)) if f"{q}_err" in r else np.nan
            paper = float(p[q].iloc[0]) if len(p) and q in p else np.nan
            z = (ours - paper) / err if err and np.isfinite(err) and err > 0 else np.nan
            out.append({"n": int(r["n"]), "quantity": q, "ours": ours, "err": err, "paper": paper,
                        "z": z})
    return pd.DataFrame(out)


def format_comparison(cmp: pd.DataFrame) -> str:
    """Text block: our row beside the paper's, with the difference in our standard errors."""
    names = {"strain": "gamma_m", "n_events": "N_e", "rate": "R_e", "mean": "<dE>/E_b", "std": "std",
             "median": "median"}
    from .numfmt import fmt_pm

    lines = [f"{'N':>3}  {'quantity':<9} {'ours':>18} {'paper':>9} {'(ours-paper)/err':>17}"]
    for _, r in cmp.iterrows():
        if r["quantity"] in ("strain", "n_events"):
            ours = f"{r['ours']:.4g}"
        else:
            ours = fmt_pm(r["ours"], r["err"]) if np.isfinite(r["err"]) and r["err"] > 0 else f"{r['ours']:.3f}"
        paper = f"{r['paper']:.4g}" if np.isfinite(r["paper"]) else "-"
        z = f"{r['z']:+.1f}" if np.isfinite(r["z"]) else ""
        lines.append(f"{int(r['n']):>3}  {names[r['quantity']]:<9} {ours:>18} {paper:>9} {z:>17}")
    return "\n".join(lines)


# ============================================================================ melting
def step_run_path(runs_dir, n: int, w: float, phi: float, seed: int, gamma: float, t_end: float) -> str:
    """Run-file name of one step-strain run; every input that changes the run is in it."""
    return os.path.join(os.fspath(runs_dir), "melt", f"N{n:02d}", f"w{w:g}",
                        f"phi{phi:.4f}_seed{seed}_gamma{gamma:g}_t{t_end:g}.h5")


def step_strain_tasks(runs_dir, *, n: int = 20, widths=(0.75, 0.10), phis=MELT_PHI, seeds: int = 1,
                      seed0: int = 0, gamma: float = 1e-5, t_end: float = 1e4) -> list[Task]:
    """One step-strain run per (w, phi, realisation), each with its own seed.

    Seeds are ``seed0, seed0 + 1, ...`` over all tasks (widths, then phi, then replicate), so
    every point is a new realisation of bubbles, as in the paper's Fig. 4.
    """
    tasks = []
    k = seed0
    for w in widths:
        for phi in phis:
            for _ in range(seeds):
                tasks.append(Task(
                    name=f"w{w:g}-phi{phi:.4f}-seed{k}",
                    path=step_run_path(runs_dir, n, w, phi, k, gamma, t_end), protocol="step-strain",
                    params=SystemParams(n=int(n), phi=float(phi), w=float(w), seed=int(k)),
                    options=(("gamma", gamma), ("t_end", t_end)), analyse=analyse_step_strain))
                k += 1
    return tasks


def _log_grid_rows(t: np.ndarray, per_decade: int = 20) -> np.ndarray:
    """Row indices nearest to a log-spaced grid of times (the extrema that the writer also
    keeps crowd the late, round-off dominated part of a record and would dominate a fit)."""
    pos = t > 0
    if pos.sum() < 2:
        return np.flatnonzero(pos)
    lo, hi = np.log10(t[pos][0]), np.log10(t[-1])
    grid = 10 ** np.linspace(lo, hi, max(4, int((hi - lo) * per_decade) + 1))
    i = np.clip(np.searchsorted(t, grid), 0, t.size - 1)
    j = np.clip(i - 1, 0, t.size - 1)
    best = np.where(np.abs(t[j] - grid) < np.abs(t[i] - grid), j, i)
    return np.unique(best)


#: Overlap (in <R>) below which a contact is not counted in ``Z_cut``: far below the overlaps
#: of a jammed packing at phi - phi_c >= 1e-3 (~1e-4 and up) and far above the residue of the
#: equilibration of an unjammed one (<~1e-11).
OVERLAP_CUT = 1e-8


def _final_structure(path, L: float):
    """Contacts (all, and above :data:`OVERLAP_CUT`) and rigid clusters of the last frame.

    Returns ``(coordination, coordination_cut, rigid_clusters, role)``.
    """
    from analysis.coordination import Coordination
    from analysis.rigidity import RigidClusters
    from simcore.cells import contact_pairs

    from .runio import read_bubbles, read_frames

    pos = read_frames(path, -1)[2]
    bubbles = read_bubbles(path)
    radius, role = bubbles["radius"].to_numpy(), bubbles["role"].to_numpy()
    co = Coordination().compute(pos, radius, role, L)
    # Below phi_c the equilibration stops at its force tolerance and leaves "contacts" with
    # overlaps of 1e-15 .. 1e-11 <R> that carry no force worth the name; Z_cut drops them.
    pi, pj, xi = contact_pairs(np.ascontiguousarray(pos), np.ascontiguousarray(radius), L)
    sel = xi > OVERLAP_CUT
    co_cut = Coordination().compute_bonds(pi[sel], pj[sel], role, dim=pos.shape[1])
    rc = RigidClusters(walls="separate").compute(pos, radius, role, L)
    return co, co_cut, rc, role


def analyse_step_strain(path, tail: float = 0.1) -> dict:
    """Numbers of one step-strain run (paper Fig. 4): G, P, Z, tau_r, rigid clusters.

    - ``G`` (F0 per unit strain per wall bubble): mean of ``sigma / gamma`` over the last
      ``tail`` of the record (``analysis.stepstrain.shear_modulus``), ``G_spread`` its spread;
    - ``P``: mean pressure over the same window;
    - ``Z``, ``Z_nr``: contacts per bulk bubble of the final configuration, with rattlers and
      without (``analysis.coordination``), ``rattler_fraction``; ``Z_cut``, ``Z_cut_nr`` the
      same counting only overlaps above :data:`OVERLAP_CUT`;
    - ``tau_r``, ``tau_r_err``: final exponential decay of ``E(t) - E_inf``
      (``analysis.stepstrain.relaxation_time``) on the record thinned to 20 points per decade;
      NaN where E does not relax (no contacts);  ``relaxed`` is ``t_end > 5 tau_r``;
    - ``spanning``: a rigid cluster (pebble game, walls as two rigid bodies) joins the walls in
      the final configuration; ``rigid_largest`` its bond count, ``n_floppy``;
    - ``E_b``: final energy per bubble.
    """
    from analysis.stepstrain import relaxation_time, shear_modulus

    from .runio import read_parameters, read_series

    p = read_parameters(path)
    s = read_series(path)
    gamma = float(p["gamma"])
    t = s["time"].to_numpy()
    keep = t > 0
    t = t[keep]
    E = s["energy"].to_numpy()[keep]
    sig = s["stress"].to_numpy()[keep]
    P = s["pressure"].to_numpy()[keep]
    G, G_spread = shear_modulus(t, sig, gamma, tail=tail)
    late = t >= t[-1] - tail * (t[-1] - t[0])
    co, co_cut, rc, role = _final_structure(path, float(p["L"]))
    rows = _log_grid_rows(t)
    tau = tau_err = np.nan
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tau, tau_err, _ = relaxation_time(t[rows], E[rows])
    except (ValueError, RuntimeError):
        pass
    if not (np.isfinite(tau) and tau > 0):
        tau = tau_err = np.nan
    span = rc.spanning
    sizes = rc.cluster_sizes
    n = int(p["n"])
    return {
        "n": n, "w": float(p["w"]), "phi": float(p["phi"]), "seed": int(p["seed"]), "gamma": gamma,
        "t_end": float(p["t_end"]), "G": G, "G_spread": G_spread, "P": float(np.mean(P[late])),
        "Z": co.Z, "Z_nr": co.Z_nr, "rattler_fraction": co.rattler_fraction,
        "Z_cut": co_cut.Z, "Z_cut_nr": co_cut.Z_nr,
        "tau_r": float(tau), "tau_r_err": float(tau_err),
        "relaxed": bool(np.isfinite(tau) and float(p["t_end"]) > 5 * tau),
        "spanning": bool(span), "rigid_largest": int(sizes[0]) if sizes.size else 0,
        "n_contacts": int(co.contacts[role == 0].sum()), "n_floppy": int(rc.n_floppy),
        "E_b": float(E[-1] / n**2),
    }


# ---------------------------------------------------------------------------- fits
def _boot(fn, data: dict, n_boot: int, rng, level: float = 0.95):
    """Percentile intervals of ``fn(resampled data)`` over a bootstrap of points."""
    rng = np.random.default_rng(rng)
    m = len(next(iter(data.values())))
    reps = []
    for _ in range(n_boot):
        i = rng.integers(0, m, m)
        try:
            reps.append(fn({k: v[i] for k, v in data.items()}))
        except (ValueError, RuntimeError, np.linalg.LinAlgError):
            continue
    if not reps:
        return {}, 0
    keys = reps[0].keys()
    lo, hi = 100 * (1 - level) / 2, 100 * (1 + level) / 2
    out = {}
    for k in keys:
        v = np.array([r[k] for r in reps], float)
        v = v[np.isfinite(v)]
        if v.size:
            out[k] = (float(np.percentile(v, lo)), float(np.percentile(v, hi)), float(np.std(v, ddof=1))
                      if v.size > 1 else np.nan)
    return out, len(reps)


def _fit_power(phi, G, phi_c0=None):
    from scipy.optimize import least_squares

    phi = np.asarray(phi, float)
    G = np.asarray(G, float)
    gmax = G.max() if G.size else 0.0
    if phi.size < 4 or np.count_nonzero(G > 0.02 * gmax) < 3 or not gmax > 0:
        raise ValueError("need at least 4 points, 3 of them rigid (G > 2 % of its maximum)")

    def res(p):
        pc, th, a = p
        return (a * np.clip(phi - pc, 0, None) ** th - G) / gmax

    best = None
    rig = phi[G > 0.02 * gmax]
    lo_pc = 0.5 * phi.min()
    hi_pc = min(rig.min() if rig.size else phi.max(), phi.max()) - 1e-6
    starts = [phi_c0] if phi_c0 is not None else list(np.linspace(max(lo_pc, rig.min() - 0.06), hi_pc, 5))
    for pc0 in starts:
        pc0 = min(max(pc0, lo_pc + 1e-6), hi_pc - 1e-6)
        for th0 in (0.5, 1.0):
            a0 = gmax / max(phi.max() - pc0, 1e-3) ** th0
            try:
                r = least_squares(res, (pc0, th0, a0), bounds=([lo_pc, 0.05, 0], [hi_pc, 4.0, np.inf]))
            except ValueError:
                continue
            if best is None or r.cost < best.cost:
                best = r
    if best is None:
        raise RuntimeError("the power-law fit failed")
    pc, th, a = best.x
    return {"phi_c": float(pc), "theta": float(th), "amplitude": float(a)}


def fit_modulus(phi, G, *, n_boot: int = 500, rng=None, phi_max: float | None = None) -> dict:
    """``G = A (phi - phi_c)^theta`` for phi > phi_c, G = 0 below (paper Fig. 4).

    Least squares on G itself over every point (the G = 0 points below the transition pin
    phi_c from the other side); intervals from a bootstrap over points (each point is an
    independent realisation, so this carries the realisation-to-realisation scatter, which
    dominates, as the paper notes).

    Returns
    -------
    dict
        ``phi_c, theta, amplitude``, their ``*_lo, *_hi`` (95 %) and ``*_se``, ``n_points``.
    """
    phi = np.asarray(phi, float)
    G = np.asarray(G, float)
    ok = np.isfinite(phi) & np.isfinite(G)
    if phi_max is not None:
        ok &= phi <= phi_max
    phi, G = phi[ok], G[ok]
    best = _fit_power(phi, G)
    out = dict(best, n_points=int(phi.size))
    ci, nb = _boot(lambda d: _fit_power(d["phi"], d["G"]), {"phi": phi, "G": G}, n_boot, rng)
    for k, (lo, hi, se) in ci.items():
        out[f"{k}_lo"], out[f"{k}_hi"], out[f"{k}_se"] = lo, hi, se
    out["n_boot"] = nb
    return out


def _fit_p(phi, Z, P):
    from scipy.optimize import least_squares

    pmax = np.max(P)
    if np.count_nonzero(P > 0) < 2:
        raise ValueError("need at least 2 points with P > 0")

    def res(p):
        c, pc = p
        return (c * Z * np.clip(phi - pc, 0, None) - P) / pmax

    best = None
    for pc0 in (0.80, 0.83, 0.85):
        r = least_squares(res, (pmax / max(Z.max() * 0.15, 1e-9), pc0), bounds=([0, 0.5], [np.inf, 0.999]))
        if best is None or r.cost < best.cost:
            best = r
    c, pc = best.x
    return {"slope": float(c), "phi_c": float(pc)}


def fit_pressure(phi, Z, P, *, n_boot: int = 500, rng=None) -> dict:
    """``P = c Z (phi - phi_c)`` (paper Fig. 4 curves), c and phi_c free, bootstrap over points."""
    phi, Z, P = (np.asarray(a, float) for a in (phi, Z, P))
    ok = np.isfinite(phi) & np.isfinite(Z) & np.isfinite(P)
    phi, Z, P = phi[ok], Z[ok], P[ok]
    out = dict(_fit_p(phi, Z, P), n_points=int(phi.size))
    ci, nb = _boot(lambda d: _fit_p(d["phi"], d["Z"], d["P"]), {"phi": phi, "Z": Z, "P": P}, n_boot, rng)
    for k, (lo, hi, se) in ci.items():
        out[f"{k}_lo"], out[f"{k}_hi"], out[f"{k}_se"] = lo, hi, se
    out["n_boot"] = nb
    return out


def _fit_line(Z, G):
    if Z.size < 3 or np.ptp(Z) == 0:
        raise ValueError("need 3 points with distinct Z")
    s, c = np.polyfit(Z, G, 1)
    if not s > 0:
        raise ValueError("G does not increase with Z")
    return {"slope": float(s), "Z_c": float(-c / s)}


def fit_modulus_vs_z(Z, G, *, g_min_frac: float = 0.0, n_boot: int = 500, rng=None) -> dict:
    """``G = s (Z - Z_c)`` by least squares (Fig. 5), on the points given with G > 0 and
    G > ``g_min_frac`` max G (``avalanche melt`` passes the points with a spanning rigid
    cluster); intervals by bootstrap over points."""
    Z, G = np.asarray(Z, float), np.asarray(G, float)
    ok = np.isfinite(Z) & np.isfinite(G) & (G > 0) & (G > g_min_frac * np.nanmax(G))
    Z, G = Z[ok], G[ok]
    out = dict(_fit_line(Z, G), n_points=int(Z.size))
    ci, nb = _boot(lambda d: _fit_line(d["Z"], d["G"]), {"Z": Z, "G": G}, n_boot, rng)
    for k, (lo, hi, se) in ci.items():
        out[f"{k}_lo"], out[f"{k}_hi"], out[f"{k}_se"] = lo, hi, se
    out["n_boot"] = nb
    return out


def spanning_threshold(phi, spanning) -> dict:
    """Where a rigid cluster first joins the walls.

    ``phi_span_first``: the smallest phi with a spanning cluster; ``phi_nonspan_last``: the
    largest without; ``phi_span``: the midpoint of the interval of thresholds that misclassify
    the fewest points by the rule "spanning iff phi > threshold" (``errors`` of them) — equal
    to the gap's midpoint when the data are clean.
    """
    phi = np.asarray(phi, float)
    sp = np.asarray(spanning, bool)
    out = {"phi_span_first": float(phi[sp].min()) if sp.any() else np.nan,
           "phi_nonspan_last": float(phi[~sp].max()) if (~sp).any() else np.nan}
    u = np.unique(phi)
    cands = np.concatenate([[u[0] - 1e-3], 0.5 * (u[1:] + u[:-1]), [u[-1] + 1e-3]])
    err = np.array([np.count_nonzero((phi > c) != sp) for c in cands])
    best = cands[err == err.min()]
    out["phi_span"] = float(0.5 * (best.min() + best.max()))
    out["phi_span_lo"], out["phi_span_hi"] = float(best.min()), float(best.max())
    out["errors"] = int(err.min())
    return out


# ---------------------------------------------------------------------------- figures
def _figure(w=5.0, h=4.0, nrows=1, ncols=1, **kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, **kw)
    return fig, axes


_STYLE = {0.75: dict(marker="o", color="C0", ls="-"), 0.10: dict(marker="s", color="C3", ls="--")}


def _style(w):
    return _STYLE.get(round(w, 2), dict(marker="^", color="C2", ls=":"))


def plot_fig1(paths: dict, out: str) -> None:
    """Paper Fig. 1: normalised ``E - E_inf`` and ``sigma / gamma`` after the step, several runs.

    ``paths``: label -> run file.  ``E_inf`` is the last recorded energy.
    """
    from .runio import read_parameters, read_series

    fig, (a0, a1) = _figure(5.5, 6.0, 2, 1, sharex=True)
    for k, (label, path) in enumerate(paths.items()):
        s = read_series(path)
        s = s[s["time"] > 0]
        t = s["time"].to_numpy()
        rows = _log_grid_rows(t, 40)
        E = s["energy"].to_numpy()
        gamma = float(read_parameters(path)["gamma"])
        ex = (E - E[-1])
        if ex[0] != 0:
            y = ex / ex[0]
            m = y[rows] > 0
            a0.loglog(t[rows][m], y[rows][m], lw=1.2, ls=["-", "--", "-.", ":"][k % 4], label=label)
        a1.semilogx(t[rows], s["stress"].to_numpy()[rows] / gamma, lw=1.2, ls=["-", "--", "-.", ":"][k % 4],
                    label=label)
    a0.set_ylabel(r"$(E - E_\infty) / (E_0 - E_\infty)$")
    a0.set_ylim(1e-7, 2)
    a1.set_ylabel(r"$\sigma / \gamma$")
    a1.set_xlabel(r"$t / \tau_d$")
    a0.legend(frameon=False, fontsize="small")
    fig.tight_layout()
    fig.savefig(out, dpi=150)


def plot_fig4(df: pd.DataFrame, fits: dict, out: str) -> None:
    """Paper Fig. 4: G, P, Z and tau_r against phi, both widths, with the G and P fits."""
    fig, ax = _figure(6.0, 9.0, 4, 1, sharex=True)
    grid = np.linspace(df["phi"].min(), df["phi"].max(), 300)
    for w, d in df.groupby("w"):
        st = _style(w)
        lab = f"w = {w:g}"
        ax[0].plot(d["phi"], d["G"], st["marker"], color=st["color"], mfc="none", label=lab)
        ax[1].plot(d["phi"], d["P"], st["marker"], color=st["color"], mfc="none", label=lab)
        ax[2].plot(d["phi"], d["Z"], st["marker"], color=st["color"], mfc="none", label=lab + " (all)")
        ax[2].plot(d["phi"], d["Z_nr"], st["marker"], color=st["color"], ms=3, label=lab + " (no rattlers)")
        ok = d["tau_r"].notna()
        ax[3].errorbar(d["phi"][ok], d["tau_r"][ok], yerr=d["tau_r_err"][ok], fmt=st["marker"],
                       color=st["color"], mfc="none", capsize=0, label=lab)
        f = fits.get(w, {})
        g = f.get("G")
        if g:
            ax[0].plot(grid, g["amplitude"] * np.clip(grid - g["phi_c"], 0, None) ** g["theta"], st["ls"],
                       color=st["color"], lw=1,
                       label=rf"$\phi_c$ = {g['phi_c']:.3f}, $\theta$ = {g['theta']:.2f}")
        pf = f.get("P")
        if pf:
            # the curve needs Z(phi): interpolate the measured Z
            o = np.argsort(d["phi"].to_numpy())
            zg = np.interp(grid, d["phi"].to_numpy()[o], d["Z"].to_numpy()[o])
            ax[1].plot(grid, pf["slope"] * zg * np.clip(grid - pf["phi_c"], 0, None), st["ls"],
                       color=st["color"], lw=1)
    ax[0].set_ylabel("G")
    ax[1].set_ylabel("P")
    ax[2].set_ylabel("Z")
    ax[3].set_ylabel(r"$\tau_r / \tau_d$")
    ax[3].set_yscale("log")
    ax[3].set_xlabel(r"gas fraction $\phi$")
    for a in ax:
        a.legend(frameon=False, fontsize="x-small")
    fig.tight_layout()
    fig.savefig(out, dpi=150)


def plot_fig5(df: pd.DataFrame, fits: dict, out: str) -> None:
    """Paper Fig. 5: G against Z, with the linear fits G = s (Z - Z_c)."""
    fig, ax = _figure(5.0, 4.0)
    for w, d in df.groupby("w"):
        st = _style(w)
        ax.plot(d["Z"], d["G"], st["marker"], color=st["color"], mfc="none", label=f"w = {w:g}")
        f = fits.get(w, {}).get("GZ")
        if f:
            z = np.linspace(f["Z_c"], d["Z"].max(), 50)
            ax.plot(z, f["slope"] * (z - f["Z_c"]), st["ls"], color=st["color"], lw=1,
                    label=rf"$Z_c$ = {f['Z_c']:.2f}")
    ax.set_xlabel("Z (rattlers included)")
    ax.set_ylabel("G")
    ax.legend(frameon=False, fontsize="small")
    fig.tight_layout()
    fig.savefig(out, dpi=150)


def fmt_interval(d: dict, key: str, digits: int = 3) -> str:
    """``v [lo, hi]`` of a fit dict (or just ``v``)."""
    v = d.get(key, np.nan)
    lo, hi = d.get(f"{key}_lo"), d.get(f"{key}_hi")
    if lo is None or not math.isfinite(lo):
        return f"{v:.{digits}f}"
    return f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
