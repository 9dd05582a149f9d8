"""The system builder and the equilibration."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from simcore.cells import build_pairs
from simcore.forces import forces
from simcore.minimize import FireSettings, equilibrate
from simcore.system import WIDTH_TOLERANCE, SystemParams, build_system


@settings(max_examples=40, deadline=None)
@given(n=st.integers(3, 14), w=st.floats(0.0, 0.9), phi=st.floats(0.5, 1.2), seed=st.integers(0, 2**31),
       dim=st.sampled_from([2, 2, 3]))
def test_exact_phi_and_radius_rules(n, w, phi, seed, dim):
    if dim == 3:
        n = min(n, 7)
    p = SystemParams(n=n, phi=phi, w=w, dim=dim, seed=seed)
    s = build_system(p)
    assert s.gas_fraction() == pytest.approx(phi, rel=1e-13)
    assert s.pos.shape == (n**dim, dim) and s.radius.shape == (n**dim,)
    assert (s.role == 0).sum() == p.n_bulk and (s.role == -1).sum() == p.n_wall == (s.role == 1).sum()
    moment = 1 + w * w / 6 if dim == 2 else 1 + w * w / 2
    for role in (-1, 1, 0):
        r = s.radius[s.role == role]
        assert np.all((r >= 1 - w - 1e-15) & (r <= 1 + w + 1e-15))
        assert np.sum(r**dim) == pytest.approx(r.size * moment, rel=1e-13)  # each group's exact share
        if w >= 1e-9:
            assert abs(np.std(r) / (w / math.sqrt(6)) - 1) <= WIDTH_TOLERANCE
    assert np.all(s.pos[s.role == -1, 1] == 0.0) and np.all(s.pos[s.role == 1, 1] == s.H)
    assert s.H == pytest.approx(s.L * (n - 1) / n)


def test_same_seed_same_bits():
    a = build_system(SystemParams(n=10, seed=3))
    b = build_system(SystemParams(n=10, seed=3))
    c = build_system(SystemParams(n=10, seed=4))
    assert np.array_equal(a.radius, b.radius) and np.array_equal(a.pos, b.pos)
    assert not np.array_equal(a.radius, c.radius)


@pytest.mark.parametrize("bad", [dict(phi=0), dict(phi=-1), dict(w=1.0), dict(w=-0.1), dict(n=2), dict(phi=math.nan),
                                 dict(dim=4), dict(seed=-1), dict(alpha=1.0)])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        SystemParams(**bad)


@pytest.mark.parametrize("phi,dim,n", [(1.0, 2, 12), (0.86, 2, 10), (0.9, 3, 5)])
def test_equilibration_reaches_zero_force(phi, dim, n):
    s = build_system(SystemParams(n=n, phi=phi, w=0.75, dim=dim, seed=1))
    reports = equilibrate(s)
    assert [r.stage for r in reports] == ["bottom wall", "top wall", "bulk"]
    assert all(r.converged and r.residual < 1e-12 for r in reports)
    pi, pj = build_pairs(s.pos, s.radius, s.L, 0.3, s.role)
    f = np.zeros_like(s.pos)
    forces(s.pos, s.radius, pi, pj, s.L, 2.0, f)
    assert np.max(np.linalg.norm(f[: s.n_bulk], axis=1)) < 1e-12
    for role in (-1, 1):
        # walls slide freely in x (and z): their total lateral force vanishes
        lateral = f[s.role == role].sum(axis=0)[[a for a in range(dim) if a != 1]]
        assert np.all(np.abs(lateral) / s.n_wall < 1e-12)
    assert np.all(s.pos[s.role == -1, 1] == 0.0) and np.all(s.pos[s.role == 1, 1] == s.H)


def test_paper_dynamics_minimiser_reaches_the_same_kind_of_minimum():
    s = build_system(SystemParams(n=6, phi=1.0, seed=2))
    rep = equilibrate(s, FireSettings(method="overdamped", dt0=0.2, ftol=1e-10))
    assert rep[-1].converged and rep[-1].iterations > 0


def test_aspect_widens_the_walls_at_the_same_phi_and_height():
    from simcore.system import SystemParams, build_system

    sq, wide = SystemParams(n=6, phi=0.95, seed=2), SystemParams(n=6, phi=0.95, seed=2, aspect=3)
    s = build_system(wide)
    assert (wide.n_wall, wide.n_bulk, s.pos.shape[0]) == (18, 72, 108)
    assert wide.L == pytest.approx(3 * sq.L) and wide.H == pytest.approx(sq.H)
    assert s.gas_fraction() == pytest.approx(0.95, rel=1e-13)
    assert np.all((s.pos[:, 0] >= 0) & (s.pos[:, 0] < wide.L))
    with pytest.raises(ValueError, match="aspect"):
        SystemParams(n=6, dim=3, aspect=2)
