"""PSOM evaluation and associative completion."""

import numpy as np
import pytest

import psom


AXES = [psom.chebyshev_nodes(4, 0, 1), psom.chebyshev_nodes(4, 0, 1), psom.chebyshev_nodes(5, 0, 1)]


@pytest.fixture(scope="module")
def net(curved):
    return psom.PSOM.from_function(AXES, curved)


def test_attributes_and_nodes(net, curved):
    assert (net.m, net.d, net.shape) == (3, 7, (4, 4, 5))
    pts = psom.grid_points(AXES).reshape(-1, 3)
    np.testing.assert_allclose(net.manifold(pts), curved(pts), atol=1e-12)
    np.testing.assert_allclose(net(pts[3]), curved(pts[3:4])[0], atol=1e-12)


def test_jacobian_against_finite_differences(net):
    s = np.random.default_rng(0).uniform(-0.05, 1.05, (30, 3))
    J = net.jacobian(s)
    assert J.shape == (30, 7, 3)
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        fd = (net.manifold(s + e) - net.manifold(s - e)) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], fd, atol=1e-7)
    assert net.jacobian(s[0]).shape == (7, 3)


def test_inverse_completion_recovers_known_s(net):
    rng = np.random.default_rng(1)
    lo, hi = [a[0] for a in AXES], [a[-1] for a in AXES]  # inside the node range
    s_true = rng.uniform(lo, hi, (500, 3))
    x = net.manifold(s_true)
    p = np.array([0, 0, 0, 1, 1, 1, 1.0])
    res = net.complete(np.where(p > 0, x, np.nan), p)
    np.testing.assert_allclose(res.s, s_true, atol=1e-7)
    np.testing.assert_allclose(res.x, x, atol=1e-7)
    assert res.converged.all() and not res.outside.any()
    assert res.cost.max() < 1e-14


def test_forward_completion_is_the_manifold(net):
    s_true = np.random.default_rng(2).uniform(0, 1, (50, 3))
    x = net.manifold(s_true)
    res = net.complete(np.c_[s_true, np.full((50, 4), np.nan)], [1, 1, 1, 0, 0, 0, 0])
    np.testing.assert_allclose(res.x, x, atol=1e-9)
    np.testing.assert_allclose(res.s, s_true, atol=1e-9)


def test_mixed_direction_and_single_query(net):
    s_true = np.array([0.3, 0.7, 0.2])
    x = net.manifold(s_true)
    q = x.copy()
    q[[1, 3, 6]] = np.nan  # inputs: s0, s2 and two derived features
    res = net.complete(q, [1, 0, 1, 0, 1, 1, 0])
    assert res.x.shape == (7,) and res.s.shape == (3,) and res.cost.shape == ()
    np.testing.assert_allclose(res.x, x, atol=1e-8)


def test_warm_start_is_tried_first_and_restarts_rescue_bad_starts():
    # 1-D manifold with two solutions of x1 = w1(s) = (s - 0.5)^2: s = 0.2 and 0.8
    axes = [psom.chebyshev_nodes(5, 0, 1)]
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s[:, 0], (s[:, 0] - 0.5) ** 2])
    q = np.array([np.nan, 0.09])
    for s0, expect in [(0.1, 0.2), (0.95, 0.8)]:
        res = net.complete(q, [0, 1], s0=[s0], max_restarts=0)
        assert res.s[0] == pytest.approx(expect, abs=1e-8)
    # a target below the parabola's minimum has no exact match: restarts are spent
    res = net.complete(np.array([np.nan, -0.1]), [0, 1], max_restarts=3)
    assert res.n_trials == 4 and res.s[0] == pytest.approx(0.5, abs=1e-4)


def test_query_outside_the_trained_region_is_held_to_the_box_and_flagged(net):
    lo, hi = net.box
    x = np.full(7, np.nan)
    x[:3] = [5.0, 0.5, 0.5]  # far beyond axis 0
    res = net.complete(x, [1, 1, 1, 0, 0, 0, 0])
    assert res.outside
    assert res.s[0] == pytest.approx(hi[0])
    res = net.complete(x, [1, 1, 1, 0, 0, 0, 0], margin=0.0)
    assert res.s[0] == pytest.approx(AXES[0][-1])


def test_schedule_reaches_the_primary_solution_set_steered_by_the_auxiliary_goal():
    # 2-D manifold, 1 primary input (x2 = s0 + s1): a line of solutions; the
    # auxiliary goal x0 = 0.8 picks one of them, then decays to zero.
    axes = [psom.chebyshev_nodes(4, 0, 1)] * 2
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s, s[:, 0] + s[:, 1]])
    x = np.array([0.8, np.nan, 1.0])
    sched = psom.Schedule.decay([0, 0, 1], [0.01, 0, 0], steps=8)
    res = net.complete(x, sched, s0=[0.2, 0.2])
    assert res.x[2] == pytest.approx(1.0, abs=1e-9)   # primary exactly met
    assert res.x[0] == pytest.approx(0.8, abs=0.05)   # steered along the line
    fixed = net.complete(x, [0.01, 0, 1], s0=[0.2, 0.2])
    assert abs(fixed.x[2] - 1.0) > abs(res.x[2] - 1.0)  # a fixed soft goal compromises


def test_learning_rule_moves_the_manifold_toward_samples():
    axes = [np.linspace(0, 1, 3)] * 2
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s, np.zeros(len(s))])
    target = lambda s: np.c_[s, 0.3 * s[:, 0] * s[:, 1]]  # noqa: E731
    rng = np.random.default_rng(3)
    S = rng.uniform(0, 1, (200, 2))
    before = np.abs(net.manifold(S)[:, 2] - target(S)[:, 2]).mean()
    net.learn(target(rng.uniform(0, 1, (300, 2))), epsilon=0.3, p=[1, 1, 0])
    after = np.abs(net.manifold(S)[:, 2] - target(S)[:, 2]).mean()
    assert after < 0.2 * before


def test_save_load_round_trip(tmp_path, net):
    path = tmp_path / "net.npz"
    net.save(path)
    back = psom.load(path)
    assert type(back) is psom.PSOM and back.shape == net.shape and back.margin == net.margin
    s = np.random.default_rng(4).uniform(0, 1, (10, 3))
    np.testing.assert_array_equal(back.manifold(s), net.manifold(s))
    with np.load(path) as z:  # a plain documented layout
        assert str(z["format"]) == "psom-npz-1" and z["weights"].shape == (4, 4, 5, 7)
    local = psom.LocalPSOM(AXES, net.weights, window=2)
    local.save(tmp_path / "local.npz")
    back = psom.load(tmp_path / "local.npz")
    assert isinstance(back, psom.LocalPSOM) and back.window == 2
    with pytest.raises(ValueError, match="path"):
        psom.load(tmp_path / "missing.npz")


@pytest.mark.parametrize("case", ["inverse", "schedule", "warm", "outside"])
def test_compiled_and_numpy_engines_agree(curved, case):
    """The numba kernel is the numpy reference algorithm, query for query."""
    a = psom.PSOM.from_function(AXES, curved)
    b = psom.PSOM.from_function(AXES, curved)
    b.engine = "numpy"
    rng = np.random.default_rng(7)
    s_true = rng.uniform(-0.2, 1.2, (300, 3))  # partly beyond the search box
    x = a.manifold(s_true)
    p = np.array([0, 0, 0, 1, 1, 1, 1.0])
    kwargs = {}
    if case == "schedule":
        p = psom.Schedule.decay([0, 0, 0, 1, 1, 0, 0], [0.01, 0, 0, 0, 0, 0, 0], steps=6)
    elif case == "warm":
        kwargs["s0"] = s_true + rng.normal(0, 0.1, s_true.shape)
    elif case == "outside":
        x = x + rng.normal(0, 0.3, x.shape)  # off the manifold: restarts are spent
    ra, rb = a.complete(x, p, **kwargs), b.complete(x, p, **kwargs)
    # where no exact match exists, several trials may tie at one cost in
    # different places (rounding picks one): compare s where the match is exact
    exact = rb.cost < 1e-12
    assert exact.mean() > 0.5 or case == "outside"
    np.testing.assert_allclose(ra.s[exact], rb.s[exact], atol=1e-9)
    np.testing.assert_allclose(ra.cost, rb.cost, rtol=1e-6, atol=1e-20)
    np.testing.assert_array_equal(ra.converged, rb.converged)
    np.testing.assert_array_equal(ra.outside, rb.outside)
    np.testing.assert_array_equal(ra.n_trials, rb.n_trials)


def _yaw_pitch_pitch(t):
    """An ordinary 3-DOF arm: base yaw, two pitch joints, links 0.4 and 0.3 m -> the tip (x, y, z)."""
    yaw, p1, p2 = t.T
    reach = 0.4 * np.cos(p1) + 0.3 * np.cos(p1 + p2)
    return np.c_[reach * np.cos(yaw), reach * np.sin(yaw), 0.4 * np.sin(p1) + 0.3 * np.sin(p1 + p2)]


def test_a_strict_restart_threshold_recovers_an_arms_exact_inverse_queries():
    """The README's arm: local minima under the default threshold, none under 1e-12, for few extra trials."""
    axes = [psom.chebyshev_nodes(5, lo, hi) for lo, hi in ((-2, 2), (-0.5, 1.5), (0.3, 2.5))]
    net = psom.PSOM.from_function(axes, lambda t: np.c_[t, _yaw_pitch_pitch(t)])
    t = np.random.default_rng(1).uniform([a[0] for a in axes], [a[-1] for a in axes], (4000, 3))
    x = net.manifold(t)
    q = np.where(np.arange(6) < 3, np.nan, x)
    p = [0, 0, 0, 1, 1, 1]
    lax = net.complete(q, p)
    assert (np.abs(lax.x - x).max(axis=1) > 1e-6).mean() > 0.003  # the default accepts some local minima
    strict = net.complete(q, p, restart_cost=1e-12)
    assert np.abs(strict.x[:, 3:] - x[:, 3:]).max() < 1e-8
    assert strict.n_trials.mean() < lax.n_trials.mean() + 0.1


def test_strict_restarts_recover_every_exact_query_of_a_nonlinear_map():
    """The documented remedy for local minima under the default restart threshold (README, psom section)."""
    r = np.random.default_rng(3)
    A, B = r.normal(size=(3, 5)), r.normal(size=(3, 5))
    axes = [psom.chebyshev_nodes(4, -1, 1)] * 3
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s, np.tanh(s @ A) + 0.3 * np.sin(2 * s @ B)])
    s_true = np.random.default_rng(0).uniform(-0.9, 0.9, (3000, 3))
    x = net.manifold(s_true)
    q = np.where(np.arange(8) < 3, np.nan, x)
    p = [0, 0, 0, 1, 1, 1, 0, 0]

    def worst(res):
        return np.abs(res.x[:, 3:6] - x[:, 3:6]).max(axis=1)

    lax = worst(net.complete(q, p))
    assert (lax > 1e-6).mean() > 0.005  # local minima that the default threshold accepts (so this test can fail)
    strict = net.complete(q, p, restart_cost=1e-12, max_restarts=30)
    assert worst(strict).max() < 1e-6 and np.all(strict.cost < 1e-12)
