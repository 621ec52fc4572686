"""The 4-DOF arm: kinematics by hand, the embedding, the 5^4 PSOM, the five tracking modes."""

import numpy as np
import pytest

from psom.robots import arm

D = np.radians


# -- forward kinematics, by hand ------------------------------------------------

@pytest.mark.parametrize("theta_deg, tip", [
    ((0, 0, 0, 0), (0.85, 0.0, 0.30)),                        # stretched out along x
    ((90, 0, 0, 0), (0.0, 0.85, 0.30)),                       # turned to +y
    ((0, 90, 90, 0), (0.50, 0.0, 0.65)),                      # link 2 up, links 3 and 4 horizontal
    ((0, 90, 90, 90), (0.30, 0.0, 0.45)),                     # ... link 4 pointing down
    ((0, 30, 30, 90), (0.35 * np.cos(D(30)) + 0.30, 0.0, 0.30 + 0.175 - 0.20)),
    ((-45, 0, 90, 0), (0.35 / np.sqrt(2), -0.35 / np.sqrt(2), 0.30 - 0.50)),  # links 3, 4 hang down
])
def test_forward_kinematics_by_hand(theta_deg, tip):
    np.testing.assert_allclose(arm.forward(D(theta_deg)), tip, atol=1e-12)


def test_joint_points_chain():
    pts = arm.joint_points(D([0, 90, 90, 90]))
    np.testing.assert_allclose(pts, [[0, 0, 0], [0, 0, 0.30], [0, 0, 0.65], [0.30, 0, 0.65], [0.30, 0, 0.45]], atol=1e-12)
    rng = np.random.default_rng(0)
    T = rng.uniform(arm.LIMITS[:, 0], arm.LIMITS[:, 1], (50, 4))
    P = arm.joint_points(T)
    np.testing.assert_allclose(P[:, -1], arm.forward(T), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=2), np.tile(arm.LINKS_M, (50, 1)), atol=1e-12)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    T = rng.uniform(arm.LIMITS[:, 0], arm.LIMITS[:, 1], (20, 4))
    h = 1e-6
    num = np.stack([(arm.forward(T + h * e) - arm.forward(T - h * e)) / (2 * h) for e in np.eye(4)], axis=-1)
    np.testing.assert_allclose(arm.jacobian(T), num, atol=1e-8)
    for k in (0, 3, arm.C8, arm.C9, arm.C10):
        num = np.stack([(arm.embed(T + h * e)[:, k] - arm.embed(T - h * e)[:, k]) / (2 * h) for e in np.eye(4)], axis=-1)
        np.testing.assert_allclose(arm.embed_gradient(T, k), num, atol=1e-7)


# -- the embedding ----------------------------------------------------------------

def test_embedding_components_by_hand():
    x = arm.embed(D([10, 40, 10, 30]))
    np.testing.assert_allclose(x[:4], D([10, 40, 10, 30]))
    np.testing.assert_allclose(x[arm.R], arm.forward(D([10, 40, 10, 30])))
    assert x[arm.C8] == pytest.approx(D(20) ** 2)          # (theta4 - theta3)^2
    assert x[arm.C9] == pytest.approx(D(30))               # link 3 rises 40 - 10 deg
    assert x[arm.C10] == pytest.approx(D(90))              # link 4 horizontal: 90 deg from the vertical
    down = arm.embed(D([0, 90, 90, 90]))
    assert down[arm.C8] == pytest.approx(0) and down[arm.C9] == pytest.approx(0) and down[arm.C10] == pytest.approx(0)
    assert arm.embed(D([0, 0, 0, 100]))[arm.C10] == pytest.approx(D(-10))   # leaning inwards: negative


def test_c9_c10_are_the_link_angles_seen_geometrically():
    rng = np.random.default_rng(2)
    T = rng.uniform(arm.LIMITS[:, 0], arm.LIMITS[:, 1], (200, 4))
    P = arm.joint_points(T)
    link3, link4 = P[:, 3] - P[:, 2], P[:, 4] - P[:, 3]
    outwards = np.c_[np.cos(T[:, 0]), np.sin(T[:, 0]), np.zeros(len(T))]
    elev3 = np.arctan2(link3[:, 2], np.sum(link3 * outwards, axis=1))
    to_down = np.arccos(-link4[:, 2] / np.linalg.norm(link4, axis=1))
    E = arm.embed(T)
    np.testing.assert_allclose(E[:, arm.C9], elev3, atol=1e-9)
    np.testing.assert_allclose(np.abs(E[:, arm.C10]), to_down, atol=1e-7)


def test_self_motion_solutions_reach_the_point_within_limits():
    theta = D([12, 55, 60, 70])
    r = arm.forward(theta)
    S = arm.self_motion(r)
    S = S[~np.isnan(S[:, 0])]
    assert len(S) > 100
    np.testing.assert_allclose(arm.forward(S), np.tile(r, (len(S), 1)), atol=1e-9)
    assert np.all((S >= arm.LIMITS[:, 0] - 1e-12) & (S <= arm.LIMITS[:, 1] + 1e-12))
    assert np.min(np.abs(S - theta).max(axis=1)) < D(0.2)     # the self-motion passes by the posture we started from


# -- the network ------------------------------------------------------------------

@pytest.fixture(scope="module")
def net():
    return arm.build_psom()


def test_psom_reproduces_its_625_nodes(net):
    assert net.shape == (5, 5, 5, 5) and net.d == 10
    nodes = np.stack(np.meshgrid(*net.axes, indexing="ij"), axis=-1).reshape(-1, 4)
    np.testing.assert_allclose(net.manifold(nodes), arm.embed(nodes), atol=1e-12)


def test_psom_box_is_the_joint_ranges_and_angles_are_exact(net):
    lo, hi = net.box
    np.testing.assert_allclose(lo, arm.LIMITS[:, 0], atol=1e-12)
    np.testing.assert_allclose(hi, arm.LIMITS[:, 1], atol=1e-12)
    rng = np.random.default_rng(3)
    T = rng.uniform(arm.LIMITS[:, 0], arm.LIMITS[:, 1], (100, 4))
    W = net.manifold(T)
    E = arm.embed(T)
    np.testing.assert_allclose(W[:, :4], T, atol=1e-12)            # polynomials of degree <= 4 are exact
    np.testing.assert_allclose(W[:, 7:], E[:, 7:], atol=1e-10)
    mean, worst = arm.fk_error(net)
    assert mean < 0.3e-3 and worst < 1e-3                          # metres


def test_equidistant_network_has_no_margin():
    net = arm.build_psom(5, "equidistant")
    np.testing.assert_allclose(net.box[0], arm.LIMITS[:, 0])
    assert arm.search_margin(5, "equidistant") == 0.0


def test_path_is_a_closed_slanted_ellipse():
    P = arm.elliptical_path(100)
    c = np.mean(P, axis=0)
    np.testing.assert_allclose(c, arm.PATH_CENTER, atol=1e-12)
    normal = np.cross(P[1] - c, P[30] - c)
    assert abs(np.dot(P[57] - c, normal)) < 1e-12                  # planar
    assert 0.1 < abs(normal[2]) / np.linalg.norm(normal) < 0.99     # slanted
    assert np.all(np.isfinite(arm.self_motion(P)).any(axis=(1, 2)))  # reachable everywhere


# -- the modes on a short path --------------------------------------------------

@pytest.fixture(scope="module")
def short_run():
    report, tracks, path = arm.experiment(n_points=24)
    rows = {(r["mode"], r["schedule"]): r for r in report["modes"] + report["baseline"]}
    return report, rows, tracks, path


def test_every_mode_tracks_within_half_a_percent_of_reach(short_run):
    _, rows, _, _ = short_run
    for key, row in rows.items():
        assert row["mean_position_error_fraction"] <= 0.005, key
        assert row["reach"] == pytest.approx(0.85)


def test_soft_goals_beat_lazy_where_attainable(short_run):
    _, rows, _, _ = short_run
    lazy = rows[("lazy", "none")]["lazy_feasible_residuals"]
    for mode in ("angle", "coupled", "flat", "top"):
        for sched in ("fixed", "decay", "null-space"):
            row = rows[(mode, sched)]
            assert row["feasible_fraction"] > 0.5
            assert row["secondary_residual_feasible"] < 0.2 * lazy[mode], (mode, sched)
            assert row["residuals"] is not None
    # where a goal cannot be met everywhere the residual left is what the kinematics allows
    for mode in ("flat", "top"):
        assert rows[(mode, "fixed")]["feasible_fraction"] < 1.0
        assert rows[(mode, "decay")]["secondary_residual"] == pytest.approx(rows[(mode, "decay")]["secondary_optimum"], rel=0.05)
        assert rows[(mode, "fixed")]["secondary_residual"] < rows[("lazy", "none")]["residuals"][{"flat": "c9_deg", "top": "c10_deg"}[mode]]


def test_decaying_schedule_does_not_compromise_the_position(short_run):
    _, rows, _, _ = short_run
    lazy = rows[("lazy", "none")]
    for mode in ("angle", "coupled", "flat", "top"):
        decay = rows[(mode, "decay")]
        assert decay["mean_manifold_position_error"] < 1e-6       # the primary goal met on the network
        assert decay["mean_position_error"] <= lazy["mean_position_error"] + 1e-4   # within its FK approximation
        assert decay["mean_position_error"] <= rows[(mode, "fixed")]["mean_position_error"] + 1e-6


def test_angle_mode_holds_the_given_joint(short_run):
    _, _, tracks, _ = short_run
    np.testing.assert_allclose(tracks[("angle", "fixed")].theta[:, 3], D(75), atol=1e-6)


def test_lazy_mode_moves_least(short_run):
    _, rows, _, _ = short_run
    lazy = rows[("lazy", "none")]["joint_travel"]
    assert all(row["joint_travel"] >= lazy - 15.0 for row in rows.values())   # degrees


def test_mode_goal_rejects_bad_input():
    with pytest.raises(ValueError, match="mode"):
        arm.mode_goal("sideways")
    with pytest.raises(ValueError, match="2, 3 or 4"):
        arm.mode_goal("angle", joint=1)
    with pytest.raises(ValueError, match="outside"):
        arm.mode_goal("angle", joint=3, angle_deg=120)


def test_changed_constants_are_followed_everywhere(monkeypatch):
    """Other link lengths, joint ranges and path: nothing derived may stay at the default arm's values."""
    links = (0.25, 0.40, 0.32, 0.18)
    ranges = np.array([[-40.0, 40.0], [10.0, 100.0], [0.0, 110.0], [0.0, 100.0]])
    monkeypatch.setattr(arm, "LINKS_M", links)
    monkeypatch.setattr(arm, "JOINT_RANGES_DEG", ranges)
    monkeypatch.setattr(arm, "PATH_CENTER", (0.55, 0.0, 0.30))
    assert arm.REACH_M == pytest.approx(0.90)
    np.testing.assert_allclose(arm.LIMITS, np.radians(ranges))
    np.testing.assert_allclose(arm.HOME, np.radians(ranges).mean(axis=1))
    T = np.random.default_rng(3).uniform(arm.LIMITS[:, 0], arm.LIMITS[:, 1], (20, 4))
    for t in T[:5]:  # the baseline's own kinematics
        tip, J = arm._tip_and_jacobian(t)
        np.testing.assert_allclose(tip, arm.forward(t), atol=1e-12)
        np.testing.assert_allclose(J, arm.jacobian(t), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(arm.joint_points(T), axis=1), axis=2), np.tile(links, (20, 1)))
    net = arm.build_psom()
    np.testing.assert_allclose(net.box[0], arm.LIMITS[:, 0], atol=1e-12)
    np.testing.assert_allclose(net.box[1], arm.LIMITS[:, 1], atol=1e-12)
    path = arm.elliptical_path(24)
    np.testing.assert_allclose(path.mean(axis=0), (0.55, 0.0, 0.30), atol=1e-12)
    S = arm.self_motion(path[0])
    S = S[~np.isnan(S[:, 0])]
    assert len(S) and np.all((S >= arm.LIMITS[:, 0] - 1e-12) & (S <= arm.LIMITS[:, 1] + 1e-12))
    np.testing.assert_allclose(arm.forward(S), np.broadcast_to(path[0], S.shape[:1] + (3,)), atol=1e-9)
    with pytest.raises(ValueError, match="110"):
        arm.mode_goal("angle", joint=3, angle_deg=115.0)
    arm.mode_goal("angle", joint=3, angle_deg=105.0)
    report, tracks, p = arm.experiment(modes=("lazy", "flat"), schedules=("decay",), n_points=24)
    np.testing.assert_allclose(p, path)
    assert report["arm"]["links"] == list(links) and report["arm"]["joint_ranges_deg"] == ranges.tolist()
    assert report["arm"]["reach"] == pytest.approx(0.90) and report["path"]["center"] == [0.55, 0.0, 0.30]
    for row in report["modes"]:
        assert row["reach"] == pytest.approx(0.90) and row["mean_position_error_fraction"] < 0.005
    for row in report["baseline"]:
        assert row["max_position_error"] < 1e-4
    for tr in tracks.values():
        assert np.all((tr.theta >= arm.LIMITS[:, 0] - 1e-9) & (tr.theta <= arm.LIMITS[:, 1] + 1e-9))
    monkeypatch.undo()
    assert arm.REACH_M == pytest.approx(0.85) and np.allclose(arm.HOME, np.radians([0.0, 50.0, 50.0, 50.0]))


@pytest.mark.parametrize("kw, message", [
    (dict(modes=("lazy", "sideways")), "modes must be drawn from"),   # was a KeyError
    (dict(modes=()), "modes must name at least one"),
    (dict(schedules=()), "schedules must name at least one"),        # was a report without the goal modes' rows
    (dict(schedules=("both",)), "schedules must be drawn from"),
])
def test_experiment_rejects_bad_modes_and_schedules(kw, message):
    with pytest.raises(ValueError, match=message):
        arm.experiment(n_points=8, baseline=False, **kw)


def test_experiment_takes_one_mode_by_name():
    report, _, _ = arm.experiment(modes="flat", schedules="decay", n_points=8, baseline=False)
    assert [(r["mode"], r["schedule"]) for r in report["modes"]] == [("flat", "decay")]


@pytest.mark.parametrize("ranges", [
    [[50.0, -50.0], [0.0, 100.0], [0.0, 100.0], [0.0, 100.0]],     # reversed
    [[-50.0, 50.0], [0.0, 0.0], [0.0, 100.0], [0.0, 100.0]],       # empty
    [[-50.0, 50.0], [0.0, 100.0], [np.nan, 100.0], [0.0, 100.0]],  # not finite
])
def test_bad_joint_ranges_are_named(monkeypatch, ranges):
    monkeypatch.setattr(arm, "JOINT_RANGES_DEG", np.array(ranges))
    for call in (arm.node_axes, arm.build_psom, lambda: arm.mode_goal("angle", 4, 50.0), lambda: arm.track_dls(
            arm.elliptical_path(4)), lambda: arm.self_motion(np.array([0.5, 0.0, 0.35]))):
        with pytest.raises(ValueError, match="JOINT_RANGES_DEG must hold finite"):
            call()


def test_one_point_is_a_path_of_one_and_bad_paths_are_refused():
    # a (3,) point was iterated as three scalar targets (0.5, 0.5, 0.5), (0, 0, 0), ...: three wrong poses
    r = np.array([0.5, 0.0, 0.35])
    net = arm.build_psom()
    for tr in (arm.track_psom(net, r), arm.track_dls(r)):
        assert tr.theta.shape == (1, 4)
        assert np.linalg.norm(arm.forward(tr.theta[0]) - r) < 1e-3
    for bad in (np.zeros((4, 2)), np.zeros((0, 3)), np.array([[0.5, np.nan, 0.3]])):
        with pytest.raises(ValueError, match="path must"):
            arm.track_dls(bad)
        with pytest.raises(ValueError, match="path must"):
            arm.track_psom(net, bad)


@pytest.mark.parametrize("links", [(0.3, -0.35, 0.3, 0.2), (0.3, 0.35, 0.3), (0.3, 0.35, np.inf, 0.2), ("a", 1, 2, 3)])
def test_bad_link_lengths_are_named(monkeypatch, links):
    # negative lengths gave a mirrored arm without a word, a wrong count an unpacking error
    monkeypatch.setattr(arm, "LINKS_M", links)
    for call in (lambda: arm.forward(np.zeros(4)), lambda: arm.jacobian(np.zeros(4)), lambda: arm.joint_points(np.zeros(4)),
                 lambda: arm.track_dls(arm.elliptical_path(4)), lambda: arm.self_motion(np.array([0.5, 0.0, 0.35])),
                 lambda: arm.REACH_M):
        with pytest.raises(ValueError, match="LINKS_M must be four"):
            call()


@pytest.mark.parametrize("name, value, error, match", [
    ("PATH_CENTER", (0.5, 0.0), ValueError, "PATH_CENTER"),            # a numpy broadcast error
    ("PATH_CENTER", (np.nan, 0.0, 0.35), ValueError, "PATH_CENTER"),   # a NaN path without a word
    ("PATH_SEMI_AXES", (0.2,), ValueError, "PATH_SEMI_AXES"),          # an IndexError
    ("PATH_SEMI_AXES", (-0.2, 0.12), ValueError, "PATH_SEMI_AXES"),
    ("PATH_TILT_DEG", np.nan, ValueError, "PATH_TILT_DEG"),            # a NaN path without a word
    ("PATH_TILT_DEG", "35", TypeError, "PATH_TILT_DEG"),
])
def test_bad_path_parameters_are_named(monkeypatch, name, value, error, match):
    monkeypatch.setattr(arm, name, value)
    with pytest.raises(error, match=match):
        arm.elliptical_path(8)


def test_path_point_count_must_be_an_integer():
    with pytest.raises(TypeError, match="n must be an integer"):
        arm.elliptical_path(2.5)   # was 2 points without a word


def test_other_path_parameters_are_followed(monkeypatch):
    monkeypatch.setattr(arm, "PATH_CENTER", (0.4, 0.1, 0.5))
    monkeypatch.setattr(arm, "PATH_SEMI_AXES", (0.1, 0.05))
    monkeypatch.setattr(arm, "PATH_TILT_DEG", 0.0)
    p = arm.elliptical_path(4)
    np.testing.assert_allclose(p, [[0.4, 0.2, 0.5], [0.45, 0.1, 0.5], [0.4, 0.0, 0.5], [0.35, 0.1, 0.5]], atol=1e-12)


def test_experiment_refuses_an_unreachable_path(monkeypatch):
    # the arm reaches at most 0.85 m from the shoulder: every mode reported metres of error and a NaN optimum
    monkeypatch.setattr(arm, "PATH_CENTER", (2.0, 0.0, 0.35))
    with pytest.raises(ValueError, match="PATH_CENTER.*unreachable"):
        arm.experiment(modes="lazy", schedules="fixed", n_points=8, baseline=False)


def test_three_joint_ranges_are_named(monkeypatch):
    monkeypatch.setattr(arm, "JOINT_RANGES_DEG", np.array([[-50.0, 50.0], [0.0, 100.0], [0.0, 100.0]]))
    with pytest.raises(ValueError, match="JOINT_RANGES_DEG must hold four"):   # was numpy's "cannot reshape"
        arm.node_axes()


def test_baseline_and_report_arguments_are_checked():
    path = arm.elliptical_path(3)
    with pytest.raises(ValueError, match="max_iter"):     # an UnboundLocalError
        arm.track_dls(path, max_iter=0)
    with pytest.raises(TypeError, match="max_iter"):      # a count, as everywhere in psom
        arm.track_dls(path, max_iter=5.0)
    with pytest.raises(ValueError, match="damping"):
        arm.track_dls(path, damping=np.nan)
    with pytest.raises(ValueError, match="home"):         # a numpy broadcast error
        arm.track_dls(path, home=[0.0, 0.0])
    with pytest.raises(ValueError, match="track.theta"):  # a numpy broadcast error
        arm.evaluate(path, arm.track_dls(arm.elliptical_path(4)), None)
    with pytest.raises(ValueError, match="n must be >= 2"):   # a ZeroDivisionError
        arm.search_margin(0)
    with pytest.raises(TypeError, match="angle_deg"):
        arm.mode_goal("angle", 4, "75")


def test_self_motion_needs_two_samples():
    with pytest.raises(ValueError, match="n must be >= 2"):   # n = 1 sampled one end of the phi4 range only
        arm.self_motion(arm.elliptical_path(3), n=1)


def test_goal_optimum_is_refined_below_its_samples():
    # the sampled minimum stood up to 0.03 deg above the exact one: above what the DLS baseline reached
    # (a review: flat 6.1304 against 6.1199 deg; angle mode, attainable everywhere, 0.036 deg)
    path = arm.elliptical_path(12)
    angle = arm.goal_optimum(path, arm.mode_goal("angle"))
    assert np.all(angle < 1e-3)
    flat = arm.goal_optimum(path, arm.mode_goal("flat"))
    dense = arm.goal_optimum(path, arm.mode_goal("flat"), n=36001)  # ten times the samples, as a reference
    assert np.all(flat <= dense + 1e-3)
    unrefined = arm._residual_min(arm.self_motion(path), arm.mode_goal("flat"))[0]
    assert np.all(flat <= unrefined) and np.max(unrefined - flat) > 1e-3
