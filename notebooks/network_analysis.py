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
# # Contact network of a frame: contacts, Z, rattlers, rigid clusters, nonaffine motion
#
# Reads a step-strain run file with `avalanche.Run` and analyses its last frame with the
# `analysis` classes, which take a frame as it comes.  When `RUN` does not exist, the next
# cells make it: a small step strain (a few seconds; the first run on a machine spends
# about 30-60 s more compiling the numba core, cached after that).

# %% tags=["parameters"]
RUN = "step_strain.h5"  # the run file to read; made below when missing
N = 10                  # bubbles per side of the run made here
PHI = 0.87              # gas fraction (jamming: about 0.84)
GAMMA = 1e-3            # step strain
T_END = 100.0           # relaxation time recorded, tau_d
SEED = 1

# %%
import os

import matplotlib.pyplot as plt

from analysis import ContactNetwork, Coordination, NonaffineField, RigidClusters
from avalanche import Run

if not os.path.exists(RUN):
    from simcore import protocols
    from simcore.system import SystemParams

    protocols.step_strain(RUN, SystemParams(n=N, phi=PHI, seed=SEED), gamma=GAMMA, t_end=T_END)
run = Run(RUN)
run

# %% [markdown]
# ## One frame
#
# `run.frame(k)` holds the positions wrapped into the box (`pos`), the periods each bubble
# crossed (`image`, so `frame.unwrapped = pos + image * L`), radii, roles (0 bulk, -1 bottom
# wall, +1 top wall), the box and the frame's time and strain.  Frame 0 of a step strain
# is right after the step; the configuration before it is `run.reference()`.

# %%
frame = run.frame(-1)
print(frame)
print("frames stored wrapped:", run.frames_wrapped, "| largest image count:", abs(frame.image).max())

# %% [markdown]
# ## Contacts and the coordination number

# %%
contacts = run.contacts(-1)
print(f"{len(contacts)} contacts, elastic energy {contacts['energy'].sum():.6g} F0 <R>")
contacts.head()

# %%
coord = Coordination().compute(frame)
print(f"Z = {coord.Z:.3f} with rattlers, Z_nr = {coord.Z_nr:.3f} without; "
      f"rattlers: {coord.rattler_fraction:.1%} of the bulk bubbles")
coord.plot();

# %% [markdown]
# ## Rigid clusters (pebble game, walls as two rigid bodies)

# %%
rc = RigidClusters(walls="separate").compute(frame)
clamped = RigidClusters(walls="clamped").compute(frame)
print(f"{rc.n_clusters} rigid clusters, largest {rc.cluster_sizes[:3].tolist()} bonds; "
      f"wall to wall: {rc.spanning}")
print(f"floppy modes: {rc.n_floppy} (walls free), {clamped.n_floppy} (walls clamped)")

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 5))
ContactNetwork().compute(frame).plot(ax=axes[0])
axes[0].set_title("bubbles and the compressed-spring network (paper Fig. 2)")
rc.plot(ax=axes[1])
axes[1].set_title(f"rigid clusters; spanning = {rc.spanning}")
fig.tight_layout()

# %% [markdown]
# ## Nonaffine motion after the step
#
# Measured from the equilibrium before the step (`run.reference()`); `gamma` is the strain
# between the two frames.

# %%
na = NonaffineField().compute(run.reference(), frame)
print(f"gamma = {na.gamma:g}, nonaffinity sum|u_na|^2 / sum|u_aff|^2 = {na.nonaffinity:.3f}, "
      f"<|u_na|^2> / gamma^2 = {na.nonaffine_msd:.3g} <R>^2")
fig, axes = plt.subplots(1, 2, figsize=(11, 5))
na.plot(ax=axes[0])
axes[0].set_title("(r - r_e) / (gamma y) (paper Fig. 3)")
na.plot(ax=axes[1], kind="nonaffine")
axes[1].set_title("nonaffine displacement u - u_aff")
fig.tight_layout()
