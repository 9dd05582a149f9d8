"""Slow, obvious O(N^2) NumPy implementations that the numba kernels are checked against."""
import numpy as np


def separations(pos, L):
    """All r_i - r_j, minimum image along every axis but 1. Shape (n, n, d)."""
    dx = pos[:, None, :] - pos[None, :, :]
    for a in range(pos.shape[1]):
        if a != 1:
            dx[..., a] -= L * np.round(dx[..., a] / L)
    return dx


def contacts(pos, radius, L):
    dx = separations(pos, L)
    r = np.linalg.norm(dx, axis=2)
    S = radius[:, None] + radius[None, :]
    i, j = np.nonzero(np.triu(r < S, k=1))
    return set(zip(i.tolist(), j.tolist())), dx, r, S


def energy_forces(pos, radius, L, alpha=2.0, skip=None):
    """Energy and forces; ``skip(i, j)`` True leaves a pair out."""
    n, d = pos.shape
    pairs, dx, r, S = contacts(pos, radius, L)
    e = 0.0
    f = np.zeros((n, d))
    for i, j in pairs:
        if skip is not None and skip(i, j):
            continue
        xi = S[i, j] - r[i, j]
        q = xi / S[i, j]
        e += S[i, j] / alpha * q**alpha
        fij = q ** (alpha - 1) * dx[i, j] / r[i, j]
        f[i] += fij
        f[j] -= fij
    return e, f


def contact_velocities(pos, radius, L, nb, nw, rate, H, beta):
    """Dense solve of (beta I + Lap) v = F + beta v_aff + w (contact closure), bulk rows."""
    n, d = pos.shape
    roles = np.r_[np.zeros(nb), -np.ones(nw), np.ones(nw)]
    _, f = energy_forces(pos, radius, L, skip=lambda i, j: roles[i] != 0 and roles[i] == roles[j])
    pairs, *_ = contacts(pos, radius, L)
    vwall = np.zeros((n, d))
    vwall[nb:nb + nw, 0] = -rate * H / 2
    vwall[nb + nw:, 0] = rate * H / 2
    A = beta * np.eye(nb)
    rhs = f[:nb].copy()
    rhs[:, 0] += beta * rate * (pos[:nb, 1] - H / 2)
    for i, j in pairs:
        if roles[i] != 0 and roles[i] == roles[j]:
            continue
        for p, q in ((i, j), (j, i)):
            if p < nb:
                A[p, p] += 1
                if q < nb:
                    A[p, q] -= 1
                else:
                    rhs[p] += vwall[q]
    return np.linalg.solve(A, rhs)
