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


def _drawn(ax):
    """Every vertex of every collection on ``ax``, in drawing order."""
    out = []
    for c in ax.collections:
        if hasattr(c, "get_segments"):
            out += [np.asarray(s) for s in c.get_segments()]
        else:
            out += [p.vertices for p in c.get_paths()]
    return out


def _unwrapped(pos, L, seed=0):
    """``pos`` moved by random whole periods along x, as a run file's frames store them."""
    image = np.random.default_rng(seed).integers(-9, 10, size=len(pos))
    out = pos.copy()
    out[:, 0] += image * L
    return out


def test_pictures_of_unwrapped_positions_are_those_of_wrapped_ones():
    pos, radius, role, L, H = lattice_packing(8, 6, overlap=0.05, jitter=0.005, rng=2)
    far = _unwrapped(pos, L)
    for draw in (lambda p: plot_packing(p, radius, role, L, H),
                 lambda p: RigidClusters().compute(p, radius, role, L).plot(),
                 lambda p: ContactNetwork().compute(p, radius, role, L, H).plot(),
                 lambda p: NonaffineField().compute(p, p, radius, role, L, H, 1e-3).plot()):
        want, got = _drawn(draw(pos)), _drawn(draw(far))
        assert len(got) == len(want) > 0
        assert all(np.allclose(a, b, rtol=0, atol=1e-9) for a, b in zip(want, got))
        x = np.concatenate([v[:, 0] for v in got])
        assert x.min() > -3 and x.max() < L + 3  # inside the box, give or take a bubble
        plt.close("all")


def test_rigid_clusters_of_unwrapped_positions():
    pos, radius, role, L, H = lattice_packing(8, 6, overlap=0.05, jitter=0.005, rng=3)
    a = RigidClusters(periodic="cut").compute(pos, radius, role, L)
    b = RigidClusters(periodic="cut").compute(_unwrapped(pos, L, 1), radius, role, L)
    assert (a.n_clusters, a.n_floppy, a.spanning) == (b.n_clusters, b.n_floppy, b.spanning)
    assert np.array_equal(a.bond_cluster, b.bond_cluster)
