"""The committed detector weights: they load, keep the detect() contract, and find rendered tips."""

import numpy as np
import pytest
import torch

from grefit.detect import CNNDetector, Detections, LLMDetector
from grefit.detect.cnn import DEFAULT_WEIGHTS
from grefit.detect.hierarchy import DEFAULT_LLM_WEIGHTS


@pytest.fixture(scope="module")
def cnn():
    torch.set_num_threads(2)
    return CNNDetector.load()


@pytest.fixture(scope="module")
def llm():
    return LLMDetector.load()


@pytest.fixture(scope="module")
def rendered():
    from grefit.render import Renderer, RenderStyle
    from grefit.rig import default_palm_pose, default_rig
    from grefit.synth import GESTURES, render_stereo

    rig = default_rig()
    r = Renderer(*rig.image_size)
    out = []
    for name, bg in (("open", "plain"), ("spread", "clutter"), ("relaxed", "noise")):
        left, _, label = render_stereo(GESTURES[name], rig, default_palm_pose(), style=RenderStyle(background=bg, seed=4),
                                       renderer=r)
        out.append((left, label))
    return out


def test_weights_are_committed_and_small():
    import os

    for p in (DEFAULT_WEIGHTS, DEFAULT_LLM_WEIGHTS):
        assert os.path.isfile(p)
    assert os.path.getsize(DEFAULT_WEIGHTS) + os.path.getsize(DEFAULT_LLM_WEIGHTS) <= 5 * 1024 * 1024


@pytest.mark.parametrize("which", ["cnn", "llm"])
def test_detect_shape_contract(which, cnn, llm):
    det = cnn if which == "cnn" else llm
    rng = np.random.default_rng(0)
    one = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    d1 = det.detect(one)
    assert isinstance(d1, Detections)
    assert d1.xy.shape == (1, 5, 2) and d1.confidence.shape == (1, 5) and d1.hand.shape == (1,)
    assert d1.hand.dtype == bool
    batch = rng.integers(0, 256, (3, 480, 640, 3), dtype=np.uint8)
    d3 = det.detect(batch)
    assert d3.xy.shape == (3, 5, 2) and d3.confidence.shape == (3, 5) and d3.hand.shape == (3,)
    assert ((d3.confidence >= 0) & (d3.confidence <= 1)).all()
    with pytest.raises(ValueError):
        det.detect(np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError):
        det.detect(np.zeros((480, 640, 3), np.float32))


@pytest.mark.parametrize("which", ["cnn", "llm"])
def test_no_hand_on_blank_images(which, cnn, llm):
    det = cnn if which == "cnn" else llm
    blank = np.stack([np.zeros((480, 640, 3), np.uint8), np.full((480, 640, 3), 128, np.uint8),
                      np.full((480, 640, 3), 255, np.uint8)])
    d = det.detect(blank)
    assert not d.hand.any()
    assert (d.confidence == 0).all()


def test_cnn_finds_rendered_tips(cnn, rendered):
    imgs = np.stack([im for im, _ in rendered])
    d = cnn.detect(imgs)
    assert d.hand.all()
    for j, (_, label) in enumerate(rendered):
        vis = label["visible"]
        err = np.linalg.norm(d.xy[j] - label["pixels_left"], axis=1)[vis]
        assert np.median(err) < 2.0, err
        assert (d.confidence[j][vis] > 0.5).mean() >= 0.8


def test_batched_matches_single(cnn, rendered):
    imgs = np.stack([im for im, _ in rendered])
    d = cnn.detect(imgs)
    for j in range(len(imgs)):
        dj = cnn.detect(imgs[j])
        assert np.allclose(dj.xy[0], d.xy[j], atol=1e-3)


def test_llm_finds_the_hand(llm, rendered):
    imgs = np.stack([im for im, _ in rendered])
    d = llm.detect(imgs)
    assert d.hand.all()
    for j, (_, label) in enumerate(rendered):
        err = np.linalg.norm(d.xy[j] - label["pixels_left"], axis=1)[label["visible"]]
        assert np.median(err) < 40.0, err


def test_without_fine_pass_the_mid_stage_still_finds_tips(rendered):
    # fine_passes=0 stops after the mid stage; its answer is coarser but must still be on the tips
    det = CNNDetector.load(threads=2, fine_passes=0)
    imgs = np.stack([im for im, _ in rendered])
    d = det.detect(imgs)
    assert d.hand.all() and ((d.confidence >= 0) & (d.confidence <= 1)).all()
    for j, (_, label) in enumerate(rendered):
        err = np.linalg.norm(d.xy[j] - label["pixels_left"], axis=1)[label["visible"]]
        assert np.median(err) < 4.0, err


def test_recentred_pass_is_a_second_pass_for_the_tips_that_moved(rendered):
    # recentre_px=0 sends every tip whose crop would move through the fine stage again: the positions of
    # fine_passes=2 (a tip whose re-centred crop is its old one would get its old answer back), with the
    # first pass's visibility opinion
    imgs = np.stack([im for im, _ in rendered])
    two = CNNDetector.load(threads=2, fine_passes=2, recentre_px=None).detect(imgs)
    one = CNNDetector.load(threads=2, recentre_px=None).detect(imgs)
    every = CNNDetector.load(threads=2, recentre_px=0.0).detect(imgs)
    np.testing.assert_allclose(every.xy, two.xy, atol=1e-3)
    np.testing.assert_array_equal(every.confidence, one.confidence)
    # a threshold no tip reaches leaves the one pass's answers; a middling one re-passes some tips
    never = CNNDetector.load(threads=2, recentre_px=1e9).detect(imgs)
    np.testing.assert_array_equal(never.xy, one.xy)
    some = CNNDetector.load(threads=2, recentre_px=0.5).detect(imgs)
    moved = np.linalg.norm(some.xy - one.xy, axis=-1) > 0
    assert moved.any() and not moved.all()
    np.testing.assert_allclose(some.xy[moved], two.xy[moved], atol=1e-3)


def test_peak_gap_is_the_peak_over_the_runner_up_beyond_the_radius():
    from grefit.detect.cnn import peak_gap

    m = torch.zeros(2, 1, 7, 9)
    m[0, 0, 3, 4] = 5.0
    m[0, 0, 3, 6] = 4.5  # 2 cells off: within radius 2, not a runner-up
    m[0, 0, 0, 0] = 1.5  # sqrt(9 + 16) = 5 cells off
    m[1, 0, 1, 1] = 2.0
    m[1, 0, 5, 7] = 1.75  # the second candidate of a map with two modes
    np.testing.assert_allclose(peak_gap(m, radius=2), [[3.5], [0.25]])
    np.testing.assert_allclose(peak_gap(m, radius=4.9)[0], [3.5])
    # (0, 0), exactly 5 cells off, is within radius 5, and no cell lies farther: nothing competes
    assert np.isinf(peak_gap(m, radius=5)[0]).all()
    assert np.isinf(peak_gap(m, radius=20)).all()


@pytest.mark.parametrize("logits, radius, match", [(np.zeros((1, 5, 30)), 3, "logits"), (np.zeros((1, 5, 0, 40)), 3, "logits"),
                                                   (np.zeros((1, 5, 30, 40)), -3, "radius"),
                                                   (np.zeros((1, 5, 30, 40)), float("nan"), "radius"),
                                                   (np.zeros((1, 5, 30, 40)), "3", "radius")])
def test_peak_gap_refuses_other_shapes_and_radii(logits, radius, match):
    # a (N, C, W) map was numpy's unpacking error; radius -3 answered as 3 and NaN as inf (nothing ambiguous)
    from grefit.detect.cnn import peak_gap

    with pytest.raises(ValueError, match=match):
        peak_gap(logits, radius=radius)


def test_ambiguous_tips_are_withheld_and_nothing_else_changes(rendered):
    from grefit.detect.cnn import _to_tensor, peak_gap, shrink

    imgs = np.stack([im for im, _ in rendered])
    free = CNNDetector.load(threads=2, ambiguity_gap=None)
    base = free.detect(imgs)
    with torch.inference_mode():
        heat, _ = free.coarse(_to_tensor(shrink(imgs, free.coarse.down)))
    gap = peak_gap(heat)
    g = float(np.median(gap[base.confidence > 0]))  # a threshold that withholds some of the reported tips
    det = CNNDetector.load(threads=2, ambiguity_gap=g).detect(imgs)
    np.testing.assert_array_equal(det.xy, base.xy)
    np.testing.assert_array_equal(det.hand, base.hand)
    withheld = gap < g
    assert withheld.any() and (~withheld & (base.confidence > 0)).any()
    np.testing.assert_array_equal(det.confidence[withheld], 0.0)
    np.testing.assert_array_equal(det.confidence[~withheld], base.confidence[~withheld])


@pytest.mark.parametrize("kwargs, match", [({"recentre_px": -1.0}, "recentre_px"), ({"recentre_px": float("nan")}, "recentre_px"),
                                           ({"recentre_px": "2"}, "recentre_px"), ({"fine_passes": 1.5}, "fine_passes"),
                                           ({"fine_passes": -1}, "fine_passes"), ({"ambiguity_gap": -0.5}, "ambiguity_gap"),
                                           ({"ambiguity_gap": "1"}, "ambiguity_gap"),
                                           ({"ambiguity_gap": float("nan")}, "ambiguity_gap")])
def test_fine_stage_settings_are_checked(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CNNDetector.load(**kwargs)


@pytest.mark.parametrize("kwargs, match", [({"coarse_radius": -1}, "coarse_radius"), ({"coarse_radius": 1.5}, "coarse_radius"),
                                           ({"coarse_radius": "2"}, "coarse_radius"), ({"threads": -1}, "threads"),
                                           ({"threads": 1.5}, "threads"), ({"threads": "2"}, "threads")])
def test_coarse_radius_and_threads_are_checked_when_built(kwargs, match):
    # they were taken as given and failed at the first detect() in torch (a negative radius: arange's
    # 'upper bound and lower bound inconsistent with step sign', threads: set_num_threads' RuntimeError)
    with pytest.raises(ValueError, match=match):
        CNNDetector.load(**kwargs)


def _duplicate_case(second_bump):
    """A detector whose mid and fine stages know each finger (they snap to its tip within 60 px)
    and whose answer for finger 2 sits on finger 3's tip."""
    from grefit.detect import cnn as C

    det = CNNDetector(C.CoarseNet(), C.MidNet(), C.FineNet())
    tips = np.array([[100.0, 200.0], [200.0, 200.0], [300.0, 200.0], [400.0, 200.0], [500.0, 200.0]])

    def snap(start, fingers):
        """Each finger's stage answer: its own tip when started within 60 px of it."""
        out = start.copy()
        near = np.linalg.norm(start - tips[fingers], axis=1) < 60
        out[near] = tips[fingers][near]
        return out

    det._mid_one = lambda imgs, rows, start, fingers: start
    det._refine_one = lambda imgs, rows, start, fingers: (snap(start, fingers), np.full(len(rows), 3.0))
    heat = np.full((1, 5, 30, 40), -5.0)
    for f, (x, y) in enumerate(C.full_to_coarse(tips)):
        heat[0, f, int(round(y)), int(round(x))] = 5.0
    cx, cy = np.round(C.full_to_coarse(tips[3])).astype(int)
    heat[0, 2, cy, cx] = 8.0  # finger 2's map likes finger 3's tip best
    if second_bump:  # and finger 3's own map has a second bump just outside the excluded disc
        heat[0, 3, cy, cx + 3] = 2.0
    xy = tips.copy()[None]
    xy[0, 2] = tips[3] + [1.0, 0.5]
    logit = np.zeros((1, 5))
    det._resolve_duplicates(np.zeros((1, 480, 640, 3), np.uint8), heat, xy, logit, np.zeros((1, 5)))
    return tips, xy[0], logit[0]


def test_two_fingers_on_one_tip_the_one_with_somewhere_else_to_go_moves():
    tips, xy, logit = _duplicate_case(second_bump=True)
    np.testing.assert_allclose(xy, tips)  # finger 2 went to its own tip, finger 3 came back to its
    assert np.all(np.isfinite(logit))


def test_two_fingers_on_one_tip_with_no_way_to_tell_are_not_reported():
    tips, xy, logit = _duplicate_case(second_bump=False)
    assert np.isneginf(logit[[2, 3]]).all() and np.isfinite(logit[[0, 1, 4]]).all()


def test_traced_networks_answer_as_the_modules_do(cnn, rendered, monkeypatch):
    from grefit.detect import cnn as C

    images = np.stack([left for left, _ in rendered])
    traced = [cnn.detect(images), cnn.detect(images[:1])]
    monkeypatch.setattr(C._Traced, "__call__", lambda self, x: self.net(x))
    eager = [cnn.detect(images), cnn.detect(images[:1])]
    for t, e in zip(traced, eager):
        np.testing.assert_allclose(t.xy, e.xy, atol=1e-4)
        np.testing.assert_allclose(t.confidence, e.confidence, atol=1e-5)
        np.testing.assert_array_equal(t.hand, e.hand)
    assert {tuple(k) for k in cnn.fine._graphs} == {(3, C.CROP, C.CROP)}


def test_grey_crops_are_those_of_the_whole_half_grey_image(rendered):
    from grefit.detect import cnn as C

    images = np.stack([left for left, _ in rendered])
    h, w = images.shape[1:3]
    rng = np.random.default_rng(0)
    orig = C.crop_origins(rng.uniform(-20, 340, (len(images), 5, 2)), w // 2, h // 2, C.MID_CROP)  # some at the borders
    whole = C._cut_crops(C.half_grey(images), np.arange(len(images)), orig, C.MID_CROP)
    np.testing.assert_array_equal(C._half_grey_crops(images, orig, C.MID_CROP), whole)


def test_single_finger_stages_answer_as_the_five_crop_ones(cnn, rendered):
    images = np.stack([left for left, _ in rendered])
    h, w = images.shape[1:3]
    xy = np.stack([lab["pixels_left"] for _, lab in rendered]) + 3.0
    mid5 = cnn._mid(images, xy)
    fine5, vis5 = cnn._refine(images, np.arange(len(images)), xy, w, h)
    rows, fingers = np.nonzero(np.ones(xy.shape[:2], bool))
    np.testing.assert_allclose(cnn._mid_one(images, rows, xy[rows, fingers], fingers), mid5[rows, fingers], atol=1e-4)
    fine1, vis1 = cnn._refine_one(images, rows, xy[rows, fingers], fingers)
    np.testing.assert_allclose(fine1, fine5[rows, fingers], atol=1e-4)
    np.testing.assert_allclose(vis1, vis5[rows, fingers], atol=1e-4)


def test_llm_level0_answers_in_the_pixels_of_a_larger_view(rendered, monkeypatch):
    """A view of twice the size (each pixel repeated 2x2) gives level 0 the same image: the tips scale with it."""
    det = LLMDetector.load(DEFAULT_LLM_WEIGHTS)
    monkeypatch.setattr(det, "refine", lambda level, greys, xy: (xy, np.zeros(xy.shape[:2])))
    img = rendered[0][0]
    big = np.repeat(np.repeat(img, 2, axis=0), 2, axis=1)
    small_xy, big_xy = det.detect(img).xy, det.detect(big).xy
    # pixel centres: x_big = 2 x_small + 0.5
    np.testing.assert_allclose(big_xy, 2.0 * small_xy + 0.5, atol=1e-6)


def test_cnn_detects_views_of_another_size_at_the_trained_scale(cnn, rendered):
    """A 1280x960 view of the same scene (each pixel repeated 2x2) is detected at the scale the nets learnt:
    the same tips, in its pixels.  At its own scale (a hand twice the trained size) tips were 13-85 px off."""
    imgs = np.stack([im for im, _ in rendered])
    big = np.repeat(np.repeat(imgs, 2, axis=1), 2, axis=2)
    small, large = cnn.detect(imgs), cnn.detect(big)
    np.testing.assert_allclose(large.xy, 2.0 * small.xy + 0.5, atol=1e-4)  # pixel centres: x_big = 2 x + 0.5
    np.testing.assert_allclose(large.confidence, small.confidence, atol=1e-5)
    assert np.array_equal(large.hand, small.hand)
    for j, (_, label) in enumerate(rendered):  # against the truth in the big view's pixels
        vis = label["visible"]
        err = np.linalg.norm(large.xy[j] - (2.0 * label["pixels_left"] + 0.5), axis=1)[vis]
        assert np.median(err) < 4.0, err
    # a half-size view: the hand was not found at all before; quick detections scale alike
    half = imgs[:, ::2, ::2]
    assert cnn.detect(half).hand.all()
    np.testing.assert_allclose(cnn.detect_right(big).xy, 2.0 * cnn.detect_right(imgs).xy + 0.5, atol=1e-4)
