"""The grefit Python API used as an outside user would: odd but legitimate input gets the right answer,
wrong input a ValueError / TypeError naming the argument (not an error from numpy, OpenCV or torch inside)."""

import cv2
import numpy as np
import pytest
import torch

from grefit.detect.common import as_batch
from grefit.hand import JOINT_NAMES, HandModel
from grefit.posture import HandPosture, PostureTracker
from grefit.rig import PalmPose, StereoRig, default_palm_pose, default_rig

HAND = HandModel()


# -- grefit.hand: joint-name dicts ------------------------------------------------------------------------------


def test_angles_from_dict_takes_numpy_scalars():
    # np.float32 / np.int64 values (a dict built from an array) were refused as "not a finite number"
    want = np.zeros(20)
    want[JOINT_NAMES.index("index_pip_flex")] = 30.0
    want[JOINT_NAMES.index("thumb_cmc_abd")] = 12.0
    got = HAND.angles_from_dict({"index_pip_flex": np.float32(30.0), "thumb_cmc_abd": np.int64(12)})
    np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="index_pip_flex must be a finite number"):
        HAND.angles_from_dict({"index_pip_flex": np.bool_(True)})


@pytest.mark.parametrize("bad", [list(range(20)), np.arange(20.0), None, "index_pip_flex"])
def test_angles_from_dict_refuses_what_is_no_mapping(bad):
    # a list of 20 angles came back as 20 zeros (its integer keys ignored), None as "not iterable"
    with pytest.raises(TypeError, match="mapping must map joint names to degrees"):
        HAND.angles_from_dict(bad)


# -- grefit.render / grefit.synth ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def renderer():
    from grefit.render import Renderer

    return Renderer()


def test_an_empty_distortion_vector_is_no_distortion(renderer):
    # OpenCV reads an empty distCoeffs as zeros, and render_camera did; its new check refused it (0 coefficients)
    M, rig = default_palm_pose().matrix, default_rig()
    a = np.zeros(20)
    np.testing.assert_array_equal(renderer.render_camera(a, rig.K1, M, D=[]).rgb, renderer.render_camera(a, rig.K1, M).rgb)
    empty = StereoRig(rig.K1, np.zeros(0), rig.K2, [], rig.R, rig.T, rig.image_size)
    np.testing.assert_array_equal(empty.D1, np.zeros(5))
    np.testing.assert_array_equal(empty.rectify().P2, StereoRig(rig.K1, np.zeros(5), rig.K2, np.zeros(5), rig.R, rig.T,
                                                                 rig.image_size).rectify().P2)


def test_render_camera_checks_distortion_and_camera_matrix(renderer):
    M = default_palm_pose().matrix
    K = default_rig().K1
    with pytest.raises(ValueError, match="D must have 4, 5, 8, 12 or 14 coefficients, got 3"):
        renderer.render_camera(np.zeros(20), K, M, D=[0.1, 0.0, 0.0])  # an OpenCV assertion
    with pytest.raises(ValueError, match="D has non-finite"):
        renderer.render_camera(np.zeros(20), K, M, D=[np.nan, 0, 0, 0, 0])  # "cannot convert float NaN to integer"
    # a zero or negative focal length rendered an empty or mirrored image without a word
    for bad in (np.zeros((3, 3)), np.diag([-800.0, 800.0, 1.0]), np.diag([800.0, 800.0, 2.0])):
        with pytest.raises(ValueError, match=r"^K "):
            renderer.render_camera(np.zeros(20), bad, M)


def test_render_takes_a_seed_for_the_noise(renderer):
    from grefit.render import RenderStyle

    rig, style = default_rig(), RenderStyle(noise_sigma=4.0)
    by_seed = renderer.render(np.zeros(20), rig, style=style, rng=3).rgb  # was AttributeError: 'int' ... 'normal'
    by_gen = renderer.render(np.zeros(20), rig, style=style, rng=np.random.default_rng(3)).rgb
    np.testing.assert_array_equal(by_seed, by_gen)
    with pytest.raises(TypeError, match="rng must be"):
        renderer.render(np.zeros(20), rig, style=style, rng="3")


def test_renderer_and_synth_name_a_hand_that_is_no_hand_model():
    from grefit.render import Renderer
    from grefit.synth import render_stereo

    with pytest.raises(TypeError, match="hand must be a grefit.hand.HandModel"):
        Renderer(hand=185)
    with pytest.raises(TypeError, match="hand must be a grefit.hand.HandModel"):
        render_stereo(np.zeros(20), default_rig(), default_palm_pose(), hand=185)
    with pytest.raises(TypeError, match="renderer must be a grefit.render.Renderer"):
        render_stereo(np.zeros(20), default_rig(), default_palm_pose(), renderer="gl")


def test_render_stereo_checks_its_posture_and_palm_pose(renderer):
    from grefit.synth import render_stereo

    rig, pose = default_rig(), default_palm_pose()
    # numpy's "cannot reshape array of size 19 into shape (20,)" / float()'s dict error before
    with pytest.raises(ValueError, match=r"angles_deg must have shape \(20,\)"):
        render_stereo(np.zeros(19), rig, pose, renderer=renderer)
    with pytest.raises(ValueError, match=r"angles_deg must have shape \(20,\): one posture"):
        render_stereo(np.zeros((2, 20)), rig, pose, renderer=renderer)
    with pytest.raises(TypeError, match="angles_deg must be an array of numbers"):
        render_stereo({"index_pip_flex": 30.0}, rig, pose, renderer=renderer)
    with pytest.raises(TypeError, match="palm_pose must be a grefit.rig.PalmPose"):
        render_stereo(np.zeros(20), rig, {"R": np.eye(3), "t": [0, 0, 0.3]}, renderer=renderer)
    # None: the default placement, as Renderer.render (it was an AttributeError after both views were drawn)
    a = np.zeros(20)
    a[JOINT_NAMES.index("index_mcp_flex")] = 40.0
    _, _, by_none = render_stereo(a, rig, None, renderer=renderer)
    _, _, by_default = render_stereo(a, rig, pose, renderer=renderer)
    np.testing.assert_array_equal(by_none["pixels_left"], by_default["pixels_left"])


def test_render_stereo_seed_gives_the_views_their_own_noise(renderer):
    from grefit.render import RenderStyle
    from grefit.synth import render_stereo

    rig, pose, style = default_rig(), default_palm_pose(), RenderStyle(noise_sigma=4.0)
    left, right, _ = render_stereo(np.zeros(20), rig, pose, style=style, renderer=renderer, rng=5)
    gl, gr, _ = render_stereo(np.zeros(20), rig, pose, style=style, renderer=renderer, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(left, gl)
    np.testing.assert_array_equal(right, gr)
    # the background is the same image in both views (at infinity): there the difference is the noise alone
    clean_l, clean_r, _ = render_stereo(np.zeros(20), rig, pose, style=RenderStyle(), renderer=renderer)
    bg = np.all(clean_l == clean_l[0, 0], axis=2) & np.all(clean_r == clean_r[0, 0], axis=2)
    assert bg.mean() > 0.5 and np.any(left[bg] != right[bg])


def test_labels_of_a_distorted_rig_of_another_size_match_opencv(renderer):
    from grefit.render import Renderer
    from grefit.synth import render_stereo_views

    # an 800x600 rig with both lenses distorted and the right camera verged, a 230 mm hand
    K1 = np.array([[700.0, 0, 410], [0, 705, 290], [0, 0, 1]])
    K2 = np.array([[690.0, 0, 395], [0, 698, 305], [0, 0, 1]])
    D1, D2 = np.array([-0.22, 0.08, 0.001, -0.0015, 0.0]), np.array([-0.15, 0.05, -0.001, 0.001, 0.0])
    rvec, T = np.array([0.01, -0.05, 0.005]), np.array([-0.08, 0.002, 0.001])
    rig = StereoRig(K1, D1, K2, D2, cv2.Rodrigues(rvec)[0], T, (800, 600))
    hand, pose = HandModel(230), default_palm_pose()
    a = np.zeros(20)
    a[JOINT_NAMES.index("middle_pip_flex")] = 45.0
    left, right, lab = render_stereo_views(a, rig, pose, renderer=Renderer(800, 600, hand=hand))
    tips = hand.fingertips(a) @ pose.R.T + pose.t
    want_l = cv2.projectPoints(tips, np.zeros(3), np.zeros(3), K1, D1)[0].reshape(-1, 2)
    want_r = cv2.projectPoints(tips, rvec, T, K2, D2)[0].reshape(-1, 2)
    np.testing.assert_allclose(lab["pixels_left"], want_l, atol=1e-6)
    np.testing.assert_allclose(lab["pixels_right"], want_r, atol=1e-6)
    np.testing.assert_allclose(lab["fingertips_cam"], tips, atol=1e-12)
    assert left.rgb.shape == (600, 800, 3) and lab["visible"].all() and lab["visible_right"].all()
    for out, px in ((left, want_l), (right, want_r)):  # each tip pixel lies on that digit's distal segment
        for d in range(5):
            u, v = np.rint(px[d]).astype(int)
            assert np.any(out.ids[v - 1:v + 2, u - 1:u + 2] == 3 * d + 4)


# -- grefit.rig: units ----------------------------------------------------------------------------------------


def test_rig_and_palm_pose_refuse_millimetres():
    r = default_rig()
    # cv2.stereoCalibrate on a board measured in mm gives T in mm: nothing matched in the working depth range
    with pytest.raises(ValueError, match="T is in metres: a baseline of 60 m"):
        StereoRig(r.K1, r.D1, r.K2, r.D2, r.R, 1000.0 * r.T, r.image_size)
    with pytest.raises(ValueError, match="T is in metres"):
        StereoRig(r.K1, r.D1, r.K2, r.D2, r.R, 100.0 * r.T, r.image_size)  # centimetres
    assert StereoRig(r.K1, r.D1, r.K2, r.D2, r.R, 10.0 * r.T, r.image_size).baseline == pytest.approx(0.6)
    p = default_palm_pose()
    with pytest.raises(ValueError, match="PalmPose.t is in metres"):
        PalmPose(p.R, 1000.0 * p.t)


def test_rectify_alpha_is_checked():
    rig = default_rig()
    for bad in ("0", 2.0, -0.5, np.nan, None):
        with pytest.raises(ValueError, match="alpha must be a number in"):
            rig.rectify(alpha=bad)
    np.testing.assert_array_equal(rig.rectify(alpha=np.float64(1.0)).P1, rig.rectify(alpha=1).P1)


# -- grefit.detect ----------------------------------------------------------------------------------------------


def test_detectors_name_a_file_that_holds_no_weights(tmp_path):
    from grefit.detect import CNNDetector, LLMDetector
    from grefit.detect.cnn import DEFAULT_WEIGHTS
    from grefit.detect.hierarchy import DEFAULT_LLM_WEIGHTS

    junk = tmp_path / "junk.bin"
    junk.write_text("not weights")
    array = tmp_path / "one.npy"
    np.save(array, np.zeros(3))
    tensor = tmp_path / "tensor.pt"
    torch.save(torch.zeros(3), tensor)
    # torch's unpickler / zip reader, numpy's pickle refusal or a KeyError came out before
    for path in (junk, DEFAULT_LLM_WEIGHTS, tensor, tmp_path):
        with pytest.raises(ValueError, match=rf"{path}: not CNN detector weights"):
            CNNDetector.load(path)
    for path in (junk, DEFAULT_WEIGHTS, array, tmp_path):
        with pytest.raises(ValueError, match=rf"{path}: not a grefit-llm-detector-1 file"):
            LLMDetector.load(path)
    with pytest.raises(ValueError, match=r"not a grefit-llm-detector-1 file \(not an \.npz archive\)$"):
        LLMDetector.load(junk)  # numpy's advice to load it with allow_pickle= misled


def test_as_batch_reports_the_shape_it_was_given():
    with pytest.raises(ValueError, match=r"got shape \(48, 64, 1\) \(grey or RGBA"):
        as_batch(np.zeros((48, 64, 1), np.uint8))
    with pytest.raises(ValueError, match=r"got shape \(48, 64\) \(grey or RGBA"):
        as_batch(np.zeros((48, 64), np.uint8))


# -- grefit.posture / grefit.pipeline ------------------------------------------------------------------------------


def test_hand_posture_checks_its_parts():
    for bad in (185, None):  # "'int' object has no attribute 'limits_deg'"
        with pytest.raises(TypeError, match="hand_model must be a grefit.hand.HandModel"):
            HandPosture(bad)
    with pytest.raises(TypeError, match="rig must be a grefit.rig.StereoRig"):
        HandPosture(HAND, rig="data/rig.yaml", palm_pose=default_palm_pose())
    with pytest.raises(TypeError, match="palm_pose must be a grefit.rig.PalmPose"):
        HandPosture(HAND, rig=default_rig(), palm_pose=np.eye(4))
    # a rig alone built an unplaced posture: solve_mono then said "needs rig and palm_pose" about a given rig
    with pytest.raises(ValueError, match="rig and palm_pose go together"):
        HandPosture(HAND, rig=default_rig())
    for name in ("margin", "tip_depth_mix"):
        with pytest.raises(ValueError, match=name):
            HandPosture(HAND, **{name: "a"})
    with pytest.raises(ValueError, match="mode must be 'tip'"):
        PostureTracker(HandPosture(HAND)).update(np.zeros((1, 5, 3)), np.ones((1, 5), bool), mode="stereo")


def test_pipeline_checks_its_parts():
    from grefit.pipeline import Pipeline

    rig, pose = default_rig(), default_palm_pose()
    cases = [((rig, None), {}, "palm_pose must be a grefit.rig.PalmPose"),
             (("data/rig.yaml", pose), {}, "rig must be a grefit.rig.StereoRig"),
             ((rig, pose), {"hand": 185}, "hand must be a grefit.hand.HandModel"),
             ((rig, pose), {"posture": "psoms"}, "posture must be a grefit.posture.HandPosture"),
             ((rig, pose), {"detector": object()}, r"detector must have a detect\(images\) method")]
    for args, kwargs, message in cases:
        with pytest.raises(TypeError, match=message):
            Pipeline(*args, **kwargs)


# -- grefit.stereo / grefit.evaluation ------------------------------------------------------------------------------


def test_stereo_helpers_name_palm_pose_and_points():
    from grefit.stereo import depth_range_for, to_camera, to_hand

    pose = default_palm_pose()
    for f in (to_hand, to_camera):
        with pytest.raises(TypeError, match="palm_pose must be a grefit.rig.PalmPose"):
            f(np.zeros(3), None)  # "'NoneType' object has no attribute 't'"
        with pytest.raises(ValueError, match=r"must have shape \(\.\.\., 3\), got \(5, 2\)"):
            f(np.zeros((5, 2)), pose)  # numpy's broadcast error
    with pytest.raises(TypeError, match="palm_pose must be"):
        depth_range_for(None)
    # valid input: the two are inverse, any leading shape, as R^T (X - t) and R X + t by hand
    X = np.random.default_rng(0).normal(size=(2, 5, 3))
    np.testing.assert_allclose(to_camera(to_hand(X, pose), pose), X, atol=1e-15)
    np.testing.assert_allclose(to_camera(X[0, 0], pose), pose.R @ X[0, 0] + pose.t)


@pytest.mark.parametrize("name, bad", [("lr_tol", -1.0), ("lr_tol", "a"), ("min_score", np.nan),
                                       ("min_uniqueness", -0.1), ("color_sigma", 0.0), ("inset", np.inf)])
def test_tip_stereo_settings_are_checked(name, bad):
    from grefit.stereo import TipStereo

    # NaN or a negative tolerance refused every match without a word, a string was float()'s message
    with pytest.raises(ValueError, match=name):
        TipStereo(default_rig(), **{name: bad})


def test_triangulate_pairs_epipolar_px_is_a_number():
    from grefit.stereo import TipStereo

    st = TipStereo(default_rig())
    px = np.array([[320.0, 240.0]])
    with pytest.raises(ValueError, match="epipolar_px must be a positive number"):
        st.triangulate_pairs(px, px - [20.0, 0.0], epipolar_px="2")  # a str-int comparison TypeError


def test_evaluate_postures_checks_its_postures():
    from grefit.evaluation import evaluate_postures

    rig, pose = default_rig(), default_palm_pose()
    with pytest.raises(ValueError, match=r"angles must have shape \(20,\) or \(B, 20\), got \(40,\)"):
        evaluate_postures(np.zeros(40), rig, pose, detector="oracle")  # was read as two postures
    beyond = np.zeros((2, 20))
    beyond[1, JOINT_NAMES.index("index_pip_flex")] = 130.0
    # the PSOMs search within the limits: the error reported measured the limit, not the pipeline
    with pytest.raises(ValueError, match=r"angles\[1\]: index_pip_flex = 130.0 deg is outside its limits \[0, 110\]"):
        evaluate_postures(beyond, rig, pose, detector="oracle")
    with pytest.raises(ValueError, match="batch must be >= 1"):
        evaluate_postures(np.zeros((1, 20)), rig, pose, detector="oracle", batch=0)


# -- grefit.render.RenderStyle ----------------------------------------------------------------------------------


@pytest.mark.parametrize("field, bad", [("skin_rgb", (200, 150, 120)), ("background_rgb", (0.2, 0.2)),
                                        ("light_dir", (0, 0, 0)), ("ambient", 2.0), ("noise_sigma", -1.0),
                                        ("blur_sigma", np.nan), ("specular", "0.1"), ("seed", -1), ("seed", 1.5)])
def test_render_style_fields_are_checked(field, bad):
    from grefit.render import RenderStyle

    # skin_rgb in 8-bit units rendered a white hand, a negative noise_sigma no noise, a zero light NaN shading
    with pytest.raises(ValueError, match=field):
        RenderStyle(**{field: bad})


def test_render_style_random_takes_a_seed_and_whole_float_seeds_work(renderer):
    from grefit.render import RenderStyle

    assert RenderStyle.random(7) == RenderStyle.random(np.random.default_rng(7))  # 7 was an AttributeError
    with pytest.raises(TypeError, match="rng must be"):
        RenderStyle.random(None)
    # seed 3.0 reached numpy's default_rng as a float at the first noisy render
    a = renderer.render(np.zeros(20), default_rig(), style=RenderStyle(noise_sigma=3.0, seed=3.0)).rgb
    b = renderer.render(np.zeros(20), default_rig(), style=RenderStyle(noise_sigma=3.0, seed=3)).rgb
    np.testing.assert_array_equal(a, b)


# -- grefit.pipeline.LabelsDetector ----------------------------------------------------------------------------


def test_labels_detector_start_and_cursor(tmp_path, renderer):
    import json

    from grefit.pipeline import LabelsDetector
    from grefit.synth import label_to_json, random_postures, render_stereo

    rig, pose = default_rig(), default_palm_pose()
    frames = [label_to_json(render_stereo(a, rig, pose, renderer=renderer)[2], frame=i)
              for i, a in enumerate(random_postures(3, 0))]
    path = tmp_path / "labels.json"
    path.write_text(json.dumps({"frames": frames}))
    images = np.zeros((2, 480, 640, 3), np.uint8)
    # start=-1 gave the first image the last frame's labels (a negative index), 1.5 was cut to 1
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="start must be"):
            LabelsDetector(path, start=bad)
    det = LabelsDetector(path, start=np.int64(1))
    np.testing.assert_allclose(det.detect(images).xy, [f["pixels_left"] for f in frames[1:]])
    assert det.detect(images[:0]).xy.shape == (0, 5, 2)  # an empty batch was an IndexError
    det = LabelsDetector(path)
    det.detect(images)
    with pytest.raises(ValueError, match="the labels hold 3 frames"):
        det.detect(images)
    # the refused call did not move the cursor: the third frame is still next
    np.testing.assert_allclose(det.detect(images[:1]).xy[0], frames[2]["pixels_left"])


# -- per-tip flags ------------------------------------------------------------------------------------------------


def test_found_and_valid_flags_refuse_confidences():
    from grefit.stereo import TipStereo

    posture = HandPosture(HAND)
    tips = HAND.fingertips(np.zeros(20))
    conf = np.array([0.9, 0.2, 0.0, 0.7, 0.4])  # np.asarray(conf, bool) counted 0.2 and 0.4 as found
    with pytest.raises(ValueError, match="found must hold booleans"):
        posture.solve(tips, found=conf)
    with pytest.raises(ValueError, match="found must hold booleans"):
        PostureTracker(posture).update(tips[None], conf[None])
    px = np.full((5, 2), 300.0)
    with pytest.raises(ValueError, match="valid must hold booleans"):
        TipStereo(default_rig()).triangulate_pairs(px, px - [20.0, 0.0], valid=conf)
    # 0/1 integers are flags: the same answer as booleans
    flags = np.array([1, 0, 0, 1, 0])
    np.testing.assert_array_equal(posture.solve(tips, found=flags).found, flags.astype(bool))
    np.testing.assert_array_equal(posture.solve(tips, found=flags).angles_deg,
                                  posture.solve(tips, found=flags.astype(bool)).angles_deg)


def test_mono_evaluation_does_not_depend_on_the_right_camera():
    # mono mode reads the left view only, but the summary counted only tips visible in both views: a wider
    # baseline (the same left camera) dropped 207 of 434 measured tips (an independent review)
    from grefit.evaluation import evaluate_postures, random_test_postures

    hand = HandModel()
    rig = default_rig()
    wide = StereoRig(rig.K1, rig.D1, rig.K2, rig.D2, rig.R, [-0.2, 0.0, 0.0], rig.image_size)
    angles = random_test_postures(12, 3, hand, mono=True)
    runs = [evaluate_postures(angles, r, default_palm_pose(), detector="oracle", mono=True, hand=hand, per_tip=True)
            for r in (rig, wide)]
    for key in ("fingertip_mean_mm", "fingertip_max_mm", "angle_mean_deg", "n_visible_tips", "n_measured",
                "visible_fraction"):
        assert runs[0][key] == runs[1][key], key
    np.testing.assert_array_equal(runs[0]["per_tip"]["visible"], runs[0]["per_tip"]["visible_left"])


def test_review_of_hand_posture_and_render_inputs(renderer):
    # complex tips were solved on their real part with only numpy's ComplexWarning
    tips = HandModel().fingertips(np.zeros(20))
    with pytest.raises(TypeError, match="tips_hand must be an array of numbers"):
        HandPosture(HandModel()).solve(tips + 0.005j)
    with pytest.raises(TypeError, match="s0 must be an array of numbers"):
        HandPosture(HandModel()).solve(tips, s0=np.zeros((5, 3)) + 1j)
    # a fractional window was cut to whole pixels without a word
    with pytest.raises(ValueError, match="whole pixels"):
        renderer.render(np.zeros(20), default_rig(), window=(10.7, 0, 100, 100))
    with pytest.raises(ValueError, match="whole pixels"):
        renderer.render(np.zeros(20), default_rig(), window=(10, 0, 100))
    assert renderer.render(np.zeros(20), default_rig(), window=(10.0, 0, 100, 100)).rgb.shape[:2] == (100, 100)
