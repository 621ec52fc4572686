"""The finger model: forward kinematics, the cylinder linkage, data sets, benchmark queries."""

import numpy as np
import pytest

from psom.robots import finger as F

L1, L2, L3 = F.LINKS_MM
LT = L1 + L2 + L3


def test_link_lengths_are_110_percent_of_an_index_finger():
    assert np.allclose(F.LINKS_MM, [1.1 * 185.0 * 0.245, 1.1 * 185.0 * 0.143, 1.1 * 185.0 * 0.097])
    assert F.JOINT_RANGES_DEG.tolist() == [[-15.0, 15.0], [0.0, 90.0], [0.0, 90.0]]


@pytest.mark.parametrize("theta, expected", [
    ((0, 0, 0), (LT, 0, 0)),                                   # stretched
    ((15, 0, 0), (LT * np.cos(np.radians(15)), LT * np.sin(np.radians(15)), 0)),
    ((0, 90, 0), (0, 0, -LT)),                                 # fully adducted: on the gyration axis
    ((0, 0, 90), (L1 - L3, 0, -L2)),                           # PIP 90, DIP 90 (KAPPA = 1)
    ((0, 90, 90), (-L2, 0, -(L1 - L3))),                       # curled behind the base joint
    ((-15, 90, 90), (-L2 * np.cos(np.radians(15)), L2 * np.sin(np.radians(15)), -(L1 - L3))),
    ((0, 45, 0), (LT / np.sqrt(2), 0, -LT / np.sqrt(2))),
])
def test_forward_kinematics_hand_computed(theta, expected):
    assert np.allclose(F.tip(np.array(theta, float)), expected, atol=1e-9)


def test_forward_kinematics_batches_and_rejects_bad_shapes():
    T = F.random_test_set(7, seed=3)
    R = F.tip(T)
    assert R.shape == (7, 3)
    assert np.allclose(R[2], F.tip(T[2]))
    assert np.all(np.linalg.norm(R, axis=1) <= LT + 1e-9)      # never beyond the stretched finger
    with pytest.raises(ValueError):
        F.tip(np.zeros(4))


def test_singular_pose_does_not_depend_on_gyration():
    T = np.c_[np.linspace(-15, 15, 7), np.full(7, 90.0), np.zeros(7)]
    R = F.tip(T)
    assert np.allclose(R, R[0], atol=1e-9)
    assert np.allclose(F.lever_arm(R), 0.0, atol=1e-9)
    assert F.lever_arm(F.tip(np.array([0.0, 0.0, 0.0]))) == pytest.approx(LT)


@pytest.mark.parametrize("i", [0, 1, 2])
def test_stroke_from_the_linkage_matches_the_law_of_cosines(i):
    cyl = F.CYLINDERS[i]
    lo, hi = F.JOINT_RANGES_DEG[i]
    theta = np.linspace(lo, hi, 11)
    # the two mounting points as vectors about the joint axis
    phi = np.radians(cyl.phi0 + theta)
    A = np.c_[np.full_like(phi, cyl.b), np.zeros_like(phi)]
    B = cyl.a * np.c_[np.cos(phi), np.sin(phi)]
    assert np.allclose(cyl.length(theta), np.linalg.norm(A - B, axis=1))
    assert np.allclose(cyl.length(theta), np.sqrt(cyl.a ** 2 + cyl.b ** 2 - 2 * cyl.a * cyl.b * np.cos(phi)))
    c = cyl.piston(theta)
    assert c[0] == pytest.approx(0.0)
    assert np.all(np.diff(c) > 0)                           # monotonic over the range
    assert np.allclose(cyl.angle(c), theta, atol=1e-9)    # and invertible
    assert 0.0 < np.radians(cyl.phi0 + lo) and np.radians(cyl.phi0 + hi) < np.pi


def test_piston_strokes_and_round_trip():
    strokes = F.pistons(F.JOINT_RANGES_DEG[:, 1])
    assert np.allclose(strokes, [4.05, 14.08, 9.59], atol=0.01)
    T = F.random_test_set(20, seed=1)
    assert np.allclose(F.joints_from_pistons(F.pistons(T)), T, atol=1e-9)


def test_a_range_past_the_cylinders_fold_is_refused(monkeypatch):
    # distal arm angle 50 + 150 = 200 deg: past 180 the cylinder shortens again, so the piston of 140 deg
    # equals that of 120 deg and joints_from_pistons returned 120 silently
    ranges = F.JOINT_RANGES_DEG.copy()
    ranges[2, 1] = 150.0
    monkeypatch.setattr(F, "JOINT_RANGES_DEG", ranges)
    with pytest.raises(ValueError, match="distal cylinder.*inside \\(0, 180\\)"):
        F.pistons([0.0, 30.0, 140.0])
    with pytest.raises(ValueError, match="distal cylinder"):
        F.joints_from_pistons([0.0, 0.0, 5.0])
    with pytest.raises(ValueError, match="distal cylinder"):
        F.training_set(3)
    # a phi0 that keeps the arm angle inside (0, 180) makes the same range valid again
    geometry = list(F.CYLINDER_GEOMETRY)
    geometry[2] = (7.0, 30.0, 20.0)
    monkeypatch.setattr(F, "CYLINDER_GEOMETRY", tuple(geometry))
    T = np.array([[0.0, 30.0, 120.0], [0.0, 30.0, 140.0]])
    np.testing.assert_allclose(F.joints_from_pistons(F.pistons(T)), T, atol=1e-9)


def test_embedding_orders_theta_c_r():
    T = F.random_test_set(5, seed=2)
    X = F.embed(T)
    assert X.shape == (5, 9)
    assert np.allclose(X[:, F.THETA], T) and np.allclose(X[:, F.PISTONS], F.pistons(T))
    assert np.allclose(X[:, F.TIP], F.tip(T))


def test_workspace_length_is_the_largest_tip_distance():
    ws = F.workspace_length()
    R = F.tip(F.grid_test_set(10))
    d = np.sqrt(((R[:, None] - R[None]) ** 2).sum(-1)).max()
    assert d <= ws + 1e-9 and ws < d + 1.0
    assert 140.0 < ws < 170.0                               # the paper's finger: 160 mm


def test_training_sets():
    for n in (3, 5, 10):
        axes, W = F.training_set(n)
        assert W.shape == (n, n, n, 9)
        assert [a[0] for a in axes] == [-15.0, 0.0, 0.0] and [a[-1] for a in axes] == [15.0, 90.0, 90.0]
        assert np.allclose(W[1, 2, 0, :3], [axes[0][1], axes[1][2], axes[2][0]])
    axes, W = F.training_set(4, "chebyshev")
    z = np.cos(np.pi / 8)
    assert np.allclose(axes[1][[0, -1]], [45 - 45 * z, 45 + 45 * z])
    with pytest.raises(ValueError):
        F.training_set(3, "uniform")


def test_search_margin_covers_the_joint_ranges():
    for nodes in F.NODE_KINDS:
        for n in (3, 6):
            net = F.build_psom(n, nodes)
            lo, hi = net.box
            span = F.JOINT_RANGES_DEG[:, 1] - F.JOINT_RANGES_DEG[:, 0]
            assert np.all(lo <= F.JOINT_RANGES_DEG[:, 0] - 0.1 * span + 1e-9)
            assert np.all(hi >= F.JOINT_RANGES_DEG[:, 1] + 0.1 * span - 1e-9)


def test_test_sets():
    G = F.grid_test_set()
    assert G.shape == (1000, 3) and np.allclose(G.min(0), F.JOINT_RANGES_DEG[:, 0])
    R1, R2 = F.random_test_set(500, 0), F.random_test_set(500, 0)
    assert R1.shape == (500, 3) and np.array_equal(R1, R2)
    assert np.all((R1 >= F.JOINT_RANGES_DEG[:, 0]) & (R1 <= F.JOINT_RANGES_DEG[:, 1]))


def test_ik_queries():
    r, theta, kind = F.ik_queries(100, np.random.default_rng(0), with_kind=True)
    assert r.shape == theta.shape == (100, 3)
    assert np.bincount(kind).tolist() == [34, 33, 33]
    assert np.allclose(F.tip(theta), r)
    lo, hi = F.JOINT_RANGES_DEG[:, 0], F.JOINT_RANGES_DEG[:, 1]
    assert np.all((theta >= lo) & (theta <= hi))
    border = theta[kind == 1]
    near = np.minimum(border - lo, hi - border) <= 0.02 * (hi - lo) + 1e-12
    assert np.all(near.any(axis=1))
    assert np.all(F.lever_arm(r[kind == 2]) < 8.0)
    r2, t2 = F.ik_queries(5, np.random.default_rng(0))
    assert r2.shape == (5, 3) and t2.shape == (5, 3)
    with pytest.raises(ValueError):
        F.ik_queries(0, np.random.default_rng(0))


def test_7d_embedding_and_benchmark_network():
    T = F.random_test_set(4, seed=5)
    X = F.finger_embedding_7d(T)
    assert X.shape == (4, 7) and len(F.EMBEDDING_7D) == 7
    assert np.allclose(X[:, 3:6], F.tip(T)) and np.allclose(X[:, 6], F.pistons(T)[:, 2])
    net = F.ik_psom_7d()
    assert net.shape == (4, 4, 5) and net.d == 7
    r, theta = F.ik_queries(60, np.random.default_rng(1))
    x = np.full((60, 7), np.nan)
    x[:, 3:6] = r
    res = net.complete(x, F.IK_WEIGHTS_7D)
    err = np.linalg.norm(F.tip(res.x[:, :3]) - r, axis=1)
    assert err.mean() < 0.3 and err.max() < 1.0


def test_changed_constants_are_followed_everywhere(monkeypatch):
    """README: change F.KAPPA / F.JOINT_RANGES_DEG / the proportions; nothing derived may stay stale."""
    import psom.robots.finger_eval as E

    ws0, links0 = F.workspace_length(), F.LINKS_MM
    ranges = np.array([[-10.0, 10.0], [10.0, 80.0], [5.0, 60.0]])
    monkeypatch.setattr(F, "JOINT_RANGES_DEG", ranges)
    lo, hi = ranges[:, 0], ranges[:, 1]
    # pistons: c = 0 at the (new) lower limits, the stroke from there, invertible
    assert [c.theta_min for c in F.CYLINDERS] == lo.tolist()
    np.testing.assert_allclose(F.pistons(lo), 0.0, atol=1e-12)
    T = F.random_test_set(50, seed=4)
    assert np.all((T >= lo) & (T <= hi))
    np.testing.assert_allclose(F.joints_from_pistons(F.pistons(T)), T, atol=1e-9)
    np.testing.assert_allclose(F.finger_embedding_7d(T)[:, 6], F.pistons(T)[:, 2])
    # node axes, training set, search box, test sets, benchmark queries
    axes, W = F.training_set(3)
    assert [a[0] for a in axes] == lo.tolist() and [a[-1] for a in axes] == hi.tolist()
    np.testing.assert_allclose(W[0, 0, 0, F.PISTONS], 0.0, atol=1e-12)
    net = F.build_psom(3, "chebyshev")
    assert np.all(net.box[0] <= lo - 0.1 * (hi - lo) + 1e-9) and np.all(net.box[1] >= hi + 0.1 * (hi - lo) - 1e-9)
    G = F.grid_test_set(4)
    assert np.allclose(G.min(0), lo) and np.allclose(G.max(0), hi)
    _, th = F.ik_queries(60, np.random.default_rng(1))
    assert np.all((th >= lo) & (th <= hi))
    # the workspace length follows without cache_clear()
    R = F.tip(F.grid_test_set(12))
    d = np.sqrt(((R[:, None] - R[None]) ** 2).sum(-1)).max()
    ws = F.workspace_length()
    assert d <= ws + 1e-9 and ws < d + 1.0 and abs(ws - ws0) > 5.0
    assert E.evaluate_psom(3, with_multiway=False)["workspace_mm"] == ws
    # the coupling
    monkeypatch.setattr(F, "KAPPA", 0.5)
    l1, l2, l3 = F.LINKS_MM
    np.testing.assert_allclose(F.tip(np.array([0.0, 10.0, 60.0])),
                               [l1 * np.cos(D10) + l2 * np.cos(D10 + D60) + l3 * np.cos(D10 + 1.5 * D60), 0.0,
                                -(l1 * np.sin(D10) + l2 * np.sin(D10 + D60) + l3 * np.sin(D10 + 1.5 * D60))], atol=1e-9)
    assert F.workspace_length() != ws
    # the proportions: LINKS_MM is derived from them; an assignment overrides until deleted
    monkeypatch.setattr(F, "SCALE", 1.0)
    monkeypatch.setattr(F, "HAND_LENGTH_MM", 200.0)
    assert np.allclose(F.LINKS_MM, [200.0 * f for f in F.INDEX_FRACTIONS])
    np.testing.assert_allclose(F.tip(np.zeros(3)), [200.0 * sum(F.INDEX_FRACTIONS), 0, 0])
    try:
        F.LINKS_MM = (50.0, 30.0, 20.0)
        np.testing.assert_allclose(F.tip(np.zeros(3)), [100.0, 0.0, 0.0], atol=1e-12)
    finally:
        del F.LINKS_MM
    np.testing.assert_allclose(F.tip(np.zeros(3)), [200.0 * sum(F.INDEX_FRACTIONS), 0, 0])
    monkeypatch.undo()
    assert F.LINKS_MM == links0 and F.workspace_length() == ws0
    assert [c.theta_min for c in F.CYLINDERS] == [-15.0, 0.0, 0.0]


D10, D60 = np.radians(10.0), np.radians(60.0)


@pytest.mark.parametrize("ranges", [
    [[15.0, -15.0], [0.0, 90.0], [0.0, 90.0]],       # reversed: numpy's "high - low < 0" from the test set
    [[-15.0, 15.0], [0.0, 90.0], [np.nan, 90.0]],    # not finite: an OverflowError
    [[-15.0, 15.0], [45.0, 45.0], [0.0, 90.0]],      # empty
])
def test_bad_joint_ranges_are_named(monkeypatch, ranges):
    monkeypatch.setattr(F, "JOINT_RANGES_DEG", np.array(ranges))
    for call in (F.random_test_set, F.grid_test_set, lambda: F.training_set(3), F.workspace_length,
                 lambda: F.pistons(np.zeros(3))):
        with pytest.raises(ValueError, match="JOINT_RANGES_DEG must hold finite"):
            call()


@pytest.mark.parametrize("links", [(50.0, -30.0, 20.0), (50.0, 30.0), (50.0, np.nan, 20.0), ("a", "b", "c")])
def test_bad_link_lengths_are_named(monkeypatch, links):
    # negative lengths gave a mirrored finger without a word, a wrong count an unpacking error
    monkeypatch.setattr(F, "LINKS_MM", links, raising=False)
    for call in (lambda: F.tip(np.zeros(3)), F.workspace_length, lambda: F.training_set(3)):
        with pytest.raises(ValueError, match="LINKS_MM must be three"):
            call()


@pytest.mark.parametrize("kappa, error", [(np.nan, ValueError), ("2/3", TypeError), (None, TypeError)])
def test_bad_kappa_is_named(monkeypatch, kappa, error):
    # a NaN coupling gave NaN fingertips (and a NaN training set) without a word
    monkeypatch.setattr(F, "KAPPA", kappa)
    for call in (lambda: F.tip(np.zeros(3)), F.workspace_length, lambda: F.training_set(3)):
        with pytest.raises(error, match="KAPPA"):
            call()


def test_other_kappa_is_followed(monkeypatch):
    monkeypatch.setattr(F, "KAPPA", 0.5)
    l1, l2, l3 = F.LINKS_MM
    # PIP 60 deg, DIP 30 deg, flexion 0: the tip by hand
    u = l1 + l2 * np.cos(np.radians(60)) + l3 * np.cos(np.radians(90))
    w = l2 * np.sin(np.radians(60)) + l3 * np.sin(np.radians(90))
    np.testing.assert_allclose(F.tip([0.0, 0.0, 60.0]), [u, 0.0, -w], atol=1e-9)


@pytest.mark.parametrize("geometry", [
    ((0.0, 36.0, 90.0), (10.0, 40.0, 40.0), (7.0, 30.0, 50.0)),     # zero arm: every stroke 0, NaN joints back
    ((-8.0, 36.0, 90.0), (10.0, 40.0, 40.0), (7.0, 30.0, 50.0)),    # negative arm: a reversed stroke
    ((8.0, 36.0, 90.0), (10.0, 40.0, 40.0)),                        # two cylinders: two piston columns
    ((8.0, 36.0, np.nan), (10.0, 40.0, 40.0), (7.0, 30.0, 50.0)),
    "abc",
])
def test_bad_cylinder_geometry_is_named(monkeypatch, geometry):
    monkeypatch.setattr(F, "CYLINDER_GEOMETRY", geometry)
    for call in (lambda: F.pistons(np.zeros(3)), lambda: F.joints_from_pistons(np.zeros(3)),
                 lambda: F.training_set(3)):
        with pytest.raises(ValueError, match="CYLINDER_GEOMETRY must be three"):
            call()


def test_assigned_cylinders_are_checked(monkeypatch):
    good = F.CYLINDERS
    monkeypatch.setattr(F, "CYLINDERS", good[:2], raising=False)
    with pytest.raises(ValueError, match="CYLINDERS must be three"):
        F.pistons(np.zeros(3))
    monkeypatch.setattr(F, "CYLINDERS", (F.Cylinder(0.0, 36.0, 90.0, -15.0),) + good[1:], raising=False)
    with pytest.raises(ValueError, match="CYLINDERS must be three"):
        F.joints_from_pistons(np.zeros(3))


def test_other_cylinder_geometry_round_trips(monkeypatch):
    monkeypatch.setattr(F, "CYLINDER_GEOMETRY", ((12.0, 30.0, 80.0), (9.0, 45.0, 45.0), (6.0, 25.0, 60.0)))
    theta = np.array([[-10.0, 20.0, 70.0], [5.0, 80.0, 10.0]])
    c = F.pistons(theta)
    # law of cosines by hand for the flexion cylinder, zero at the lower limit 0 deg
    ell = lambda t: np.sqrt(9.0 ** 2 + 45.0 ** 2 - 2 * 9.0 * 45.0 * np.cos(np.radians(45.0 + t)))
    np.testing.assert_allclose(c[:, 1], ell(theta[:, 1]) - ell(0.0))
    np.testing.assert_allclose(F.joints_from_pistons(c), theta, atol=1e-9)


def test_test_set_sizes_are_checked():
    rng = np.random.default_rng(0)
    with pytest.raises(TypeError, match="n must be an integer"):
        F.ik_queries(2.5, rng)                     # was 2 queries without a word
    with pytest.raises(ValueError, match="n must be >= 1"):
        F.random_test_set(-1)                      # numpy's "negative dimensions"
    with pytest.raises(ValueError, match="seed must be >= 0"):
        F.random_test_set(5, seed=-1)              # numpy's "expected non-negative integer"
    with pytest.raises(ValueError, match="k must be >= 2"):
        F.grid_test_set(1)                         # one point at the lower limits
    assert F.random_joints(0, rng).shape == (0, 3)
    assert F.grid_test_set(2).shape == (8, 3)
