# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The melting sweep: G, P, Z and tau_r against the gas fraction
#
# `avalanche melt` runs a step strain at every gas fraction of a grid, for two widths of
# the radius distribution, and writes one row per run to `data/results/melt.csv` and the
# fits per width to `melt_fits.csv` (docs/reproduction.md).  This notebook plots both, then
# makes one point of the sweep on a small system and reads it with `avalanche.Run`, to show
# where the numbers of a row come from.

# %% tags=["parameters"]
DATA = "../data/results"   # folder of melt.csv and melt_fits.csv
RUN = "melt_point.h5"      # one step-strain run; made below when missing
N = 8                      # bubbles per side of that run
W = 0.75                   # radius-distribution width
PHI = 0.9                  # gas fraction
GAMMA = 1e-5               # step strain
T_END = 2000.0             # relaxation time recorded, tau_d
SEED = 0

# %%
import os

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from analysis import Coordination, StepStrain
from avalanche import Run
from avalanche.reproduce import analyse_step_strain

melt = pd.read_csv(os.path.join(DATA, "melt.csv"))
fits = pd.read_csv(os.path.join(DATA, "melt_fits.csv")).set_index("w")
melt.groupby("w")[["phi", "G", "P", "Z", "Z_nr", "tau_r"]].describe().T.head(12)

# %% [markdown]
# ## Fits per width
#
# `G = A (phi - phi_c)^theta`, `P = c Z (phi - phi_c)`, `G = s (Z - Z_c)`, with 95 % bootstrap
# intervals; `phi_span` is where a rigid cluster first joins the walls.

# %%
cols = ["G_phi_c", "G_phi_c_lo", "G_phi_c_hi", "G_theta", "G_theta_lo", "G_theta_hi", "P_phi_c", "GZ_Z_c",
        "phi_span"]
fits[cols]

# %%
fig, axes = plt.subplots(2, 2, figsize=(10, 7))
grid = np.linspace(melt["phi"].min(), melt["phi"].max(), 300)
for (w, d), color in zip(melt.groupby("w"), ("tab:blue", "tab:red")):
    f = fits.loc[w]
    label = f"w = {w:g}"
    axes[0, 0].plot(d["phi"], d["G"], "o", mfc="none", color=color, label=label)
    axes[0, 0].plot(grid, f["G_amplitude"] * np.clip(grid - f["G_phi_c"], 0, None) ** f["G_theta"], "-",
                    color=color, lw=1, label=rf"$\phi_c$ = {f['G_phi_c']:.3f}, $\theta$ = {f['G_theta']:.2f}")
    axes[0, 1].plot(d["phi"], d["P"], "o", mfc="none", color=color, label=label)
    axes[1, 0].plot(d["phi"], d["Z"], "o", mfc="none", color=color, label=label + " (all)")
    axes[1, 0].plot(d["phi"], d["Z_nr"], ".", color=color, label=label + " (no rattlers)")
    ok = d["tau_r"].notna()
    axes[1, 1].errorbar(d["phi"][ok], d["tau_r"][ok], yerr=d["tau_r_err"][ok], fmt="o", mfc="none",
                        color=color, label=label)
for ax, name in zip(axes.flat, ("G", "P", "Z", r"$\tau_r / \tau_d$")):
    ax.set_xlabel(r"gas fraction $\phi$")
    ax.set_ylabel(name)
    ax.legend(frameon=False, fontsize="x-small")
axes[1, 1].set_yscale("log")
fig.tight_layout()

# %%
fig, ax = plt.subplots(figsize=(5.5, 4))
for (w, d), color in zip(melt.groupby("w"), ("tab:blue", "tab:red")):
    f = fits.loc[w]
    ax.plot(d["Z"], d["G"], "o", mfc="none", color=color, label=f"w = {w:g}")
    z = np.linspace(f["GZ_Z_c"], d["Z"].max(), 50)
    ax.plot(z, f["GZ_slope"] * (z - f["GZ_Z_c"]), "-", color=color, lw=1, label=rf"$Z_c$ = {f['GZ_Z_c']:.2f}")
ax.set_xlabel("Z (rattlers included)")
ax.set_ylabel("G")
ax.legend(frameon=False, fontsize="small")
fig.tight_layout()

# %% [markdown]
# ## One point of the sweep, read with `avalanche.Run`

# %%
if not os.path.exists(RUN):
    from simcore import protocols
    from simcore.system import SystemParams

    protocols.step_strain(RUN, SystemParams(n=N, w=W, phi=PHI, seed=SEED), gamma=GAMMA, t_end=T_END)
run = Run(RUN)
s = run.series
s = s[s["t"] > 0]
relax = StepStrain().compute(s["t"].to_numpy(), s["E"].to_numpy(), s["sigma"].to_numpy(), run.parameters["gamma"])
coord = Coordination().compute(run.frame(-1))
print(run)
print(f"G = {relax.G:.4g}, tau_r = {relax.tau_r:.4g} +- {relax.tau_r_err:.2g}, "
      f"Z = {coord.Z:.3f}, Z_nr = {coord.Z_nr:.3f}")
relax.plot();

# %% [markdown]
# The row `avalanche melt` writes for this file (`avalanche.reproduce.analyse_step_strain`):

# %%
pd.Series(analyse_step_strain(RUN))
