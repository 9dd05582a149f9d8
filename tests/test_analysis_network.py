"""Contact network, forces and wall stress against plain O(N^2) NumPy."""
import numpy as np
import pytest

from analysis.lattices import lattice_packing
from analysis.network import ContactNetwork, contact_forces, wall_stress
from simcore.system import SystemParams, build_system


def naive_contacts(pos, radius, L, alpha):
    n = pos.shape[0]
    out = {}
    for i in range(n):
        for j in range(i + 1, n):
            d = pos[i] - pos[j]
            d[0] -= L * np.rint(d[0] / L)
            r = np.linalg.norm(d)
            S = radius[i] + radius[j]
            if r < S:
                xi = S - r
                out[(i, j)] = (xi, (xi / S) ** (alpha - 1) * d / r)
    return out


@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_contact_forces_match_naive(alpha):
    s = build_system(SystemParams(n=8, phi=1.0, w=0.75, seed=3))
    c = contact_forces(s.pos, s.radius, s.L, alpha)
    ref = naive_contacts(s.pos, s.radius, s.L, alpha)
    assert set(zip(c["pi"].tolist(), c["pj"].tolist())) == set(ref)
    for e, key in enumerate(zip(c["pi"].tolist(), c["pj"].tolist())):
        xi, F = ref[key]
        assert c["overlap"][e] == pytest.approx(xi, rel=1e-12)
        np.testing.assert_allclose(c["force_vector"][e], F, rtol=1e-10, atol=1e-14)
    if alpha == 2.0:
        np.testing.assert_allclose(c["force"], c["k"] * c["overlap"], rtol=1e-12)
        np.testing.assert_allclose(c["energy"], 0.5 * c["k"] * c["overlap"] ** 2, rtol=1e-12)


def test_graph_attributes_and_merged_walls():
    pos, radius, role, L, H = lattice_packing(8, 6, overlap=0.1)
    net = ContactNetwork().compute(pos, radius, role, L, H)
    g = net.graph
    assert g.number_of_nodes() == pos.shape[0]
    assert g.number_of_edges() == net.n_contacts
    i = int(np.flatnonzero(role == 0)[0])
    assert g.degree[i] == 6
    assert g.nodes[i]["role"] == 0 and g.nodes[i]["radius"] == pytest.approx(0.55)
    for _, _, d in g.edges(data=True):
        assert d["overlap"] == pytest.approx(0.1)
        assert d["force"] == pytest.approx(d["k"] * d["overlap"])
        assert np.linalg.norm(d["force_vector"]) == pytest.approx(d["force"])
    merged = ContactNetwork(merge_walls=True).compute(pos, radius, role, L, H).graph
    # each wall bubble touches 2 bubbles of the next row: 16 contacts per wall
    assert merged.degree["bottom"] == 16 and merged.degree["top"] == 16
    assert merged.number_of_nodes() == int((role == 0).sum()) + 2
    assert net.energy == pytest.approx(net.n_contacts * 0.5 * 0.1**2 / 1.1)


def test_wall_stress_signs_under_shear():
    pos, radius, role, L, H = lattice_packing(8, 6, overlap=0.05)
    s0, P0 = wall_stress(pos, radius, role, L)
    assert s0 == pytest.approx(0.0, abs=1e-12) and P0 > 0
    sheared = pos.copy()
    sheared[:, 0] += 0.01 * (pos[:, 1] - 0.5 * H)
    s1, _ = wall_stress(sheared, radius, role, L)
    assert s1 > 0  # resists the imposed positive strain


def test_validation_errors():
    with pytest.raises(ValueError):
        ContactNetwork(alpha=1.0)
    with pytest.raises(RuntimeError):
        ContactNetwork().graph
    with pytest.raises(ValueError):
        contact_forces(np.zeros((3, 4)), np.ones(3), 10.0)


def test_contacts_across_the_boundary_are_flagged_for_unwrapped_positions():
    """Bubbles 0 and 1 touch inside the box once x = 10.5 is wrapped to 0.5: no boundary crossing."""


    r = contact_forces(np.array([[10.5, 5.0], [0.8, 5.0], [5.0, 5.0]]), np.full(3, 0.5), 10.0)
    assert r["wrap"].tolist() == [False]
    r = contact_forces(np.array([[9.8, 5.0], [0.1, 5.0], [5.0, 5.0]]), np.full(3, 0.5), 10.0)
    assert r["wrap"].tolist() == [True]


@pytest.mark.parametrize("bad", [dict(L=-1.0), dict(L=0.0), dict(L=float("nan")), dict(pos=np.nan),
                                 dict(radius=0.0)])
def test_a_bad_configuration_is_refused(bad):
    from analysis import Coordination, RigidClusters

    rng = np.random.default_rng(0)
    pos, radius, role = rng.uniform(0, 10, (20, 2)), np.full(20, 1.0), np.zeros(20, np.int8)
    L = bad.get("L", 10.0)
    if "pos" in bad:
        pos[3, 0] = bad["pos"]
    if "radius" in bad:
        radius[2] = bad["radius"]
    for cls in (Coordination, RigidClusters):
        with pytest.raises(ValueError):
            cls().compute(pos, radius, role, L)


def test_bond_lists_are_checked():
    from analysis import Coordination, RigidClusters

    role = np.zeros(4, np.int8)
    for pi, pj in (([0], [1, 2]), ([0], [7]), ([1], [1])):
        with pytest.raises(ValueError):
            Coordination().compute_bonds(pi, pj, role)
        with pytest.raises(ValueError):
            RigidClusters().compute_bonds(4, pi, pj)
    with pytest.raises(ValueError, match="radius must have shape"):
        RigidClusters().compute(np.zeros((4, 2)) + np.arange(4)[:, None], np.ones(2), role, 10.0)
