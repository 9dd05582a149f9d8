"""The one-pass group kernel (simcore.accel.bubblepass): vector lanes against their scalar twin (bit for bit), its
tables, against the O(N^2) oracle, the scalar fused pass (the same order of additions but fused multiply-adds:
round-off) and the split pass of pairpass (round-off), and its step against step_move; the fma and the
float32-seeded reciprocal square root it is built on."""
import numba
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from simcore.accel import bubblepass as bp
from simcore.accel import pairpass as pp
from simcore.cells import build_pairs, min_image
from simcore.accel.lanes import fma
from simcore.system import SystemParams, build_system

from packings import (CASES, SKIN, assert_bitwise, dense_oracle, equilibrated_system, fused_scalar_case, pair_scale,
                      random_system)


def sums(pos, radius, pi, pj, L, hr, kernel="vector", full=True, nb=None):
    n = pos.shape[0]
    off, nbr, S, iS, X, perm = bp.neighbour_groups(pi, pj, radius, n, n if nb is None else nb, pos, L)
    acc = np.full((n, 8), np.nan)
    e = np.full(1, np.nan)
    if kernel == "vector":
        deep = bp.bubble_sums(pos, off, nbr, S, iS, X, perm, L, hr, acc, e)
    else:
        deep = bp.bubble_sums_reference(pos, off, nbr, S, iS, X, perm, L, hr, acc, e, full)
    return (off, nbr, S, iS, X, perm), acc, float(e[0]), int(deep)


# ----------------------------------------------------------------------------- tables

@pytest.mark.parametrize("n_side,phi,w,seed", CASES)
def test_neighbour_groups_tables(n_side, phi, w, seed):
    s, _ = random_system(n_side, phi, w, seed)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n, nb = s.pos.shape[0], s.n_bulk
    off, nbr, S, iS, X, perm = bp.neighbour_groups(pi, pj, s.radius, n, nb, s.pos, s.L)
    ng = -(-n // 8)
    assert off.shape == (ng + 2,) and off[0] == 0 and np.all(np.diff(off[:-1]) >= 0) and off[-1] == n
    assert nbr.shape == S.shape == iS.shape == X.shape == ((off[ng] + 1) * 8,)  # and a spare slot, all zeros
    assert not nbr[-8:].any() and not S[-8:].any() and not iS[-8:].any() and not X[-8:].any()
    deg = np.bincount(pi, minlength=n) + np.bincount(pj, minlength=n)
    # the lanes: a permutation, the bulk first, each window of GROUP_WINDOW bubbles sorted by degree (stable)
    W = bp.GROUP_WINDOW
    assert perm.dtype == np.int32 and np.array_equal(np.sort(perm), np.arange(n))
    for lo, hi in ((0, nb), (nb, n)):
        for w0 in range(lo, hi, W):
            w1 = min(w0 + W, hi)
            np.testing.assert_array_equal(perm[w0:w1], w0 + np.argsort(deg[w0:w1], kind="stable"))
    for p in range(n):
        i = perm[p]
        g, lane = divmod(p, 8)
        assert off[g + 1] - off[g] >= deg[i]
        slots = (np.arange(off[g], off[g + 1]) * 8 + lane)
        real, pad = slots[:deg[i]], slots[deg[i]:]
        # the pairs where i is second, in list order, then those where it is first
        want = np.concatenate([pi[pj == i], pj[pi == i]])
        np.testing.assert_array_equal(nbr[real], want)
        np.testing.assert_array_equal(S[real], s.radius[i] + s.radius[want])
        np.testing.assert_array_equal(iS[real], 1.0 / (s.radius[i] + s.radius[want]))
        assert np.all(nbr[pad] == i) and not S[pad].any() and not iS[pad].any() and not X[pad].any()
        # the image: x_i - x_j + X is the nearest one, to the bit
        dx = s.pos[i, 0] - s.pos[want, 0]
        assert set(np.unique(X[real])) <= {-s.L, 0.0, s.L}
        np.testing.assert_array_equal(dx + X[real], [min_image(d, s.L) for d in dx])
    # a group loops as often as its busiest bubble, and no more
    for g in range(ng):
        assert off[g + 1] - off[g] == deg[perm[8 * g:8 * g + 8]].max(initial=0)


def test_sorted_lanes_cut_the_padding():
    s = equilibrated_system(24, 1.0, 0.75, 1)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n = s.pos.shape[0]
    off = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, s.pos, s.L)[0]
    assert off[-2] * 8 <= 1.12 * 2 * pi.size  # padding under 12 % (1.28 with the lanes in index order)


def test_empty_list_and_no_bubbles():
    e0 = np.zeros(0, np.int64)
    off, nbr, S, iS, X, perm = bp.neighbour_groups(e0, e0, np.ones(11), 11, 11, np.zeros((11, 2)), 10.0)
    assert off.tolist() == [0, 0, 0, 11] and nbr.size == 8 and np.array_equal(perm, np.arange(11))
    pos = np.random.default_rng(0).uniform(0, 5, (11, 2))
    acc, e = np.full((11, 8), np.nan), np.full(1, np.nan)
    assert bp.bubble_sums(pos, off, nbr, S, iS, X, perm, 10.0, 0.0, acc, e) == 0
    assert np.all(acc == 0.0) and e[0] == 0.0
    off, nbr, S, iS, X, perm = bp.neighbour_groups(e0, e0, np.ones(0), 0, 0, np.zeros((0, 2)), 10.0)
    assert off.tolist() == [0, 0]
    assert bp.bubble_sums(np.zeros((0, 2)), off, nbr, S, iS, X, perm, 10.0, 0.0, np.zeros((0, 8)), e) == 0
    with pytest.raises(ValueError):
        bp.neighbour_groups(e0, e0, np.ones(5), 5, 6, np.zeros((5, 2)), 10.0)


def test_bad_tables_are_refused():
    s, pos = random_system(6, 1.0, 0.75, 1)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n = pos.shape[0]
    off, nbr, S, iS, X, perm = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, pos, s.L)
    acc, e = np.zeros((n, 8)), np.zeros(1)
    with pytest.raises(ValueError):
        bp.bubble_sums(pos[:-1], off, nbr, S, iS, X, perm[:-1], s.L, 0.0, acc[:-1], e)  # tables of another system
    with pytest.raises(ValueError):
        bp.bubble_sums(pos, off, nbr[:-8], S[:-8], iS[:-8], X[:-8], perm, s.L, 0.0, acc, e)
    with pytest.raises(ValueError):
        bp.bubble_sums(pos, off, nbr, S, iS, X, perm, s.L, 0.0, np.zeros((n, 7)), e)
    out, ref = np.zeros_like(pos), pos.copy()
    args = (s.L, 0.0, acc, e, ref, out, s.n_bulk, s.n_wall, 0.1, 0.0, s.H, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        bp.bubble_step(pp.STEP_AFFINE, pos, off, nbr, S, iS, X, perm, *args, np.zeros(8), np.zeros(3, np.int64))
    with pytest.raises(ValueError):
        bp.bubble_step(pp.STEP_EULER, pos, off, nbr, S, iS, X, perm, *args, np.zeros(7), np.zeros(3, np.int64))


# ----------------------------------------------------------------------------- bitwise twins

@settings(max_examples=30, deadline=None, derandomize=True)
@given(n_side=st.sampled_from([3, 4, 6, 9, 14]), phi=st.sampled_from([0.85, 1.0]), w=st.sampled_from([0.75, 0.1]),
       seed=st.integers(0, 10_000), shift=st.floats(0.0, 1.0, exclude_max=True),
       hr=st.sampled_from([0.0, 1e-4, 3e-2]), unwrap=st.booleans())
def test_vector_lanes_equal_scalar_twin_bit_for_bit(n_side, phi, w, seed, shift, hr, unwrap):
    s, pos = random_system(n_side, phi, w, seed, shift, unwrap)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    _, a, ea, da = sums(pos, s.radius, pi, pj, s.L, hr, "vector")
    _, b, eb, db = sums(pos, s.radius, pi, pj, s.L, hr, "scalar")
    assert_bitwise(a, b, "bubble sums")
    assert_bitwise(ea, eb, "energy")
    assert da == db


@settings(max_examples=20, deadline=None, derandomize=True)
@given(n_side=st.sampled_from([3, 4, 6, 9, 14]), phi=st.sampled_from([0.85, 1.0]),
       seed=st.integers(0, 10_000), shift=st.floats(0.0, 1.0, exclude_max=True), unwrap=st.booleans())
def test_forces_pass_equals_scalar_twin_bit_for_bit(n_side, phi, seed, shift, unwrap):
    """bubble_forces (the stages of rkc): every bubble's force and the energy as the explicit sums of the scalar
    twin, and the deep-overlap count (the random placements overlap deeply)."""
    s, pos = random_system(n_side, phi, 0.75, seed, shift, unwrap)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    tables, b, eb, db = sums(pos, s.radius, pi, pj, s.L, 0.0, "scalar", full=False)
    n = pos.shape[0]
    acc, e = np.full((n, 8), np.nan), np.full(1, np.nan)
    da = bp.bubble_forces(pos, *tables, s.L, acc, e, np.full(8, np.nan), np.full(3, -1, np.int64))
    assert_bitwise(acc[:, :2], b[:, :2], "forces pass")
    assert_bitwise(float(e[0]), eb, "energy")
    assert da == db


@settings(max_examples=30, deadline=None, derandomize=True)
@given(n_side=st.sampled_from([3, 5, 8, 11]), kind=st.sampled_from([pp.STEP_EULER, pp.STEP_BLOCK]),
       seed=st.integers(0, 10_000), thr2=st.sampled_from([-1.0, 0.0, 1e-6, 1e-3, 1e300]),
       dgamma=st.sampled_from([0.0, 2e-3]), poison=st.booleans())
def test_step_equals_scalar_twin_bit_for_bit(n_side, kind, seed, thr2, dgamma, poison):
    s, pos = random_system(n_side, 1.0, 0.75, seed)
    if poison:  # a bubble at NaN: its displacement, and its neighbours', are not finite
        pos[seed % s.n_bulk] = np.nan
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n, nb, nw = pos.shape[0], s.n_bulk, s.n_wall
    tables = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, pos, s.L)
    ref = pos + np.random.default_rng(seed).normal(0, 1e-3, pos.shape)
    h, rate, wall_dx = 0.1, 1e-3, 1e-4
    outs = []
    for fn in (bp.bubble_step, bp.bubble_step_reference):
        out, acc, e = np.full_like(pos, np.nan), np.full((n, 8), np.nan), np.full(1, np.nan)
        extra = (np.full(8, np.nan), np.full(3, -1, np.int64)) if fn is bp.bubble_step else ()
        got = fn(kind, pos, *tables, s.L, rate * h, acc, e, ref, out, nb, nw, h, rate, s.H, wall_dx, dgamma, thr2,
                 *extra)
        outs.append((out, acc, e[0], tuple(int(x) for x in got)))
    (o1, a1, e1, c1), (o2, a2, e2, c2) = outs
    assert_bitwise(o1, o2, "positions")
    assert_bitwise(e1, e2, "energy")
    assert c1 == c2
    assert (c1[1] > 0) == poison
    kept = tables[5][8 * (nb // 8):]  # the bubbles whose sums the vector pass stores: the groups that hold walls
    assert_bitwise(a1[kept], a2[kept], "stored sums (walls)")
    # and the twin is step_move on the sums of bubble_sums
    acc, e = np.zeros((n, 8)), np.zeros(1)
    bp.bubble_sums_reference(pos, *tables, s.L, rate * h, acc, e, kind != pp.STEP_EULER)
    want = np.full_like(pos, np.nan)
    bad, far = pp.step_move(kind, acc, acc, pos, ref, want, nb, nw, h, rate, s.H, wall_dx, dgamma, thr2)
    assert_bitwise(o1, want, "step_move on the sums")
    assert (bad, far) == c1[1:]


# ----------------------------------------------------------------------------- physics

@pytest.mark.parametrize("n_side,phi,w,seed", CASES)
def test_sums_match_naive_oracle(n_side, phi, w, seed):
    s, pos = random_system(n_side, phi, w, seed)
    hr = 2e-3
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    _, acc, e, deep = sums(pos, s.radius, pi, pj, s.L, hr)
    e_ref, f_ref, D, cc, on, r, S = dense_oracle(pos, s.radius, s.L, s.role, hr)
    assert e == pytest.approx(e_ref, rel=1e-12)
    assert acc[:, 7].sum() == pytest.approx(e_ref, rel=1e-12)  # each pair's energy once, with its first bubble
    scale = np.abs(f_ref).max()
    assert np.max(np.abs(acc[:, :2] - f_ref)) <= 1e-12 * scale
    sb = np.abs(D).max()
    assert np.max(np.abs(acc[:, [2, 3, 4]] - D[:, [0, 0, 1], [0, 1, 1]])) <= 1e-12 * sb
    assert np.max(np.abs(acc[:, 5:7] - cc)) <= 1e-12 * np.abs(cc).max()
    iu = np.triu_indices(pos.shape[0], 1)
    assert deep == int(((r[iu] < 0.5 * S[iu]) & on[iu]).sum())
    # Newton's third law to the bit: the forces on all bubbles cancel pair by pair
    assert np.abs(acc[:, :2].sum(axis=0)).max() <= 1e-12 * scale


@pytest.mark.parametrize("which", ["random", "equilibrated"])
@pytest.mark.parametrize("seed", [0, 1])
def test_sums_are_the_scalar_fused_pass_to_round_off(which, seed):
    """The scalar fused pass mf_pass_2d adds the same terms in the same order, but rounds every product on its
    own where the group kernels fuse it into a multiply-add: round-off apart, relative to the pair terms
    (the sums of an equilibrated packing cancel to ~1e-12 of them, so a relative test on the sums says nothing)."""
    hr = 1e-3
    s, pos, pi, pj, f, blocks, e2, worst, _ = fused_scalar_case(which, seed, hr)
    nb = s.n_bulk
    _, acc, e, deep = sums(pos, s.radius, pi, pj, s.L, hr)
    d = pos[pi] - pos[pj]
    d[:, 0] -= s.L * np.round(d[:, 0] / s.L)
    r = np.hypot(d[:, 0], d[:, 1])
    S = s.radius[pi] + s.radius[pj]
    fpair = np.abs(1.0 - r / S)[r < S].max()  # the largest contact force (per unit stiffness); blocks scale as 1/S
    assert np.max(np.abs(acc[:, :2] - f)) <= 1e-14 * fpair * 10
    bl = np.column_stack(blocks)
    for cols, scale in (([0, 1, 2], 1.0 / S.min()), ([3, 4], hr * s.H / S.min())):
        assert np.max(np.abs(acc[:nb, 2:7][:, cols] - bl[:, cols])) <= 1e-13 * scale
    assert np.max(np.abs(acc[:, :2] - f)) > 0.0 or which == "equilibrated"  # the fused arithmetic is another
    assert e == pytest.approx(e2, rel=1e-13)  # the energy in lanes: another order
    assert (deep > 0) == (worst > 0.5)


@pytest.mark.parametrize("n_side,phi,w,seed", CASES[:2])
def test_sums_match_the_split_pass(n_side, phi, w, seed):
    s, pos = random_system(n_side, phi, w, seed)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n = pos.shape[0]
    _, acc, e, deep = sums(pos, s.radius, pi, pj, s.L, 1e-3)
    S, iS, pi8, pj8, rowptr, jptr, jq, t = pp.pull_structure(pi, pj, s.radius, n)
    acc2, e2 = pp.aligned_rows(n), np.zeros(1)
    deep2 = pp.pair_rows(pos, pi8, pj8, S, iS, s.L, 1e-3, t, e2)
    pp.pull_rows(rowptr, jptr, jq, t, acc2)
    for cols in ([0, 1], [2, 3, 4], [5, 6]):
        assert np.max(np.abs(acc[:, cols] - acc2[:, cols])) <= 1e-13 * pair_scale(t, cols)
    # the first bubble's pairs, in list order (the group kernels fuse s - r^2 / r into a multiply-add)
    assert np.max(np.abs(acc[:, 7] - acc2[:, 7])) <= 1e-13 * max(np.abs(acc2[:, 7]).max(), 1e-300)
    assert e == pytest.approx(e2[0], rel=1e-13) and deep == deep2


def test_explicit_sums_leave_the_block_terms_out():
    s, pos = random_system(9, 1.0, 0.75, 4)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    _, full, e1, _ = sums(pos, s.radius, pi, pj, s.L, 1e-3, "scalar", True)
    _, part, e2, _ = sums(pos, s.radius, pi, pj, s.L, 1e-3, "scalar", False)
    assert_bitwise(part[:, [0, 1, 7]], full[:, [0, 1, 7]], "force and energy")
    assert not part[:, 2:7].any() and full[:, 2:7].any() and e1 == e2


@pytest.mark.parametrize("kind", [pp.STEP_EULER, pp.STEP_BLOCK])
def test_step_moves_bulk_and_walls(kind):
    s = equilibrated_system(9, 1.0, 0.75, 2, noise=0.03)
    pos, n, nb, nw = s.pos, s.pos.shape[0], s.n_bulk, s.n_wall
    pi, pj = build_pairs(pos, s.radius, s.L, SKIN, s.role)
    tables = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, pos, s.L)
    out, acc, e = np.full_like(pos, np.nan), np.zeros((n, 8)), np.zeros(1)
    wall_dx = 1e-3
    deep, bad, far = bp.bubble_step(kind, pos, *tables, s.L, 1e-4, acc, e, pos, out, nb, nw, 0.1, 1e-3, s.H,
                                    wall_dx, 0.0, 1e-12, np.zeros(8), np.zeros(3, np.int64))
    assert deep == 0 and bad == 0
    assert np.all(out[nb:nb + nw, 0] == pos[nb:nb + nw, 0] - wall_dx) and np.all(out[nb:, 1] == pos[nb:, 1])
    assert np.all(out[nb + nw:, 0] == pos[nb + nw:, 0] + wall_dx)
    moved = np.sum((out - pos) ** 2, axis=1) > 1e-12
    assert far == int(moved.sum()) and moved[:nb].any()
    # the wall sums are stored (wall stress and pressure): the oracle's forces on the walls
    _, f_ref = dense_oracle(pos, s.radius, s.L, s.role, 0.0)[:2]
    assert np.max(np.abs(acc[nb:, :2] - f_ref[nb:])) <= 1e-12 * np.abs(f_ref).max()


# ----------------------------------------------------------------------------- trapezoid-jacobi in group form

def jacobi_run(pos, s, pi, pj, h, rate, sweeps, kernel="vector"):
    n, nb = pos.shape[0], s.n_bulk
    tables = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, pos, s.L)
    K, gq = bp.jacobi_tables(tables[0])
    acc, e = np.zeros((n, 8)), np.zeros(1)
    du, du2 = np.zeros((n, 2)), np.zeros((n, 2))
    if kernel == "vector":
        deep = bp.jacobi_start(pos, *tables, s.L, rate * h, acc, e, K, gq, du, nb, h, rate, np.zeros(8),
                               np.zeros(3, np.int64))
        sweep = bp.jacobi_sweep
    else:
        deep = bp.jacobi_start_reference(pos, *tables, s.L, rate * h, acc, e, K, gq, du, nb, h, rate)
        sweep = bp.jacobi_sweep_reference
    starts = du.copy()
    for k in range(sweeps):
        a, b = (du, du2) if k % 2 == 0 else (du2, du)
        sweep(tables[0], tables[1], tables[5], K, gq, a, b, nb, h)
    return dict(acc=acc, e=e[0], deep=deep, K=K, gq=gq, start=starts, du=du2 if sweeps % 2 else du, perm=tables[5])


@settings(max_examples=25, deadline=None, derandomize=True)
@given(n_side=st.sampled_from([3, 4, 6, 9, 13]), phi=st.sampled_from([0.85, 1.0]), seed=st.integers(0, 10_000),
       sweeps=st.integers(0, 3), rate=st.sampled_from([0.0, 1e-3, 5e-2]))
def test_jacobi_vector_lanes_equal_scalar_twin_bit_for_bit(n_side, phi, seed, sweeps, rate):
    s, pos = random_system(n_side, phi, 0.75, seed)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    v = jacobi_run(pos, s, pi, pj, 0.1, rate, sweeps, "vector")
    r = jacobi_run(pos, s, pi, pj, 0.1, rate, sweeps, "scalar")
    for key in ("K", "gq", "start", "du"):
        assert_bitwise(v[key], r[key], key)
    assert_bitwise(v["e"], r["e"], "energy")
    assert v["deep"] == r["deep"]
    nb = s.n_bulk
    rows = v["perm"][8 * (nb // 8):]  # the rows the vector start stores: the groups that hold walls
    assert_bitwise(v["acc"][rows], r["acc"][rows], "stored sums")
    assert np.all(v["du"][nb:] == 0.0) and np.all(v["start"][nb:] == 0.0)  # walls have no iterate


def test_jacobi_start_and_sweeps_match_pairpass_and_the_full_system():
    s = equilibrated_system(8, 1.0, 0.75, 2, noise=0.05)
    pos, nb, n = s.pos, s.n_bulk, s.pos.shape[0]
    h, rate = 0.1, 0.05
    pi, pj = build_pairs(pos, s.radius, s.L, SKIN, s.role)
    # against the split pass: block_rows, then one jacobi_rows sweep (other summation order: round-off)
    S, iS, pi8, pj8, rowptr, jptr, jq, t = pp.pull_structure(pi, pj, s.radius, n)
    acc, e = pp.aligned_rows(n), np.zeros(1)
    pp.pair_rows(pos, pi8, pj8, S, iS, s.L, rate * h, t, e)
    pp.pull_rows(rowptr, jptr, jq, t, acc)
    minv, du, du2 = np.zeros((nb, 4)), np.zeros((n, 2)), np.zeros((n, 2))
    pp.block_rows(acc, nb, h, rate, minv, du)
    pp.jacobi_rows(rowptr, jptr, jq, pi, pj, t, acc, minv, du, du2, nb, h)
    g0, g1 = jacobi_run(pos, s, pi, pj, h, rate, 0), jacobi_run(pos, s, pi, pj, h, rate, 1)
    assert np.max(np.abs(g0["start"] - du)) <= 1e-13 * np.abs(du).max()
    assert np.max(np.abs(g1["du"] - du2)) <= 1e-13 * np.abs(du2).max()
    assert np.max(np.abs(du2[:nb] - du[:nb])) > 1e-6 * np.abs(du).max()  # the sweep did correct something
    # many sweeps: the solution of (I - h/2 J) du = h F + h/2 c over the bulk, J the full Jacobian (with rate)
    from simcore.forces import jacobian_sparse

    J = jacobian_sparse(pos, s.radius, pi, pj, s.L, 2.0, rate=rate, dofs=np.arange(nb)).toarray()
    b = (h * acc[:nb, 0:2] + 0.5 * h * acc[:nb, 5:7]).ravel()
    ref = np.linalg.solve(np.eye(2 * nb) - 0.5 * h * J, b).reshape(nb, 2)
    g40 = jacobi_run(pos, s, pi, pj, h, rate, 40)
    assert np.all(g40["du"][nb:] == 0.0)
    assert np.max(np.abs(g40["du"][:nb] - ref)) <= 1e-12 * np.abs(ref).max()


def test_jacobi_tables_are_checked():
    s, pos = random_system(6, 1.0, 0.75, 1)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n, nb = pos.shape[0], s.n_bulk
    off, nbr, S, iS, X, perm = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, pos, s.L)
    K, gq = bp.jacobi_tables(off)
    acc, e, du = np.zeros((n, 8)), np.zeros(1), np.zeros((n, 2))
    w8, c3 = np.zeros(8), np.zeros(3, np.int64)
    with pytest.raises(ValueError):
        bp.jacobi_start(pos, off, nbr, S, iS, X, perm, s.L, 0.0, acc, e, K[:-1], gq, du, nb, 0.1, 0.0, w8, c3)
    with pytest.raises(ValueError):
        bp.jacobi_start(pos, off, nbr, S, iS, X, perm, s.L, 0.0, acc, e, K, gq, du[:-1], nb, 0.1, 0.0, w8, c3)
    with pytest.raises(ValueError):
        bp.jacobi_sweep(off, nbr, perm, K, gq[:-8], du, du.copy(), nb, 0.1)
    with pytest.raises(ValueError):
        bp.jacobi_sweep(off, nbr, perm, K, gq, du, du.copy(), n + 1, 0.1)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(n_side=st.sampled_from([3, 5, 8, 12, 20]), lattice=st.booleans(), seed=st.integers(0, 10_000),
       sweeps=st.integers(0, 4), thr2=st.sampled_from([0.0, 1e-6, 1e300]))
def test_pipelined_jacobi_step_is_the_passes_bit_for_bit(n_side, lattice, seed, sweeps, thr2):
    """jacobi_step runs start, sweeps and move in one loop, each stage group_lag groups behind: the same bits as
    the passes one after the other, whether the lag is small (the builder's row order) or the whole system."""
    if lattice:
        s = build_system(SystemParams(n=n_side, phi=1.0, w=0.75, seed=seed))
        s.pos[: s.n_bulk] += np.random.default_rng(seed).normal(0, 0.05, size=(s.n_bulk, 2))
        pos = s.pos
    else:
        s, pos = random_system(n_side, 1.0, 0.75, seed)
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    n, nb, nw = pos.shape[0], s.n_bulk, s.n_wall
    tables = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, pos, s.L)
    lag = bp.group_lag(tables[0], tables[1], tables[5], nb)
    h, rate, wall_dx = 0.1, 1e-3, 1e-4
    ref = pos + np.random.default_rng(seed).normal(0, 1e-3, pos.shape)
    # the passes
    want = jacobi_run(pos, s, pi, pj, h, rate, sweeps)
    out_ref = np.full_like(pos, np.nan)
    counts_ref = pp.step_move(pp.STEP_AFFINE, want["acc"], want["du"], pos, ref, out_ref, nb, nw, h, rate, s.H,
                              wall_dx, 0.0, thr2)
    # the pipeline
    K, gq = bp.jacobi_tables(tables[0])
    acc, e = np.zeros((n, 8)), np.zeros(1)
    du, du2, out = np.zeros((n, 2)), np.zeros((n, 2)), np.full_like(pos, np.nan)
    deep, bad, far = bp.jacobi_step(pos, *tables, s.L, rate * h, acc, e, K, gq, du, du2, ref, out, nb, nw, h, rate,
                                    s.H, wall_dx, 0.0, thr2, sweeps, lag, np.zeros(8), np.zeros(3, np.int64))
    assert_bitwise(out, out_ref, "positions")
    assert_bitwise(e[0], want["e"], "energy")
    assert (deep, bad, far) == (want["deep"],) + tuple(int(c) for c in counts_ref)
    assert_bitwise(du2 if sweeps % 2 else du, want["du"], "last iterate")
    if lattice and n_side >= 12:
        # the builder's row order keeps neighbours a few rows apart, and the sorted windows keep a bubble in its
        # own window (of GROUP_WINDOW, from a multiple of it): lane positions differ by less than the index
        # distance plus two windows, a short pipeline
        bulk = (pi < nb) & (pj < nb)
        far_index = int(np.abs(pi[bulk] - pj[bulk]).max())
        assert far_index <= 3 * n_side
        assert lag <= (far_index + 2 * bp.GROUP_WINDOW - 2) // 8 + 1


def test_group_lag():
    s = build_system(SystemParams(n=16, phi=1.0, w=0.75, seed=1))
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    nb = s.n_bulk
    off, nbr, _, _, _, perm = bp.neighbour_groups(pi, pj, s.radius, s.pos.shape[0], nb, s.pos, s.L)
    where = np.argsort(perm) // 8  # each bubble's group
    gaps = [abs(where[j] - where[i]) for i, j in zip(pi, pj) if j < nb]
    assert bp.group_lag(off, nbr, perm, nb) == max(gaps)


def test_pipeline_one_group_short_reads_stale_iterates():
    """The lag matters: one group short of group_lag, a sweep reads iterates not yet written (so the bitwise
    test above can fail)."""
    s = build_system(SystemParams(n=20, phi=1.0, w=0.75, seed=3))
    s.pos[: s.n_bulk] += np.random.default_rng(3).normal(0, 0.05, size=(s.n_bulk, 2))
    pos, n, nb, nw = s.pos, s.pos.shape[0], s.n_bulk, s.n_wall
    pi, pj = build_pairs(pos, s.radius, s.L, SKIN, s.role)
    tables = bp.neighbour_groups(pi, pj, s.radius, n, s.n_bulk, pos, s.L)
    lag = bp.group_lag(tables[0], tables[1], tables[5], nb)
    outs = []
    for lg in (lag, lag - 1):
        K, gq = bp.jacobi_tables(tables[0])
        du, du2, out = np.zeros((n, 2)), np.zeros((n, 2)), np.full_like(pos, np.nan)
        bp.jacobi_step(pos, *tables, s.L, 1e-4, np.zeros((n, 8)), np.zeros(1), K, gq, du, du2, pos, out, nb, nw, 0.1,
                       1e-3, s.H, 1e-4, 0.0, 1.0, 2, lg, np.zeros(8), np.zeros(3, np.int64))
        outs.append(out)
    assert lag > 0 and not np.array_equal(outs[0], outs[1])


# ----------------------------------------------------------------------------- the arithmetic of the group kernels

@numba.njit
def _fma(a, b, c):
    return fma(a, b, c)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(a=st.floats(-1e6, 1e6), b=st.floats(-1e6, 1e6), c=st.floats(-1e12, 1e12))
def test_scalar_fma_rounds_once(a, b, c):
    """lanes.fma is the IEEE fused multiply-add: the exact a b + c, rounded once (oracle: rational arithmetic)."""
    from fractions import Fraction

    exact = Fraction(a) * Fraction(b) + Fraction(c)
    assert _fma(a, b, c) == float(exact)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(x=st.floats(1e-30, 1e30))
def test_rsqrt_is_float64_accurate(x):
    """The float32-seeded Newton reciprocal square root of the group kernels: within 2 ulp of 1/sqrt(x)
    (the correctly rounded value, from 80-bit long double arithmetic)."""
    want = float(np.longdouble(1) / np.sqrt(np.longdouble(x)))
    got = pp.rsqrt_reference(x)
    assert abs(got - want) <= 2 * np.spacing(want)


def test_rsqrt_twin_in_the_lanes():
    """The vector rsqrt against its scalar twin, bit for bit, through the energy of a two-bubble pair at many
    separations (the energy is (S - r)^2 / (2 S) with r = r^2 / sqrt(r^2))."""
    radius = np.ones(16)
    pos = np.zeros((16, 2))
    pos[::2, 0] = np.arange(8) * 10.0
    pos[1::2, 0] = pos[::2, 0] + np.linspace(0.3, 1.99, 8)
    pi, pj = np.arange(0, 16, 2), np.arange(1, 16, 2)
    L = 1000.0
    (tables, acc, e, _), (_, acc2, e2, _) = [sums(pos, radius, pi, pj, L, 0.0, kernel=k) for k in ("vector", "scalar")]
    assert_bitwise(acc, acc2, "sums")
    assert e == e2 and e == pytest.approx(sum((2.0 - d) ** 2 / 4.0 for d in np.linspace(0.3, 1.99, 8)), rel=1e-14)


def test_fixed_images_need_a_wide_box():
    """The tables' images hold while 2 (2 rmax + 2 skin) < L (the boundary; the 3 x 3 box fails it), and a 3 x 3
    run (pair rows: below GROUP_MIN_BUBBLES too) agrees with the scalar kernel along a sheared run whose walls cross
    the periodic seam.  That the Runner takes the pair rows when the images fail, above GROUP_MIN_BUBBLES, is
    tested bit for bit in test_pairpass.test_vector_step_is_the_composition_of_the_kernels (skin = 3)."""
    from simcore.integrate import IntegratorSettings, Runner

    assert bp.fixed_images_valid(6.01, 1.0, 0.5) and not bp.fixed_images_valid(6.0, 1.0, 0.5)
    s = build_system(SystemParams(n=3, phi=1.0, w=0.75, seed=5))
    assert not bp.fixed_images_valid(s.L, s.radius.max(), 0.3)
    runs = []
    for kernel in ("vector", "scalar"):
        r = Runner(s, IntegratorSettings(integrator="trapezoid-block", dt=0.1, kernel=kernel), rate=5e-2, stride=1)
        runs.append((r.advance(steps=400), r.unwrapped()))
    (a, pa), (b, pb) = runs
    assert np.max(np.abs(pa - pb)) <= 1e-10 and np.max(np.abs(pa - s.pos)) > 1.0
    np.testing.assert_allclose(a["energy"], b["energy"], rtol=1e-10, atol=1e-14)
