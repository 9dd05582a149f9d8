"""Every picture renders to a file with the Agg backend."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis import (Coordination, ContactNetwork, NonaffineField, RigidClusters, StepStrain,  # noqa: E402
                      lattice_packing, plot_event, plot_nonaffine, plot_packing)


def test_figures(tmp_path):
    pos, radius, role, L, H = lattice_packing(8, 6, jitter=0.005, rng=1)
    ax = plot_packing(pos, radius, role, L, H)
    ax.figure.savefig(tmp_path / "fig2.png")
    cur = pos.copy()
    gamma = 1e-3
    cur[:, 0] += gamma * (pos[:, 1] - H / 2) + 1e-4 * np.sin(pos[:, 1]) * (role == 0)
    ax = plot_nonaffine(pos, cur, role, L, H, gamma, radius=radius)
    ax.figure.savefig(tmp_path / "fig3.png")
    traj = pos[None] + np.linspace(0, 1, 10)[:, None, None] * np.array([0.3, 0.0])
    ax = plot_event(traj, radius, L, H, role)
    ax.figure.savefig(tmp_path / "fig8.png")
    fig, axes = plt.subplots(2, 3, figsize=(12, 6))
    ContactNetwork().compute(pos, radius, role, L, H).plot(ax=axes[0, 0])
    RigidClusters().compute(pos, radius, role, L).plot(ax=axes[0, 1])
    Coordination().compute(pos, radius, role, L).plot(ax=axes[0, 2])
    NonaffineField().compute(pos, cur, radius, role, L, H, gamma).plot(ax=axes[1, 0], kind="nonaffine")
    t = np.logspace(-2, 3, 200)
    StepStrain().compute(t, 1 + 1e-9 * np.exp(-t / 50), 1e-5 * (0.3 + np.exp(-t / 50)), 1e-5).plot(ax=axes[1, 1:])
    fig.savefig(tmp_path / "all.png")
    plt.close("all")
    for name in ("fig2.png", "fig3.png", "fig8.png", "all.png"):
        assert (tmp_path / name).stat().st_size > 1000
