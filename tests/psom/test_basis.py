"""The Lagrange basis against its defining properties and scipy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BarycentricInterpolator

import psom
from psom._basis import barycentric_weights, lagrange_basis, tensor_basis


def test_chebyshev_nodes_are_the_scaled_zeros():
    x = psom.chebyshev_nodes(5, 2.0, 4.0)
    z = np.sort(np.cos((2 * np.arange(1, 6) - 1) * np.pi / 10))
    np.testing.assert_allclose(x, 3.0 + z, atol=1e-15)
    assert np.all(np.diff(x) > 0) and x[0] > 2.0 and x[-1] < 4.0


def test_barycentric_weights_hand_computed():
    # nodes 0, 1, 3: w_j = 1 / prod_{k != j}(x_j - x_k)
    np.testing.assert_allclose(barycentric_weights([0.0, 1.0, 3.0]), [1 / 3, -1 / 2, 1 / 6])


@pytest.mark.parametrize("nodes", [np.linspace(0, 1, 4), psom.chebyshev_nodes(6, -2, 5), np.array([0.0, 0.1, 0.5, 2.0])])
def test_orthonormality_and_partition_of_unity(nodes):
    l, _ = lagrange_basis(nodes, nodes)
    np.testing.assert_allclose(l, np.eye(len(nodes)), atol=1e-13)
    s = np.random.default_rng(0).uniform(nodes[0] - 0.5, nodes[-1] + 0.5, 200)
    l, dl = lagrange_basis(nodes, s)
    np.testing.assert_allclose(l.sum(axis=1), 1.0, atol=1e-10)
    np.testing.assert_allclose(dl.sum(axis=1), 0.0, atol=1e-8)


def test_agrees_with_scipy_barycentric_interpolator():
    rng = np.random.default_rng(1)
    nodes = np.sort(rng.uniform(-1, 2, 7))
    values = rng.normal(size=7)
    s = rng.uniform(-1.2, 2.2, 300)
    l, dl = lagrange_basis(nodes, s)
    ref = BarycentricInterpolator(nodes, values)
    np.testing.assert_allclose(l @ values, ref(s), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(dl @ values, ref.derivative(s), rtol=1e-7, atol=1e-7)


def test_derivative_at_and_next_to_nodes_is_smooth():
    nodes = np.array([0.0, 0.5, 1.0])
    # l_0 = 2(s - 0.5)(s - 1): l_0'(s) = 4s - 3
    for s in [0.0, 1e-12, 0.5, 0.5 + 1e-13, 1.0]:
        _, dl = lagrange_basis(nodes, np.array([s]))
        assert dl[0, 0] == pytest.approx(4 * s - 3, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(n1=st.integers(2, 5), n2=st.integers(2, 5), seed=st.integers(0, 10_000))
def test_tensor_product_reproduces_polynomials_of_degree_below_n(n1, n2, seed):
    """A PSOM reproduces exactly every polynomial of degree < n_i per axis."""
    rng = np.random.default_rng(seed)
    axes = [np.sort(rng.uniform(-1, 1, n1)) + np.arange(n1), psom.chebyshev_nodes(n2, 0, 2)]
    c = rng.normal(size=(n1, n2))

    def poly(s):
        return np.stack([np.polynomial.polynomial.polyval2d(s[:, 0], s[:, 1], c)], axis=-1)

    net = psom.PSOM.from_function(axes, poly)
    s = rng.uniform([axes[0][0], 0], [axes[0][-1], 2], (50, 2))
    np.testing.assert_allclose(net.manifold(s), poly(s), rtol=1e-7, atol=1e-7)


def test_tensor_basis_is_the_product_of_1d_bases_per_axis():
    """Axis by axis agreement with scipy's 1-D interpolator on a 3-D grid."""
    rng = np.random.default_rng(2)
    axes = [np.linspace(0, 1, 3), psom.chebyshev_nodes(4, 0, 1), np.linspace(0, 2, 5)]
    W = rng.normal(size=(3, 4, 5, 2))
    net = psom.PSOM(axes, W)
    s = rng.uniform(0, 1, (20, 3)) * [1, 1, 2]
    for b in range(len(s)):
        # interpolate along axis 2, then 1, then 0 with scipy, one query at a time
        v = BarycentricInterpolator(axes[2], np.moveaxis(W, 2, 0))(s[b, 2])
        v = BarycentricInterpolator(axes[1], np.moveaxis(v, 1, 0))(s[b, 1])
        v = BarycentricInterpolator(axes[0], v)(s[b, 0])
        np.testing.assert_allclose(net.manifold(s[b]), v, rtol=1e-9, atol=1e-12)
    H, dH = tensor_basis([lagrange_basis(a, s[:, i]) for i, a in enumerate(axes)])
    np.testing.assert_allclose(H.sum(axis=1), 1.0, atol=1e-12)
    assert dH.shape == (20, 3, 60)


def test_public_basis_functions_check_their_input():
    # lagrange_basis(..., derivative=False) returns l alone: tensor_basis gave an IndexError on it,
    # mismatched batches a numpy broadcast error, and lagrange_basis a NaN basis for a NaN position
    a = np.linspace(0, 1, 3)
    s = np.array([0.2, 0.7])
    H = tensor_basis([(lagrange_basis(a, s, derivative=False), None)] * 2, derivative=False)
    np.testing.assert_allclose(H.sum(axis=1), 1.0)
    with pytest.raises(ValueError, match=r"per_axis\[0\] must be a pair"):
        tensor_basis([lagrange_basis(a, s, derivative=False)], derivative=False)
    with pytest.raises(ValueError, match=r"per_axis\[1\]\[0\] must have shape \(2, n_1\)"):
        tensor_basis([lagrange_basis(a, s), lagrange_basis(a, s[:1])])
    with pytest.raises(ValueError, match=r"per_axis\[0\]\[1\] is None"):
        tensor_basis([(np.ones((2, 3)), None)])
    with pytest.raises(ValueError, match="per_axis must hold"):
        tensor_basis([])
    with pytest.raises(ValueError, match="s holds NaN"):
        lagrange_basis(a, [0.5, np.nan])
    with pytest.raises(ValueError, match="nodes holds NaN"):
        lagrange_basis([0.0, np.nan, 1.0], 0.5)
