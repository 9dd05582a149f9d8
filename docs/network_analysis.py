# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Contact network, coordination, rattlers and rigid clusters
#
# Builds a small bubble system, equilibrates it with `simcore.minimize.equilibrate`
# when that exists (otherwise uses a hand-made jammed triangular lattice), and reads
# off the contact network, Z with and without rattlers, and the rigid-cluster
# decomposition by the pebble game.  Set `N`, `PHI`, `OUT_DIR` before running (or
# pass them as `init_globals` to `runpy.run_path`).

# %%
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis import ContactNetwork, Coordination, RigidClusters, lattice_packing, plot_packing, wall_stress  # noqa: E402

N = globals().get("N", 10)
PHI = globals().get("PHI", 0.88)
W = globals().get("W", 0.75)
SEED = globals().get("SEED", 1)
OUT_DIR = globals().get("OUT_DIR", os.environ.get("NETWORK_ANALYSIS_OUT", "."))

# %% [markdown]
# ## A configuration

# %%
try:
    from simcore.minimize import equilibrate
    from simcore.system import SystemParams, build_system
except ImportError:  # the minimiser is not there yet
    equilibrate = None

if equilibrate is not None:
    system = build_system(SystemParams(n=N, phi=PHI, w=W, seed=SEED))
    reports = equilibrate(system)
    pos, radius, role, L, H = system.pos, system.radius, system.role, system.L, system.H
    source = f"{N}x{N}, phi={PHI}, w={W}, seed={SEED}, equilibrated ({reports[-1].iterations} FIRE steps)"
else:
    pos, radius, role, L, H = lattice_packing(N, N, overlap=0.05, jitter=0.005, rng=SEED)
    source = f"hand-made jammed triangular lattice {N}x{N}"
print(source)

# %% [markdown]
# ## Network, Z, rattlers

# %%
net = ContactNetwork().compute(pos, radius, role, L, H)
coord = Coordination().compute(pos, radius, role, L)
sigma, P = wall_stress(pos, radius, role, L)
print(f"contacts {net.n_contacts}, energy {net.energy:.6g}")
print(f"Z = {coord.Z:.3f} (all), Z_nr = {coord.Z_nr:.3f} (no rattlers), rattlers {coord.rattler_fraction:.1%}")
print(f"sigma = {sigma:.3g}, P = {P:.4g}")

# %% [markdown]
# ## Rigid clusters (pebble game, walls as rigid bodies)

# %%
rc = RigidClusters(walls="separate").compute(pos, radius, role, L)
clamped = RigidClusters(walls="clamped").compute(pos, radius, role, L)
print(f"rigid clusters {rc.n_clusters}, largest {rc.cluster_sizes[:3].tolist()} bonds, spanning {rc.spanning}")
print(f"floppy modes: {rc.n_floppy} (walls free), {clamped.n_floppy} (walls clamped); "
      f"redundant bonds {int(rc.redundant.sum())}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 5.5))
plot_packing(pos, radius, role, L, H, ax=axes[0])
axes[0].set_title("compressed-spring network (cf. paper Fig. 2)")
rc.plot(ax=axes[1])
axes[1].set_title(f"rigid clusters; spanning = {rc.spanning}")
fig.suptitle(source)
figure_path = os.path.join(OUT_DIR, "network_analysis.png")
fig.savefig(figure_path, dpi=80)
plt.close(fig)
print("wrote", figure_path)
