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


def plot_fig7(df, sdf, fits: dict, paths, out: str, inset_rates=(1e-5, 1e-3, 1e-1)) -> None:
    """Average and maximum wall stress vs rate (error bars: rms), fits, Eq. 7; raw sigma(gamma) inset."""
    from simcore import runfile

    from .rheology import eq7_rate

    fig, ax = _figure()
    ax.errorbar(df["rate"], df["mean"], yerr=df["rms"], fmt="o", ms=4, capsize=2, label="average (bars: rms)")
    ax.plot(df["rate"], df["max"], "s", ms=4, mfc="none", label="maximum")
    g = np.logspace(np.log10(df["rate"].min()), np.log10(df["rate"].max()), 200)
    b = fits.get("bingham_max", {})
    if "mu_p" in b:
        ax.plot(g, b["sigma_y"] + b["mu_p"] * g, "k-", lw=1,
                label=rf"Bingham (max): $\sigma_y$={b['sigma_y']:.3g}, $\mu_p$={b['mu_p']:.3g}")
        sa = b["sigma_y"] * (1 + np.logspace(-4, 3, 300))
        ax.plot(eq7_rate(sa, b["sigma_y"], b["mu_p"]), sa, "k:", lw=1, label="Eq. 7")
    h = fits.get("herschel_bulkley_mean", {})
    if "n" in h:
        ax.plot(g, h["sigma_y"] + h["k"] * g ** h["n"], "C0--", lw=1, label=f"HB (average): n={h['n']:.2f}")
    if sdf is not None and len(sdf):
        moving = sdf[sdf["rate"] > 0]
        ax.errorbar(moving["rate"], moving["stress"], xerr=moving["rate_err"], fmt="D", ms=4, color="C3",
                    label="constant stress")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$\dot\gamma\,\tau_d$")
    ax.set_ylabel(r"$\sigma$ ($F_0$ per wall bubble)")
    ax.legend(loc="upper left", fontsize=7)
    ins = ax.inset_axes([0.62, 0.08, 0.35, 0.32])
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
