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


@pytest.mark.parametrize("window, err", [(1, ValueError), (2.5, TypeError), (True, TypeError), ("3", TypeError)])
def test_window_must_be_an_integer_of_at_least_two(window, err):
    with pytest.raises(err, match="window"):
        psom.LocalPSOM([np.linspace(0, 1, 4)] * 2, np.zeros((4, 4, 1)), window=window)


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


@pytest.mark.parametrize("k", [2, 3, 4])
def test_window_regions_are_exactly_where_each_window_serves(k):
    """_window_region(start) bounds the positions whose window is start: inside maps to it, just outside does not."""
    axes = [np.array([0.0, 0.1, 0.35, 0.5, 0.9, 1.0, 1.6]), np.linspace(-1, 1, 5)]
    local = psom.LocalPSOM.from_function(axes, lambda s: np.c_[s, s[:, :1] * s[:, 1:]], window=k)
    S = np.random.default_rng(1).uniform([-0.5, -1.5], [2.0, 1.5], (5000, 2))
    start = local._window_start(S)
    lo, hi = local._window_region(start)
    assert np.all((S >= lo) & (S <= hi))
    for bound, step in ((lo, -1e-6), (hi, 1e-6)):
        finite = np.isfinite(bound)
        for i in range(2):
            edge = S[finite[:, i]].copy()
            edge[:, i] = bound[finite[:, i], i]
            assert np.all(local._window_start(edge) == start[finite[:, i]])  # the edge itself still belongs
            edge[:, i] += step
            assert np.all(local._window_start(edge)[:, i] != start[finite[:, i], i])  # a hair beyond does not


def test_a_search_ending_on_a_window_move_is_confined_to_its_window():
    """Where the window ping-pongs between two cells, s* is searched again inside the last window's region."""
    axes = [np.linspace(0, 1, 8)] * 2

    def g(s):
        return np.c_[s, np.sin(3 * s[:, 0]) * np.cos(2 * s[:, 1]), s[:, 0] * np.exp(s[:, 1])]

    local = psom.LocalPSOM.from_function(axes, g, window=2)
    x = g(np.random.default_rng(0).uniform(0, 1, (600, 2)))
    p = np.array([0, 0, 1, 1.0])
    res = local.complete(np.where(p > 0, x, np.nan), p, max_restarts=0)
    # every answer is the best of its own window over that window's region (a dense scan of it as reference)
    start = local._window_start(res.s)
    lo, hi = local._window_region(start)
    lo, hi = np.maximum(lo, local.box[0]), np.minimum(hi, local.box[1])
    worst = 0.0
    for q in np.argsort(res.cost)[-20:]:  # the largest residuals: where the gaps between windows are
        u = np.linspace(0, 1, 61)
        grid = lo[q] + (hi[q] - lo[q]) * np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
        H, Wl = local._local(grid, np.repeat(start[q:q + 1], len(grid), 0), derivative=False)
        w = np.matmul(H[:, None, :], Wl)[:, 0]
        scan = (p * (w - x[q]) ** 2).sum(1).min()
        worst = max(worst, res.cost[q] - scan)
    assert worst <= 1e-6


def test_a_ping_pong_between_windows_keeps_the_better_of_the_two_windows():
    """A redundant planar 3-link arm under a decaying soft goal on its base joint: the window
    swung between two cells, and the search confined to the last one ended on its region's
    border with the tip 2.8 % of the reach off (cost 8e-4 of the spread), though the other
    window's region holds an exact answer (the full PSOM finds one next to it)."""
    def planar3(S):
        a, L = np.cumsum(S, axis=1), np.array([0.5, 0.4, 0.3])
        return np.c_[S, (L * np.cos(a)).sum(1), (L * np.sin(a)).sum(1)]

    axes = [psom.chebyshev_nodes(4, -1, 1), psom.chebyshev_nodes(5, 0.2, 1.8), psom.chebyshev_nodes(6, 0.2, 1.8)]
    local = psom.LocalPSOM.from_function(axes, planar3, window=3)
    # base-joint goal, then the tip (x, y)
    q = np.array([[-0.8219112015666603, np.nan, np.nan, 0.574305730464416, 0.9644477747748411],
                  [0.5531762868997243, np.nan, np.nan, 0.5326509516812923, 0.3819034929183119]])
    res = local.complete(q, psom.Schedule.decay([0, 0, 0, 1, 1], [1, 0, 0, 0, 0], steps=10))
    np.testing.assert_allclose(res.x[:, 3:], q[:, 3:], atol=1e-9)
    np.testing.assert_allclose(res.x, local.manifold(res.s), atol=1e-12)  # cost and x are those of s*'s window
    assert np.all(res.cost < 1e-16)


@pytest.mark.parametrize("window, max_shifts", [(2, 0), (3, 0)])
def test_an_answer_held_on_a_window_border_is_not_called_converged(window, max_shifts):
    """With the window moves spent, the confined search stops on its region's border while the cost
    still falls across it: a small cost (under the default restart threshold) but no minimum.
    It said converged (an independent review: 98 of 2000 exact queries of a 2-link arm, up to 3.4 mm off)."""
    def arm(t):
        return np.c_[t, .35 * np.cos(t[:, 0]) + .25 * np.cos(t[:, 0] + t[:, 1]),
                     .35 * np.sin(t[:, 0]) + .25 * np.sin(t[:, 0] + t[:, 1])]

    axes = [psom.equidistant_nodes(7, -.5, 1.9), psom.equidistant_nodes(7, -2.4, -.3)]
    local = psom.LocalPSOM.from_function(axes, arm, window=window, max_shifts=max_shifts)
    x = local.manifold(np.random.default_rng(0).uniform([-.5, -2.4], [1.9, -.3], (2000, 2)))
    p = np.array([0, 0, 1, 1.0])
    res = local.complete(np.where(p > 0, x, np.nan), p)
    wrong = np.abs(res.x - x)[:, 2:].max(1) > 1e-5  # 10 um on a 0.6 m arm: beyond the search tolerance
    assert wrong.any()  # the case exists on this grid
    assert not res.converged[wrong & ~res.outside].any()  # those beyond the node range are minima there
    assert res.converged[~wrong].all()
