"""Bad input gets a ValueError/TypeError that names the argument."""

import numpy as np
import pytest

import psom

AX = [np.linspace(0, 1, 3), np.linspace(0, 1, 4)]
W = np.zeros((3, 4, 5))


@pytest.mark.parametrize("axes, weights, match", [
    ([np.linspace(0, 1, 3)], W, "weights must have shape"),
    ([np.linspace(0, 1, 4), np.linspace(0, 1, 3)], W, "weights must have shape"),
    ([np.array([0, 0.5, 0.5]), np.linspace(0, 1, 4)], W, r"axes\[0\] has repeated"),
    ([np.array([0, 1, 0.5]), np.linspace(0, 1, 4)], W, r"axes\[0\] must be strictly increasing"),
    ([np.array([0, 1, np.nan]), np.linspace(0, 1, 4)], W, r"axes\[0\] holds non-finite"),
    ([np.linspace(0, 1, 3), np.array([[0, 1]])], W, r"axes\[1\] must be 1-D"),
    (AX, np.where(np.arange(5) == 2, np.inf, W), "weights holds non-finite"),
    ([], W, "axes must hold at least one axis"),
])
def test_constructor_rejects(axes, weights, match):
    with pytest.raises(ValueError, match=match):
        psom.PSOM(axes, weights)


def test_single_1d_array_as_axes_is_a_type_error():
    with pytest.raises(TypeError, match="axes"):
        psom.PSOM(np.linspace(0, 1, 3), np.zeros((3, 1)))


@pytest.fixture
def net():
    return psom.PSOM(AX, np.random.default_rng(0).normal(size=(3, 4, 5)))


@pytest.mark.parametrize("x, p, match", [
    (np.zeros(4), np.ones(5), r"x must have shape \(5,\)"),
    (np.zeros(5), np.ones(4), "p must have length d=5"),
    (np.zeros(5), [1, -1, 0, 0, 0], "p must hold finite weights"),
    (np.zeros(5), np.zeros(5), "at least one positive"),
    ([0, np.nan, 0, 0, 0], np.ones(5), "component 1, whose weight p is > 0"),
    (np.zeros((3, 5)), np.ones((2, 5)), r"p must have shape \(5,\) or \(3, 5\)"),
])
def test_complete_rejects(net, x, p, match):
    with pytest.raises(ValueError, match=match):
        net.complete(x, p)


def test_complete_rejects_bad_s0_and_options(net):
    with pytest.raises(ValueError, match="s0"):
        net.complete(np.zeros(5), np.ones(5), s0=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="max_restarts"):
        net.complete(np.zeros(5), np.ones(5), max_restarts=-1)
    with pytest.raises(ValueError, match="margin"):
        net.complete(np.zeros(5), np.ones(5), margin=-0.1)
    with pytest.raises(ValueError, match="Schedule table"):
        net.complete(np.zeros(5), psom.Schedule(np.ones((3, 4))))


def test_nan_allowed_where_p_is_zero(net):
    res = net.complete([np.nan, 0.1, np.nan, np.nan, np.nan], [0, 1, 0, 0, 0])
    assert np.all(np.isfinite(res.x))


def test_manifold_rejects_wrong_shape(net):
    with pytest.raises(ValueError, match=r"s must have shape \(2,\)"):
        net.manifold(np.zeros(3))


def test_node_helpers_reject():
    with pytest.raises(ValueError, match="n must be >= 2"):
        psom.chebyshev_nodes(1)
    with pytest.raises(ValueError, match="lo < hi"):
        psom.equidistant_nodes(3, 1.0, 0.0)
    with pytest.raises(TypeError, match="n must be an integer"):
        psom.chebyshev_nodes(2.5)


def test_empty_batches_nan_starts_and_complex_weights_are_refused():
    axes = [np.linspace(0.0, 1.0, 3)] * 2
    W = np.random.default_rng(0).normal(size=(3, 3, 4))
    net = psom.PSOM(axes, W)
    with pytest.raises(ValueError, match="x is an empty batch"):
        net.complete(np.zeros((0, 4)), np.ones(4))
    with pytest.raises(ValueError, match="s is an empty batch"):
        net.manifold(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="s holds NaN"):
        net.manifold([np.nan, 0.1])
    with pytest.raises(ValueError, match="s0 holds NaN"):
        net.complete(np.zeros(4), np.ones(4), s0=[np.nan, 0.1])
    with pytest.raises(TypeError, match="weights must be real"):
        psom.PSOM(axes, W + 1j)
    # NaN stays allowed where it belongs: the output components of a query
    res = net.complete(np.array([0.1, 0.2, np.nan, np.nan]), np.array([1.0, 1.0, 0.0, 0.0]))
    assert np.all(np.isfinite(res.x))


def test_network_does_not_share_the_callers_axis_arrays():
    a, b = np.linspace(0, 1, 4), np.linspace(0, 1, 3)
    W = np.random.default_rng(0).normal(size=(4, 3, 2))
    net = psom.PSOM([a, b], W)
    s = np.array([0.4, 0.7])
    before = net.manifold(s)
    a *= 2.0  # the caller reuses its buffer
    W[:] = 0.0
    np.testing.assert_array_equal(net.axes[0], np.linspace(0, 1, 4))
    np.testing.assert_array_equal(net.manifold(s), before)


@pytest.mark.parametrize("margin", ["0.1", True])
def test_margin_must_be_a_number(net, margin):
    with pytest.raises(TypeError, match="margin must be a number"):
        psom.PSOM(net.axes, net.weights, margin=margin)
    with pytest.raises(TypeError, match="margin must be a number"):
        net.complete(np.zeros(5), np.ones(5), margin=margin)


def test_margin_per_axis_must_have_one_per_axis(net):
    with pytest.raises(ValueError, match=r"margin must be one number or one per axis, shape \(2,\)"):
        psom.PSOM(net.axes, net.weights, margin=[0.1])
    with pytest.raises(ValueError, match="one per axis"):
        net.complete(np.zeros(5), np.ones(5), margin=[0.1, 0.1, 0.1])


@pytest.mark.parametrize("cls, engine", [(psom.PSOM, "Numba"), (psom.PSOM, None), (psom.LocalPSOM, "numba"),
                                         (psom.LocalPSOM, "fast")])
def test_unknown_engine_is_a_value_error(cls, engine):
    """A misspelt engine ran the numpy search silently; "numba" on a LocalPSOM searched the whole grid."""
    w = np.random.default_rng(0).normal(size=(3, 4, 5))
    net = cls(AX, w) if cls is psom.PSOM else cls(AX, w, window=2)
    before = net.engine
    with pytest.raises(ValueError, match="engine must be one of"):
        net.engine = engine
    assert net.engine == before


def test_engines_can_be_chosen_per_network():
    a, b = psom.PSOM(AX, W), psom.PSOM(AX, W)
    a.engine = "numpy"
    assert (a.engine, b.engine, psom.PSOM.engines) == ("numpy", "numba", ("numba", "numpy"))
    assert psom.LocalPSOM(AX, W, window=2).engine == "numpy"
