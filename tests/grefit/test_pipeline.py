"""grefit.pipeline, grefit.evaluation and grefit.stereo_video: rendered postures end to end, video checks."""

import os

import numpy as np
import pytest

from grefit.detect.common import Detections
from grefit.evaluation import METRIC_KEYS, evaluate_postures, random_test_postures, render_pairs
from grefit.hand import HandModel
from grefit.pipeline import Pipeline, load_stereo_calibration, palm_centre_hand
from grefit.rig import default_palm_pose, default_rig
from grefit.stereo_video import StereoReader, VideoError, open_mono, open_stereo, probe
from grefit.video import VideoSink

HAND = HandModel()


@pytest.fixture(scope="module")
def rendered():
    rig, palm = default_rig(), default_palm_pose()
    angles = random_test_postures(16, 21, HAND)
    lefts, rights, labels = render_pairs(angles, rig, palm)
    return rig, palm, angles, lefts, rights, labels


def oracle(labels):
    px = np.stack([l["pixels_left"] for l in labels]).astype(float)
    vis = np.stack([l["visible"] for l in labels])
    return Detections(px, vis.astype(float), np.ones(len(labels), bool))


def oracle_right(labels):
    px = np.stack([l["pixels_right"] for l in labels]).astype(float)
    vis = np.stack([l["visible_right"] for l in labels])
    return Detections(px, vis.astype(float), np.ones(len(labels), bool))


@pytest.mark.parametrize("mode, median_mm", [("template", 3.0), ("tips", 0.5), ("fused", 1.0)])
def test_pipeline_from_rendered_pixels(rendered, mode, median_mm):
    rig, palm, angles, lefts, rights, labels = rendered
    pipe = Pipeline(rig, palm, stereo_mode=mode)
    res = pipe.process(np.arange(16), lefts, rights, detections=oracle(labels), warm=False,
                       right_detections=None if mode == "template" else oracle_right(labels))
    vis = np.stack([l["visible"] & l["visible_right"] for l in labels])
    gt = np.stack([l["fingertips_cam"] for l in labels])
    err = 1000.0 * np.linalg.norm(res.tips_cam - gt, axis=2)
    used = res.found & vis
    assert used.sum() >= 0.6 * vis.sum()
    assert np.median(err[used]) < median_mm
    assert HAND.within_limits(res.angles_deg).all() and HAND.is_coupled(res.angles_deg).all()
    assert np.all(res.confidence[~res.found] == 0) and np.all(res.confidence[res.found] > 0)
    assert np.isnan(res.measured_cam[~res.found]).all()
    t = pipe.times
    assert t.frames == 16 and t.stereo > 0 and t.psom > 0


def test_refinement_by_synthesis_improves_the_tips(rendered):
    rig, palm = rendered[:2]
    lefts, rights, labels = render_pairs(random_test_postures(30, 22, HAND), rig, palm)
    det = oracle(labels)
    vis = np.stack([l["visible"] & l["visible_right"] for l in labels])
    gt = np.stack([l["fingertips_cam"] for l in labels])
    errs = {}
    for r in (0, 1):
        res = Pipeline(rig, palm, refine=r, stereo_mode="template").process(np.arange(30), lefts, rights,
                                                                             detections=det, warm=False)
        used = res.found & vis
        assert used.sum() >= 0.5 * vis.sum()
        errs[r] = np.mean(1000.0 * np.linalg.norm(res.tips_cam - gt, axis=2)[used])
        assert HAND.within_limits(res.angles_deg).all()
    assert errs[1] < 0.8 * errs[0]


def test_refinement_renders_only_the_box_round_the_tips(rendered):
    from grefit.pipeline import REFINE_HALF, _align, _tip_window
    from grefit.render import Renderer

    rig, palm, angles, lefts, rights, labels = rendered
    renderer = Renderer(*rig.image_size)
    # the model tips slightly off the truth, as in a refinement round
    p = np.stack([l["pixels_left"] for l in labels]) + np.random.default_rng(0).normal(0, 2.0, (16, 5, 2))
    mask = np.stack([l["visible"] for l in labels])
    mask[3] = False
    wins = [_tip_window(p[b], mask[b], rig.image_size) for b in range(len(p))]
    assert wins[3] is None
    for b, w in enumerate(wins):
        if w is not None:  # the box holds every masked tip's neighbourhood
            q = p[b][mask[b]]
            assert np.all(q - REFINE_HALF >= w[:2]) and np.all(q + REFINE_HALF + 1 <= np.add(w[:2], w[2:]))
    full = np.stack([renderer.render(a, rig, "left", palm).rgb for a in angles])
    part = [None if w is None else renderer.render(a, rig, "left", palm, window=w).rgb for a, w in zip(angles, wins)]
    s_full, c_full = _align(lefts, full, p, mask)
    s_part, c_part = _align(lefts, part, p, mask, [w and w[:2] for w in wins])
    ok = c_full > -1
    assert ok.sum() > 40 and np.array_equal(ok, c_part > -1)
    np.testing.assert_allclose(s_part[ok], s_full[ok], atol=0.05)


def _blobs(size, centre, rng_seed=3, n=40):
    """Gaussian blobs (analytic, so exact at any sub-pixel shift) on a ``size`` square, blob field centred at ``centre``."""
    rng = np.random.default_rng(rng_seed)
    x, y = rng.uniform(-14, 14, (2, n))
    s, c = rng.uniform(1.5, 3.5, n), rng.uniform(-90, 90, n)
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    img = np.full((size, size), 120.0)
    for xi, yi, si, ci in zip(x + centre[0], y + centre[1], s, c):
        img += ci * np.exp(-((xx - xi) ** 2 + (yy - yi) ** 2) / (2 * si * si))
    return np.clip(img, 0, 255).astype(np.uint8)


def test_lucas_kanade_finds_sub_pixel_shifts():
    from grefit.pipeline import REFINE_HALF, REFINE_SEARCH, _lk_translation

    n, m = 2 * REFINE_HALF + 1, REFINE_HALF + REFINE_SEARCH
    true = np.array([[0.3, -0.45], [-2.7, 1.2], [4.49, 3.51], [0.0, 0.0]])
    # the template is the blob field at the window's centre; in the window it sits shifted by `true`
    tmpl = np.stack([_blobs(n, (REFINE_HALF, REFINE_HALF), k) for k in range(4)])
    wins = np.stack([_blobs(2 * m + 1, (m + dx, m + dy), k) for k, (dx, dy) in enumerate(true)])
    start = np.round(true)  # the correlation peak's whole pixels
    got = _lk_translation(wins, tmpl, start, REFINE_SEARCH)
    np.testing.assert_allclose(got, true, atol=0.05)
    # gain and bias do not matter
    brighter = np.clip(wins.astype(float) * 0.8 + 30, 0, 255).astype(np.uint8)
    np.testing.assert_allclose(_lk_translation(brighter, tmpl, start, REFINE_SEARCH), true, atol=0.06)


def test_lucas_kanade_gives_each_tip_the_same_shift_alone_or_in_a_batch():
    # the iteration stopped when the slowest tip of the batch converged, so a tip's refined shift (and
    # grefit evaluate --refine's figures) depended on the frames batched with it
    from grefit.pipeline import REFINE_HALF, REFINE_SEARCH, _lk_translation

    n, m = 2 * REFINE_HALF + 1, REFINE_HALF + REFINE_SEARCH
    true = np.array([[0.3, -0.45], [-2.7, 1.2], [4.49, 3.51], [0.0, 0.0], [1.8, -3.3], [-0.6, 2.4]])
    tmpl = np.stack([_blobs(n, (REFINE_HALF, REFINE_HALF), k) for k in range(len(true))])
    wins = np.stack([_blobs(2 * m + 1, (m + dx, m + dy), k) for k, (dx, dy) in enumerate(true)])
    start = np.round(true)
    together = _lk_translation(wins, tmpl, start, REFINE_SEARCH)
    for k in range(len(true)):
        alone = _lk_translation(wins[k:k + 1], tmpl[k:k + 1], start[k:k + 1], REFINE_SEARCH)
        assert np.array_equal(alone[0], together[k]), k


def test_right_view_check_limits_the_stereo_match(rendered):
    from grefit.pipeline import RIGHT_CHECK_PX

    rig, palm, angles, lefts, rights, labels = rendered
    det = oracle(labels)
    right = Detections(np.stack([l["pixels_right"] for l in labels]).astype(float),
                       np.stack([l["visible_right"] for l in labels]).astype(float), np.ones(16, bool))
    vis = np.stack([l["visible"] & l["visible_right"] for l in labels])
    pipe = Pipeline(rig, palm, stereo_mode="template")
    lim = pipe._disparity_limits(det.xy, vis, right)
    d = det.xy[..., 0] - right.xy[..., 0]  # the default rig's rectification is the identity
    np.testing.assert_allclose(lim[vis], np.stack([d - RIGHT_CHECK_PX, d + RIGHT_CHECK_PX], -1)[vis])
    assert np.isnan(lim[~vis]).all()
    checked = pipe.process(np.arange(16), lefts, rights, detections=det, warm=False, right_detections=right)
    assert checked.found[vis].mean() > 0.6
    # right-view tips 12 px off: the true disparity is out of the allowed range, nothing passes
    off = Detections(right.xy - [12.0, 0.0], right.confidence, right.hand)
    wrong = Pipeline(rig, palm, stereo_mode="template").process(np.arange(16), lefts, rights, detections=det,
                                                                warm=False, right_detections=off)
    assert wrong.found[vis].mean() < 0.1
    unchecked = Pipeline(rig, palm, right_check=False, stereo_mode="template").process(
        np.arange(16), lefts, rights, detections=det, warm=False, right_detections=off)
    assert unchecked.found[vis].mean() > 0.5


def test_two_view_tips_refuse_a_right_tip_off_the_row_or_on_another_finger(rendered):
    rig, palm, angles, lefts, rights, labels = rendered
    det, right = oracle(labels), oracle_right(labels)
    vis = np.stack([l["visible"] & l["visible_right"] for l in labels])
    pipe = Pipeline(rig, palm)
    assert pipe.stereo_mode == "tips"
    good = pipe.process(np.arange(16), lefts, rights, detections=det, right_detections=right, warm=False)
    assert good.found[vis].mean() > 0.8
    # the same tips 3 px lower in the right view: off the epipolar row, nothing is measured
    low = Detections(right.xy + [0.0, 3.0], right.confidence, right.hand)
    off_row = pipe.process(np.arange(16), lefts, rights, detections=det, right_detections=low, warm=False)
    assert not off_row.found.any()
    # every right-view answer on the neighbouring finger's tip: wrong depths, which the PSOMs cannot reach
    swapped = Detections(right.xy[:, [1, 2, 3, 4, 0]], right.confidence[:, [1, 2, 3, 4, 0]], right.hand)
    swapped.xy[..., 1] = right.xy[..., 1]  # and on the right row, so only the disparity is wrong
    wrong = pipe.process(np.arange(16), lefts, rights, detections=det, right_detections=swapped, warm=False)
    assert wrong.found[vis].mean() < 0.15


def test_two_view_tips_need_right_detections_or_a_detector(rendered):
    rig, palm, angles, lefts, rights, labels = rendered
    with pytest.raises(ValueError, match="right_detections"):
        Pipeline(rig, palm).process(np.arange(16), lefts, rights, detections=oracle(labels))
    with pytest.raises(ValueError, match="right images"):
        Pipeline(rig, palm).process(np.arange(16), lefts, None, detections=oracle(labels),
                                    right_detections=oracle_right(labels))
    with pytest.raises(ValueError, match="stereo_mode"):
        Pipeline(rig, palm, stereo_mode="sgbm")


def test_warm_up_leaves_no_trace(rendered, tmp_path):
    """A warm-up batch changes neither the answers, nor the times, nor a frame-counting detector's place."""
    import json

    from grefit.pipeline import LabelsDetector

    rig, palm, angles, lefts, rights, labels = rendered
    doc = {"frames": [{k: np.asarray(l[k]).tolist() for k in ("pixels_left", "visible", "pixels_right", "visible_right")}
                      for l in labels]}
    (tmp_path / "labels.json").write_text(json.dumps(doc))
    plain = Pipeline(rig, palm, LabelsDetector(tmp_path / "labels.json"))
    warmed = Pipeline(rig, palm, LabelsDetector(tmp_path / "labels.json"))
    ref = [plain.process(np.arange(s, s + 8), lefts[s:s + 8], rights[s:s + 8]) for s in (0, 8)]
    warmed.warm_up(lefts[:8], rights[:8])
    assert warmed.times.frames == 0 and warmed.times.detect == 0 and warmed.detector.i == 0
    got = [warmed.process(np.arange(s, s + 8), lefts[s:s + 8], rights[s:s + 8]) for s in (0, 8)]
    for a, b in zip(ref, got):
        assert np.array_equal(a.angles_deg, b.angles_deg) and np.array_equal(a.found, b.found)
    assert warmed.times.frames == 16


def test_no_hand_frames_hold_the_posture(rendered):
    rig, palm, angles, lefts, rights, labels = rendered
    pipe = Pipeline(rig, palm)
    det, right = oracle(labels[:4]), oracle_right(labels[:4])
    det.hand[1:3] = False
    res = pipe.process(np.arange(4), lefts[:4], rights[:4], detections=det, right_detections=right)
    assert not res.found[1:3].any()
    assert np.allclose(res.angles_deg[1], res.angles_deg[0]) and np.allclose(res.angles_deg[2], res.angles_deg[0])
    assert not res.hand[1] and res.hand[3]


def test_process_holds_blas_and_numba_to_one_thread_and_restores_them(rendered):
    threadpoolctl = pytest.importorskip("threadpoolctl")
    numba = pytest.importorskip("numba")
    rig, palm, angles, lefts, rights, labels = rendered

    def blas_threads():
        return [d["num_threads"] for d in threadpoolctl.threadpool_info() if d["user_api"] == "blas"]

    class Recording:
        seen = None

        def detect(self, images):
            Recording.seen = blas_threads()
            Recording.numba = numba.get_num_threads()
            return oracle(labels[:len(images)])

        def detect_pair(self, lefts_, rights_):
            return self.detect(lefts_), oracle_right(labels[:len(lefts_)])

    before = blas_threads()
    if not before:
        pytest.skip("numpy has no BLAS that threadpoolctl sees")
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        outside = blas_threads()
        Pipeline(rig, palm, Recording()).process(np.arange(2), lefts[:2], rights[:2])
        assert Recording.seen == [1] * len(before) and Recording.numba == 1
        assert blas_threads() == outside
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    assert blas_threads() == before


def test_mono_pipeline(rendered):
    rig, palm, angles, lefts, _, labels = rendered
    pipe = Pipeline(rig, palm, mono=True)
    res = pipe.process(np.arange(16), lefts, None, detections=oracle(labels), warm=False)
    assert res.found.sum() > 0 and HAND.within_limits(res.angles_deg).all()


def test_evaluate_summary_keys(rendered):
    rig, palm, *_ = rendered
    s = evaluate_postures(random_test_postures(8, 5, HAND), rig, palm, detector="oracle", batch=4, per_tip=True)
    t = s.pop("per_tip")  # the arrays behind the summary
    used = t["visible"] & t["found"]
    assert t["tip_err_mm"].shape == (8, 5) and t["psom_err_mm"].shape == (8, 5)
    assert s["fingertip_max_mm"] == pytest.approx(t["tip_err_mm"][used].max())
    assert s["psom_stage_mean_mm"] == pytest.approx(t["psom_err_mm"].mean())
    for k in METRIC_KEYS:
        assert k in s
    assert s["n_postures"] == 8 and s["n_tips"] == 40
    assert s["n_measured"] + s["n_missed"] == s["n_visible_tips"]
    assert s["with_hidden"]["n_postures"] + s["all_visible"]["n_postures"] == 8
    assert s["psom_stage_mean_mm"] < 0.3 and s["detection_mean_px"] == 0.0
    assert 0 < s["visible_fraction"] <= 1 and s["frames_per_second"] > 0


def test_calibration_file_and_palm_centre():
    doc = load_stereo_calibration()
    assert 0.0 <= doc["tip_depth_mix"] <= 1.0
    c = palm_centre_hand(HAND)
    assert 0.0 < c[1] < 0.1  # between the wrist and the knuckles


# -- video reading ----------------------------------------------------------------

def write_video(path, n, size=(64, 48), fps=30.0):
    """Frames whose green channel counts the frame and whose left half is red."""
    with VideoSink(path, fps, size) as sink:
        for i in range(n):
            f = np.zeros((size[1], size[0], 3), np.uint8)
            f[:, :, 1] = (i * 20) % 256
            f[:, : size[0] // 2, 0] = 200
            sink.write(f)


def collect(reader, batch=4):
    out = list(reader.batches(batch))
    reader.close()
    return out


def test_reader_pairs_and_batches(tmp_path):
    write_video(tmp_path / "l.mp4", 10)
    write_video(tmp_path / "r.mp4", 10)
    batches = collect(open_stereo(tmp_path / "l.mp4", tmp_path / "r.mp4"))
    assert [len(b[0]) for b in batches] == [4, 4, 2]
    assert np.concatenate([b[0] for b in batches]).tolist() == list(range(10))
    assert batches[0][1].shape == (4, 48, 64, 3) and batches[0][2].shape == (4, 48, 64, 3)
    later = collect(open_stereo(tmp_path / "l.mp4", tmp_path / "r.mp4", start=7))
    assert np.concatenate([b[0] for b in later]).tolist() == [7, 8, 9]
    assert abs(later[0][1][0][:, :, 1].mean() - 140) < 8  # frame 7's green level
    mono = collect(open_mono(tmp_path / "l.mp4"))
    assert mono[0][2] is None and sum(len(b[0]) for b in mono) == 10


def test_reader_side_by_side(tmp_path, monkeypatch):
    write_video(tmp_path / "sbs.mp4", 5, size=(128, 48))
    batches = collect(open_stereo(tmp_path / "sbs.mp4", side_by_side=True))
    idx, lefts, rights = batches[0]
    assert lefts.shape == (4, 48, 64, 3) and rights.shape == (4, 48, 64, 3)
    assert lefts[..., 0].mean() > 150 and rights[..., 0].mean() < 50  # the red half is the left view
    # OpenCV's writers round odd widths down, so fake the probe of an odd-width file
    import grefit.stereo_video as sv

    real = sv.probe
    monkeypatch.setattr(sv, "probe", lambda p: sv.VideoInfo(str(p), 129, 48, 30.0, 5) if "odd" in str(p) else real(p))
    with pytest.raises(VideoError, match="even width"):
        sv.open_stereo(tmp_path / "odd.mp4", side_by_side=True)


def test_reader_refuses_inconsistent_inputs(tmp_path):
    write_video(tmp_path / "a.mp4", 10)
    write_video(tmp_path / "short.mp4", 7)
    write_video(tmp_path / "big.mp4", 10, size=(80, 48))
    write_video(tmp_path / "fast.mp4", 10, fps=25.0)
    with pytest.raises(VideoError, match="length"):
        open_stereo(tmp_path / "a.mp4", tmp_path / "short.mp4")
    with pytest.raises(VideoError, match="frame size"):
        open_stereo(tmp_path / "a.mp4", tmp_path / "big.mp4")
    with pytest.raises(VideoError, match="frame rate"):
        open_stereo(tmp_path / "a.mp4", tmp_path / "fast.mp4")
    with pytest.raises(VideoError, match="not found"):
        probe(tmp_path / "missing.mp4")
    (tmp_path / "junk.mp4").write_bytes(os.urandom(5000))
    with pytest.raises(VideoError):
        probe(tmp_path / "junk.mp4")
    data = (tmp_path / "a.mp4").read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) // 2])
    with pytest.raises(VideoError):
        collect(open_stereo(tmp_path / "cut.mp4", tmp_path / "a.mp4"))


def test_reader_reports_truncation_after_the_good_frames(tmp_path):
    write_video(tmp_path / "a.mp4", 6)
    info = probe(tmp_path / "a.mp4")
    announced = type(info)(info.path, info.width, info.height, info.fps, 9)  # the container claims 9 frames
    reader = StereoReader([info.path, info.path], announced)
    got = []
    with pytest.raises(VideoError, match="truncated"):
        for idx, _, _ in reader.batches(4):
            got.extend(idx.tolist())
    reader.close()
    assert got == list(range(6))


def test_evaluation_renders_and_labels_the_given_hand():
    """A non-default hand is rendered, labelled and solved as itself, never as the 185 mm hand."""
    rig, palm = default_rig(), default_palm_pose()
    small = HandModel(150)
    angles = random_test_postures(4, 8, small)
    _, _, labels = render_pairs(angles, rig, palm, hand=small)
    np.testing.assert_allclose(np.stack([l["fingertips_hand"] for l in labels]), small.fingertips(angles), atol=1e-12)
    s = evaluate_postures(angles, rig, palm, detector="oracle", batch=4, hand=small)
    assert s["psom_stage_max_mm"] < 0.5 and s["n_measured"] == s["n_visible_tips"] > 0
    assert s["fingertip_mean_mm"] < 0.5 and s["angle_mean_deg"] < 1.0


def test_pipeline_hand_follows_its_posture_and_refines_with_it(rendered):
    from grefit.posture import HandPosture

    rig, palm = rendered[:2]
    big = HandModel(230)
    pipe = Pipeline(rig, palm, posture=HandPosture(big, rig=rig, palm_pose=palm))
    assert pipe.hand is big
    np.testing.assert_allclose(pipe.palm_centre_px, Pipeline(rig, palm, hand=big).palm_centre_px)
    with pytest.raises(ValueError, match="230"):
        Pipeline(rig, palm, hand=HandModel(), posture=pipe.posture)
    angles = random_test_postures(2, 9, big)
    lefts, rights, labels = render_pairs(angles, rig, palm, hand=big)
    pipe = Pipeline(rig, palm, hand=big, refine=1)
    res = pipe.process(np.arange(2), lefts, rights, detections=oracle(labels), warm=False,
                       right_detections=oracle_right(labels))
    assert pipe._renderer.hand is big
    vis = np.stack([l["visible"] & l["visible_right"] for l in labels]) & res.found
    gt = np.stack([l["fingertips_cam"] for l in labels])
    assert vis.sum() >= 5 and np.median(1000.0 * np.linalg.norm(res.tips_cam - gt, axis=2)[vis]) < 0.5


def test_stereo_depth_range_holds_a_long_hand():
    """The searched depths reach as far as the hand's fingertips do, for a hand longer than 185 mm too."""
    rig, palm = default_rig(), default_palm_pose()
    for length in (185.0, 240.0):
        hand = HandModel(length)
        reach = np.linalg.norm(hand.fingertips(np.zeros(20)), axis=1).max()  # the stretched hand, from the wrist
        near, far = Pipeline(rig, palm, hand=hand).stereo.depth_range
        assert near <= palm.t[2] - reach and far >= palm.t[2] + reach
    assert Pipeline(rig, palm).stereo.depth_range == pytest.approx((palm.t[2] - 0.22, palm.t[2] + 0.22))
