"""Fractal dimensions of sets with known dimension; cluster sizes; unwrapping."""
import numpy as np
import pytest

from analysis.fractal import box_counting_dimension, cluster_size_distribution, mass_radius_dimension, unwrap_cluster


def sierpinski(level):
    pts = np.array([[0.0, 0.0]])
    corners = np.array([[0, 0], [1, 0], [0.5, np.sqrt(3) / 2]])
    for k in range(level):
        pts = np.concatenate([pts / 2 + c for c in corners])
    return pts * 2**level


def test_known_dimensions():
    line = np.column_stack([np.arange(2000) * 0.1, np.zeros(2000)])
    D, _, _, _ = box_counting_dimension(line, 0.5, 20)
    assert D == pytest.approx(1.0, abs=0.05)
    g = np.stack(np.meshgrid(np.arange(128.0), np.arange(128.0)), -1).reshape(-1, 2)
    D, _, _, _ = mass_radius_dimension(g, 5, 50)  # below r ~ 5 the lattice discreteness shows
    assert D == pytest.approx(2.0, abs=0.03)
    D, _, _, _ = box_counting_dimension(g, 2, 32, n_eps=5)  # powers of 2 tile 128 exactly
    assert D == pytest.approx(2.0, abs=1e-9)
    s = sierpinski(8)
    D, _, _, _ = box_counting_dimension(s, 4, 128, n_eps=6)  # point spacing 2, side 512
    assert D == pytest.approx(np.log(3) / np.log(2), abs=0.03)


def test_cluster_size_distribution():
    s, n = cluster_size_distribution([1, 1, 2, 5, 5, 5], normalise_by=3)
    np.testing.assert_array_equal(s, [1, 2, 5])
    np.testing.assert_allclose(n, [2 / 3, 1 / 3, 1.0])


def test_unwrap_across_periodic_boundary():
    L = 10.0
    pos = np.array([[9.5, 0.0], [0.3, 0.0], [1.1, 0.5]])
    idx, xy = unwrap_cluster(pos, [0, 1], [1, 2], L)
    np.testing.assert_array_equal(idx, [0, 1, 2])
    np.testing.assert_allclose(xy, [[9.5, 0.0], [10.3, 0.0], [11.1, 0.5]])
