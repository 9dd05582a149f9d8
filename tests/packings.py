"""Packings and checks shared by the tests of the 2-D mean-field kernels (test_pairpass, test_bubblepass)."""
import numpy as np

from simcore.cells import build_pairs
from simcore.steppers.common import inverse_contact_distance
from simcore.steppers.meanfield import mf_pass_2d
from simcore.minimize import equilibrate
from simcore.system import SystemParams, build_system

import naive

SKIN = 0.3

def random_system(n_side, phi, w, seed, shift=0.37, unwrap=True):
    """A wall-bounded system with the bulk placed uniformly at random (deep overlaps, rattlers), everything
    shifted along x by ``shift * L`` so that many bubbles straddle the seam.

    Returns the system (positions wrapped, for the list build) and the positions the kernels see: with
    ``unwrap`` some bubbles near x = L are moved to just below x = 0 (legal between rebuilds, |dx| < 1.5 L).
    """
    s = build_system(SystemParams(n=n_side, phi=phi, w=w, seed=seed))
    rng = np.random.default_rng(seed + 1000)
    nb = s.n_bulk
    s.pos[:nb, 0] = rng.uniform(0, s.L, nb)
    s.pos[:nb, 1] = rng.uniform(0, s.H, nb)
    s.pos[:, 0] = (s.pos[:, 0] + shift * s.L) % s.L
    # a few bubbles right on the seam
    k = max(2, nb // 8)
    s.pos[:k, 0] = rng.uniform(-0.5, 0.5, k) % s.L
    pos = s.pos.copy()
    if unwrap:
        far = pos[:, 0] > s.L - 0.8
        pos[far, 0] -= s.L
    return s, np.ascontiguousarray(pos)


def equilibrated_system(n_side=8, phi=1.0, w=0.75, seed=3, noise=0.0):
    s = build_system(SystemParams(n=n_side, phi=phi, w=w, seed=seed))
    equilibrate(s)
    if noise:
        s.pos[: s.n_bulk] += np.random.default_rng(seed).normal(0, noise, size=(s.n_bulk, 2))
    return s


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def assert_bitwise(a, b, what):
    a, b = np.atleast_1d(np.asarray(a, np.float64)), np.atleast_1d(np.asarray(b, np.float64))
    assert a.shape == b.shape, what
    diff = bits(a) != bits(b)
    assert not diff.any(), f"{what}: {int(diff.sum())} entries differ, e.g. {a[diff][:3]} vs {b[diff][:3]}"


def dense_oracle(pos, radius, L, role, hr):
    """O(N^2) NumPy: forces and energy from tests/naive.py, and the harmonic pair blocks
    ``K_ij = dF_ij / d r_ij = (1/r - 1/S) I - r_ij r_ij^T / r^3`` summed into the diagonal blocks and the
    co-moving terms ``c_i = sum_j K_ij (a_i - a_j)``, ``a = hr y x_hat``.  Wall-wall pairs are left out (as
    in build_pairs with the roles)."""
    n = pos.shape[0]
    walls = lambda i, j: role[i] != 0 and role[j] != 0  # noqa: E731
    e, f = naive.energy_forces(pos, radius, L, 2.0, skip=walls)
    d = naive.separations(pos, L)
    r = np.linalg.norm(d, axis=2)
    S = radius[:, None] + radius[None, :]
    on = (r < S) & ~np.eye(n, dtype=bool) & ~((role[:, None] != 0) & (role[None, :] != 0))
    rs = np.where(on, r, 1.0)
    g = np.where(on, 1 / rs - 1 / S, 0.0)
    c = np.where(on, rs**-3, 0.0)
    K = g[..., None, None] * np.eye(2) - c[..., None, None] * d[..., :, None] * d[..., None, :]
    D = K.sum(axis=1)
    rel = hr * (pos[:, None, 1] - pos[None, :, 1])
    cc = (K[..., :, 0] * rel[..., None]).sum(axis=1)
    return e, f, D, cc, on, r, S


def pair_scale(t, cols):
    """Largest magnitude of a pair term (sums over a bubble's pairs lose a few ulps of this)."""
    return np.max(np.abs(t[:, cols])) if t.size else 0.0


CASES = [(8, 1.0, 0.75, 0), (8, 0.85, 0.1, 1), (12, 1.0, 0.1, 2), (12, 0.85, 0.75, 3)]


def fused_scalar_case(which, seed, hr):
    """A random or an equilibrated (noisy) packing, its list, and the scalar fused pass (steppers.meanfield.mf_pass_2d) on it.

    Returns ``(s, pos, pi, pj, f, blocks, e, worst, kp)``: the system, the positions, the list, the forces, the
    bulk's ``[bxx, bxy, byy, cx, cy]``, the energy, the largest relative overlap and the stored pair blocks.
    """
    if which == "random":
        s, pos = random_system(10, 1.0, 0.75, seed)
    else:
        s = equilibrated_system(8, 1.0, 0.75, seed, noise=0.02)
        pos = s.pos
    nb, nw, n = s.n_bulk, s.n_wall, pos.shape[0]
    pi, pj = build_pairs(s.pos, s.radius, s.L, SKIN, s.role)
    f = np.zeros((n, 2))
    blocks = [np.zeros(nb) for _ in range(5)]
    kp = np.zeros((3, pi.size))
    e, worst = mf_pass_2d(pos, s.radius, inverse_contact_distance(s.radius, pi, pj), pi, pj, s.L, 2.0, nb, nw,
                          True, hr, f, *blocks, True, kp)
    return s, pos, pi, pj, f, blocks, e, worst, kp
