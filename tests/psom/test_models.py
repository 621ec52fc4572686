"""The public API on kinematic models in units the project's own tests never use."""

import tracemalloc

import numpy as np
import pytest

import psom

L1, L2 = 0.5, 0.4


def planar_fk(th):
    """A 2-link planar arm, links L1, L2 (m): joint angles (N, 2) rad -> tip (N, 2) m."""
    return np.c_[L1 * np.cos(th[:, 0]) + L2 * np.cos(th[:, 0] + th[:, 1]),
                 L1 * np.sin(th[:, 0]) + L2 * np.sin(th[:, 0] + th[:, 1])]


@pytest.mark.parametrize("engine", ["numba", "numpy"])
@pytest.mark.parametrize("counts_per_rad, metres", [(1e5, 1e-6), (1e7, 1e-3), (1.0, 1.0)])
def test_inverse_is_unit_invariant(engine, counts_per_rad, metres):
    # joints in encoder counts, the tip in micrometres-as-metres: dw/ds ~ 1e-11.
    # An absolute damping floor of 1e-12 used to swamp that curvature: the
    # first step hardly moved, passed ftol, and 996 of 1000 answers came back
    # 0.77 rad off with converged=True.
    k = counts_per_rad
    axes = [psom.chebyshev_nodes(6, -1.0 * k, 1.5 * k), psom.chebyshev_nodes(6, 0.3 * k, 2.5 * k)]
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s, planar_fk(s / k) * metres])
    net.engine = engine
    rng = np.random.default_rng(0)
    th = np.c_[rng.uniform(-0.9, 1.4, 50), rng.uniform(0.4, 2.4, 50)]
    res = net.complete(np.c_[np.full((50, 2), np.nan), planar_fk(th) * metres], p=[0, 0, 1, 1])
    assert res.converged.all()
    # the 6x6 Chebyshev grid interpolates the arm to about 2 mrad
    assert np.abs(res.x[:, :2] / k - th).max() < 5e-3


@pytest.mark.parametrize("unit", [1e-9, 1e6])
def test_som_fit_is_unit_equivariant(unit):
    # a 4x6 map tries two pairings of grid and principal axes and keeps the
    # one of smaller quantisation error; an absolute 1e-12 tie margin kept the
    # first (worse) one for data in units of 1e-9
    rng = np.random.default_rng(0)
    th = rng.uniform(0, 1, (400, 2)) * 1.5 + [-0.5, 0.5]
    X = np.c_[th, planar_fk(th)] + rng.normal(0, 0.005, (400, 4))
    ref = psom.SOM((4, 6)).fit(X)
    som = psom.SOM((4, 6)).fit(X * unit)
    np.testing.assert_allclose(som.weights_ / unit, ref.weights_, rtol=0, atol=1e-9)
    assert som.quantization_error_ / unit == pytest.approx(ref.quantization_error_, rel=1e-9)


def test_som_fit_is_offset_invariant():
    # tip positions 1e8 from the origin (micrometres in a site frame): the
    # expanded |w|^2 - 2 x.w of the best-match search lost the distances and
    # the quantisation error grew from 0.23 to 0.90
    rng = np.random.default_rng(1)
    th = np.c_[rng.uniform(-0.9, 1.4, 500), rng.uniform(0.4, 2.4, 500)]
    X = np.c_[th, planar_fk(th)]
    ref = psom.SOM((4, 4)).fit(X)
    som = psom.SOM((4, 4)).fit(X + [0, 0, 1e8, 1e8])
    assert som.quantization_error_ == pytest.approx(ref.quantization_error_, rel=1e-6)
    np.testing.assert_array_equal(som.predict(X + [0, 0, 1e8, 1e8]), ref.predict(X))


def test_numpy_search_starts_from_the_nearest_node_far_from_the_origin():
    # tip positions 1e6 from the origin: the numpy engine's node ranking
    # (|w|^2 - 2 x.w) lost the distances, started from arbitrary nodes and
    # spent 11.6 iterations per query instead of 3.9; it now matches the
    # compiled engine, which ranks by direct differences, start for start
    axes = [psom.chebyshev_nodes(10, -1.0, 1.5), psom.chebyshev_nodes(10, 0.3, 2.5)]
    rng = np.random.default_rng(1)
    th = np.c_[rng.uniform(-0.9, 1.4, 200), rng.uniform(0.4, 2.4, 200)]
    x = np.c_[np.full((200, 2), np.nan), planar_fk(th) + 1e6]
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s, planar_fk(s) + 1e6])
    compiled = net.complete(x, p=[0, 0, 1, 1], max_iter=0, max_restarts=0)
    net.engine = "numpy"
    res = net.complete(x, p=[0, 0, 1, 1], max_iter=0, max_restarts=0)
    np.testing.assert_array_equal(res.s, compiled.s)


def _peak_bytes(fn):
    """The peak of numpy's traced allocations while ``fn()`` runs."""
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("kind", ["PSOM", "LocalPSOM"])
@pytest.mark.parametrize("what", ["manifold", "jacobian", "complete"])
def test_memory_on_a_big_grid_does_not_grow_with_the_batch(kind, what):
    # a 4^6 grid in 12-D: manifold held the (12 288, B) product of the weights
    # with the last axis' basis, 1.2 GB for 10 000 points (jacobian 2.7 GB,
    # the numpy search 2048 queries' worth per block); in query blocks the
    # temporaries stay bounded, and the values are the point-by-point ones
    axes = [psom.chebyshev_nodes(4, 0.0, 1.0)] * 6
    W = psom.grid_points(axes)
    W = np.concatenate([W, np.sin(W) + 0.3 * np.roll(W, 1, axis=-1) ** 2], axis=-1)
    net = psom.PSOM(axes, W) if kind == "PSOM" else psom.LocalPSOM(axes, W, window=3)
    net.engine = "numpy"
    s = np.random.default_rng(0).uniform(0.1, 0.9, (1600, 6))
    if what == "complete":
        x = np.c_[s, np.full((1600, 6), np.nan)]
        call = lambda b: net.complete(x[:b], p=[1] * 6 + [0] * 6, max_restarts=0)  # noqa: E731
    else:
        call = lambda b: getattr(net, what)(s[:b])  # noqa: E731
    small, big = _peak_bytes(lambda: call(400)), _peak_bytes(lambda: call(1600))
    assert big < 1.5 * small + 4 * 1600 * 12 * 6 * 8  # the answers themselves may grow
    out = call(1600)
    idx = np.arange(0, 1600, 97)
    ref = net.basis(s[idx]) @ W.reshape(-1, 12)  # the tensor-product basis: another code path
    if what == "jacobian":
        h = 1e-6
        ref = np.stack([(net.basis(s[idx] + h * e) - net.basis(s[idx] - h * e)) @ W.reshape(-1, 12) / (2 * h)
                        for e in np.eye(6)], axis=-1)
        np.testing.assert_allclose(out[idx], ref, rtol=0, atol=1e-6)
    else:
        np.testing.assert_allclose(out.x[idx] if what == "complete" else out[idx], ref, rtol=0, atol=1e-9)


def scara_fk(q):
    """A SCARA arm (links 0.4, 0.25 m): joints (N, 4) (rad, rad, m, rad) -> tip x, y, z (m) and yaw (rad)."""
    a, b = q[:, 0], q[:, 0] + q[:, 1]
    return np.c_[0.4 * np.cos(a) + 0.25 * np.cos(b), 0.4 * np.sin(a) + 0.25 * np.sin(b), 0.3 - q[:, 2], b + q[:, 3]]


@pytest.mark.parametrize("shape", [(5, 5, 2, 3), (6, 6, 3, 3)])  # 150 nodes: sorted distances; 324: the k-d tree
@pytest.mark.parametrize("per_query_p", [False, True])
def test_engines_agree_where_nodes_tie_on_the_inputs(shape, per_query_p):
    # a SCARA's target position (x, y) does not depend on its lift and wrist:
    # the 6 or 9 nodes of one (th1, th2) tie exactly under those inputs.  The
    # compiled engine starts from the lowest node index among them; the numpy
    # engine took whichever the k-d tree or argsort put first, so for 84-89 %
    # of these queries the two engines returned different joints
    axes = [psom.chebyshev_nodes(shape[0], -1, 1), psom.chebyshev_nodes(shape[1], 0.3, 2.2),
            psom.equidistant_nodes(shape[2], 0, 0.15), psom.equidistant_nodes(shape[3], -1, 1)]
    net = psom.PSOM.from_function(axes, lambda q: np.c_[q, scara_fk(q)])
    rng = np.random.default_rng(0)
    q = rng.uniform([a[0] for a in axes], [a[-1] for a in axes], (300, 4))
    r = net.manifold(q)
    x = np.c_[np.full((300, 4), np.nan), r[:, 4:6], np.full((300, 2), np.nan)]
    p = np.array([0, 0, 0, 0, 1, 1, 0, 0.0])
    if per_query_p:
        p = p * rng.uniform(0.5, 2.0, (300, 1))
    # the start (no iteration): the lowest-index node among the nearest, border nodes moved a third inwards
    nodes = psom.grid_points(axes).reshape(-1, 4)
    dist = (((net.weights.reshape(-1, 8) - np.nan_to_num(x)[:, None, :]) ** 2) * np.broadcast_to(p, x.shape)[:, None, :]).sum(-1)
    first = nodes[np.argsort(dist, axis=1, kind="stable")[:, 0]]
    for i, a in enumerate(axes):
        first[:, i] = np.where(first[:, i] == a[0], a[0] + (a[1] - a[0]) / 3, first[:, i])
        first[:, i] = np.where(first[:, i] == a[-1], a[-1] - (a[-1] - a[-2]) / 3, first[:, i])
    for engine in ("numba", "numpy"):
        net.engine = engine
        np.testing.assert_allclose(net.complete(x, p, max_iter=0, max_restarts=0).s, first, rtol=0, atol=1e-12)
    net.engine = "numba"
    compiled = net.complete(x, p)
    net.engine = "numpy"
    res = net.complete(x, p)
    np.testing.assert_allclose(res.s, compiled.s, rtol=0, atol=1e-9)
    assert np.abs(res.x[:, 4:6] - r[:, 4:6]).max() < 1e-9


def test_som_order_on_a_big_grid_holds_only_the_cost_matrix():
    # order() formed the (N, N, d) differences of nodes and samples: 1.6 GB
    # for a 4^6 grid in 12-D; here a 4^5 grid in 10-D (84 MB before)
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    g = psom.grid_points([psom.chebyshev_nodes(4, 0.0, 1.0)] * 5).reshape(-1, 5)
    X = np.c_[g, np.sin(g)][np.random.default_rng(0).permutation(len(g))]
    som = psom.SOM((4,) * 5, n_epochs=10).fit(X)
    out = []
    peak = _peak_bytes(lambda: out.append(som.order(X)))
    assert peak < 3 * len(g) ** 2 * 8
    W = som.weights_.reshape(-1, 10)
    rows, cols = linear_sum_assignment(cdist(W, X, "sqeuclidean"))
    np.testing.assert_array_equal(out[0].reshape(-1, 10)[rows], X[cols])
