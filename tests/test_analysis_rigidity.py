"""Pebble game against direct rank computations, lattices, pyrigi, and rigidity percolation."""
import numpy as np
import pytest

from analysis.lattices import lattice_packing, square_lattice, triangular_lattice
from analysis.rigidity import (P_C_TRIANGULAR, RigidClusters, pebble_game, rigid_body_bonds,
                               rigidity_threshold_samples)


def rigidity_matrix(P, pi, pj):
    """Plain rigidity matrix: row e has (r_a - r_b) at a and (r_b - r_a) at b."""
    n = P.shape[0]
    R = np.zeros((len(pi), 2 * n))
    for e, (a, b) in enumerate(zip(pi, pj)):
        d = P[a] - P[b]
        R[e, 2 * a:2 * a + 2] = d
        R[e, 2 * b:2 * b + 2] = -d
    return R


def rank(R):
    return int(np.linalg.matrix_rank(R)) if R.shape[0] else 0


def random_graph(rng, n_lo=3, n_hi=13):
    n = int(rng.integers(n_lo, n_hi))
    m = int(rng.integers(1, min(3 * n, n * (n - 1) // 2) + 1))
    pairs = set()
    while len(pairs) < m:
        a, b = rng.choice(n, 2, replace=False)
        pairs.add((int(min(a, b)), int(max(a, b))))
    e = np.array(sorted(pairs), np.int64)
    rng.shuffle(e)
    return n, e[:, 0], e[:, 1]


def test_free_pebbles_equal_2n_minus_rank_on_random_graphs():
    rng = np.random.default_rng(0)
    for _ in range(300):
        n, pi, pj = random_graph(rng)
        independent, n_free = pebble_game(n, pi, pj)
        R = rigidity_matrix(rng.random((n, 2)), pi, pj)
        assert n_free == 2 * n - rank(R)
        # the greedy independent set really is independent and spans the row space
        assert rank(R[independent]) == independent.sum() == rank(R)


def test_rigid_clusters_match_rank_tests():
    rng = np.random.default_rng(1)
    for _ in range(40):
        n, pi, pj = random_graph(rng, 4, 11)
        P = rng.random((n, 2))
        R = rigidity_matrix(P, pi, pj)
        r0 = rank(R)
        rc = RigidClusters(walls="none").compute_bonds(n, pi, pj)
        lab = rc.bond_cluster
        for e1 in range(pi.size):
            u, v = pi[e1], pj[e1]
            # w is rigid with bond (u, v) iff bars w-u and w-v add no rank
            rigid = {int(u), int(v)}
            for w in range(n):
                if w in rigid:
                    continue
                extra = rigidity_matrix(P, [w, w], [u, v])
                if rank(np.vstack([R, extra])) == r0:
                    rigid.add(w)
            same = np.array([int(a) in rigid and int(b) in rigid for a, b in zip(pi, pj)])
            np.testing.assert_array_equal(same, lab == lab[e1])


def test_triangular_lattice_is_one_rigid_cluster():
    _, pi, pj, _, _, _ = triangular_lattice(7, 6, periodic=False)
    rc = RigidClusters(walls="none").compute_bonds(42, pi, pj)
    assert rc.n_clusters == 1 and rc.n_floppy == 0
    assert rc.redundant.sum() == pi.size - (2 * 42 - 3)


@pytest.mark.parametrize("nx,ny", [(3, 3), (6, 5), (10, 4)])
def test_square_lattice_floppy_modes(nx, ny):
    # generic square grid: all 2 n - nx - ny bonds independent, every bond its own cluster
    _, pi, pj, _, _, _ = square_lattice(nx, ny)
    n = nx * ny
    rc = RigidClusters(walls="none").compute_bonds(n, pi, pj)
    assert rc.rank == pi.size == 2 * n - nx - ny
    assert rc.n_floppy == nx + ny - 3
    assert rc.n_clusters == pi.size and not rc.redundant.any()


def test_walls_are_rigid_bodies_and_spanning():
    pos, radius, role, L, H = lattice_packing(8, 6, kind="triangular")
    rc = RigidClusters().compute(pos, radius, role, L)
    assert rc.spanning and rc.n_clusters == 1 and rc.n_floppy == 0
    # cut the lattice between rows 2 and 3, then reconnect the two rigid halves by
    # k bars: two rigid bodies in the plane are mutually rigid iff k >= 3 (generic)
    from simcore.cells import contact_pairs

    pi, pj, _ = contact_pairs(pos, radius, L)
    yi, yj = pos[pi, 1], pos[pj, 1]
    h = np.sqrt(3) / 2
    across = np.minimum(yi, yj).round(6) == round(2 * h, 6)
    across &= np.maximum(yi, yj).round(6) == round(3 * h, 6)
    keep_base = ~across
    cross = np.flatnonzero(across)
    for k, want in ((0, False), (1, False), (2, False), (3, True), (4, True)):
        keep = keep_base.copy()
        keep[cross[::2][:k]] = True  # every other bar: no two share a bubble
        rc = RigidClusters().compute_bonds(pos.shape[0], pi[keep], pj[keep], role=role)
        assert rc.spanning == want, k
        # relative motion of the halves: 3 - k modes for k < 3
        assert rc.n_floppy == max(3 - k, 0)
        clamped = RigidClusters(walls="clamped").compute_bonds(pos.shape[0], pi[keep], pj[keep], role=role)
        assert clamped.n_floppy == 0


def test_rigid_body_bonds_are_isostatic():
    b = rigid_body_bonds(np.arange(7))
    assert b.shape == (2 * 7 - 3, 2)
    rc = RigidClusters(walls="none").compute_bonds(7, b[:, 0], b[:, 1])
    assert rc.n_clusters == 1 and rc.n_floppy == 0 and not rc.redundant.any()


def test_cut_periodic_needs_wrap_and_drops_bonds():
    pos, radius, role, L, H = lattice_packing(8, 5)
    rc = RigidClusters(periodic="cut").compute(pos, radius, role, L)
    assert (rc.bond_cluster == -1).sum() > 0 and rc.spanning
    with pytest.raises(ValueError):
        RigidClusters(periodic="cut").compute_bonds(3, [0, 1], [1, 2])
    with pytest.raises(ValueError):
        RigidClusters().compute_bonds(3, [0, 1], [1, 1])


def test_against_pyrigi():
    pyrigi = pytest.importorskip("pyrigi")
    rng = np.random.default_rng(3)
    for _ in range(25):
        n, pi, pj = random_graph(rng, 4, 10)
        rc = RigidClusters(walls="none").compute_bonds(n, pi, pj)
        ours = {frozenset(v.tolist()) for v in rc.cluster_vertices}
        g = pyrigi.Graph([(int(a), int(b)) for a, b in zip(pi, pj)])
        theirs = {frozenset(c) for c in g.rigid_components() if len(c) > 1}
        assert ours == theirs
        touched = len(set(pi.tolist()) | set(pj.tolist()))
        # pyrigi's graph holds only the touched vertices; isolated ones carry 2 free pebbles each
        assert g.is_rigid() == (rc.n_free - 2 * (n - touched) == 3)


def test_rigidity_percolation_threshold_small():
    # 16 x 16 strip between rigid bus bars; Jacobs & Thorpe: p_c = 0.6602(3).
    # Finite size: free x edges shift p_c(16) by < 0.01 (measured 0.6607 +- 0.0013 at
    # 16, 0.6599 +- 0.0005 at 128); periodic (quotient) x approaches from below,
    # 0.645 at 16 and 0.659 at 128. Tolerances cover shift + 3 standard errors.
    p_open = rigidity_threshold_samples(16, 16, 120, rng=11, periodic=False)
    assert abs(np.mean(p_open) - P_C_TRIANGULAR) < 0.012
    p_per = rigidity_threshold_samples(16, 16, 120, rng=12, periodic=True)
    assert abs(np.mean(p_per) - P_C_TRIANGULAR) < 0.025
    assert np.mean(p_per) < np.mean(p_open)


@pytest.mark.validate
def test_rigidity_percolation_threshold_finite_size_scaling():
    """p*(L) = p_c + a L**(-1/nu), nu = 1.21 (Jacobs & Thorpe 1995), extrapolated to L -> inf."""
    sizes = np.array([24, 32, 48, 64, 96, 128])
    nu = 1.21
    for periodic in (False, True):
        means, errs = [], []
        for k, L in enumerate(sizes):
            ns = int(max(60, 40000 // L))
            p = rigidity_threshold_samples(int(L), int(L), ns, rng=100 + k, periodic=periodic)
            means.append(p.mean())
            errs.append(p.std(ddof=1) / np.sqrt(ns))
        x = sizes ** (-1.0 / nu)
        w = 1.0 / np.asarray(errs)
        A = np.vstack([np.ones_like(x), x]).T * w[:, None]
        coef, *_ = np.linalg.lstsq(A, np.asarray(means) * w, rcond=None)
        cov = np.linalg.inv(A.T @ A)
        pc, pc_err = coef[0], np.sqrt(cov[0, 0])
        print(f"periodic={periodic}: p_c = {pc:.4f} +- {pc_err:.4f}; p*(L) = {np.round(means, 4)}")
        assert abs(pc - P_C_TRIANGULAR) < max(0.004, 4 * pc_err)


def test_clamped_walls_are_one_body_in_one_cluster_and_an_empty_graph_has_no_floppy_mode():
    role = np.array([-1, -1, 1, 1, 0], np.int8)
    pi, pj = np.array([0, 1, 0, 1]), np.array([4, 4, 2, 3])
    rc = RigidClusters(walls="clamped").compute_bonds(5, pi, pj, role=role)
    wc = rc.wall_cluster
    assert wc["bottom"] == wc["top"] != -1 and not rc.spanning  # spanning is a question for separate walls
    assert RigidClusters().compute_bonds(0, np.zeros(0, np.int64), np.zeros(0, np.int64)).n_floppy == 0
