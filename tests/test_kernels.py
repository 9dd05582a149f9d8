"""Kernels against the O(N^2) NumPy oracle, finite differences and each other."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from simcore.cells import build_pairs, contact_pairs, NeighbourList
from simcore.forces import energy, forces, forces_and_stiffness, jacobian_sparse, wall_stress, diagonal_blocks

from conftest import random_packing
import naive

CASES = [(2, 60, 0), (2, 200, 1), (3, 120, 2), (3, 250, 3)]


def _box(dim, n):
    L = (n * (np.pi if dim == 2 else 4.19) / 0.9) ** (1 / dim)
    return L, L


@pytest.mark.parametrize("dim,n,seed", CASES)
@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_forces_energy_contacts_match_naive(dim, n, seed, alpha):
    L, H = _box(dim, n)
    pos, rad = random_packing(n, dim, L, H, seed=seed)
    pi, pj = build_pairs(pos, rad, L, 0.3, np.zeros(n, np.int8))
    f = np.zeros_like(pos)
    e = forces(pos, rad, pi, pj, L, alpha, f)
    e_ref, f_ref = naive.energy_forces(pos, rad, L, alpha)
    assert e == pytest.approx(e_ref, rel=1e-12)
    assert np.max(np.abs(f - f_ref)) <= 1e-12 * np.max(np.abs(f_ref))
    assert energy(pos, rad, pi, pj, L, alpha) == pytest.approx(e_ref, rel=1e-12)
    ci, cj, xi = contact_pairs(pos, rad, L)
    ref_set, dx, r, S = naive.contacts(pos, rad, L)
    assert set(zip(ci.tolist(), cj.tolist())) == ref_set
    np.testing.assert_allclose(xi, S[ci, cj] - r[ci, cj], rtol=1e-12)


@pytest.mark.parametrize("dim,n,seed", CASES)
def test_verlet_list_holds_every_pair_within_cutoff(dim, n, seed):
    L, H = _box(dim, n)
    pos, rad = random_packing(n, dim, L, H, seed=seed)
    skin = 0.4
    pi, pj = build_pairs(pos, rad, L, skin, np.zeros(n, np.int8))
    got = set(zip(pi.tolist(), pj.tolist()))
    assert len(got) == pi.size  # no duplicates, even with few cells per axis
    dx = naive.separations(pos, L)
    r = np.linalg.norm(dx, axis=2)
    S = rad[:, None] + rad[None, :] + skin
    i, j = np.nonzero(np.triu(r < S, k=1))
    assert got == set(zip(i.tolist(), j.tolist()))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(n=st.integers(2, 400), dens=st.floats(0.3, 1.2), seed=st.integers(0, 10_000), skin=st.sampled_from([0.0, 0.3, 1.0]),
       walls=st.booleans())
def test_vector_candidate_runs_equal_scalar_runs(n, dens, seed, skin, walls):
    """2-D build: candidates tested 8 per vector (compress-store) give the scalar sweep's list in its order, for
    boxes from one cell to many (seam runs, runs shorter than a vector), with and without excluded groups."""
    L = H = (n * np.pi / dens) ** 0.5
    pos, rad = random_packing(n, 2, L, H, seed=seed)
    pos[:, 0] %= L
    group = np.zeros(n, np.int8)
    if walls:
        group[np.random.default_rng(seed).random(n) < 0.3] = 1
    from simcore.accel.cells8 import build_pairs_lanes

    a = build_pairs_lanes(pos, rad, L, skin, group)
    b = build_pairs(pos, rad, L, skin, group)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    if n > 50:
        assert a[0].size > 0


def test_polydisperse_extremes_and_tiny_box():
    # w = 0.75 puts 1.75 beside 0.25; a box only a few cells wide checks the deduplication
    pos = np.array([[0.1, 1.0], [3.2, 1.0], [1.9, 1.2], [6.9, 1.1]])
    rad = np.array([1.75, 1.75, 0.25, 0.25])
    L = 7.0
    pi, pj = build_pairs(pos, rad, L, 0.0, np.zeros(4, np.int8))
    ref, *_ = naive.contacts(pos, rad, L)
    assert set(zip(pi.tolist(), pj.tolist())) >= ref


def test_neighbour_list_rebuilds_only_after_half_skin():
    pos, rad = random_packing(100, 2, 18.0, 18.0, seed=4)
    nl = NeighbourList(rad, 18.0, skin=0.4)
    assert nl.update(pos) and nl.rebuilds == 1
    moved = pos.copy()
    moved[7, 0] += 0.19
    assert not nl.update(moved)
    moved[7, 0] += 0.02
    assert nl.update(moved) and nl.rebuilds == 2


@pytest.mark.parametrize("dim,n,seed", CASES[::2])
def test_forces_are_minus_gradient_of_energy(dim, n, seed):
    L, H = _box(dim, n)
    pos, rad = random_packing(n, dim, L, H, seed=seed)
    pi, pj = build_pairs(pos, rad, L, 0.5, np.zeros(n, np.int8))
    f = np.zeros_like(pos)
    forces(pos, rad, pi, pj, L, 2.0, f)
    rng = np.random.default_rng(seed)
    eps = 1e-6
    for i in rng.choice(n, 10, replace=False):
        for a in range(dim):
            p, m = pos.copy(), pos.copy()
            p[i, a] += eps
            m[i, a] -= eps
            g = (energy(p, rad, pi, pj, L, 2.0) - energy(m, rad, pi, pj, L, 2.0)) / (2 * eps)
            assert -g == pytest.approx(f[i, a], abs=1e-8)


@pytest.mark.parametrize("dim,n,seed", CASES[::2])
@pytest.mark.parametrize("alpha", [2.0, 2.4])
def test_jacobian_is_derivative_of_mean_field_velocity(dim, n, seed, alpha):
    L, H = _box(dim, n)
    pos, rad = random_packing(n, dim, L, H, seed=seed)
    pi, pj = build_pairs(pos, rad, L, 0.5, np.zeros(n, np.int8))
    rate = 0.3

    def vel(x):
        f = np.zeros_like(x)
        forces(x, rad, pi, pj, L, alpha, f)
        f[:, 0] += rate * (x[:, 1] - H / 2)
        return f.ravel()

    J = jacobian_sparse(pos, rad, pi, pj, L, alpha, rate=rate).toarray()
    eps = 1e-6
    rng = np.random.default_rng(seed)
    for col in rng.choice(n * dim, 12, replace=False):
        p, m = pos.copy().ravel(), pos.copy().ravel()
        p[col] += eps
        m[col] -= eps
        fd = (vel(p.reshape(pos.shape)) - vel(m.reshape(pos.shape))) / (2 * eps)
        np.testing.assert_allclose(J[:, col], fd, atol=1e-7)
    # the per-bubble blocks are the diagonal of the full matrix
    f = np.zeros_like(pos)
    kb = np.zeros((pi.size, dim, dim))
    c = np.zeros(pi.size, bool)
    forces_and_stiffness(pos, rad, pi, pj, L, alpha, f, kb, c)
    blocks = np.zeros((n, dim, dim))
    diagonal_blocks(pi, pj, kb, c, n, blocks)
    Jf = jacobian_sparse(pos, rad, pi, pj, L, alpha).toarray()
    for i in range(n):
        np.testing.assert_allclose(blocks[i], Jf[i * dim:(i + 1) * dim, i * dim:(i + 1) * dim], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_wall_stress_matches_naive(dim):
    from simcore.system import SystemParams, build_system

    s = build_system(SystemParams(n=6, phi=1.1, w=0.75, dim=dim, seed=3))
    s.pos[: s.n_bulk] += np.random.default_rng(0).normal(0, 0.2, size=(s.n_bulk, dim))
    pi, pj = build_pairs(s.pos, s.radius, s.L, 0.3, s.role)
    f = np.zeros_like(s.pos)
    forces(s.pos, s.radius, pi, pj, s.L, 2.0, f)
    sigma, P, fb, ft = wall_stress(f, s.role)
    role = s.role
    _, fr = naive.energy_forces(s.pos, s.radius, s.L, skip=lambda i, j: role[i] != 0 and role[i] == role[j])
    fb_ref = fr[role == -1].sum(axis=0)
    ft_ref = fr[role == 1].sum(axis=0)
    np.testing.assert_allclose(fb, fb_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ft, ft_ref, rtol=1e-12, atol=1e-14)
    assert sigma == pytest.approx((fb_ref[0] - ft_ref[0]) / (2 * s.n_wall), rel=1e-12)
    assert P == pytest.approx((ft_ref[1] - fb_ref[1]) / (2 * s.n_wall), rel=1e-12)
    assert P > 0  # compressed bulk pushes the walls apart


@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_fused_2d_pass_matches_generic_kernels(alpha):
    from simcore.steppers.common import inverse_contact_distance
    from simcore.steppers.meanfield import mf_pass_2d
    from simcore.system import SystemParams, build_system

    s = build_system(SystemParams(n=10, phi=1.05, w=0.75, seed=9))
    s.pos[: s.n_bulk] += np.random.default_rng(2).normal(0, 0.15, size=(s.n_bulk, 2))
    nb, nw = s.n_bulk, s.n_wall
    pi, pj = build_pairs(s.pos, s.radius, s.L, 0.3, s.role)
    n = s.pos.shape[0]
    f, f2 = np.zeros((n, 2)), np.zeros((n, 2))
    kb = np.zeros((pi.size, 2, 2))
    c = np.zeros(pi.size, bool)
    e_ref, worst_ref = forces_and_stiffness(s.pos, s.radius, pi, pj, s.L, alpha, f2, kb, c)
    blocks = np.zeros((n, 2, 2))
    diagonal_blocks(pi, pj, kb, c, n, blocks)
    arr = [np.zeros(nb) for _ in range(5)]
    hr = 1e-3
    kp = np.zeros((3, pi.size))
    e, worst = mf_pass_2d(s.pos, s.radius, inverse_contact_distance(s.radius, pi, pj), pi, pj, s.L, alpha, nb, nw,
                          True, hr, f, *arr, True, kp)
    assert e == pytest.approx(e_ref, rel=1e-12) and worst == pytest.approx(worst_ref, rel=1e-12)
    assert np.max(np.abs(f - f2)) <= 1e-12 * np.max(np.abs(f2))
    bxx, bxy, byy, cx, cy = arr
    scale = np.max(np.abs(blocks))
    assert np.max(np.abs(bxx - blocks[:nb, 0, 0])) <= 1e-12 * scale
    assert np.max(np.abs(bxy - blocks[:nb, 0, 1])) <= 1e-12 * scale
    assert np.max(np.abs(byy - blocks[:nb, 1, 1])) <= 1e-12 * scale
    # co-moving term: sum_j K_ij (a_i - a_j) with a = hr (y - H/2) x_hat
    cref = np.zeros((n, 2))
    for k in np.flatnonzero(c):
        i, j = pi[k], pj[k]
        rel = np.array([hr * (s.pos[i, 1] - s.pos[j, 1]), 0.0])
        cref[i] += kb[k] @ rel
        cref[j] -= kb[k] @ rel
    cref = cref[:nb]
    np.testing.assert_allclose(np.c_[cx, cy], cref, rtol=1e-12, atol=1e-17)
    # stored pair blocks are the generic kernel's K_ij
    np.testing.assert_allclose(kp.T, kb[:, [0, 0, 1], [0, 1, 1]], rtol=1e-12, atol=1e-15 * scale)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 70), dim=st.sampled_from([2, 3]), seed=st.integers(0, 10_000),
       dgamma=st.floats(-0.05, 0.05), scale=st.floats(0.0, 0.4))
def test_rebuild_due_is_the_largest_comoving_displacement_against_the_threshold(n, dim, seed, dgamma, scale):
    """The blocked test of rebuild_due gives the verdict of the plain rule on every bubble (NumPy)."""
    from simcore.cells import rebuild_due, rebuild_threshold2

    rng = np.random.default_rng(seed)
    H, skin, ycut = 7.0, 0.3, 2.5
    ref = rng.uniform(0.0, H, (n, dim))
    pos = ref + scale * rng.standard_normal((n, dim)) * (rng.random((n, 1)) < 0.1)
    u = pos - ref
    u[:, 0] -= dgamma * (ref[:, 1] - 0.5 * H)
    thr2 = rebuild_threshold2(dgamma, skin, ycut)
    expect = thr2 < 0.0 or bool(((u * u).sum(axis=1) > thr2).any())
    assert rebuild_due(pos, ref, dgamma, H, skin, ycut) == expect


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_all_finite_finds_any_nonfinite_entry_of_the_bulk_rows(bad):
    from simcore.steppers.common import all_finite

    for n in range(1, 11):
        for dim in (2, 3):
            a = np.ones((n + 2, dim))
            a[n:] = bad  # rows past nb are not tested
            assert all_finite(a, n)
            for i in range(n):
                for k in range(dim):
                    b = a.copy()
                    b[i, k] = bad
                    assert not all_finite(b, n)
