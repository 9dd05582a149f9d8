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
# # Avalanches of a steady shear: series, events, P(Delta E), fit
#
# Reads a steady-shear run file with `avalanche.Run`.  When `RUN` does not exist, the next
# cell makes a small one (about ten seconds; the first run on a machine spends 30-60 s more
# compiling the numba core).  The paper's Table I runs are `avalanche table1`; this is the
# same analysis on one file.

# %% tags=["parameters"]
RUN = "steady_shear.h5"  # the run file to read; made below when missing
N = 8                    # bubbles per side of the run made here
RATE = 1e-3              # strain rate, 1/tau_d
STRAIN = 4.0             # total strain
SEED = 1
SKIP_STRAIN = 0.5        # transient left out of the statistics

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from avalanche import Run
from avalanche.fits import Fit

if not os.path.exists(RUN):
    from simcore import protocols
    from simcore.system import SystemParams

    protocols.steady_shear(RUN, SystemParams(n=N, seed=SEED), rate=RATE, strain=STRAIN)
run = Run(RUN)
run

# %% [markdown]
# ## The series
#
# `run.series` is a DataFrame: `t` (tau_d), `strain`, `E` (F0 <R>), `sigma` and `P` (F0).

# %%
s = run.series
fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
for ax, col, label in zip(axes, ("E", "sigma", "P"), ("energy E", "shear stress sigma", "pressure P")):
    ax.plot(s["strain"], s[col], lw=0.7)
    ax.set_ylabel(label)
axes[-1].set_xlabel("strain")
fig.tight_layout()

# %% [markdown]
# ## Events
#
# An event is a drop of E between a local maximum and the next minimum, larger than the
# noise floor (`avalanche.events.detect_events`); `x = Delta E / E_b` with `E_b` the mean
# energy per bubble.

# %%
ev = run.events(skip_strain=SKIP_STRAIN)
print(f"{len(ev)} events; E_b = {ev.attrs['e_b']:.4g} F0 <R>, threshold {ev.attrs['threshold']:.3g}")
ev[["strain_start", "strain_end", "dE", "x", "duration"]].head()

# %%
fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(s["strain"], s["E"], lw=0.7, color="0.4")
ax.plot(ev["strain_start"], ev["energy_start"], "v", color="tab:red", ms=4, label="event start")
ax.plot(ev["strain_end"], ev["energy_end"], "^", color="tab:blue", ms=4, label="event end")
ax.set_xlabel("strain")
ax.set_ylabel("E")
ax.legend(frameon=False)
fig.tight_layout()

# %% [markdown]
# ## P(Delta E) and its fit
#
# Log-binned density of `x`, and the truncated power law `x^-tau exp(-x / x_c)` fitted by
# maximum likelihood (`avalanche.fits.Fit`; `avalanche fit` adds bootstrap intervals and
# the goodness of fit).

# %%
x = ev["x"].to_numpy()
x = x[np.isfinite(x) & (x > 0)]
fig, ax = plt.subplots(figsize=(6, 4.5))
if x.size >= 3:
    fit = Fit(x)
    edges = np.logspace(np.log10(x.min()), np.log10(x.max()) + 1e-9, max(4, min(15, x.size // 3)))
    density, _ = np.histogram(x, bins=edges, density=True)
    centres = np.sqrt(edges[1:] * edges[:-1])
    ax.loglog(centres[density > 0], density[density > 0], "o", mfc="none", label=f"{x.size} events")
    t = fit.truncated_power_law
    grid = np.logspace(np.log10(fit.xmin), np.log10(x.max()), 100)
    ax.loglog(grid, fit.pdf("truncated_power_law", grid), "-",
              label=f"tau = {t.params['tau']:.2f}, x_c = {t.params['x_c']:.3g}")
    print(f"truncated power law: tau = {t.params['tau']:.3f}, x_c = {t.params['x_c']:.4g}, "
          f"KS distance {t.ks:.3f}, {t.n} events above xmin = {fit.xmin:.3g}")
else:
    ax.text(0.5, 0.5, f"{x.size} events: too few to fit", transform=ax.transAxes, ha="center")
ax.set_xlabel(r"$x = \Delta E / E_b$")
ax.set_ylabel(r"$P(x)$")
ax.legend(frameon=False)
fig.tight_layout()
