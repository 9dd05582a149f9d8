import numpy as np
import pytest


def random_packing(n, dim, L, H, w=0.75, seed=0, seam=True):
    """Random overlapping bubbles in an L x H (x L) box, some straddling the periodic seam."""
    rng = np.random.default_rng(seed)
    radius = rng.triangular(1 - w, 1, 1 + w, size=n)
    pos = rng.uniform(0, 1, size=(n, dim)) * np.array([L, H, L][:dim])
    if seam:
        k = max(2, n // 8)
        pos[:k, 0] = rng.uniform(-0.5, 0.5, size=k) % L  # across x = 0 = L
        if dim == 3:
            pos[k:2 * k, 2] = rng.uniform(-0.5, 0.5, size=k) % L
    return pos, radius


@pytest.fixture
def packing():
    return random_packing
