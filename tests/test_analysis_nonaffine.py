"""Affine maps give zero nonaffinity; D2_min, segments and minimum images."""
import numpy as np
import pytest

from analysis.nonaffine import NonaffineField, d2min, neighbour_pairs, nonaffine_displacement
from simcore.system import SystemParams, build_system


def sheared(pos, gamma, H, L):
    out = pos.copy()
    out[:, 0] = (out[:, 0] + gamma * (pos[:, 1] - 0.5 * H)) % L
    return out


@pytest.mark.parametrize("gamma", [1e-5, 0.05, 0.4])
def test_affine_map_is_exactly_nonaffine_free(gamma):
    s = build_system(SystemParams(n=8, phi=1.0, w=0.75, seed=4))
    cur = sheared(s.pos, gamma, s.H, s.L)
    # unrelaxed packing: some bubbles have < 2 non-collinear contacts, so use a cutoff
    f = NonaffineField(r_cut=4.0).compute(s.pos, cur, s.radius, s.role, s.L, s.H, gamma)
    assert np.max(np.abs(f.nonaffine)) < 1e-12
    assert f.nonaffinity < 1e-20
    np.testing.assert_allclose(f.segments, np.tile([1.0, 0.0], (s.pos.shape[0], 1)), atol=1e-9 / gamma * 1e-3 + 1e-9)
    ok = np.isfinite(f.d2min)
    assert ok.all()
    assert np.nanmax(f.d2min) < 1e-20
    np.testing.assert_allclose(f.local_gradient[ok], np.tile([[1, gamma], [0, 1]], (ok.sum(), 1, 1)), atol=1e-10)


def test_single_bubble_kick_and_minimum_image():
    s = build_system(SystemParams(n=6, phi=1.0, w=0.75, seed=5))
    gamma = 1e-3
    cur = sheared(s.pos, gamma, s.H, s.L)
    i = int(np.argmin(s.pos[:, 0] + 10 * (s.role != 0)))  # a bulk bubble near x = 0
    cur[i, 0] = (cur[i, 0] - 0.2) % s.L  # crosses the periodic boundary
    cur[i, 1] += 0.1
    u, u_na = nonaffine_displacement(s.pos, cur, s.L, s.H, gamma)
    np.testing.assert_allclose(u_na[i], [-0.2, 0.1], atol=1e-12)
    others = np.delete(np.arange(s.pos.shape[0]), i)
    assert np.max(np.abs(u_na[others])) < 1e-12
    f = NonaffineField(r_cut=4.0).compute(s.pos, cur, s.radius, s.role, s.L, s.H, gamma)
    assert f.d2min[i] > 0
    assert f.nonaffine_msd == pytest.approx(0.05 / gamma**2 / (s.role == 0).sum())


def test_d2min_of_a_rotation_vs_shear_and_cutoff_neighbourhood():
    rng = np.random.default_rng(0)
    P = rng.random((30, 2)) * 10
    L = 1e6  # effectively open
    pi, pj = np.triu_indices(30, 1)
    near = np.linalg.norm(P[pi] - P[pj], axis=1) < 3
    th = 0.1
    Rm = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    D2, J, nn = d2min(P, P @ Rm.T, pi[near], pj[near], L)
    assert np.nanmax(D2) < 1e-20
    ok = np.isfinite(D2)
    np.testing.assert_allclose(J[ok], np.broadcast_to(Rm, J[ok].shape), atol=1e-10)
    s = build_system(SystemParams(n=6, phi=1.0, w=0.1, seed=1))
    ci, cj = neighbour_pairs(s.pos, s.radius, s.L, r_cut=4.0)
    d = s.pos[ci] - s.pos[cj]
    d[:, 0] -= s.L * np.rint(d[:, 0] / s.L)
    assert np.all(np.hypot(d[:, 0], d[:, 1]) < 4.0) and ci.size > 0
    # brute force count
    n = s.pos.shape[0]
    a, b = np.triu_indices(n, 1)
    dd = s.pos[a] - s.pos[b]
    dd[:, 0] -= s.L * np.rint(dd[:, 0] / s.L)
    assert ci.size == int(np.sum(np.hypot(dd[:, 0], dd[:, 1]) < 4.0))
