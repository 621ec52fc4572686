"""grefit.posture: the five finger PSOMs against the hand model's forward kinematics."""

import numpy as np
import pytest

from grefit.evaluation import random_test_postures
from grefit.hand import HandModel
from grefit.posture import HandPosture, PostureTracker, finger_joint_index, mono_couple
from grefit.rig import default_palm_pose, default_rig


@pytest.fixture(scope="module")
def hand():
    return HandModel()


@pytest.fixture(scope="module")
def placed(hand):
    return HandPosture(hand, rig=default_rig(), palm_pose=default_palm_pose(), tip_depth_mix=0.4)


def test_grid_is_the_papers_4x4x5_and_passes_through_fk(hand):
    hp = HandPosture(hand)
    assert len(hp.nets) == 5
    for f, net in enumerate(hp.nets):
        assert net.shape == (4, 4, 5)
        nodes = net._node_s  # (80, 3) free joints, degrees
        a4 = hp.digit_angles(f, nodes)
        tips = 1000.0 * hand.finger_tip(hp.fingers[f], a4)
        assert np.allclose(net.weights.reshape(-1, net.d)[:, :3], tips)
        assert np.allclose(net.weights.reshape(-1, net.d)[:, 3:7], a4)
        # Chebyshev zeros strictly inside the joint ranges
        lim = hand.limits_deg[finger_joint_index(f)[:3]]
        for a, (lo, hi) in zip(net.axes, lim):
            assert lo < a[0] and a[-1] < hi


def test_psom_stage_accuracy_against_fk(hand):
    """True 3-D fingertips in, forward kinematics of the recovered angles out (the paper's measure)."""
    hp = HandPosture(hand)
    angles = random_test_postures(400, 11, hand)
    tips = hand.fingertips(angles)
    res = hp.solve(tips)
    err = 1000.0 * np.linalg.norm(res.tips_hand - tips, axis=2)
    assert err.mean() < 0.3 and err.max() < 2.0
    assert np.abs(res.angles_deg - angles).mean() < 1.0
    # within the limits and coupled, always
    assert hand.within_limits(res.angles_deg).all()
    assert hand.is_coupled(res.angles_deg).all()
    assert res.found.all() and not res.rejected.any()
    assert np.all(res.residual < 2.0)


@pytest.mark.parametrize("length", [150.0, 230.0])
def test_psom_stage_scales_with_the_hand(length):
    """Another hand size: its own PSOMs, its own fingertips; the error scales with the hand."""
    small = HandModel(length)
    hp = HandPosture(small)
    angles = random_test_postures(300, 12, small)
    tips = small.fingertips(angles)
    res = hp.solve(tips)
    err = 1000.0 * np.linalg.norm(res.tips_hand - tips, axis=2)
    assert err.mean() < 0.3 * length / 185.0 and err.max() < 2.0 * length / 185.0
    assert small.within_limits(res.angles_deg).all() and small.is_coupled(res.angles_deg).all()
    assert res.found.all()


def test_chebyshev_beats_equidistant(hand):
    angles = random_test_postures(300, 5, hand)
    tips = hand.fingertips(angles)
    errs = {}
    for kind in ("chebyshev", "equidistant"):
        res = HandPosture(hand, node_kind=kind).solve(tips)
        errs[kind] = np.linalg.norm(res.tips_hand - tips, axis=2).mean()
    assert errs["chebyshev"] < errs["equidistant"]


def test_single_and_batch_agree(hand):
    hp = HandPosture(hand)
    angles = random_test_postures(4, 2, hand)
    tips = hand.fingertips(angles)
    batch = hp.solve(tips)
    one = hp.solve(tips[2])
    assert one.angles_deg.shape == (20,)
    assert np.allclose(one.angles_deg, batch.angles_deg[2], atol=1e-6)


def test_observed_point_embedding(hand, placed):
    """Stereo-observed points (k = 0.4) map back to the postures that produced them."""
    angles = random_test_postures(200, 3, hand)
    tips = hand.fingertips(angles)
    obs = np.stack([placed.observed_point(f, angles[:, 4 * f:4 * f + 3], tips[:, f]) for f in range(5)], axis=1)
    # the observed point lies on the tip's line of sight, between the depths of the tip and its cap's centre
    pose = default_palm_pose()
    t_c, o_c = pose.apply(tips), pose.apply(obs)
    cos = np.sum(t_c * o_c, axis=2) / np.linalg.norm(t_c, axis=2) / np.linalg.norm(o_c, axis=2)
    assert np.all(cos > 1 - 1e-9)
    frames = hand.forward(angles)
    axis = np.stack([frames[:, 1 + 3 * f + 2, :3, 1] for f in range(5)], axis=1)
    radius = np.array([hand.radii[f][-1] for f in placed.fingers])
    c_c = pose.apply(tips - radius[None, :, None] * axis)
    lo = np.minimum(t_c[..., 2], c_c[..., 2]) - 1e-12
    hi = np.maximum(t_c[..., 2], c_c[..., 2]) + 1e-12
    assert np.all((o_c[..., 2] >= lo) & (o_c[..., 2] <= hi))
    res = placed.solve_observed(obs)
    err = 1000.0 * np.linalg.norm(res.tips_hand - tips, axis=2)
    assert err.mean() < 0.3 and np.all(res.residual[res.found] < 2.0)
    # with k = 0 the observed point is the fingertip itself
    hp0 = HandPosture(hand, rig=default_rig(), palm_pose=pose, tip_depth_mix=0.0)
    obs0 = np.stack([hp0.observed_point(f, angles[:, 4 * f:4 * f + 3], tips[:, f]) for f in range(5)], axis=1)
    assert np.allclose(obs0, tips)


def test_fused_query_weighs_both_measurements(hand, placed):
    """solve_fused: the fingertip and the stereo-observed point of one tip in one best match."""
    angles = random_test_postures(100, 4, hand)
    tips = hand.fingertips(angles)
    obs = np.stack([placed.observed_point(f, angles[:, 4 * f:4 * f + 3], tips[:, f]) for f in range(5)], axis=1)
    both = placed.solve_fused(np.concatenate([tips, obs], axis=2))
    err = 1000.0 * np.linalg.norm(both.tips_hand - tips, axis=2)
    assert both.found.all() and err.mean() < 0.3
    # without an observed point (NaN), or at weight 0, it is the fingertip query itself
    alone = placed.solve(tips)
    for q, w in ((np.concatenate([tips, np.full_like(obs, np.nan)], axis=2), 0.25),
                 (np.concatenate([tips, obs], axis=2), 0.0)):
        np.testing.assert_allclose(placed.solve_fused(q, observed_weight=w).angles_deg, alone.angles_deg, atol=1e-9)
    # a fingertip 3 mm too far from the camera, its observed point right: the answer lands in between,
    # nearer the fingertip at weight 1/4 than at 1 (both stay within the digit's reach)
    pose = default_palm_pose()
    ray = pose.apply(tips) / np.linalg.norm(pose.apply(tips), axis=2, keepdims=True)
    far = tips + 0.003 * (ray @ pose.R)
    q = np.concatenate([far, obs], axis=2)
    d = {w: 1000.0 * np.linalg.norm(placed.solve_fused(q, observed_weight=w).tips_hand - tips, axis=2)
         for w in (0.25, 1.0)}
    assert np.median(d[1.0]) < np.median(d[0.25]) < 2.9
    with pytest.raises(ValueError, match="points_hand"):
        placed.solve_fused(tips)
    with pytest.raises(ValueError, match="observed_weight"):
        placed.solve_fused(q, observed_weight=-1.0)
    with pytest.raises(ValueError, match="rig and palm_pose"):
        HandPosture(hand).solve_fused(q)


def test_mono_pixels_under_the_tendon_coupling(hand, placed):
    rig, pose = default_rig(), default_palm_pose()
    angles = random_test_postures(200, 4, hand, mono=True)
    assert np.allclose(mono_couple(angles, hand.limits_deg), angles)
    tips = hand.fingertips(angles)
    px = rig.project(pose.apply(tips).reshape(-1, 3), "left").reshape(-1, 5, 2)
    res = placed.solve_mono(px)
    err = 1000.0 * np.linalg.norm(res.tips_hand - tips, axis=2)
    # a line of sight can cross a curling finger's workspace twice: most tips exact, some on the other branch
    assert np.median(err) < 1.0
    assert np.mean(err < 2.0) > 0.7
    assert np.nanmedian(res.residual) < 1.0  # pixels


def test_mono_flags_digits_whose_pixel_another_flexion_fits(hand, placed):
    """The other branch's answers were reported with confidence 0.99; now they are flagged ambiguous, confidence halved."""
    rig, pose = default_rig(), default_palm_pose()
    angles = random_test_postures(120, 14, hand, mono=True)
    tips = hand.fingertips(angles)
    px = rig.project(pose.apply(tips).reshape(-1, 3), "left").reshape(-1, 5, 2)
    res = placed.solve_mono(px)
    err = 1000.0 * np.linalg.norm(res.tips_hand - tips, axis=2)
    assert np.mean(err > 5.0) > 0.05  # the ambiguity is real on this draw
    assert np.all(res.ambiguous[err > 10.0]) and np.mean(res.ambiguous[err > 5.0]) > 0.95  # the wrong branch's
    assert np.mean(res.ambiguous[err <= 5.0]) < 0.35  # most right ones are not
    assert np.mean(err[~res.ambiguous]) < 1.0
    # the flag halves the residual's confidence
    sigma = 3.0
    conf = np.exp(-0.5 * (res.residual / sigma) ** 2)
    np.testing.assert_allclose(res.confidence, np.where(res.ambiguous, 0.5, 1.0) * conf)
    # stereo input is never ambiguous
    assert not placed.solve(tips).ambiguous.any()


def test_unreachable_measurement_is_rejected_and_held(hand, placed):
    angles = random_test_postures(3, 6, hand)
    tips = hand.fingertips(angles)
    obs = np.stack([placed.observed_point(f, angles[:, 4 * f:4 * f + 3], tips[:, f]) for f in range(5)], axis=1)
    obs[1, 2] += [0.0, 0.0, 0.08]  # 8 cm off the middle finger's workspace
    prev = hand.couple(np.full(20, 10.0))
    res = placed.solve_observed(obs, prev_angles=prev)
    assert res.rejected[1, 2] and not res.found[1, 2] and res.confidence[1, 2] == 0
    assert np.allclose(res.angles_deg[1, 8:12], prev[8:12])
    assert res.found.sum() == 14


def test_tracker_warm_start_and_held_digits(hand, placed):
    angles = random_test_postures(6, 8, hand)
    tips = hand.fingertips(angles)
    obs = np.stack([placed.observed_point(f, angles[:, 4 * f:4 * f + 3], tips[:, f]) for f in range(5)], axis=1)
    found = np.ones((6, 5), bool)
    found[2:5, 3] = False  # the ring fingertip is lost for three frames
    obs[~found] = np.nan
    tr = PostureTracker(placed, mode="observed")
    res = tr.update(obs[:4], found[:4])
    res2 = tr.update(obs[4:], found[4:])
    ring = finger_joint_index(3)
    assert np.allclose(res.angles_deg[2, ring], res.angles_deg[1, ring])
    assert np.allclose(res.angles_deg[3, ring], res.angles_deg[1, ring])
    assert np.allclose(res2.angles_deg[0, ring], res.angles_deg[1, ring])
    assert not res.found[2:, 3].any() and not res2.found[0, 3] and res2.found[1, 3]
    assert np.allclose(res2.angles_deg[1, ring], angles[5, ring], atol=1.0)
    # the state survives a checkpoint round trip
    state = tr.state()
    tr2 = PostureTracker(placed, mode="observed")
    tr2.set_state(state)
    assert np.allclose(tr2.last_angles, tr.last_angles) and np.allclose(tr2.last_s, tr.last_s)


def test_tracker_answers_do_not_depend_on_the_batching(hand):
    from grefit.synth import smooth_trajectory

    posture = HandPosture(hand)
    angles = smooth_trajectory(24, fps=30.0, rng=np.random.default_rng(4), hand=hand)
    tips = hand.fingertips(angles) + np.random.default_rng(5).normal(0.0, 0.002, (24, 5, 3))  # 2 mm noise
    found = np.ones((24, 5), bool)
    found[9:12, 0] = False
    runs = []
    for size in (1, 5, 24):
        tr = PostureTracker(posture)
        parts = [tr.update(tips[i:i + size], found[i:i + size]) for i in range(0, 24, size)]
        runs.append(np.concatenate([r.angles_deg for r in parts]))
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-9)
    np.testing.assert_allclose(runs[2], runs[0], atol=1e-9)
    # two starts per digit: never a worse residual than the cold start (the best-match node) alone
    cold = posture.solve(tips, found=found, max_restarts=0)
    res = PostureTracker(posture).update(tips, found)
    both = cold.found & res.found
    assert np.all(res.residual[both] <= cold.residual[both] + 1e-12)


def test_tracker_gives_up_no_tip_that_the_full_search_finds(hand, placed):
    """The tracker's two quick searches (no restarts) rejected mono tips that solve_mono recovers: exact pixels of
    independent coupled postures came back found = False for 11 of 63 tips (grefit process --mono --labels)."""
    rig, pose = default_rig(), default_palm_pose()
    angles = random_test_postures(40, 4, hand, mono=True)
    tips = hand.fingertips(angles)
    px = rig.project(pose.apply(tips).reshape(-1, 3), "left").reshape(-1, 5, 2)
    full = placed.solve_mono(px)
    assert full.found.all()
    res = PostureTracker(placed, mode="mono").update(px, np.ones((40, 5), bool))
    assert res.found.all()
    assert np.median(res.residual) < 0.5  # pixels: exact pixels are fitted, not merely accepted
    # and the rescue does not tie the answers to the batching
    tr = PostureTracker(placed, mode="mono")
    parts = np.concatenate([tr.update(px[i:i + 7], np.ones((len(px[i:i + 7]), 5), bool)).angles_deg
                            for i in range(0, 40, 7)])
    np.testing.assert_allclose(parts, res.angles_deg, atol=1e-9)


def test_bad_arguments(hand):
    with pytest.raises(ValueError):
        HandPosture(hand, node_kind="random")
    with pytest.raises(ValueError):
        HandPosture(hand).solve(np.zeros((4, 3)))
    with pytest.raises(ValueError):
        HandPosture(hand).solve_mono(np.zeros((5, 2)))
    with pytest.raises(ValueError):
        PostureTracker(HandPosture(hand), mode="x")


@pytest.mark.parametrize("nodes", [(4, 4, 5.5), "445", (4, 4), (4, 4, 1), (4, 4, True)])
def test_node_counts_must_be_three_whole_numbers(hand, nodes):
    # (4, 4, 5.5) was built as (4, 4, 5) and the string "445" as (4, 4, 5)
    with pytest.raises(ValueError, match="nodes must be three whole counts >= 2"):
        HandPosture(hand, nodes=nodes)


def test_mono_couple_checks_its_shapes(hand):
    with pytest.raises(ValueError, match=r"angles_deg must have shape \(20,\) or \(B, 20\), got \(19,\)"):
        mono_couple(np.zeros(19), hand.limits_deg)
    with pytest.raises(ValueError, match=r"limits_deg must have shape \(20, 2\)"):
        mono_couple(np.zeros(20), hand.limits_deg[:, 0])


def test_held_digits_stay_within_the_limits(hand):
    post = HandPosture(hand)
    tips = hand.fingertips(np.zeros(20))
    tips[2] = np.nan  # the middle finger not found: it holds prev_angles, which were returned as given
    bad = np.zeros(20)
    bad[10] = 200.0
    with pytest.raises(ValueError, match=r"prev_angles must lie within the joint limits: middle_pip_flex is 200"):
        post.solve(tips, prev_angles=bad)
    held = hand.couple(np.full(20, 10.0))
    res = post.solve(tips, prev_angles=held)
    assert not res.found[2] and np.array_equal(res.angles_deg[8:12], held[8:12])


def test_tracker_takes_one_frame_unbatched(hand):
    angles = random_test_postures(3, 11, hand)
    tips = hand.fingertips(angles)
    batched = PostureTracker(HandPosture(hand)).update(tips, np.ones((3, 5), bool))
    one = PostureTracker(HandPosture(hand))
    # a (5, 3) frame ended in numpy's concatenate error; it is a batch of one, answered unbatched
    for b in range(3):
        res = one.update(tips[b], np.ones(5, bool))
        assert res.angles_deg.shape == (20,) and res.found.shape == (5,) and res.s.shape == (5, 3)
        np.testing.assert_allclose(res.angles_deg, batched.angles_deg[b], atol=1e-9)
        np.testing.assert_allclose(res.tips_hand, tips[b], atol=2e-3)  # metres: the FK of the answer is the input


def test_the_search_box_is_the_joint_limits_on_every_axis(hand):
    # one margin for all three axes (the 4-node axes') let the 5-node axis' search stray beyond its limits and be
    # clipped back: a thumb of bench_posture's seed 2 ended 0.70 mm off under the thorough search, 0.04 by default
    from grefit.evaluation import random_test_postures

    hp = HandPosture(hand)
    lo, hi = hp.net.box
    np.testing.assert_allclose(lo, 0.0, atol=1e-12)
    np.testing.assert_allclose(hi, 1.0, atol=1e-12)
    tips = hand.fingertips(random_test_postures(1000, 2, hand)[77])
    thorough = HandPosture(hand, search={"max_iter": 50, "tol": 1e-10, "max_restarts": 4, "restart_cost": 1e-8})
    for solver in (hp, thorough):
        err = 1000 * np.linalg.norm(solver.solve(tips).tips_hand - tips, axis=1)
        assert err.max() < 0.31, err
