"""The finger's PSOMs, metrics, multi-way mapping and baselines (fast cases only)."""

import numpy as np
import pytest

from psom.robots import finger as F
from psom.robots import finger_eval as E
from psom.robots.finger_baselines import fit_mlp, fit_mlps, fit_rbf, merge_duplicates


def test_psom_passes_through_the_training_samples():
    for nodes in F.NODE_KINDS:
        net = F.build_psom(3, nodes)
        axes, W = F.training_set(3, nodes)
        S = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        assert np.allclose(net.manifold(S), W.reshape(-1, 9), atol=1e-9)
        # the inverse of a training fingertip is its training joint angles (off the singular pose)
        W = W.reshape(-1, 9)
        ok = F.lever_arm(W[:, F.TIP]) > 1.0
        res = E.psom_inverse(net, W[ok][:, F.TIP])
        assert np.allclose(res.x[:, F.THETA], W[ok][:, F.THETA], atol=1e-5)


def test_local_psom_passes_through_the_training_samples():
    net = F.build_psom(5, "equidistant", local=3)
    axes, W = F.training_set(5)
    S = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    assert np.allclose(net.manifold(S), W.reshape(-1, 9), atol=1e-9)


def test_inverse_errors_small_at_n5():
    row = E.evaluate_psom(5, "chebyshev", None, "grid", with_multiway=False)
    assert row["relative_error_percent"] <= 0.1
    assert row["nrms"] < 0.05
    row = E.evaluate_psom(5, "equidistant", 3, "random", points=200, with_multiway=False)
    assert row["mean_error_mm"] < 0.6 and row["max_error_mm"] < 2.0


def test_metrics():
    T = F.grid_test_set(10)
    m = E.metrics(T, T, seconds=1e-3)
    assert m["mean_error_mm"] == 0 and m["nrms"] == 0 and m["mean_angle_error_deg"] == 0
    assert m["us_per_query"] == pytest.approx(1.0)
    assert m["singular_points"] >= 10                      # the fully adducted edge at least
    # a wrong gyration angle at the singular pose costs nothing in Cartesian space
    sing = F.lever_arm(F.tip(T)) < E.SINGULAR_LEVER_MM
    P = T.copy()
    P[sing, 0] = -P[sing, 0] + 7.0
    m = E.metrics(P, T)
    assert m["nrms"] == 0 and m["mean_error_mm"] < 0.5 / len(T) * sing.sum() + 1e-9
    # NRMS: a constant offset of 1 deg on every joint
    ok = ~sing
    dev = T[ok] - T[ok].mean(0)
    m = E.metrics(T + 1.0, T)
    assert m["nrms"] == pytest.approx(np.sqrt(3 * ok.sum() / (dev ** 2).sum()))
    assert m["mean_angle_error_deg"] == pytest.approx(1.0)


def test_multiway_with_one_network():
    net = F.build_psom(5, "chebyshev")
    mw = E.multiway(net, F.random_test_set(100, seed=4))
    for key in ("forward_theta_to_r", "inverse_r_to_theta", "pistons_c_to_r"):
        assert mw[key]["mean_error_mm"] < 0.2, key
    assert mw["forward_theta_to_c"]["mean_error_mm"] < 0.01
    assert mw["inverse_r_to_c"]["mean_error_mm"] < 0.05


def test_merge_duplicates():
    X = np.array([[0.0, 0], [1, 1], [0, 0], [0, 0]])
    Y = np.array([[1.0], [5], [2], [3]])
    Xu, Ym, floor = merge_duplicates(X, Y)
    assert len(Xu) == 2 and sorted(Ym[:, 0]) == [2.0, 5.0]
    assert floor == pytest.approx(np.mean([1, 0, 0, 1]))


def test_baselines_tiny():
    axes, W = F.training_set(3)
    W = W.reshape(-1, 9)
    rbf = fit_rbf(W[:, F.TIP], W[:, F.THETA])
    assert rbf.info["merged_duplicates"] == 2               # three gyration angles at the singular pose
    assert rbf.info["training_loss"] == pytest.approx(rbf.info["training_loss_floor"], abs=1e-9)
    th = rbf.predict(F.tip(F.random_test_set(10)))
    assert th.shape == (10, 3) and np.all(np.isfinite(th))
    mlp = fit_mlp("mlp-3-50-3", W[:, F.TIP], W[:, F.THETA], seeds=(0, 1, 2), max_iter=15)
    info = mlp.info
    assert info["seed"] in (0, 1, 2) and len(info["seed_losses"]) == 3
    assert info["training_loss"] == pytest.approx(min(info["seed_losses"]))
    assert info["training_loss"] >= info["training_loss_floor"] - 1e-12
    assert mlp.predict(W[:, F.TIP]).shape == (27, 3)


def test_mlps_trained_in_worker_processes_are_the_same():
    """Worker processes change the wall time, not the models (fixed seeds, one torch thread each)."""
    W = F.training_set(3)[1].reshape(-1, 9)
    W4 = F.training_set(4, "chebyshev")[1].reshape(-1, 9)
    jobs = [("mlp-3-50-3", W[:, F.TIP], W[:, F.THETA]), ("mlp-3-30-30-3", W4[:, F.TIP], W4[:, F.THETA])]
    seen = []
    here = fit_mlps(jobs, seeds=(0, 1), max_iter=20, workers=1)
    there = fit_mlps(jobs, seeds=(0, 1), max_iter=20, workers=2, done=lambda m: seen.append(m.name))
    assert sorted(seen) == sorted(name for name, *_ in jobs)
    for a, b, (name, r, _) in zip(here, there, jobs):
        assert a.name == b.name == name and a.info["seed_losses"] == b.info["seed_losses"]
        assert np.array_equal(a.predict(r), b.predict(r))


def test_non_integer_node_counts_and_windows_are_refused():
    # 2.5 nodes per joint and a 2.7 window were truncated to 2 without a word
    with pytest.raises(TypeError, match="n must be an int"):
        F.node_axes(2.5)
    with pytest.raises(TypeError, match="n must be an int"):
        E.evaluate_psom(n=2.5, with_multiway=False)
    with pytest.raises(TypeError, match="local must be an int"):
        F.build_psom(3, local=2.7)
    assert len(F.node_axes(np.int64(3))[0]) == 3


def test_evaluate_psom_with_nodes_per_joint():
    # a (3, 4, 5) grid builds and evaluates; the row reports the counts (it crashed in int(n) after the work)
    row = E.evaluate_psom(n=(3, 4, 5), test="random", points=20, with_multiway=False)
    assert row["n"] == [3, 4, 5] and row["test_points"] == 20 and row["mean_error_mm"] < 5.0


def test_one_target_gives_one_inverse():
    # a (3,) target was broadcast into three identical queries: a (3, 9) result for one point
    net = F.build_psom(4, "chebyshev")
    theta = np.array([5.0, 30.0, 40.0])
    one = E.psom_inverse(net, F.tip(theta))
    assert one.x.shape == (9,)
    np.testing.assert_allclose(one.x, E.psom_inverse(net, F.tip(theta)[None]).x[0])
    assert np.linalg.norm(F.tip(one.x[F.THETA]) - F.tip(theta)) < 1.0
    with pytest.raises(ValueError, match=r"r must have shape \(3,\) or \(N, 3\)"):
        E.psom_inverse(net, np.zeros((2, 4)))
    mw = E.multiway(net, theta)
    assert mw["inverse_r_to_theta"]["mean_error_mm"] == pytest.approx(mw["inverse_r_to_theta"]["max_error_mm"])


def test_test_set_and_metric_arguments_are_named():
    with pytest.raises(TypeError, match="points must be an integer"):
        E.test_joints("random", points=2.5)        # was 2 points without a word
    with pytest.raises(ValueError, match="points must be >= 1"):
        E.test_joints("random", points=0)          # the core's "x is an empty batch"
    with pytest.raises(ValueError, match="theta_pred and theta_true"):
        E.metrics(np.zeros((3, 3)), np.zeros((4, 3)))   # a numpy broadcast error
