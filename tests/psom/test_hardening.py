"""Regression tests of the review: bad input named in one line, edge cases of the search, persistence."""

import warnings

import numpy as np
import pytest

import psom
from psom.cli import main


def _map(S):
    return np.c_[S, np.cos(S[:, 0]) * (1 + S[:, 1]), np.sin(S[:, 0]) * (1 + S[:, 1])]


AX = [np.linspace(0, 1, 4), np.linspace(0, 1, 3)]


@pytest.fixture
def net():
    return psom.PSOM.from_function(AX, _map)


# -- the search --------------------------------------------------------------

@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_outside_flag_with_zero_margin(net, engine):
    """With margin 0 s* cannot leave the node range: a query beyond it is still flagged, s* held to the box."""
    net.engine = engine
    beyond = _map(np.array([[1.3, 0.5], [0.5, -0.2], [0.5, 0.5]]))
    res = net.complete(beyond, [0, 0, 1, 1], margin=0)
    np.testing.assert_array_equal(res.outside, [True, True, False])
    assert res.s[0, 0] == 1.0 and res.s[1, 1] == 0.0
    # points on the manifold, at the nodes and on the border, are inside
    pts = psom.grid_points(AX).reshape(-1, 2)
    border = np.r_[pts, np.c_[np.linspace(0, 1, 7), np.ones(7)], np.c_[np.zeros(7), np.linspace(0, 1, 7)]]
    for p in ([0, 0, 1, 1], [1, 1, 1, 1]):
        res = net.complete(net.manifold(border), p, margin=0)
        assert not res.outside.any()
        np.testing.assert_allclose(res.s, border, atol=1e-8)


def test_local_psom_outside_flag_with_zero_margin():
    loc = psom.LocalPSOM.from_function(AX, _map, window=2)
    res = loc.complete(_map(np.array([[1.3, 0.5], [0.5, 0.5]])), [0, 0, 1, 1], margin=0)
    np.testing.assert_array_equal(res.outside, [True, False])


@pytest.mark.parametrize("name, value, error", [
    ("tol", "a", TypeError), ("tol", -1.0, ValueError), ("tol", np.nan, ValueError),
    ("ftol", "a", TypeError), ("ftol", -1e-3, ValueError),
    ("restart_cost", "a", TypeError), ("restart_cost", -1.0, ValueError), ("restart_cost", np.inf, ValueError),
    # counts as everywhere in psom (window, max_shifts): TypeError for a non-integer, ValueError below the least
    ("max_iter", 5.0, TypeError), ("max_iter", True, TypeError), ("max_iter", -1, ValueError),
    ("max_restarts", 2.5, TypeError), ("max_restarts", -1, ValueError),
])
def test_search_options_are_checked(net, name, value, error):
    with pytest.raises(error, match=name):
        net.complete([0.5, 0.5, np.nan, np.nan], [1, 1, 0, 0], **{name: value})


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_schedule_cost_is_under_the_final_weights_when_iterations_end_early(net, engine):
    net.engine = engine
    x = _map(np.array([[0.3, 0.6]]))[0]
    sch = psom.Schedule.decay([0, 0, 1, 1], [1, 1, 0, 0], steps=20)
    res = net.complete(np.r_[0.9, 0.1, x[2:]], sch, max_iter=5)
    assert res.cost == pytest.approx(((res.x - x)[2:] ** 2).sum(), rel=1e-12)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
@pytest.mark.parametrize("steps", [1, 3, 8])
def test_schedule_cost_is_under_the_final_weights_when_max_iter_is_the_schedule_length(net, engine, steps):
    # iteration t uses row t: with max_iter = T - 1 the last iteration ran on row T - 2
    net.engine = engine
    x = _map(np.array([[0.3, 0.6], [0.8, 0.2]]))
    q = x + [0.3, -0.2, 0.0, 0.0]
    sch = psom.Schedule.decay([0, 0, 1, 1], [1, 1, 0, 0], steps=steps)
    for max_iter in (steps, steps + 1):
        res = net.complete(q, sch, max_iter=max_iter, max_restarts=0)
        np.testing.assert_allclose(res.cost, ((res.x - q)[:, 2:] ** 2).sum(axis=1), rtol=1e-9, atol=1e-300)


def _pan_tilt(S):
    """The unit line-of-sight vector of a pan-tilt head, (B, 2) rad -> (B, 3)."""
    return np.c_[np.cos(S[:, 1]) * np.cos(S[:, 0]), np.cos(S[:, 1]) * np.sin(S[:, 0]), np.sin(S[:, 1])]


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_targets_far_off_the_manifold_settle_on_the_least_squares_optimum(engine):
    """Large residuals: the Gauss-Newton model then halves the curvature, and a damping
    that fell after every accepted step let the search swing across the optimum (the
    ray (2, 0, 0): pan +-0.14 until the iterations ran out).  Compared with scipy's
    least_squares on the same manifold, box and start."""
    from scipy.optimize import least_squares

    net = psom.PSOM.from_function([np.linspace(-1, 1, 6), np.linspace(-0.5, 0.5, 6)], _pan_tilt)
    net.engine = engine
    res = net.complete(np.array([2.0, 0.0, 0.0]), [1, 1, 1])
    assert res.converged and np.abs(res.s).max() < 1e-6
    X = np.random.default_rng(3).normal(scale=1.5, size=(300, 3))
    res = net.complete(X, [1, 1, 1])
    lo, hi = net.box
    ref = np.array([2 * least_squares(lambda s, x=x: net.manifold(s) - x, s0, jac=net.jacobian, bounds=(lo, hi),
                                      xtol=1e-14, ftol=1e-14, gtol=1e-14).cost for x, s0 in zip(X, res.s)])
    assert res.converged.mean() >= 0.99
    assert np.all(res.cost <= ref * (1 + 1e-6) + 1e-12)


def test_the_kernels_damping_update_is_the_numpy_references_nan_and_thresholds_included():
    """The kernel once kept the damping for an accepted step with a NaN gain ratio
    (its ``rho < POOR_GAIN`` is False for NaN) where the numpy reference raised it."""
    from psom._kernel import _damping_factor
    from psom._search import damping_factor

    for accepted in (True, False):
        for rho in (np.nan, -np.inf, -1.0, 0.0, 0.2499, 0.25, 0.5, 0.75, 0.7501, 1.0, np.inf):
            ref = damping_factor(np.array([accepted]), np.array([rho]))[0]
            assert _damping_factor(accepted, rho) == ref, (accepted, rho)
    assert damping_factor(np.array([True]), np.array([np.nan]))[0] == 10.0  # poor, not "unchanged"


# -- construction --------------------------------------------------------------

def test_complex_axes_are_a_type_error():
    with pytest.raises(TypeError, match=r"axes\[0\] must be real"):
        psom.PSOM([np.linspace(0, 1, 4) + 1j, AX[1]], np.zeros((4, 3, 2)))


def test_from_function_names_func():
    with pytest.raises(TypeError, match="func must be a callable"):
        psom.PSOM.from_function(AX, 3)
    with pytest.raises(TypeError, match="func's return value"):
        psom.PSOM.from_function(AX, lambda S: np.full(S.shape, "a"))
    with pytest.raises(ValueError, match="func returned non-finite values at 1 node"):
        psom.PSOM.from_function(AX, lambda S: np.where(np.all(S == 1.0, axis=1, keepdims=True), np.nan, S))


def test_local_psom_max_shifts_is_checked():
    # max_shifts=-1 ran no search at all and returned the start node with cost 0
    for bad, err in ((-1, ValueError), ("a", TypeError), (1.5, TypeError), (True, TypeError)):
        with pytest.raises(err, match="max_shifts"):
            psom.LocalPSOM.from_function(AX, _map, window=2, max_shifts=bad)
    assert psom.LocalPSOM.from_function(AX, _map, window=2, max_shifts=np.int64(0)).max_shifts == 0


def test_node_helpers_name_lo_hi_and_refuse_coinciding_nodes():
    with pytest.raises(TypeError, match="lo must be a number"):
        psom.chebyshev_nodes(3, "a", 1.0)
    with pytest.raises(TypeError, match="hi must be a number"):
        psom.equidistant_nodes(3, 0.0, None)
    hi = np.nextafter(1.0, 2.0)  # one ulp above lo: no room for 10 distinct nodes
    with pytest.raises(ValueError, match="too close"):
        psom.equidistant_nodes(10, 1.0, hi)
    with pytest.raises(ValueError, match="too close"):
        psom.chebyshev_nodes(10, 1.0, hi)


def test_barycentric_weights_refuse_repeated_nodes():
    with pytest.raises(ValueError, match="distinct"):
        psom.barycentric_weights([0.0, 0.0, 1.0])


@pytest.mark.parametrize("span", [1e200, 1e-200])
def test_an_axis_out_of_float_range_is_named(span):
    # the products of the node differences overflow (or underflow): the error
    # named "nodes", which the caller never passed, after a RuntimeWarning
    axes = [np.linspace(0, span, 3), np.linspace(0, 1, 2)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"axes\[0\] spans"):
            psom.PSOM(axes, np.zeros((3, 2, 1)))


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(nodes="abc", s=0.5), TypeError, "nodes must be an array of numbers"),
    (dict(nodes=[0, 1, 2], s=[[0.5]]), ValueError, r"s must be a scalar or have shape \(B,\)"),
    (dict(nodes=[[0, 1, 2]] * 3, s=[0.5, 0.6]), ValueError, r"nodes must have shape \(n,\) or \(2, n\)"),
    (dict(nodes=[0, 1, 2], s=0.5, weights=[1, 2]), ValueError, "weights must have the shape of nodes"),
])
def test_lagrange_basis_names_its_arguments(kwargs, error, match):
    # numpy's broadcasting or conversion errors came through instead
    with pytest.raises(error, match=match):
        psom.lagrange_basis(**kwargs)


# -- learning --------------------------------------------------------------------

def test_learn_names_epsilon():
    net = psom.PSOM.from_function(AX, _map)
    with pytest.raises(TypeError, match="epsilon"):
        net.learn(_map(np.array([[0.5, 0.5]])), epsilon="a")


def test_local_psom_basis_is_its_manifold_and_learning_stays_in_the_window():
    axes = [np.linspace(0, 1, 6)] * 2
    loc = psom.LocalPSOM.from_function(axes, _map, window=3)
    S = np.random.default_rng(0).uniform(0, 1, (30, 2))
    H = loc.basis(S)
    assert H.shape == (30, 36) and loc.basis(S[0]).shape == (36,)
    np.testing.assert_allclose(H @ loc.weights.reshape(36, -1), loc.manifold(S), atol=1e-13)
    assert np.all((H != 0).sum(axis=1) == 9)
    before = loc.weights.copy()
    sample = _map(np.array([[0.1, 0.1]])) + 0.05
    loc.learn(sample, epsilon=0.5)
    changed = np.any(loc.weights != before, axis=-1)
    assert changed[:3, :3].any() and not changed[3:, :].any() and not changed[:, 3:].any()


# -- persistence -------------------------------------------------------------------

def _npz(path, **kw):
    base = dict(format=np.array("psom-npz-1"), kind=np.array("PSOM"), weights=np.zeros((3, 2)),
                margin=np.array(0.1), axis_0=np.arange(3.0))
    base.update(kw)
    np.savez(path, **{k: v for k, v in base.items() if v is not None})
    return path


@pytest.mark.parametrize("kw, match", [
    (dict(kind=None), "lacks kind"),
    (dict(weights=None), "lacks weights"),
    (dict(axis_2=np.arange(3.0)), "lacks axis_1"),
    (dict(margin=np.array([0.1, 0.2])), "margin must be one number or one per axis"),
    (dict(kind=np.array("LocalPSOM")), "lacks window"),
    (dict(kind=np.array("LocalPSOM"), window=np.array(2.5)), "window must be a single integer"),
])
def test_load_refuses_wrong_layouts_with_value_error(tmp_path, kw, match):
    path = _npz(tmp_path / "bad.npz", **kw)
    with pytest.raises(ValueError, match=match):
        psom.load(path)


def test_load_and_save_bad_paths(tmp_path, net):
    np.save(tmp_path / "a.npy", np.zeros(3))
    with pytest.raises(ValueError, match="not a .npz archive"):
        psom.load(tmp_path / "a.npy")
    with pytest.raises(TypeError, match="path must be a str"):
        psom.load(None)
    with pytest.raises(FileNotFoundError, match="no such file"):
        psom.load(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="no such directory"):
        net.save(tmp_path / "nope" / "net.npz")
    (tmp_path / "dir.npz").mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        net.save(tmp_path / "dir.npz")
    with pytest.raises(TypeError, match="net must be a PSOM"):
        psom.save("not a network", tmp_path / "x.npz")
    # a folder that takes no files: the error names the caller's path, not the hidden temporary beside it
    with pytest.raises(OSError, match=r"cannot write '/proc/net\.npz'"):
        net.save("/proc/net.npz")


def test_load_refuses_corrupt_and_foreign_files_with_value_error(tmp_path, net):
    net.save(tmp_path / "good.npz")
    raw = (tmp_path / "good.npz").read_bytes()
    (tmp_path / "truncated.npz").write_bytes(raw[:200])
    flipped = bytearray(raw)
    at = raw.find(b"weights.npy") + 200  # inside the weights' data: a bad CRC
    flipped[at] ^= 0xFF
    (tmp_path / "crc.npz").write_bytes(bytes(flipped))
    for name in ("truncated.npz", "crc.npz"):
        with pytest.raises(ValueError, match="not a readable .npz"):
            psom.load(tmp_path / name)
    # wrong content reaches the constructor: still a ValueError that names the file
    for name, kw in (("strings.npz", dict(weights=np.array(["a", "b", "c"]))),
                     ("shape.npz", dict(weights=np.zeros((2, 2))))):
        with pytest.raises(ValueError, match=name):
            psom.load(_npz(tmp_path / name, **kw))
    # an entry merely starting with axis_ is not an axis
    back = psom.load(_npz(tmp_path / "extra.npz", axis_notes=np.arange(3.0)))
    assert back.m == 1


def test_local_psom_round_trip_keeps_max_shifts(tmp_path):
    loc = psom.LocalPSOM.from_function([np.linspace(0, 1, 5)] * 2, _map, window=3, max_shifts=2)
    loc.save(tmp_path / "l.npz")
    back = psom.load(tmp_path / "l.npz")
    assert (back.window, back.max_shifts) == (3, 2)


# -- Schedule and SOM ----------------------------------------------------------------

def test_schedule_arguments_are_named():
    with pytest.raises(TypeError, match="Schedule table"):
        psom.Schedule("abc").validated(3)
    with pytest.raises(TypeError, match="primary"):
        psom.Schedule.decay("ab", [0, 1])
    with pytest.raises(ValueError, match="auxiliary must hold finite weights"):
        psom.Schedule.decay([1, 0], [0, -1])
    with pytest.raises(ValueError, match="primary must have a positive component"):
        psom.Schedule.decay([0, 0], [0, 1])


@pytest.mark.parametrize("kwargs, X, error, match", [
    (dict(sigma="a"), None, TypeError, "sigma must be a number"),
    (dict(sigma_end=np.inf), None, ValueError, "finite"),
    (dict(init="random", random_state="a"), None, ValueError, "random_state"),
    ({}, np.zeros((9, 0)), ValueError, "X must have shape"),
    ({}, np.ones((9, 2)) + 1j, TypeError, "X must be real"),
])
def test_som_rejects(kwargs, X, error, match):
    X = np.random.default_rng(0).uniform(0, 1, (9, 2)) if X is None else X
    with pytest.raises(error, match=match):
        psom.SOM((3, 3), **kwargs).fit(X)


def test_som_to_psom_needs_two_nodes_per_axis():
    som = psom.SOM((1, 4)).fit(np.random.default_rng(0).uniform(0, 1, (4, 2)))
    with pytest.raises(ValueError, match="to_psom needs at least 2 nodes"):
        som.to_psom()


# -- the CLIs ----------------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["finger", "--n", "1"],
    ["finger", "--n", "16"],
    ["finger", "--compare", "--max-n", "13"],
    ["finger", "--figure", "{dir}"],
    ["finger", "--figure", "{file}/f.png"],
    ["arm", "--figure", "{dir}"],
    ["arm", "--figure", "{file}/f.png"],
])
def test_cli_bad_values_one_line_exit_2(tmp_path, capsys, monkeypatch, argv):
    from psom.robots import arm, finger_eval

    def no_work(*args, **kwargs):  # each of these is refused before any work is done
        pytest.fail("the command ran instead of refusing its arguments")

    for mod, name in ((finger_eval, "evaluate_psom"), (finger_eval, "compare"), (arm, "experiment")):
        monkeypatch.setattr(mod, name, no_work)
    (tmp_path / "d.png").mkdir()
    (tmp_path / "f.txt").write_text("x")
    argv = [a.format(dir=tmp_path / "d.png", file=tmp_path / "f.txt") for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"psom {argv[0]}: error:") and err.count("\n") == 1


@pytest.mark.parametrize("argv", [
    ["finger", "--nodes", "uniform"], ["finger", "--n", "three"], ["finger", "--bogus"], ["arm", "--mode"], [],
])
def test_argparse_errors_are_one_line(capsys, argv):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and err.count("\n") == 1 and "Traceback" not in err


def test_demo_refuses_a_negative_seed_in_one_line(capsys):
    assert main(["demo", "--seed", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("psom demo: error: --seed") and err.count("\n") == 1


def test_demo_json_is_deterministic_and_accurate(capsys):
    import json

    runs = []
    for _ in range(2):
        assert main(["demo", "--json", "--seed", "3"]) == 0
        runs.append(json.loads(capsys.readouterr().out))
    assert runs[0] == runs[1]
    assert runs[0]["queries"] == 1000 and runs[0]["inverse_converged_fraction"] == 1.0
    assert runs[0]["forward_max_error"] < 1e-2 and runs[0]["inverse_max_error"] < 1e-2


def test_saved_files_get_the_mode_of_a_plain_open(tmp_path):
    import os
    import stat

    net = psom.PSOM([np.linspace(0, 1, 3)], np.arange(6.0).reshape(3, 2))
    net.save(tmp_path / "net.npz")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(tmp_path / "net.npz").st_mode) == 0o666 & ~umask


def test_weights_and_axes_cannot_go_stale(net):
    # weights and axes are documented attributes; an in-place edit, or
    # assigning new weights, left the manifold and the search on the old ones
    # while basis(s) @ weights used the new: two answers without a word
    s = np.array([0.3, 0.6])
    with pytest.raises(ValueError, match="read-only"):
        net.weights[..., 2] *= 2
    with pytest.raises(ValueError, match="read-only"):
        net.axes[0][0] = -5.0
    with pytest.raises(AttributeError):
        net.axes = AX
    net.weights = net.weights * 3  # assigning re-derives the network
    ref = net.basis(s) @ net.weights.reshape(-1, net.d)
    np.testing.assert_allclose(ref, 3 * _map(s[None])[0], atol=0.05)  # the 4x3 grid's own error
    np.testing.assert_allclose(net.manifold(s), ref, atol=1e-12)
    for engine in net.engines:
        net.engine = engine
        np.testing.assert_allclose(net.complete(np.r_[ref[:2], np.nan, np.nan], [1, 1, 0, 0]).x, ref, atol=1e-9)
    with pytest.raises(ValueError, match="weights must have shape"):
        net.weights = np.zeros((3, 3, 1))
    with pytest.raises(TypeError, match="margin"):
        net.margin = "0.2"


def test_local_psom_window_is_fixed_and_max_shifts_checked():
    loc = psom.LocalPSOM.from_function(AX, _map, window=2)
    with pytest.raises(AttributeError):
        loc.window = 3  # the windows' nodes and offsets are built for 2
    with pytest.raises(ValueError, match="max_shifts"):
        loc.max_shifts = -1
    loc.weights = loc.weights + 1.0
    s = np.array([[0.3, 0.6], [0.8, 0.1]])
    np.testing.assert_allclose(loc.manifold(s), loc.basis(s) @ loc.weights.reshape(-1, loc.d), atol=1e-12)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_query_whose_cost_overflows_keeps_s_in_the_box_and_is_flagged(engine):
    # at cost inf no trial was "better" than the initial inf: s* stayed at
    # zero, outside this box (axes from 1 to 2), and x was read off there
    axes = [psom.chebyshev_nodes(5, 1.0, 2.0)] * 2
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s, s[:, 0] * s[:, 1]])
    net.engine = engine
    with np.errstate(over="ignore", invalid="ignore"):
        res = net.complete([[np.nan, np.nan, 1e200], [np.nan, np.nan, 2.0]], [0, 0, 1])
    lo, hi = net.box
    assert np.all((res.s >= lo) & (res.s <= hi))
    assert np.isinf(res.cost[0]) and not res.converged[0] and res.outside[0]
    assert res.converged[1] and not res.outside[1] and res.x[1, 0] * res.x[1, 1] == pytest.approx(2.0, abs=1e-9)


@pytest.mark.parametrize("kind", ["PSOM", "LocalPSOM"])
def test_pickled_and_deep_copied_networks_stay_locked_and_answer_alike(kind):
    # pickle and deepcopy handed back writeable weights whose in-place edit the manifold never saw
    import copy
    import pickle

    net = getattr(psom, kind)([np.linspace(0, 1, 4)] * 2, _map(psom.grid_points([np.linspace(0, 1, 4)] * 2)
                                                              .reshape(-1, 2)).reshape(4, 4, -1))
    s = np.array([[0.3, 0.6], [0.9, 0.1]])
    for twin in (pickle.loads(pickle.dumps(net)), copy.deepcopy(net)):
        assert type(twin) is type(net)
        with pytest.raises(ValueError, match="read-only"):
            twin.weights[0, 0, 2] = 5.0
        with pytest.raises(ValueError, match="read-only"):
            twin.axes[1][0] = -1.0
        np.testing.assert_array_equal(twin.manifold(s), net.manifold(s))
        q = np.c_[net.manifold(s)[:, :2], np.full((2, net.d - 2), np.nan)]
        p = [1, 1] + [0] * (net.d - 2)
        np.testing.assert_array_equal(twin.complete(q, p).x, net.complete(q, p).x)
        twin.weights = twin.weights * 2  # the twin re-derives itself, the original is untouched
        np.testing.assert_allclose(twin.manifold(s), 2 * net.manifold(s))


def test_counts_and_weights_of_the_wrong_type_are_type_errors(net):
    # a review: Schedule.decay(steps=2.0) was a ValueError, p=None "must have shape (3,) ..., got ()",
    # and a float chunk a bare TypeError from range() naming nothing
    with pytest.raises(TypeError, match="steps must be an integer"):
        psom.Schedule.decay([1, 1, 0, 0], [0, 0, 1, 0], steps=2.0)
    with pytest.raises(TypeError, match="p must be an array of weights or a psom.Schedule, got None"):
        net.complete([0.5, 0.5, np.nan, np.nan], p=None)
    net.engine = "numpy"
    net.chunk = 2.5
    with pytest.raises(TypeError, match="chunk must be an integer"):
        net.complete([np.nan, np.nan, 1.0, 0.5], p=[0, 0, 1, 1])


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_an_overflowing_query_is_flagged_without_warnings(net, engine):
    net.engine = engine
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's overflow warnings came from the numpy engine only
        res = net.complete([1e160, np.nan, np.nan, 0.2], p=[1, 0, 0, 1])
    assert np.isinf(res.cost) and not res.converged and res.outside


def test_a_margin_per_axis(tmp_path):
    # a box that ends exactly at limits beyond Chebyshev nodes of different counts needs one margin per axis
    axes = [psom.chebyshev_nodes(4, 0, 1), psom.chebyshev_nodes(5, 0, 1)]
    net = psom.PSOM.from_function(axes, lambda s: np.c_[s, s[:, 0] + s[:, 1] ** 2])
    m = [a[0] / (a[-1] - a[0]) for a in axes]
    net.margin = m
    lo, hi = net.box
    np.testing.assert_allclose(lo, [0, 0], atol=1e-15)
    np.testing.assert_allclose(hi, [1, 1], atol=1e-15)
    assert not net.margin.flags.writeable
    # the search stays in that box: a target beyond the limits ends on them
    res = net.complete([np.nan, np.nan, 2.5], [0, 0, 1])
    assert np.all(res.s >= lo - 1e-12) and np.all(res.s <= hi + 1e-12) and res.outside
    np.testing.assert_allclose(net.complete([np.nan, np.nan, 2.5], [0, 0, 1], margin=m).s, res.s)
    path = tmp_path / "net.npz"
    psom.save(net, path)
    back = psom.load(path)
    np.testing.assert_array_equal(back.margin, net.margin)
    import pickle

    assert not pickle.loads(pickle.dumps(net)).margin.flags.writeable
    for bad, err in (([0.1], ValueError), ([0.1, -1], ValueError), ([0.1, np.nan], ValueError),
                     (["a", "b"], TypeError), ([True, False], TypeError)):
        with pytest.raises(err, match="margin"):
            net.margin = bad
