"""Figures of the rheology commands in the style of the paper's Fig. 6 (stress ramp) and Fig. 7 (flow curve)."""
from __future__ import annotations

import numpy as np

__all__ = ["plot_fig6", "plot_fig7"]


def _figure():
    """A figure outside pyplot (no backend chosen, nothing left open)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    return fig, fig.subplots()


def plot_fig6(branches: dict, out: str) -> None:
    """``branches``: {label: dict of arrays (applied_stress, strain, slip)}; sigma/gamma vs |gamma|, raw inset."""
    fig, ax = _figure()
    ins = ax.inset_axes([0.55, 0.55, 0.42, 0.4])
    for (label, b), marker in zip(branches.items(), "os^vD<>"):
        s, g, slip = np.abs(b["applied_stress"]), np.abs(b["strain"]), b["slip"] > 0
        ax.plot(g, s / g, marker, ms=3.5, mfc="none", label=label)
        line, = ins.plot(b["strain"], b["applied_stress"], marker, ms=2.0)
        for k in np.flatnonzero(slip):
            if k > 0:
                ins.plot(b["strain"][k - 1:k + 1], b["applied_stress"][k - 1:k + 1], "--", color=line.get_color(), lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(r"$|\gamma|$")
    ax.set_ylabel(r"$\sigma/\gamma$ ($F_0$ per wall bubble)")
    ax.legend(loc="lower left", fontsize=8)
    ins.set_xlabel(r"$\gamma$", fontsize=8)
    ins.set_ylabel(r"$\sigma$", fontsize=8)
    ins.tick_params(labelsize=7)
    fig.savefig(out, dpi=150)


def _flow_panel(ax, df, fits, kind):
    """One panel of Fig. 7: ``kind`` '' (the springs' wall stress) or 'drive_' (with the walls' drag)."""
    from .rheology import eq7_rate

    mean, mx = df[f"{kind}mean"], df[f"{kind}max"]
    ax.errorbar(df["rate"], mean, yerr=df["rms"], fmt="o", ms=4, capsize=2, label="average (bars: rms)")
    ax.plot(df["rate"], mx, "s", ms=4, mfc="none", label="maximum")
    b = fits.get(f"bingham_{kind}max", {})
    top = df["rate"].max() if kind else min(df["rate"].max(), b.get("max_rate", np.inf))
    g = np.logspace(np.log10(df["rate"].min()), np.log10(top), 200)  # the springs' fits: their range only
    if "mu_p" in b:
        ax.plot(g, b["sigma_y"] + b["mu_p"] * g, "k-", lw=1,
                label=rf"Bingham (max): $\sigma_y$={b['sigma_y']:.3g}, $\mu_p$={b['mu_p']:.3g}")
        if kind:
            sa = b["sigma_y"] * (1 + np.logspace(-4, 3, 300))
            ax.plot(eq7_rate(sa, b["sigma_y"], b["mu_p"]), sa, "k:", lw=1, label="Eq. 7")
    h = fits.get(f"herschel_bulkley_{kind}mean", {})
    if "n" in h:
        ax.plot(g, h["sigma_y"] + h["k"] * g ** h["n"], "C0--", lw=1, label=f"HB (average): n = {h['n']:.2f}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$\dot\gamma\,\tau_d$")
    ax.legend(loc="upper left", fontsize=6)


def plot_fig7(df, sdf, fits: dict, paths, out: str, inset_rates=(1e-5, 1e-3, 1e-1)) -> None:
    """Fig. 7 in two panels: the wall stress of the springs, and the driving stress (springs plus
    the walls' drag) with Eq. 7 and the constant-stress runs; raw sigma(gamma) of a few rates inset."""
    from matplotlib.figure import Figure

    from simcore import runfile

    fig = Figure(figsize=(10, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    pos = df[df["mean"] > 0]
    _flow_panel(left, pos, fits, "")
    left.set_ylabel(r"wall stress $\sigma$ ($F_0$ per wall bubble)")
    _flow_panel(right, df, fits, "drive_")
    right.set_ylabel(r"driving stress $\sigma + b\,v_{wall}$")
    if sdf is not None and len(sdf):
        moving = sdf[sdf["rate"] > 0]
        for (a, d), color in zip(moving.groupby("aspect"), ("C3", "C2", "C4", "C5")):
            right.errorbar(d["rate"], d["stress"], xerr=d["rate_err"], fmt="D", ms=4 - 0.6 * (a > 1), color=color,
                           label=f"constant stress, walls {a} x" if a > 1 else "constant stress")
        right.legend(loc="upper left", fontsize=6)
    ins = left.inset_axes([0.6, 0.08, 0.37, 0.3])
    for path in paths:
        rate = float(runfile.read_parameters(path)["rate"])
        if any(np.isclose(rate, r) for r in inset_rates):
            o = runfile.read_observables(path, ("strain", "shear_stress"))
            keep = o["strain"] <= 1.0
            ins.plot(o["strain"][keep], o["shear_stress"][keep], lw=0.6, label=f"{rate:g}")
    ins.set_xlabel(r"$\gamma$", fontsize=7)
    ins.tick_params(labelsize=6)
    ins.legend(fontsize=5, loc="upper right")
    fig.savefig(out, dpi=150)
