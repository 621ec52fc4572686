"""The Kohonen SOM orders shuffled samples onto their grid."""

import numpy as np
import pytest

import psom


def _is_grid_isomorphism(index, shape):
    """index[a] = grid position assigned to true node a; neighbours stay neighbours."""
    true = np.stack(np.unravel_index(np.arange(index.shape[0]), shape), axis=-1)
    for a in range(len(true)):
        for b in range(len(true)):
            if np.abs(true[a] - true[b]).sum() == 1 and np.abs(index[a] - index[b]).sum() != 1:
                return False
    return True


@pytest.mark.parametrize("shape", [(5, 5), (3, 4, 3), (4, 3, 5)])
def test_som_recovers_the_topology_of_a_shuffled_grid(shape):
    axes = [np.arange(n, dtype=float) for n in shape]  # unit node spacing
    pts = psom.grid_points(axes).reshape(-1, len(shape))
    # embed the grid in a higher space through a smooth, bending map
    X = np.c_[pts, np.sin(0.5 * pts[:, 0]) * 0.5, pts.sum(1) ** 2 * 0.02]
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(X))
    som = psom.SOM(shape, n_epochs=80, random_state=0).fit(X[perm])
    assigned = som.predict(X)  # grid index of each true node
    assert len({tuple(a) for a in assigned}) == len(X)  # one sample per node
    assert _is_grid_isomorphism(assigned, shape)
    ordered = som.order(X[perm])
    net = som.to_psom(X[perm], axes=axes)
    # the PSOM built on the ordered samples passes through every sample
    for a, x in zip(np.ndindex(*shape), ordered.reshape(-1, X.shape[1])):
        np.testing.assert_allclose(net.weights[a], x)


@pytest.mark.parametrize("span", [(1.0, 1.0), (1.0, 0.6), (0.6, 1.0)])
def test_som_pca_start_fits_a_rectangular_grid_whatever_its_spread(span):
    # 4 x 6 nodes: with the spans equal the data spread most along the 4-node axis,
    # across the pairing "longest grid axis along the first principal axis"
    axes = [np.linspace(0, span[0], 4), np.linspace(0, span[1], 6)]
    pts = psom.grid_points(axes).reshape(-1, 2)
    perm = np.random.default_rng(0).permutation(len(pts))
    som = psom.SOM((4, 6)).fit(pts[perm])
    assigned = som.predict(pts)
    assert len({tuple(a) for a in assigned}) == len(pts)
    assert _is_grid_isomorphism(assigned, (4, 6))
    assert som.quantization_error_ < 1e-2


def test_som_orders_shuffled_cubes_whose_principal_axes_are_arbitrary():
    # equal spreads along the three axes leave the PCA frame arbitrary; with the pairings alone
    # (and 60 epochs) 7 of 20 shuffles of this 4x4x4 cube came out twisted
    pts = psom.grid_points([np.linspace(0, 1, 4)] * 3).reshape(-1, 3)
    for seed in range(8):
        perm = np.random.default_rng(seed).permutation(len(pts))
        ordered = psom.SOM((4, 4, 4)).fit(pts[perm]).order(pts[perm])
        for axis in range(3):  # every grid edge of the ordered samples joins two true neighbours
            np.testing.assert_allclose(np.linalg.norm(np.diff(ordered, axis=axis), axis=-1), 1 / 3,
                                       err_msg=f"seed {seed}, axis {axis}")


def test_som_orders_noisy_samples_of_a_box():
    # the broad first neighbourhood alone pulled the fitting PCA start to a point and unfolded it folded
    # (2 of 30 shuffles in order); the narrow-width start keeps it
    pts = psom.grid_points([np.linspace(0, 1, 4), np.linspace(0, 2, 4), np.linspace(0, 3, 4)]).reshape(-1, 3)
    for seed in range(5):
        X = pts + np.random.default_rng(100 + seed).normal(scale=0.01, size=pts.shape)
        perm = np.random.default_rng(seed).permutation(len(X))
        ordered = psom.SOM((4, 4, 4)).fit(X[perm]).order(X[perm])
        # each ordered sample's true node: grid neighbours must be true neighbours
        node = np.argmin(((ordered.reshape(-1, 1, 3) - pts[None]) ** 2).sum(-1), axis=1)
        idx = np.stack(np.unravel_index(node, (4, 4, 4)), axis=-1).reshape(4, 4, 4, 3)
        for axis in range(3):
            assert np.all(np.abs(np.diff(idx, axis=axis)).sum(-1) == 1), (seed, axis)


def test_som_then_psom_refines_with_the_online_rule():
    shape = (4, 4)
    pts = psom.grid_points([np.linspace(0, 1, 4)] * 2).reshape(-1, 2)
    f = lambda s: np.c_[s, np.sin(2 * s[:, 0]) * s[:, 1]]  # noqa: E731
    X = f(pts)
    som = psom.SOM(shape, n_epochs=60).fit(X[np.random.default_rng(1).permutation(16)])
    net = som.to_psom()  # node vectors: averaged, not yet exact
    test = f(np.random.default_rng(2).uniform(0.05, 0.95, (200, 2)))
    err = lambda: np.abs(net.complete(np.c_[test[:, :2], np.full(200, np.nan)], [1, 1, 0]).x[:, 2] - test[:, 2]).mean()  # noqa: E731
    before = err()
    net.learn(f(np.random.default_rng(3).uniform(0, 1, (200, 2))), epsilon=0.2)
    assert err() < before


def test_som_validation():
    for bad in (-1, 1.5, True, "4"):
        with pytest.raises(ValueError, match="n_rotations"):
            psom.SOM((3, 3), n_rotations=bad).fit(np.random.default_rng(0).normal(size=(9, 2)))
    with pytest.raises(ValueError, match="X"):
        psom.SOM((3, 3)).fit(np.zeros(5))
    with pytest.raises(ValueError, match="shape"):
        psom.SOM((0, 3)).fit(np.zeros((5, 2)))
    with pytest.raises(TypeError, match="shape"):
        psom.SOM((2.5, 5)).fit(np.zeros((5, 2)))
    with pytest.raises(RuntimeError, match="fit"):
        psom.SOM((3, 3)).predict(np.zeros((2, 2)))
    som = psom.SOM((2, 2)).fit(np.random.default_rng(0).normal(size=(20, 3)))
    with pytest.raises(ValueError, match="one sample per node"):
        som.order(np.zeros((5, 3)))
