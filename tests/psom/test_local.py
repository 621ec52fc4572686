"""LocalPSOM: recall on a sub-grid around the best match."""

import numpy as np
import pytest

import psom


def test_local_equals_full_when_the_window_is_the_whole_grid(curved):
    axes = [psom.chebyshev_nodes(3, 0, 1)] * 3
    full = psom.PSOM.from_function(axes, curved)
    local = psom.LocalPSOM.from_function(axes, curved, window=3)
    s = np.random.default_rng(0).uniform(0, 1, (40, 3))
    np.testing.assert_allclose(local.manifold(s), full.manifold(s), atol=1e-13)
    np.testing.assert_allclose(local.jacobian(s), full.jacobian(s), atol=1e-11)
    x = full.manifold(s)
    p = [0, 0, 0, 1, 1, 1, 0]
    np.testing.assert_allclose(local.complete(x, p).s, full.complete(x, p).s, atol=1e-8)


def test_window_is_the_subgrid_polynomial():
    """Inside one window the local manifold is the PSOM built on that window alone."""
    axes = [np.linspace(0, 9, 10)] * 2
    rng = np.random.default_rng(1)
    W = rng.normal(size=(10, 10, 2))
    local = psom.LocalPSOM(axes, W, window=3)
    s = np.array([[4.2, 6.9]])  # nearest nodes 4 and 7: windows 3..5 and 6..8
    sub = psom.PSOM([axes[0][3:6], axes[1][6:9]], W[3:6, 6:9])
    np.testing.assert_allclose(local.manifold(s), sub.manifold(s), atol=1e-12)
    even = psom.LocalPSOM(axes, W, window=2)  # bilinear in the cell holding s
    sub = psom.PSOM([axes[0][4:6], axes[1][6:8]], W[4:6, 6:8])
    np.testing.assert_allclose(even.manifold(s), sub.manifold(s), atol=1e-12)


@pytest.mark.parametrize("k", [2, 3, 4])
def test_local_inverse_on_a_large_grid(k, curved):
    axes = [np.linspace(0, 1, 10)] * 3
    local = psom.LocalPSOM.from_function(axes, curved, window=k)
    s_true = np.random.default_rng(2).uniform(0.02, 0.98, (300, 3))
    x = curved(s_true)
    res = local.complete(np.c_[np.full((300, 3), np.nan), x[:, 3:]], [0, 0, 0, 1, 1, 1, 1])
    tol = {2: 0.02, 3: 2e-3, 4: 2e-4}[k]
    assert np.abs(res.s - s_true).max() < tol
    assert res.converged.mean() > 0.95


def test_window_larger_than_grid_is_rejected():
    with pytest.raises(ValueError, match="window"):
        psom.LocalPSOM([np.linspace(0, 1, 3)] * 2, np.zeros((3, 3, 1)), window=4)


@pytest.mark.parametrize("k", [2, 3])
def test_cost_is_that_of_the_returned_x_when_the_window_moved_last(k):
    """cost = sum_k p_k (x_k - w_k(s*))^2 with w the local manifold at s*, also where the search ended on a window move."""
    axes = [np.linspace(0, 1, 8)] * 2

    def g(s):
        return np.c_[s, np.sin(3 * s[:, 0]) * np.cos(2 * s[:, 1]), s[:, 0] * np.exp(s[:, 1])]

    local = psom.LocalPSOM.from_function(axes, g, window=k)
    x = g(np.random.default_rng(0).uniform(0, 1, (600, 2)))
    p = np.array([0, 0, 1, 1.0])
    res = local.complete(np.where(p > 0, x, np.nan), p)
    np.testing.assert_allclose(res.x, local.manifold(res.s), atol=1e-14)
    np.testing.assert_allclose(res.cost, ((res.x - x)[:, 2:] ** 2).sum(axis=1), rtol=1e-9, atol=1e-20)
