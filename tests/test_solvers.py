"""The 2-D block solve of the error-controlled steppers (``solvers.pcg_blocks_2d``) against a dense solve.

The matrix ``W = I - hh J`` of a sheared packing is assembled densely from the pair list (the slow
obvious way) and solved by numpy; the tables of ``bulk_contacts_2d`` and ``diagonal_blocks_2d``
must hold the same matrix, and the preconditioned CG must reach numpy's solution from a cold and
from a warm start, and stop at its residual tolerance.
"""
import numpy as np
import pytest

from simcore.minimize import equilibrate
from simcore.protocols import wall_energy
from simcore.runner import Runner
from simcore.settings import IntegratorSettings
from simcore.solvers import _blocks_matvec_pairs_2d, bulk_contacts_2d, diagonal_blocks_2d, pcg_blocks_2d
from simcore.steppers.common import inverse_contact_distance
from simcore.steppers.meanfield import mf_pass_2d
from simcore.system import SystemParams, build_system


@pytest.fixture(scope="module")
def blocks():
    """Forces' diagonal and pair blocks of a 10 x 10 foam after some slow shear."""
    s = build_system(SystemParams(n=10, phi=0.95, w=0.75, seed=3))
    equilibrate(s)
    r = Runner(s, IntegratorSettings(integrator="trapezoid-jacobi", dt=0.1, kernel="scalar"), rate=1e-3,
               e_wall=wall_energy(s), stride=0)
    r.advance(steps=200)
    n, nb, nw = s.pos.shape[0], s.n_bulk, s.n_wall
    pi, pj = r.pi, r.pj
    f, b = np.zeros((n, 2)), [np.zeros(nb) for _ in range(5)]
    kp = np.zeros((3, pi.size))
    mf_pass_2d(r.pos, r.radius, inverse_contact_distance(r.radius, pi, pj), pi, pj, s.L, 2.0, nb, nw, True, 0.0,
               f, *b, True, kp)
    return dict(pi=pi, pj=pj, kp=kp, nb=nb, n=n, bxx=b[0], bxy=b[1], byy=b[2])


def _sym(a, b, c):
    """The symmetric 2 x 2 block ``[[a, b], [b, c]]``."""
    return np.array([[a, b], [b, c]])


def _add_pair(W, i, j, K):
    """``W_ij += K`` and ``W_ji += K``."""
    W[2 * i:2 * i + 2, 2 * j:2 * j + 2] += K
    W[2 * j:2 * j + 2, 2 * i:2 * i + 2] += K


def _dense(bl, hh):
    """``W = I - hh J`` over the bulk, from the pair list: ``W_ii = I - hh D_i``, ``W_ij = hh K_ij``."""
    nb = bl["nb"]
    W = np.eye(2 * nb)
    for i in range(nb):
        W[2 * i:2 * i + 2, 2 * i:2 * i + 2] -= hh * _sym(bl["bxx"][i], bl["bxy"][i], bl["byy"][i])
    for k, (i, j) in enumerate(zip(bl["pi"], bl["pj"])):
        if i < nb and j < nb:
            _add_pair(W, i, j, hh * _sym(*bl["kp"][:, k]))
    return W


def _tables(bl, hh):
    nb, m = bl["nb"], bl["pi"].size
    t = dict(pc=np.zeros((3, nb)), ci=np.zeros(m, np.int64), cj=np.zeros(m, np.int64), ck=np.zeros((3, m)))
    diagonal_blocks_2d(bl["bxx"], bl["bxy"], bl["byy"], nb, hh, t["pc"])
    t["mc"] = bulk_contacts_2d(bl["pi"], bl["pj"], bl["kp"], nb, t["ci"], t["cj"], t["ck"])
    return t


def _solve(bl, t, hh, x, rhs, rtol, atol, maxit):
    work = np.zeros((4, bl["n"], 2))
    return pcg_blocks_2d(x, rhs, t["ci"], t["cj"], t["ck"], t["mc"], bl["nb"], bl["bxx"], bl["bxy"], bl["byy"],
                         t["pc"], hh, work, rtol, atol, maxit)


@pytest.mark.parametrize("hh", [0.3, 50.0])
def test_tables_hold_the_matrix(blocks, hh):
    nb = blocks["nb"]
    t = _tables(blocks, hh)
    W = np.zeros((2 * nb, 2 * nb))
    for i in range(nb):
        W[2 * i:2 * i + 2, 2 * i:2 * i + 2] = _sym(*t["pc"][:, i])
    for k in range(t["mc"]):
        i, j = t["ci"][k], t["cj"][k]
        assert i < nb and j < nb and i != j
        K = hh * _sym(*t["ck"][:, k])
        assert np.abs(K).max() > 0.0
        _add_pair(W, i, j, K)
    dense = _dense(blocks, hh)
    assert t["mc"] > nb  # a jammed packing: more than one bulk contact per bubble
    np.testing.assert_allclose(W, dense, rtol=1e-14, atol=1e-14 * np.abs(dense).max())


@pytest.mark.parametrize("hh", [0.3, 50.0])
def test_cg_reaches_the_dense_solution(blocks, hh):
    nb, n = blocks["nb"], blocks["n"]
    t = _tables(blocks, hh)
    rng = np.random.default_rng(0)
    rhs = np.zeros((n, 2))
    rhs[:nb] = rng.standard_normal((nb, 2))
    W = _dense(blocks, hh)
    exact = np.linalg.solve(W, rhs[:nb].ravel()).reshape(nb, 2)
    x = np.zeros((n, 2))
    its = _solve(blocks, t, hh, x, rhs, 1e-13, 0.0, 10 * nb)
    assert its > 0
    np.testing.assert_allclose(x[:nb], exact, rtol=0, atol=1e-10 * np.abs(exact).max())
    assert (x[nb:] == 0.0).all()
    x = np.zeros((n, 2))
    x[:nb] = exact * (1.0 + 1e-6)
    its_warm = _solve(blocks, t, hh, x, rhs, 1e-13, 0.0, 10 * nb)
    assert its_warm < its
    np.testing.assert_allclose(x[:nb], exact, rtol=0, atol=1e-10 * np.abs(exact).max())
    assert _solve(blocks, t, hh, np.zeros((n, 2)), rhs, 1e-13, 0.0, 1) == -1  # not converged in one iteration
    atol = 1e-3 * np.linalg.norm(rhs)  # a loose absolute tolerance: the residual meets it at the stop
    x = np.zeros((n, 2))
    its_loose = _solve(blocks, t, hh, x, rhs, 0.0, atol, 10 * nb)
    assert 0 < its_loose < its
    assert np.linalg.norm(rhs[:nb].ravel() - W @ x[:nb].ravel()) <= atol * (1 + 1e-6)


def _pairs_one_by_one(x, y, ci, cj, ck, mc, hh):
    """The pair product as one update of ``y_i`` and ``y_j`` per pair, in list order (the obvious loop)."""
    for k in range(mc):
        i, j = ci[k], cj[k]
        kxx, kxy, kyy = ck[:, k]
        y[i, 0] += hh * (kxx * x[j, 0] + kxy * x[j, 1])
        y[i, 1] += hh * (kxy * x[j, 0] + kyy * x[j, 1])
        y[j, 0] += hh * (kxx * x[i, 0] + kxy * x[i, 1])
        y[j, 1] += hh * (kxy * x[i, 0] + kyy * x[i, 1])


@pytest.mark.parametrize("order", ["list", "shuffled", "reversed"])
def test_pair_product_is_the_one_by_one_sum(blocks, order):
    """The pair product sums ``y_i`` over runs of equal ``ci`` in registers: the same bits as one update per
    pair, in the list's order and in orders whose runs are broken up, and the dense matrix's product."""
    nb, n, hh = blocks["nb"], blocks["n"], 7.5
    t = _tables(blocks, hh)
    mc = t["mc"]
    perm = {"list": np.arange(mc), "reversed": np.arange(mc)[::-1],
            "shuffled": np.random.default_rng(1).permutation(mc)}[order]
    ci, cj, ck = t["ci"][:mc][perm].copy(), t["cj"][:mc][perm].copy(), np.ascontiguousarray(t["ck"][:, :mc][:, perm])
    rng = np.random.default_rng(2)
    x = np.zeros((n, 2))
    x[:nb] = rng.standard_normal((nb, 2))
    y0 = np.zeros((n, 2))
    y0[:nb] = rng.standard_normal((nb, 2))
    mine, slow = y0.copy(), y0.copy()
    _blocks_matvec_pairs_2d(x, mine, ci, cj, ck, mc, hh)
    _pairs_one_by_one(x, slow, ci, cj, ck, mc, hh)
    assert np.array_equal(mine.view(np.int64), slow.view(np.int64))
    W = _dense(blocks, hh)
    off = W - np.kron(np.eye(nb), np.ones((2, 2))) * W  # the pair blocks alone
    np.testing.assert_allclose(mine[:nb].ravel(), y0[:nb].ravel() + off @ x[:nb].ravel(), rtol=0, atol=1e-12 * hh)
