"""Synthetic postures, trajectories, labels and visibility."""

import numpy as np
import pytest

from grefit.hand import FINGERS, JOINT_NAMES, HandModel, segment_index
from grefit.render import Renderer
from grefit.rig import default_palm_pose, default_rig
from grefit.synth import GESTURES, gesture, random_postures, render_stereo, smooth_trajectory

HAND = HandModel()


@pytest.fixture(scope="module")
def renderer():
    return Renderer()


def test_random_postures_uniform_within_limits():
    rng = np.random.default_rng(0)
    free = random_postures(4000, rng, coupled=False)
    lo, hi = HAND.limits_deg.T
    assert free.shape == (4000, 20) and HAND.within_limits(free).all()
    np.testing.assert_allclose(free.mean(0), (lo + hi) / 2, atol=0.05 * (hi - lo).max())
    np.testing.assert_allclose(free.std(0), (hi - lo) / np.sqrt(12), rtol=0.06)
    coupled = random_postures(500, np.random.default_rng(1))
    assert HAND.within_limits(coupled).all() and HAND.is_coupled(coupled).all()
    np.testing.assert_array_equal(random_postures(3, np.random.default_rng(5)), random_postures(3, np.random.default_rng(5)))


def test_gestures_are_valid():
    assert {"open", "fist", "point", "pinch"} <= set(GESTURES)
    for name, g in GESTURES.items():
        assert g.shape == (20,)
        assert HAND.within_limits(g) and HAND.is_coupled(g), name
    tips = HAND.fingertips(GESTURES["pinch"])
    assert np.linalg.norm(tips[0] - tips[1]) < 0.02  # thumb and index tips meet
    fist = HAND.fingertips(GESTURES["fist"])
    assert np.all(np.linalg.norm(fist[1:] - [0, 0.06, 0], axis=1) < 0.05)  # curled into the palm


def test_smooth_trajectory():
    fps = 30.0
    tr = smooth_trajectory(150, np.random.default_rng(2), fps=fps)
    assert tr.shape == (150, 20)
    assert HAND.within_limits(tr).all() and HAND.is_coupled(tr).all()
    speed = np.abs(np.diff(tr, axis=0)).max() * fps  # deg/s
    assert speed < 400
    accel = np.abs(np.diff(tr, 2, axis=0)).max() * fps**2
    assert accel < 8000
    assert tr.std(0).max() > 10  # it moves
    np.testing.assert_array_equal(tr, smooth_trajectory(150, np.random.default_rng(2), fps=fps))


def test_labels_match_projection(renderer):
    rig, palm = default_rig(), default_palm_pose()
    a = GESTURES["relaxed"]
    left, right, lab = render_stereo(a, rig, palm, renderer=renderer)
    assert left.shape == right.shape == (480, 640, 3)
    tips = palm.R @ HAND.fingertips(a).T + palm.t[:, None]
    np.testing.assert_allclose(lab["fingertips_cam"], tips.T, atol=1e-12)
    import cv2

    for view, key in (("left", "pixels_left"), ("right", "pixels_right")):
        rvec = cv2.Rodrigues(rig.extrinsics(view)[0])[0]
        px, _ = cv2.projectPoints(tips.T, rvec, rig.extrinsics(view)[1], rig.K(view), rig.D(view))
        np.testing.assert_allclose(lab[key], px.reshape(-1, 2), atol=1e-9)
    np.testing.assert_array_equal(lab["angles_deg"], a)
    assert lab["visible"].dtype == bool and lab["visible"].all() and lab["visible_right"].all()
    np.testing.assert_array_equal(lab["palm_pose"]["t"], palm.t)


def sight_line_clearance(cam_centre, tip, segments, skip, radius):
    """Smallest distance, minus the segment's ``radius(r_min, r_max)``, from the camera->tip line to another segment's axis."""
    s = np.linspace(0.0, 1.0, 400)[:, None]
    end = tip + (cam_centre - tip) * 0.004 / np.linalg.norm(cam_centre - tip)  # stop 4 mm short of the tip
    line = cam_centre + s * (end - cam_centre)
    best = np.inf
    for k, (a, b, r_min, r_max) in enumerate(segments):
        if k in skip:
            continue
        ab = b - a
        t = np.clip(((line - a) @ ab) / (ab @ ab), 0, 1)
        d = np.linalg.norm(line - (a + t[:, None] * ab), axis=1).min()
        best = min(best, d - radius(r_min, r_max))
    return best


def phalanx_axes(a, palm):
    """(start, end, min radius, max radius) of each phalanx, left camera frame."""
    F = HAND.forward(a)[0]
    out = {}
    for d, f in enumerate(FINGERS):
        lengths = list(HAND.segment_lengths[f].values())[1:]
        for k in range(3):
            s = segment_index(f, k)
            start = F[s, :3, 3]
            end = start + lengths[k] * F[s, :3, 1]
            r = HAND.radii[f][k:k + 2]
            out[s] = (palm.apply(start), palm.apply(end), r.min(), r.max())
    return out


def test_fist_visibility(renderer):
    rig, palm = default_rig(), default_palm_pose()
    a = GESTURES["fist"]
    _, _, lab = render_stereo(a, rig, palm, renderer=renderer)
    expect = np.array([True, False, False, False, False])  # only the thumb, lying over the fingers, is seen
    np.testing.assert_array_equal(lab["visible"], expect)
    np.testing.assert_array_equal(lab["visible_right"], expect)
    # independent check from the bone axes: a covered tip's line of sight passes through
    # another phalanx; the thumb's sight line clears every phalanx
    axes = phalanx_axes(a, palm)
    segs = [axes[k] for k in sorted(axes)]
    keys = sorted(axes)
    for view in ("left", "right"):
        c = rig.camera_center(view)
        for d, f in enumerate(FINGERS):
            own = {keys.index(segment_index(f, 2))}
            tip = lab["fingertips_cam"][d]
            if expect[d]:  # clear of every other phalanx's outer surface
                assert sight_line_clearance(c, tip, segs, own, max) > 0.0, (view, f)
            else:  # passes inside another phalanx
                assert sight_line_clearance(c, tip, segs, own, min) < -0.001, (view, f)


def test_open_hand_all_visible_and_offscreen_not(renderer):
    rig, palm = default_rig(), default_palm_pose()
    _, _, lab = render_stereo(GESTURES["open"], rig, palm, renderer=renderer)
    assert lab["visible"].all() and lab["visible_right"].all()
    from grefit.rig import PalmPose

    far_left = PalmPose(palm.R, palm.t + [-0.3, 0, 0])  # out of both images
    _, _, lab = render_stereo(GESTURES["open"], rig, far_left, renderer=renderer)
    assert not lab["visible"].any() and not lab["visible_right"].any()


def test_joint_names_cover_postures():
    assert len(JOINT_NAMES) == random_postures(1, np.random.default_rng(0)).shape[1]


def test_synth_arguments_are_checked():
    rng = np.random.default_rng(0)
    for bad in (2.5, -1, "3", True):  # 2.5 was cut to 2, -1 a numpy error
        with pytest.raises(ValueError, match="n must be"):
            random_postures(bad, rng)
        with pytest.raises(ValueError, match="n_frames must be"):
            smooth_trajectory(bad, rng)
    for fps in (0, -30.0, float("nan")):  # 0: ZeroDivisionError; -30: one frozen key posture
        with pytest.raises(ValueError, match="fps must be positive"):
            smooth_trajectory(5, rng, fps=fps)
    for interval in ((0.0, 0.0), (1.0, 0.5), (1.0,)):  # (0, 0) never reached the end of the clip
        with pytest.raises(ValueError, match="key_interval_s"):
            smooth_trajectory(5, rng, key_interval_s=interval)
    with pytest.raises(ValueError, match="p_gesture"):
        smooth_trajectory(5, rng, p_gesture=1.5)
    with pytest.raises(ValueError, match="unknown joint or finger name.*index_pip"):
        gesture(index_pip=30.0)  # was "tuple.index(x): x not in tuple"
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator or a seed"):
        random_postures(3, None)


def test_an_integer_seed_is_its_generator():
    # a seed stands for default_rng(seed): the same draws; it was an AttributeError
    assert np.array_equal(random_postures(4, 7), random_postures(4, np.random.default_rng(7)))
    assert np.array_equal(smooth_trajectory(20, 3), smooth_trajectory(20, np.random.default_rng(3)))
    assert random_postures(3.0, 0).shape == (3, 20) and random_postures(0, 0).shape == (0, 20)


def test_a_whole_float_seed_is_that_integer_seed():
    # RenderStyle took seed 3.0 while the other seeded functions refused it; a fraction stays refused
    assert np.array_equal(random_postures(4, 3.0), random_postures(4, 3))
    assert np.array_equal(random_postures(4, np.int64(3)), random_postures(4, np.array(3)))
    for bad in (3.5, -1, True, "3"):
        with pytest.raises(TypeError, match="rng must be a numpy.random.Generator or a seed"):
            random_postures(2, bad)
