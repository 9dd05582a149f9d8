"""Z of lattices, rattler pruning against a plain Python fixed point."""
import numpy as np
import pytest

from analysis.coordination import Coordination
from analysis.lattices import lattice_packing
from simcore.system import SystemParams, build_system


def naive_rattlers(n, pi, pj, role, z_min):
    alive = np.ones(n, bool)
    changed = True
    while changed:
        changed = False
        for i in range(n):
            if role[i] != 0 or not alive[i]:
                continue
            z = sum(1 for a, b in zip(pi, pj) if (a == i and alive[b]) or (b == i and alive[a]))
            if z < z_min:
                alive[i] = False
                changed = True
    return ~alive


@pytest.mark.parametrize("kind,z", [("triangular", 6.0), ("square", 4.0)])
def test_lattice_coordination(kind, z):
    pos, radius, role, L, H = lattice_packing(9 if kind == "square" else 8, 7, kind=kind)
    c = Coordination().compute(pos, radius, role, L)
    assert c.Z == z and c.Z_nr == z and c.rattler_fraction == 0.0


def test_cascading_rattlers():
    # bulk 0..4, walls 5 (bottom), 6 (top). 0 has 2 contacts; removing it drops 1 to 2, then 2.
    role = np.array([0, 0, 0, 0, 0, -1, 1], np.int8)
    bonds = [(0, 1), (0, 5), (1, 2), (1, 6), (2, 3), (2, 4), (3, 4), (3, 5), (3, 6), (4, 5), (4, 6)]
    pi, pj = np.array(bonds).T
    c = Coordination().compute_bonds(pi, pj, role)
    np.testing.assert_array_equal(c.rattlers, [True, True, True, False, False, False, False])
    assert c.Z == pytest.approx((2 + 3 + 3 + 4 + 4) / 5)
    assert c.Z_nr == pytest.approx((3 + 3) / 2)  # 3: {4, 5, 6}; 4: {3, 5, 6}
    assert c.rattler_fraction == pytest.approx(3 / 5)


def test_rattlers_match_naive_on_random_graphs():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = 20
        role = np.zeros(n, np.int8)
        role[-3:] = -1
        m = int(rng.integers(10, 40))
        e = rng.integers(0, n, size=(m, 2))
        e = np.unique(np.sort(e[e[:, 0] != e[:, 1]], axis=1), axis=0)
        c = Coordination().compute_bonds(e[:, 0], e[:, 1], role)
        np.testing.assert_array_equal(c.rattlers, naive_rattlers(n, e[:, 0], e[:, 1], role, 3))


def test_unrelaxed_system_runs_and_3d_threshold():
    s = build_system(SystemParams(n=6, phi=1.0, w=0.75, seed=2))
    c = Coordination().compute(s.pos, s.radius, s.role, s.L)
    assert 0 < c.Z_nr and 0 <= c.rattler_fraction <= 1
    s3 = build_system(SystemParams(n=4, phi=0.8, w=0.1, dim=3, seed=2))
    c3 = Coordination().compute(s3.pos, s3.radius, s3.role, s3.L)
    assert c3.rattlers.shape == (64,) and c3.Z > 0
