"""The split 2-D mean-field pass (simcore.accel.pairpass): vector lanes against their scalar twins (bit for bit),
against the O(N^2) oracle (tests/naive.py) and the old fused scalar kernel (mf_pass_2d), its edge cases, the
step kernels, and the vector steppers against the scalar ones."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from simcore.accel import pairpass as pp
from simcore.cells import build_pairs
from simcore.forces import jacobian_sparse
from simcore.integrate import IntegratorSettings, Runner
from simcore.steppers.common import inverse_contact_distance
from simcore.steppers.meanfield import _jacobi_sweep, mf_pass_2d
from simcore.system import SystemParams, build_system

import naive
from packings import (CASES, SKIN, assert_bitwise, dense_oracle, equilibrated_system, fused_scalar_case,
                      pair_scale, random_system)


# ----------------------------------------------------------------------------- helpers

def split_pass(pos, radius, pi, pj, L, hr, kernel="vector"):
    """Both stages of the split pass; returns the tables, the rows, the bubble sums, the bad count and E."""
    n = pos.shape[0]
    S, iS, pi8, pj8, rowptr, jptr, jq, t = pp.pull_structure(pi, pj, radius, n)
    t[:] = np.nan  # every row must be written by the pass
    acc = pp.aligned_rows(n)
    acc[:] = np.nan
    eout = np.full(1, np.nan)
    if kernel == "vector":
        bad = pp.pair_rows(pos, pi8, pj8, S, iS, L, hr, t, eout)
        pp.pull_rows(rowptr, jptr, jq, t, acc)
    else:
        bad = pp.pair_rows_reference(pos, pi8, pj8, S, iS, L, hr, t, eout)
        pp.pull_rows_reference(rowptr, jptr, jq, t, acc)
    return dict(S=S, iS=iS, pi8=pi8, pj8=pj8, rowptr=rowptr, jptr=jptr, jq=jq, t=t, acc=acc, bad=int(bad),
                e=float(eout[0]))


# ----------------------------------------------------------------------------- 1. bitwise twins

@settings(max_examples=30, deadline=None, derandomize=True)
@given(n_side=st.sampled_from([4, 6, 9, 14]), phi=st.sampled_from([0.85, 1.0]), w=st.sampled_from([0.75, 0.1]),
       seed=st.integers(0, 10_000), shift=st.floats(0.0, 1.0, exclude_max=True),
       hr=st.sampled_from([0.0, 1e-4, 3e-2]), unwrap=st.booleans())
def test_vector_lanes_equal_scalar_twins_bit_for_bit(n_side, phi, w, seed, shift, hr, unwrap):
    s, pos = random_system(n_side, phi, w, seed, shift, unwrap)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    v = split_pass(pos, s.radius, pi, pj, s.L, hr, "vector")
    r = split_pass(pos, s.radius, pi, pj, s.L, hr, "scalar")
    assert_bitwise(v["t"], r["t"], "pair rows")
    assert v["bad"] == r["bad"]
    assert_bitwise(v["e"], r["e"], "energy")
    assert_bitwise(v["acc"], r["acc"], "bubble sums")
    # one Jacobi correction: random du in the bulk rows, zero wall rows, random inverse blocks
    nb, n = s.n_bulk, pos.shape[0]
    rng = np.random.default_rng(seed)
    du = np.zeros((n, 2))
    du[:nb] = rng.normal(0, 0.1, size=(nb, 2))
    minv = rng.normal(1.0, 0.3, size=(nb, 4))
    h = 0.1
    outs = []
    for fn in (pp.jacobi_rows, pp.jacobi_rows_reference):
        out = np.full((n, 2), np.nan)
        fn(v["rowptr"], v["jptr"], v["jq"], pi, pj, v["t"], v["acc"], minv, du, out, nb, h)
        outs.append(out)
    assert np.isfinite(outs[0][:nb]).all()
    assert_bitwise(outs[0][:nb], outs[1][:nb], "jacobi")
    assert np.isnan(outs[0][nb:]).all() and np.isnan(outs[1][nb:]).all(), "wall rows written"


@pytest.mark.parametrize("n_side,phi,w,seed", CASES)
def test_pull_structure_tables(n_side, phi, w, seed):
    s, _ = random_system(n_side, phi, w, seed)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n, m = s.pos.shape[0], pi.size
    S, iS, pi8, pj8, rowptr, jptr, jq, t = pp.pull_structure(pi, pj, s.radius, n)
    m8 = -(-m // 8) * 8
    assert S.shape == iS.shape == pi8.shape == pj8.shape == (m8,) and t.shape == (m8, 8)
    assert t.ctypes.data % 64 == 0 and t.flags.c_contiguous
    np.testing.assert_array_equal(S[:m], s.radius[pi] + s.radius[pj])
    np.testing.assert_array_equal(iS[:m], 1.0 / (s.radius[pi] + s.radius[pj]))
    np.testing.assert_array_equal(pi8[:m], pi)
    np.testing.assert_array_equal(pj8[:m], pj)
    assert not S[m:].any() and not iS[m:].any() and not pi8[m:].any() and not pj8[m:].any()
    assert rowptr[0] == 0 and rowptr[-1] == m and jptr[0] == 0 and jptr[-1] == m
    for i in range(n):
        np.testing.assert_array_equal(pi[rowptr[i]:rowptr[i + 1]], i)
        np.testing.assert_array_equal(jq[jptr[i]:jptr[i + 1]], np.flatnonzero(pj == i))


@pytest.mark.parametrize("rows", [0, 1, 7, 8, 9, 33])
def test_aligned_rows(rows):
    a = pp.aligned_rows(rows)
    assert a.shape == (rows, 8) and a.dtype == np.float64 and a.flags.c_contiguous
    assert a.ctypes.data % 64 == 0
    assert not a.any()


# ----------------------------------------------------------------------------- 2. physics

@pytest.mark.parametrize("n_side,phi,w,seed", CASES)
def test_split_pass_matches_naive_oracle(n_side, phi, w, seed):
    s, pos = random_system(n_side, phi, w, seed)
    hr = 2e-3
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    v = split_pass(pos, s.radius, pi, pj, s.L, hr)
    e_ref, f_ref, D, cc, on, r, S = dense_oracle(pos, s.radius, s.L, s.role, hr)
    acc, t = v["acc"], v["t"]
    assert v["e"] == pytest.approx(e_ref, rel=1e-12)
    assert acc[:, pp.ROW_E].sum() == pytest.approx(e_ref, rel=1e-12)  # the per-bubble shares add up
    sf = max(np.max(np.abs(f_ref)), pair_scale(t, [0, 1]))
    assert np.max(np.abs(acc[:, :2] - f_ref)) <= 1e-12 * sf
    sb = max(np.max(np.abs(D)), pair_scale(t, [2, 3, 4]))
    np.testing.assert_array_less(np.abs(acc[:, [2, 3, 4]] - D[:, [0, 0, 1], [0, 1, 1]]), 1e-12 * sb + 1e-300)
    assert np.max(np.abs(D[:, 0, 1] - D[:, 1, 0])) <= 1e-12 * sb  # the oracle's blocks are symmetric
    sc = max(np.max(np.abs(cc)), pair_scale(t, [5, 6]))
    assert sc > 0
    assert np.max(np.abs(acc[:, 5:7] - cc)) <= 1e-12 * sc
    # the count of pairs closer than S/2 (the blow-up bound)
    iu = np.triu_indices(pos.shape[0], 1)
    deep = (r[iu] < 0.5 * S[iu]) & on[iu]
    assert v["bad"] == int(deep.sum())
    if phi == 1.0 and n_side == 12:
        assert v["bad"] > 0  # random placement does overlap deeply somewhere
    # contacts across the periodic seam (raw |x_i - x_j| > L/2) are part of the check
    ci, cj = np.nonzero(np.triu(on, 1))
    assert np.any(np.abs(pos[ci, 0] - pos[cj, 0]) > 0.5 * s.L)


def test_dense_oracle_blocks_are_derivatives_of_naive_forces():
    # the blocks of the oracle above are checked against finite differences of tests/naive.py
    s, pos = random_system(6, 1.0, 0.75, 5)
    _, _, D, _, _, _, _ = dense_oracle(pos, s.radius, s.L, s.role, 0.0)
    walls = lambda i, j: s.role[i] != 0 and s.role[j] != 0  # noqa: E731
    eps = 1e-6
    for i in range(0, s.n_bulk, 3):
        for a in range(2):
            p, m = pos.copy(), pos.copy()
            p[i, a] += eps
            m[i, a] -= eps
            fd = (naive.energy_forces(p, s.radius, s.L, skip=walls)[1][i]
                  - naive.energy_forces(m, s.radius, s.L, skip=walls)[1][i]) / (2 * eps)
            np.testing.assert_allclose(D[i, :, a], fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(D[i]).max()))


@pytest.mark.parametrize("which", ["random", "equilibrated"])
@pytest.mark.parametrize("seed", [0, 1])
def test_split_pass_matches_fused_scalar_kernel(which, seed):
    hr = 1e-3
    s, pos, pi, pj, f, (bxx, bxy, byy, cx, cy), e, worst, kp = fused_scalar_case(which, seed, hr)
    nb = s.n_bulk
    v = split_pass(pos, s.radius, pi, pj, s.L, hr)
    acc, t = v["acc"], v["t"]
    assert v["e"] == pytest.approx(e, rel=1e-13)
    assert (v["bad"] > 0) == (worst > 0.5)
    sf = max(np.max(np.abs(f)), pair_scale(t, [0, 1]))
    assert np.max(np.abs(acc[:, :2] - f)) <= 1e-13 * sf
    sb = pair_scale(t, [2, 3, 4])
    assert np.max(np.abs(acc[:nb, 2:5] - np.c_[bxx, bxy, byy])) <= 1e-13 * sb
    sc = pair_scale(t, [5, 6])
    assert np.max(np.abs(acc[:nb, 5:7] - np.c_[cx, cy])) <= 1e-13 * sc
    # pair by pair: the same blocks as the stored ones of the scalar kernel
    assert np.max(np.abs(t[:pi.size, 2:5] - kp.T)) <= 1e-14 * sb


# ----------------------------------------------------------------------------- 3. edge cases

def _two_body(xj, yj, rj, L=10.0, ri=1.0):
    pos = np.array([[1.0, 1.0], [xj, yj]])
    radius = np.array([ri, rj])
    return pos, radius, np.array([0]), np.array([1]), L


def test_padded_and_out_of_contact_rows_are_exact_zeros():
    s, pos = random_system(9, 0.85, 0.75, 7)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    v = split_pass(pos, s.radius, pi, pj, s.L, 1e-3)
    m, t = pi.size, v["t"]
    assert m % 8 != 0  # there is padding to check
    assert np.all(t[m:] == 0.0)
    d = pos[pi] - pos[pj]
    d[:, 0] -= s.L * np.round(d[:, 0] / s.L)
    r = np.hypot(d[:, 0], d[:, 1])
    off = r >= s.radius[pi] + s.radius[pj]
    assert off.any() and (~off).any()
    assert np.all(t[:m][off] == 0.0)
    assert np.all(t[:m][~off, 0:2].any(axis=1)) and np.all(t[:m][~off, 7] > 0)


def test_touching_pair_is_out_and_deep_pair_counted():
    # r == S exactly: not a contact; r just below S: a contact; r == S/2: not counted; just below: counted
    for xj, contact, deep in [(3.0, False, False), (3.0 - 1e-9, True, False), (2.0, True, False),
                              (np.nextafter(2.0, 0), True, True), (1.3, True, True)]:
        pos, radius, pi, pj, L = _two_body(xj, 1.0, 1.0)
        for kernel in ("vector", "scalar"):
            v = split_pass(pos, radius, pi, pj, L, 0.0, kernel)
            assert v["t"][0].any() == contact and (v["e"] > 0) == contact
            assert v["bad"] == int(deep), (xj, kernel)
            assert np.all(v["t"][1:] == 0.0)


@pytest.mark.parametrize("dx,dy", [(1.2, 0.7), (-0.4, 1.1), (9.3 - 1.0, 0.5)])  # the last across the seam
def test_single_pair(dx, dy):
    L, hr = 10.0, 0.01
    pos = np.array([[1.0, 1.0], [1.0 + dx, 1.0 + dy]])
    radius = np.array([1.1, 0.7])
    pi, pj = np.array([0]), np.array([1])
    v = split_pass(pos, radius, pi, pj, L, hr)
    e_ref, f_ref, D, cc, *_ = dense_oracle(pos, radius, L, np.zeros(2, np.int8), hr)
    acc = v["acc"]
    assert e_ref > 0
    assert v["e"] == pytest.approx(e_ref, rel=1e-14)
    np.testing.assert_allclose(acc[:, :2], f_ref, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(acc[:, 2:5], D[:, [0, 0, 1], [0, 1, 1]], rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(acc[:, 5:7], cc, rtol=1e-14, atol=1e-18)
    # Newton's third law and the signs of the pull, exactly
    assert_bitwise(acc[1, [0, 1, 5, 6]], -acc[0, [0, 1, 5, 6]], "antisymmetric terms")
    assert_bitwise(acc[1, 2:5], acc[0, 2:5], "blocks")
    assert acc[0, 7] == v["e"] and acc[1, 7] == 0.0
    assert np.all(v["t"][1:] == 0.0)


def test_list_length_already_a_multiple_of_8():
    s, pos = random_system(9, 1.0, 0.75, 11)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    m = pi.size // 8 * 8
    pi, pj = pi[:m].copy(), pj[:m].copy()  # still sorted by pi
    v = split_pass(pos, s.radius, pi, pj, s.L, 1e-3)
    r = split_pass(pos, s.radius, pi, pj, s.L, 1e-3, "scalar")
    assert v["t"].shape == (m, 8)
    assert_bitwise(v["t"], r["t"], "rows")
    assert_bitwise(v["acc"], r["acc"], "sums")
    assert v["bad"] == r["bad"] and v["e"] == r["e"]
    # against the scalar fused kernel on the same (truncated) list
    n, nb, nw = pos.shape[0], s.n_bulk, s.n_wall
    f = np.zeros((n, 2))
    arr = [np.zeros(nb) for _ in range(5)]
    e, _ = mf_pass_2d(pos, s.radius, inverse_contact_distance(s.radius, pi, pj), pi, pj, s.L, 2.0, nb, nw, True,
                      1e-3, f, *arr, False, np.zeros((3, 0)))
    assert v["e"] == pytest.approx(e, rel=1e-13)
    assert np.max(np.abs(v["acc"][:, :2] - f)) <= 1e-13 * pair_scale(v["t"], [0, 1])


def test_empty_list():
    pos = np.array([[1.0, 1.0], [5.0, 1.0]])
    radius = np.array([1.0, 1.0])
    e = np.zeros(0, np.int64)
    for kernel in ("vector", "scalar"):
        v = split_pass(pos, radius, e, e.copy(), 10.0, 0.0, kernel)
        assert v["t"].shape == (0, 8) and v["bad"] == 0 and v["e"] == 0.0
        assert np.all(v["acc"] == 0.0)


@pytest.mark.parametrize("n_side,phi,w,seed", CASES[:2])
def test_jacobi_with_zero_du_is_the_block_solution(n_side, phi, w, seed):
    s, pos = random_system(n_side, phi, w, seed)
    nb, n = s.n_bulk, pos.shape[0]
    h, rate = 0.1, 1e-3
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    v = split_pass(pos, s.radius, pi, pj, s.L, rate * h)
    minv = np.zeros((nb, 4))
    du = np.zeros((n, 2))
    pp.block_rows(v["acc"], nb, h, rate, minv, du)
    for fn in (pp.jacobi_rows, pp.jacobi_rows_reference):
        out = np.full((n, 2), np.nan)
        fn(v["rowptr"], v["jptr"], v["jq"], pi, pj, v["t"], v["acc"], minv, np.zeros((n, 2)), out, nb, h)
        assert_bitwise(out[:nb], du[:nb], fn.__name__)


# ----------------------------------------------------------------------------- 4. the step kernels

@pytest.mark.parametrize("n_side,phi,w,seed", CASES[:3])
def test_block_rows_solves_the_block_system(n_side, phi, w, seed):
    s = equilibrated_system(n_side, phi, w, seed, noise=0.05) if seed == 0 else random_system(n_side, phi, w, seed)[0]
    pos = s.pos
    nb, nw, n = s.n_bulk, s.n_wall, pos.shape[0]
    h, rate, H = 0.1, 0.03, s.H
    pi, pj = build_pairs(pos, s.radius, s.L, SKIN, s.role)
    acc = split_pass(pos, s.radius, pi, pj, s.L, rate * h)["acc"]
    minv = np.zeros((nb, 4))
    du = np.zeros((n, 2))
    pp.block_rows(acc, nb, h, rate, minv, du)
    D = np.empty((nb, 2, 2))
    D[:, 0, 0], D[:, 0, 1], D[:, 1, 0], D[:, 1, 1] = acc[:nb, 2], acc[:nb, 3] + rate, acc[:nb, 3], acc[:nb, 4]
    M = np.eye(2) - 0.5 * h * D
    b = h * acc[:nb, 0:2] + 0.5 * h * acc[:nb, 5:7]
    res = np.einsum("iab,ib->ia", M, du[:nb]) - b
    scale = np.abs(b) + np.einsum("iab,ib->ia", np.abs(M), np.abs(du[:nb]))
    assert np.all(np.abs(res) <= 4e-16 * scale + 1e-300)
    np.testing.assert_allclose(minv.reshape(nb, 2, 2) @ M, np.broadcast_to(np.eye(2), (nb, 2, 2)), atol=1e-14)
    assert np.all(du[nb:] == 0.0)
    # the step's own solve (step_move, nothing stored) moves each bulk bubble by du + a, the walls rigidly
    wall_dx = 0.5 * rate * H * h
    out = np.full((n, 2), np.nan)
    dun = np.full((n, 2), np.nan)  # not read by the block kind
    assert pp.step_move(pp.STEP_BLOCK, acc, dun, pos, pos, out, nb, nw, h, rate, H, wall_dx, 0.0, 1e300) == (0, 0)
    want = pos.copy()
    want[:nb, 0] += du[:nb, 0] + h * rate * (pos[:nb, 1] - 0.5 * H)
    want[:nb, 1] += du[:nb, 1]
    want[nb:nb + nw, 0] -= wall_dx
    want[nb + nw:, 0] += wall_dx
    assert_bitwise(out, want, "block step")
    # a non-finite row is reported (two in vector lanes, one in the scalar remainder or last lane)
    acc[3, 0] = np.inf
    acc[5, 1] = np.nan
    acc[nb - 1, 4] = np.nan
    assert pp.step_move(pp.STEP_BLOCK, acc, dun, pos, pos, out, nb, nw, h, rate, H, wall_dx, 0.0, 1e300)[0] == 3


def test_step_move_euler():
    s, pos = random_system(8, 1.0, 0.75, 4, unwrap=False)
    nb, nw, n, h, rate = s.n_bulk, s.n_wall, pos.shape[0], 0.07, 0.02
    pi, pj = build_pairs(pos, s.radius, s.L, SKIN, s.role)
    acc = split_pass(pos, s.radius, pi, pj, s.L, rate * h)["acc"]
    out = np.full((n, 2), 7.0)
    du = np.zeros((0, 2))
    assert pp.step_move(pp.STEP_EULER, acc, du, pos, pos, out, nb, nw, h, rate, s.H, 0.0, 0.0, 1e300) == (0, 0)
    assert_bitwise(out[:nb, 0], pos[:nb, 0] + h * (acc[:nb, 0] + rate * (pos[:nb, 1] - 0.5 * s.H)), "x")
    assert_bitwise(out[:nb, 1], pos[:nb, 1] + h * acc[:nb, 1], "y")
    assert_bitwise(out[nb:], pos[nb:], "walls (wall_dx = 0)")
    acc[2, 1] = -np.inf
    assert pp.step_move(pp.STEP_EULER, acc, du, pos, pos, out, nb, nw, h, rate, s.H, 0.0, 0.0, 1e300)[0] == 1


@settings(max_examples=40, deadline=None, derandomize=True)
@given(n=st.integers(1, 70), nb_frac=st.floats(0.0, 1.0), kind=st.sampled_from([0, 1, 2]),
       seed=st.integers(0, 10_000), thr2=st.sampled_from([-1.0, 0.0, 1e-3, 0.05]),
       dgamma=st.sampled_from([0.0, 1e-3, -0.02]), poison=st.booleans())
def test_step_move_vector_lanes_equal_scalar_twin(n, nb_frac, kind, seed, thr2, dgamma, poison):
    """Bit for bit, for any number of bulk bubbles (full groups of 8 and a remainder) and walls."""
    rng = np.random.default_rng(seed)
    nb = int(round(nb_frac * n))
    nw = (n - nb) // 2
    pos = rng.uniform(-5, 40, (n, 2))
    ref = pos + rng.normal(0, 0.05, (n, 2))
    acc = pp.aligned_rows(n)
    acc[:] = rng.normal(0, 1, (n, 8))
    acc[:, 2:5] *= 3.0  # blocks large enough that some I - h/2 D are far from I
    du = rng.normal(0, 1e-2, (n, 2))
    if poison and nb:
        k = rng.integers(0, nb, 3)
        acc[k[0], rng.integers(0, 8)] = np.nan
        acc[k[1], 1] = np.inf
        du[k[2], 0] = np.nan
    h, rate, H, wall_dx = 0.1, 3e-3, 37.0, 1e-4
    p0 = pos.copy()
    a = np.full((n, 2), 7.0)
    b = np.full((n, 2), 7.0)
    ca = pp.step_move(kind, acc, du, pos, ref, a, nb, nw, h, rate, H, wall_dx, dgamma, thr2)
    cb = pp.step_move_reference(kind, acc, du, pos, ref, b, nb, nw, h, rate, H, wall_dx, dgamma, thr2)
    assert ca == cb
    assert_bitwise(a, b, f"kind {kind}, nb {nb}")
    assert_bitwise(pos, p0, "pos untouched")
    if not poison:
        assert ca[0] == 0
    u = b - ref
    u[:, 0] -= dgamma * (ref[:, 1] - 0.5 * H)
    assert ca[1] == int(np.sum(np.sum(u * u, axis=1) > thr2))


def test_step_move_rejects_bad_shapes():
    z2 = np.zeros((4, 2))
    with pytest.raises(ValueError):
        pp.step_move(pp.STEP_BLOCK, np.zeros((4, 7)), z2, z2, z2, z2.copy(), 4, 0, 0.1, 0.0, 1.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        pp.step_move(pp.STEP_AFFINE, pp.aligned_rows(4), np.zeros((2, 2)), z2, z2, z2.copy(), 4, 0, 0.1, 0.0, 1.0,
                     0.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        pp.step_move(pp.STEP_EULER, pp.aligned_rows(4), z2, z2, z2, np.zeros((3, 2)), 4, 0, 0.1, 0.0, 1.0, 0.0,
                     0.0, 1.0)


def test_jacobi_sweeps_converge_to_the_full_trapezoid_system():
    s = equilibrated_system(8, 1.0, 0.75, 2, noise=0.05)
    pos, nb, n = s.pos, s.n_bulk, s.pos.shape[0]
    h, rate = 0.1, 0.05
    pi, pj = build_pairs(pos, s.radius, s.L, SKIN, s.role)
    v = split_pass(pos, s.radius, pi, pj, s.L, rate * h)
    acc = v["acc"]
    minv = np.zeros((nb, 4))
    du = np.zeros((n, 2))
    pp.block_rows(acc, nb, h, rate, minv, du)
    # one sweep equals the scalar sweep of the fused path (different summation order)
    du_old = du[:nb].copy()
    f = acc[:, :2].copy()
    kp = v["t"][:pi.size, 2:5].T.copy()
    _jacobi_sweep(pi, pj, kp, nb, 0.5 * h, rate, h, f, acc[:nb, 5].copy(), acc[:nb, 6].copy(), acc[:nb, 2].copy(),
                  acc[:nb, 3].copy(), acc[:nb, 4].copy(), du_old, np.zeros((n, 2)))
    du2 = np.zeros((n, 2))
    pp.jacobi_rows(v["rowptr"], v["jptr"], v["jq"], pi, pj, v["t"], acc, minv, du, du2, nb, h)
    assert np.max(np.abs(du2[:nb] - du_old)) <= 1e-13 * np.max(np.abs(du_old))
    assert np.max(np.abs(du2[:nb] - du[:nb])) > 1e-6 * np.max(np.abs(du[:nb]))  # the sweep did correct something
    # many sweeps: the solution of (I - h/2 J) du = h F + h/2 c over the bulk, J the full Jacobian (with rate)
    J = jacobian_sparse(pos, s.radius, pi, pj, s.L, 2.0, rate=rate, dofs=np.arange(nb)).toarray()
    b = (h * acc[:nb, 0:2] + 0.5 * h * acc[:nb, 5:7]).ravel()
    ref = np.linalg.solve(np.eye(2 * nb) - 0.5 * h * J, b).reshape(nb, 2)
    a, c = du, du2
    for _ in range(40):
        pp.jacobi_rows(v["rowptr"], v["jptr"], v["jq"], pi, pj, v["t"], acc, minv, a, c, nb, h)
        a, c = c, a
    assert np.all(a[nb:] == 0.0)
    assert np.max(np.abs(a[:nb] - ref)) <= 1e-12 * np.max(np.abs(ref))


# ----------------------------------------------------------------------------- 5. the vector steppers in the loop

@pytest.fixture(scope="module")
def sheared_system():
    return equilibrated_system(10, 1.0, 0.75, 3)


@pytest.mark.parametrize("integrator,sweeps,rate,steps", [
    ("euler", 2, 1e-3, 200), ("trapezoid-block", 2, 1e-3, 200), ("trapezoid-jacobi", 2, 1e-3, 200),
    ("trapezoid-jacobi", 1, 1e-3, 200), ("trapezoid-jacobi", 3, 2e-2, 300), ("trapezoid-block", 2, 2e-2, 300),
    ("euler", 2, 2e-2, 300)])
def test_vector_steppers_follow_the_scalar_steppers(sheared_system, integrator, sweeps, rate, steps):
    s = sheared_system
    runs = {}
    for kernel in ("vector", "scalar"):  # 'scalar': the one-sweep mf_pass_2d, other summation order
        r = Runner(s, IntegratorSettings(integrator=integrator, dt=0.1, sweeps=sweeps, kernel=kernel), rate=rate,
                   stride=1)
        runs[kernel] = (r, r.advance(steps=steps))
    (fast, a), (slow, b) = runs["vector"], runs["scalar"]
    assert fast.step == slow.step == steps
    np.testing.assert_array_equal(a["step"], np.arange(steps + 1))
    np.testing.assert_array_equal(a["step"], b["step"])
    assert fast.rebuilds == slow.rebuilds
    if rate > 1e-2:
        assert fast.rebuilds > 1  # the list was rebuilt inside the run (pull_structure redone)
    pa, pb = fast.unwrapped(), slow.unwrapped()
    assert np.max(np.abs(pa - pb)) <= 1e-10
    # the two runs really went through different kernels (the group kernel's fused multiply-adds, or the split
    # pass's order of additions)
    assert not np.array_equal(pa, pb)
    moved = np.max(np.abs(pa - s.pos))
    assert moved > 1e-4
    np.testing.assert_allclose(a["energy"], b["energy"], rtol=1e-11)
    for key in ("stress", "pressure"):
        assert np.max(np.abs(a[key] - b[key])) <= 1e-9 * np.max(np.abs(b[key]))


@pytest.mark.parametrize("integrator,sweeps,n_side,skin", [
    ("euler", 2, 10, 0.3), ("trapezoid-block", 2, 10, 0.3), ("trapezoid-jacobi", 1, 10, 0.3),
    ("trapezoid-jacobi", 2, 10, 0.3), ("trapezoid-block", 2, 101, 0.3), ("trapezoid-jacobi", 2, 101, 0.3),
    ("euler", 2, 101, 0.3),
    # below GROUP_MIN_BUBBLES: the pair rows (Table I's N = 6)
    ("euler", 2, 6, 0.3), ("trapezoid-block", 2, 6, 0.3), ("trapezoid-jacobi", 1, 6, 0.3),
    # above it, but a skin too wide for the group kernels' fixed images: the pair rows again
    ("trapezoid-block", 2, 10, 3.0), ("trapezoid-jacobi", 1, 10, 3.0)])
def test_vector_step_is_the_composition_of_the_kernels(integrator, sweeps, n_side, skin):
    """Bit for bit: one step of the Runner equals the kernels of its path called here: the group kernel
    (bubblepass.bubble_step_reference) where accel.GROUP_MIN_BUBBLES and bubblepass.fixed_images_valid put
    it, else pair_rows -> pull_rows -> euler/block (+ Jacobi).

    Besides the wiring (hr = rate h, which buffer the odd sweep leaves the result in, wall motion) this catches
    a stale numba cache: the loop's cached machine code has the kernels compiled in.
    """
    from simcore.accel import bubblepass as bp
    from simcore.accel import GROUP_MIN_BUBBLES

    if n_side > 10:  # large enough for the group kernels of every integrator; not equilibrated (slow at this size)
        s = build_system(SystemParams(n=n_side, phi=1.0, w=0.75, seed=3))
        s.pos[: s.n_bulk] += np.random.default_rng(3).normal(0, 0.05, size=(s.n_bulk, 2))
        assert s.pos.shape[0] >= max(GROUP_MIN_BUBBLES.values())
    else:
        s = equilibrated_system(n_side, 1.0, 0.75, 3, noise=0.05)  # forces O(1e-2): a wrong dr shows in pos + dr
    h, rate = 0.1, 3e-3
    groups = s.pos.shape[0] >= GROUP_MIN_BUBBLES[integrator] and bp.fixed_images_valid(s.L, s.radius.max(), skin)
    assert groups == (n_side >= 10 and skin < 1.0)  # each case is on the path its comment says
    r = Runner(s, IntegratorSettings(integrator=integrator, dt=h, sweeps=sweeps, skin=skin), rate=rate, stride=1)
    pos, pi, pj = r.pos.copy(), r.pi.copy(), r.pj.copy()
    out = r.advance(steps=1)
    assert r.stepper == ("VectorJacobi" if integrator == "trapezoid-jacobi" else "VectorGroup") if groups else "VectorRows"
    assert r.rebuilds == 1  # no rebuild at step 0: the list is the one built by the constructor
    nb, nw, n, H = s.n_bulk, s.n_wall, pos.shape[0], s.H
    kind = pp.STEP_EULER if integrator == "euler" else pp.STEP_BLOCK
    want = np.full_like(pos, np.nan)
    wall_dx = 0.5 * rate * H * h
    js = sweeps if integrator == "trapezoid-jacobi" else 0
    if groups:
        tables = bp.neighbour_groups(pi, pj, s.radius, n, nb, pos, s.L)
        e, acc = np.zeros(1), np.zeros((n, 8))
        if js:
            K, gq = bp.jacobi_tables(tables[0])
            du, du2 = np.zeros((n, 2)), np.zeros((n, 2))
            assert bp.jacobi_start_reference(pos, *tables, s.L, rate * h, acc, e, K, gq, du, nb, h, rate) == 0
            for k in range(js):
                a, b = (du, du2) if k % 2 == 0 else (du2, du)
                bp.jacobi_sweep_reference(tables[0], tables[1], tables[5], K, gq, a, b, nb, h)
            du = du2 if js % 2 else du
            assert pp.step_move_reference(pp.STEP_AFFINE, acc, du, pos, pos, want, nb, nw, h, rate, H, wall_dx, 0.0,
                                          1e300)[0] == 0
        else:
            got = bp.bubble_step_reference(kind, pos, *tables, s.L, rate * h, acc, e, pos, want, nb, nw, h, rate,
                                           H, wall_dx, 0.0, 1e300)
            assert got[:2] == (0, 0)
        assert_bitwise(out["energy"][0], e[0], "energy of step 0")
    else:
        v = split_pass(pos, s.radius, pi, pj, s.L, rate * h)
        assert_bitwise(out["energy"][0], v["e"], "energy of step 0")
        du = np.zeros((n, 2))
        if js:
            minv, du2 = np.zeros((nb, 4)), np.zeros((n, 2))
            pp.block_rows(v["acc"], nb, h, rate, minv, du)
            for k in range(js):
                a, b = (du, du2) if k % 2 == 0 else (du2, du)
                pp.jacobi_rows(v["rowptr"], v["jptr"], v["jq"], pi, pj, v["t"], v["acc"], minv, a, b, nb, h)
            kind, du = pp.STEP_AFFINE, (du2 if js % 2 else du)
        assert pp.step_move_reference(kind, v["acc"], du, pos, pos, want, nb, nw, h, rate, H, wall_dx, 0.0,
                                      1e300)[0] == 0
    assert_bitwise(r.pos, want, "positions after one step")
    # and the same step by hand: bulk by its displacement, walls rigidly
    assert np.all(want[nb:nb + nw, 0] == pos[nb:nb + nw, 0] - wall_dx)
    assert np.all(want[nb + nw:, 0] == pos[nb + nw:, 0] + wall_dx)
    assert np.max(np.abs(want[:nb] - pos[:nb])) > 1e-5
