"""Bad input to the grefit library API: a clear ValueError / TypeError naming the argument, never a silent wrong answer."""

import numpy as np
import pytest

from grefit.detect.common import Detections, as_batch
from grefit.hand import HandModel
from grefit.rig import PalmPose, StereoRig, default_palm_pose, default_rig

HAND = HandModel()


# -- grefit.hand ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["fingertips", "forward", "keypoints"])
def test_hand_fk_refuses_3d_batches_instead_of_flattening(method):
    # (2, 3, 20) came back as 6 postures, the batch shape lost
    with pytest.raises(ValueError, match=r"angles_deg must have shape \(20,\) or \(B, 20\), got \(2, 3, 20\)"):
        getattr(HAND, method)(np.zeros((2, 3, 20)))
    with pytest.raises(ValueError, match="angles4_deg"):
        HAND.finger_tip("index", np.zeros((2, 3, 4)))


@pytest.mark.parametrize("bad", [["1"] * 20, np.zeros(20, complex), np.array([None] * 20)])
def test_hand_refuses_strings_complex_and_objects(bad):
    # ["1", ...] was parsed as numbers, complex angles lost their imaginary part with only a warning
    for method in ("fingertips", "clip", "couple", "within_limits"):
        with pytest.raises(TypeError, match="angles_deg must be an array of numbers"):
            getattr(HAND, method)(bad)


@pytest.mark.parametrize("method", ["clip", "couple", "within_limits", "is_coupled"])
def test_hand_angle_utilities_check_shape_and_nan(method):
    m = getattr(HAND, method)
    for bad in (np.zeros(19), np.zeros((2, 21)), 0.0):  # clip(0.0) broadcast to a (20,) answer
        with pytest.raises(ValueError, match=r"angles_deg must have shape \(\.\.\., 20\)"):
            m(bad)
    with pytest.raises(ValueError, match="angles_deg holds NaN"):
        m(np.full(20, np.nan))
    # valid input: single and batch answers agree
    a = np.random.default_rng(0).uniform(-10, 100, (3, 20))
    np.testing.assert_array_equal(np.asarray(m(a))[1], m(a[1]))


def test_hand_length_must_be_a_number():
    with pytest.raises(TypeError, match="hand_length_mm"):
        HandModel("abc")
    with pytest.raises(TypeError, match="hand_length_mm"):
        HandModel(None)
    # a length in metres built a hand a fifth of a millimetre long, fingertips and all
    with pytest.raises(ValueError, match=r"hand_length_mm is in millimetres .* got 0.185"):
        HandModel(0.185)
    # centimetres, a unit slip, a string: refused too (a review)
    for bad in (18.5, 1e6):
        with pytest.raises(ValueError, match="hand_length_mm is in millimetres"):
            HandModel(bad)
    with pytest.raises(TypeError, match="hand_length_mm"):
        HandModel("185")
    assert HandModel(50.0).hand_length_mm == 50.0 and HandModel(1000).hand_length_mm == 1000.0


# -- grefit.rig -----------------------------------------------------------------------------------------------


def _rig_args(**kw):
    r = default_rig()
    d = dict(K1=r.K1, D1=r.D1, K2=r.K2, D2=r.D2, R=r.R, T=r.T, image_size=r.image_size)
    d.update(kw)
    return d


@pytest.mark.parametrize("size", ["640x480", None, (640, 480, 3), (640.5, 480), (np.inf, 480), (0, 480), ("640", 480)])
def test_rig_image_size_is_checked(size):
    # "640x480" and (640, 480, 3) died unpacking, inf in int(), and 640.5 was cut to 640
    with pytest.raises(ValueError, match="image_size"):
        StereoRig(**_rig_args(image_size=size))
    assert StereoRig(**_rig_args(image_size=(640.0, 480))).image_size == (640, 480)


@pytest.mark.parametrize("name", ["K1", "D2", "R", "T"])
def test_rig_matrices_must_be_numbers(name):
    with pytest.raises(TypeError, match=f"{name} must be an array of numbers"):
        StereoRig(**_rig_args(**{name: "abc"}))
    with pytest.raises(TypeError, match=name):
        StereoRig(**_rig_args(**{name: None}))


def test_project_refuses_3d_point_arrays():
    rig = default_rig()
    P = np.array([[0.0, 0.0, 0.4], [0.01, 0.02, 0.5]])
    with pytest.raises(ValueError, match=r"points_left_cam must have shape \(N, 3\)"):
        rig.project(np.stack([P, P]))  # was flattened to (4, 2)
    with pytest.raises(TypeError, match="points_left_cam"):
        rig.project("abc")
    assert rig.project(P[0]).shape == (1, 2)
    np.testing.assert_array_equal(rig.project(P)[1], rig.project(P[1])[0])


def test_palm_pose_inputs_are_named():
    with pytest.raises(ValueError, match=r"PalmPose.R must have shape \(3, 3\)"):
        PalmPose(np.eye(2), np.zeros(3))
    with pytest.raises(ValueError, match=r"PalmPose.t must have shape \(3,\)"):
        PalmPose(np.eye(3), np.zeros(2))
    with pytest.raises(TypeError, match="PalmPose.R"):
        PalmPose("abc", np.zeros(3))
    with pytest.raises(ValueError, match="PalmPose.R has non-finite"):
        PalmPose(np.full((3, 3), np.nan), np.zeros(3))
    with pytest.raises(ValueError, match="points_hand"):
        default_palm_pose().apply(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="palm pose needs"):
        PalmPose.from_dict({"R": "abc", "t": [0, 0, 0]})


# -- grefit.detect --------------------------------------------------------------------------------------------


def test_as_batch_names_images():
    img = np.zeros((480, 640, 3), np.uint8)
    with pytest.raises(ValueError, match="images must be one .* of one size"):
        as_batch([img, img[:10]])
    with pytest.raises(ValueError, match=r"images must be at least 96x96 pixels, got 0x0"):
        as_batch(img[:0, :0], min_size=96)
    assert as_batch(img[:, ::-1]).flags.c_contiguous and as_batch([img, img]).shape == (2, 480, 640, 3)


@pytest.fixture(scope="module")
def detectors():
    from grefit.detect import CNNDetector, LLMDetector

    return {"cnn": CNNDetector.load(), "llm": LLMDetector.load()}


@pytest.mark.parametrize("which", ["cnn", "llm"])
def test_detectors_small_and_empty_input(detectors, which):
    det = detectors[which]
    # an empty batch: empty Detections (the LLM died in np.stack)
    d = det.detect(np.zeros((0, 480, 640, 3), np.uint8))
    assert d.xy.shape == (0, 5, 2) and d.confidence.shape == (0, 5) and d.hand.shape == (0,)
    # images the crops do not fit in: a named error, not an OpenCV assertion or a broadcast error
    for shape in ((0, 0, 3), (1, 1, 3), (40, 60, 3)):
        with pytest.raises(ValueError, match="images must be at least"):
            det.detect(np.zeros(shape, np.uint8))


# -- grefit.render --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def renderer():
    from grefit.render import Renderer

    return Renderer()


def test_render_one_posture_and_typed_arguments(renderer):
    rig = default_rig()
    with pytest.raises(ValueError, match=r"angles_deg must have shape \(20,\): one posture"):
        renderer.render(np.zeros((2, 20)), rig)  # rendered the first posture only
    with pytest.raises(TypeError, match="rig must be a grefit.rig.StereoRig"):
        renderer.render(np.zeros(20), "data/rig.yaml")
    with pytest.raises(TypeError, match="palm_pose must be"):
        renderer.render(np.zeros(20), rig, palm_pose=np.eye(4))
    with pytest.raises(TypeError, match="style must be"):
        renderer.render(np.zeros(20), rig, style="noise")


def test_render_sizes_are_checked(renderer):
    from grefit.render import Renderer

    rig = default_rig()
    K = rig.K1
    for size in ((0, 0), (-5, 10)):
        with pytest.raises(ValueError, match="image_size must be two positive"):
            renderer.render_camera(np.zeros(20), K, np.eye(4), image_size=size)
    with pytest.raises(ValueError, match=r"image_size 100000x100000 is larger than this OpenGL can render"):
        renderer.render_camera(np.zeros(20), K, np.eye(4), image_size=(100000, 100000))
    with pytest.raises(ValueError, match="K must be a finite"):
        renderer.render_camera(np.zeros(20), np.eye(2), np.eye(4))
    with pytest.raises(ValueError, match="cam_from_hand must be a finite"):
        renderer.render_camera(np.zeros(20), K, np.eye(3))
    with pytest.raises(ValueError, match="width, height"):
        Renderer(0, 0)


# -- grefit.stereo / grefit.posture ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stereo():
    from grefit.stereo import TipStereo

    return TipStereo(default_rig())


def test_tip_stereo_checks_tips_and_images(stereo):
    L = np.zeros((4, 480, 640, 3), np.uint8)
    tips = np.full((4, 5, 2), 300.0)
    with pytest.raises(ValueError, match=r"tips_left_px must have shape .* \(4, n, 2\)"):
        stereo.measure(L, L, tips[:2])  # (2, 5, 2) for 4 pairs was reshaped into (4, 2.5, 2) / (4, n, 2)
    with pytest.raises(ValueError, match="tips_left_px"):
        stereo.measure(L, L, tips[0, :4])  # (4, 2) for 4 pairs: silently 4 pairs of one tip
    with pytest.raises(ValueError, match="must be uint8"):
        stereo.measure(L.astype(float) / 255, L.astype(float) / 255, tips)  # truncated to black
    with pytest.raises(ValueError, match=r"valid must have shape \(n,\) or \(B, n\)"):
        stereo.measure(L, L, tips, valid=np.ones(3, bool))
    with pytest.raises(ValueError, match="inward_px"):
        stereo.measure(L, L, tips, inward_px=np.ones(3))
    with pytest.raises(ValueError, match=r"valid must have shape"):
        stereo.triangulate_pairs(tips, tips, valid=np.ones(3, bool))
    assert stereo.triangulate_pairs(tips[:0], tips[:0]).points_cam.shape == (0, 5, 3)
    assert stereo.measure(L[:0], L[:0], tips[:0]).points_cam.shape == (0, 5, 3)


def test_tip_stereo_constructor_arguments():
    from grefit.stereo import TipStereo

    with pytest.raises(TypeError, match="rig must be a grefit.rig.StereoRig"):
        TipStereo(None)
    with pytest.raises(ValueError, match="depth_range"):
        TipStereo(default_rig(), depth_range="ab")


@pytest.fixture(scope="module")
def posture():
    from grefit.posture import HandPosture

    return HandPosture(HAND, rig=default_rig(), palm_pose=default_palm_pose())


def test_solve_optional_arguments_are_checked(posture):
    tips = HAND.fingertips(np.zeros((4, 20)))
    for kw, name in ((dict(found=np.ones(3, bool)), "found"), (dict(found=np.ones((2, 5), bool)), "found"),
                     (dict(prev_angles=np.zeros(19)), "prev_angles"), (dict(prev_angles=np.zeros((2, 20))), "prev_angles"),
                     (dict(s0=np.zeros(3)), "s0"), (dict(s0=np.zeros((2, 5, 3))), "s0")):
        with pytest.raises(ValueError, match=f"{name} must have shape"):
            posture.solve(tips, **kw)
    with pytest.raises(ValueError, match="prev_angles holds NaN"):
        posture.solve(tips, prev_angles=np.full(20, np.nan))
    # the accepted forms still broadcast
    a = posture.solve(tips, found=np.ones(5, bool), prev_angles=np.zeros(20)).angles_deg
    np.testing.assert_allclose(a, posture.solve(tips).angles_deg)


# -- grefit.pipeline ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pipeline(posture):
    from grefit.pipeline import Pipeline

    return Pipeline(default_rig(), default_palm_pose(), posture=posture, stereo_mode="tips")


def _dets(B):
    return Detections(np.full((B, 5, 2), 300.0), np.ones((B, 5)), np.ones(B, bool))


def test_pipeline_checks_batches(pipeline):
    L = np.zeros((4, 480, 640, 3), np.uint8)
    with pytest.raises(ValueError, match=r"frames must have shape \(B,\) = \(4,\)"):
        pipeline.process(np.arange(3), L, L, detections=_dets(4), right_detections=_dets(4), warm=False)
    with pytest.raises(ValueError, match="lefts and rights must hold as many images, got 4 and 3"):
        pipeline.process(np.arange(4), L, L[:3], detections=_dets(4), right_detections=_dets(4), warm=False)
    with pytest.raises(ValueError, match="detections must hold 4 frames"):
        pipeline.process(np.arange(4), L, L, detections=_dets(3), right_detections=_dets(4), warm=False)
    with pytest.raises(ValueError, match="right_detections must hold 4 frames"):
        pipeline.process(np.arange(4), L, L, detections=_dets(4), right_detections=_dets(3), warm=False)
    with pytest.raises(TypeError, match="detections must be grefit.detect.Detections"):
        pipeline.process(np.arange(4), L, L, detections=np.zeros((4, 5, 2)), right_detections=_dets(4), warm=False)
    with pytest.raises(ValueError, match=r"lefts must have shape \(B, H, W, 3\)"):
        pipeline.process([0], L[0], L[0], detections=_dets(1), right_detections=_dets(1), warm=False)
    # tips mode triangulated the detections through the 640x480 rig whatever the images' size
    with pytest.raises(ValueError, match="lefts are 320x240 but the rig is 640x480"):
        pipeline.process(np.arange(4), L[:, :240, :320], L[:, :240, :320], detections=_dets(4),
                         right_detections=_dets(4), warm=False)
    with pytest.raises(ValueError, match="lefts must be uint8"):
        pipeline.process(np.arange(4), L.astype(float), L, detections=_dets(4), right_detections=_dets(4), warm=False)
    res = pipeline.process(np.arange(0), L[:0], L[:0], detections=_dets(0), right_detections=_dets(0))
    assert res.angles_deg.shape == (0, 20) and res.tips_cam.shape == (0, 5, 3) and res.frames.shape == (0,)


def _tilted_rig():
    """A rig whose rectification is not the identity (rotation, distortion, two different cameras)."""
    import cv2

    K1 = np.array([[700.0, 0, 330], [0, 705, 250], [0, 0, 1]])
    K2 = np.array([[720.0, 0, 310], [0, 718, 235], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.01, -0.03, 0.02]))[0]
    return StereoRig(K1, [-0.2, 0.05, 0.001, -0.001, 0], K2, [-0.15, 0.03, -0.001, 0.002, 0], R,
                     [-0.08, 0.002, 0.003], (640, 480))


def test_tip_stereo_geometry_names_its_view_and_shapes():
    import cv2

    from grefit.stereo import TipStereo

    rig = _tilted_rig()
    st = TipStereo(rig)
    px = np.array([[100.0, 120.0], [500.0, 300.0]])
    rect = rig.rectify()
    ref = cv2.undistortPoints(px.reshape(-1, 1, 2), rig.K1, rig.D1, R=rect.R1, P=rect.P1).reshape(-1, 2)
    assert np.allclose(st.rectify_points(px, "left"), ref)
    # any view but "left" was rectified as the right camera without a word
    for bad in ("Left", "l", None):
        with pytest.raises(ValueError, match="view must be 'left' or 'right'"):
            st.rectify_points(px, bad)
        with pytest.raises(ValueError, match="view must be 'left' or 'right'"):
            rect.remap(np.zeros((480, 640), np.uint8), bad)
    # (4, 3) was reshaped into six pixels, (3, 2) into two points
    with pytest.raises(ValueError, match=r"px must have shape \(N, 2\)"):
        st.rectify_points(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"points_cam must have shape \(N, 3\)"):
        st.disparity_of(np.ones((3, 2)))
    with pytest.raises(ValueError, match="disparity must hold one number per point"):
        st.triangulate(px, [10.0, 20.0, 30.0])
    # one point as a flat row still works, and triangulate inverts disparity_of
    X = np.array([0.02, -0.01, 0.4])
    x = st.rectify_points(rig.project(X)[0])
    assert np.allclose(st.triangulate(x, st.disparity_of(X)), X, atol=1e-6)


def test_pipeline_refuses_a_posture_built_for_another_placement(posture):
    from grefit.pipeline import Pipeline
    from grefit.posture import mono_couple

    rig, pose = default_rig(), default_palm_pose()
    moved = PalmPose(pose.R, pose.t + np.array([0.03, 0.0, 0.05]))
    # the mono PSOMs' pixels are the default pose's projections: at the moved pose the answer was
    # tens of degrees off (or the tips rejected) without a word
    with pytest.raises(ValueError, match="built for another palm_pose"):
        Pipeline(rig, moved, mono=True, posture=posture)
    with pytest.raises(ValueError, match="built for another rig"):
        Pipeline(_tilted_rig(), pose, posture=posture)
    # equal placements loaded afresh are the same placement; built right, the moved pose's pixels give the angles
    assert Pipeline(default_rig(), default_palm_pose(), posture=posture).posture is posture
    angles = HAND.couple(mono_couple(np.array([[10.0, 10, 20, 0, 5, 20, 0, 0, 0, 30, 0, 0, 0, 10, 0, 0, 0, 5, 0, 0]]),
                                     HAND.limits_deg))
    px = rig.project(moved.apply(HAND.fingertips(angles)[0]))[None]
    res = Pipeline(rig, moved, mono=True).process([0], np.zeros((1, 480, 640, 3), np.uint8),
                                                  detections=Detections(px, np.ones((1, 5)), np.ones(1, bool)), warm=False)
    assert res.found.all() and np.abs(res.angles_deg - angles).max() < 3.0


def test_posed_scene_poses_one_posture():
    from grefit import mesh
    from grefit.synth import GESTURES

    two = np.stack([GESTURES["fist"], GESTURES["open"]])
    # a (2, 20) batch was posed as its first posture, export_mesh wrote a fist without a word
    with pytest.raises(ValueError, match=r"angles_deg must have shape \(20,\) \(one posture\), got \(2, 20\)"):
        mesh.posed_scene(two)
    with pytest.raises(ValueError, match="angles_deg must have shape"):
        mesh.export_mesh("never_written.glb", two)
    with pytest.raises(ValueError, match=r"transform must be a finite \(4, 4\)"):
        mesh.posed_scene(GESTURES["open"], transform=np.eye(3))
    # one posture: the distal segments' tip poles sit on the hand model's fingertips, moved by the transform
    pose = default_palm_pose()
    scene = mesh.posed_scene(GESTURES["point"], transform=pose.matrix)
    tips = pose.apply(HAND.fingertips(GESTURES["point"]))
    for d, f in enumerate(("thumb", "index", "middle", "ring", "little")):
        v = scene.geometry[f"{f}_distal"].vertices
        assert np.min(np.linalg.norm(v - tips[d], axis=1)) < 1e-9


def test_whole_number_settings_are_not_cut(posture):
    from grefit.pipeline import Pipeline
    from grefit.stereo import TipStereo

    for kw in (dict(half=5.5), dict(half=True), dict(lk_iter=2.5), dict(lk_iter=-1), dict(fallback_half=3.5)):
        with pytest.raises(ValueError, match=f"{next(iter(kw))} must be"):
            TipStereo(default_rig(), **kw)
    with pytest.raises(ValueError, match="refine must be a whole number"):
        Pipeline(default_rig(), default_palm_pose(), posture=posture, refine=1.5)
    assert TipStereo(default_rig(), half=6.0, fallback_half=None).n == 13


@pytest.mark.parametrize("size", [0, -2, 2.5, True])
def test_stereo_reader_refuses_a_batch_size_that_is_not_positive(tmp_path, size):
    # batches(0) yielded batches of one without a word
    import cv2

    from grefit.stereo_video import open_stereo

    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for _ in range(3):
        w.write(np.zeros((48, 64, 3), np.uint8))
    w.release()
    reader = open_stereo(path, path)
    try:
        with pytest.raises(ValueError, match="batch_size must be a positive integer"):
            next(iter(reader.batches(size)))
        assert [len(i) for i, _, _ in reader.batches(2)] == [2, 1]
    finally:
        reader.close()


def test_palm_pose_perturbed_takes_a_seed():
    from grefit.rig import default_palm_pose

    pose = default_palm_pose()
    a, b = pose.perturbed(5), pose.perturbed(np.random.default_rng(5))
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.t, b.t)
    with pytest.raises(TypeError, match="rng must be"):
        pose.perturbed("5")


def test_detector_inputs_of_a_review(tmp_path, capsys):
    import torch

    from grefit.cli import main
    from grefit.detect import CNNDetector
    from grefit.detect.evaluate import evaluate

    with pytest.raises(TypeError, match="got str .*cv2.imread"):
        as_batch("frame.png")
    with pytest.raises(TypeError, match="got NoneType"):
        as_batch(None)
    assert as_batch([], min_size=96).shape[0] == 0  # as an empty (0, H, W, 3) array: no frames
    with pytest.raises(ValueError, match="channels first"):
        as_batch(np.zeros((3, 480, 640), np.uint8))
    det = CNNDetector.load()
    assert det.detect([]).xy.shape == (0, 5, 2)
    # detect-eval's 2-core setting no longer outlives it
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        evaluate([("cnn", det)], n=2, seed=5)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    assert main(["detect-eval", "--n", "2", "--cnn", str(tmp_path)]) == 2
    assert "is a folder, not a weights file" in capsys.readouterr().err
