"""End-to-end accuracy on rendered postures (``grefit evaluate``, ``grefit demo``).

Postures are rendered in both views with the rig and palm placement, the
whole pipeline runs from the pixels (detector on the left image, local stereo,
PSOMs), and the result is compared with the ground truth of the renderer:

* ``fingertip_*_mm``: the reconstructed fingertips (forward kinematics of the
  recovered angles) against the true ones, over the tips visible in both
  views (in mono mode: in the left view, the only one it reads) that the
  pipeline measured;
* ``angle_*_deg``: the four angles of those digits against the true ones;
* ``psom_stage_*_mm``: the true 3-D fingertips fed straight into the PSOMs
  (the paper's measure), over every tip of every posture;
* ``detection_mean_px``: the detector's pixel error on the tips visible in
  the left view, in the frames where it found a hand, whether it reported
  each tip or withheld it (``grefit detect-eval`` counts the reported tips
  only, so it reads lower); null when it found no hand at all;
* ``visible_fraction``: tips visible in both views (mono mode: the left), of all tips;
* ``frames_per_second``: detect + stereo + PSOM, rendering excluded, after
  one untimed warm-up pass over the first batch (the first call traces the
  detector's graphs and loads the compiled PSOM search: seconds, which
  would otherwise dominate a small ``n``).

Postures with hidden fingertips are not dropped: their visible tips count
above, and ``with_hidden`` reports them apart (how many, and the error of the
tips the pipeline could not see).  Visible tips the pipeline failed to
measure are counted in ``n_missed``.
"""

from __future__ import annotations

import time

import numpy as np

from ._arrays import whole_number
from .hand import FINGERS, HandModel
from .posture import HandPosture, finger_joint_index, mono_couple

__all__ = ["METRIC_KEYS", "evaluate_postures", "random_test_postures", "compare", "render_pairs"]

METRIC_KEYS = ("fingertip_mean_mm", "fingertip_max_mm", "angle_mean_deg", "angle_max_deg",
               "psom_stage_mean_mm", "psom_stage_max_mm", "detection_mean_px", "visible_fraction",
               "frames_per_second")


def random_test_postures(n, seed, hand=None, mono=False):
    """``n`` random postures uniform within the limits, coupled (and mono-coupled for mono mode)."""
    from .synth import random_postures

    hand = hand or HandModel()
    a = random_postures(n, np.random.default_rng(seed), coupled=True, hand=hand)
    if mono:
        a = hand.couple(mono_couple(a, hand.limits_deg))
    return a


def render_pairs(angles, rig, palm_pose, style=None, progress=False, desc="render", hand=None):
    """Render stereo pairs of postures: (lefts, rights, labels list).

    ``hand``: the :class:`~grefit.hand.HandModel` rendered and labelled
    (default: the 185 mm hand).
    """
    from .render import Renderer
    from .synth import render_stereo_views

    renderer = Renderer(*rig.image_size, hand=hand)
    lefts, rights, labels = [], [], []
    it = angles
    if progress:
        from tqdm import tqdm

        it = tqdm(angles, desc=desc, unit="pair", mininterval=0.5, leave=False)
    for a in it:
        l, r, lab = render_stereo_views(a, rig, palm_pose, style, renderer)
        lefts.append(l.rgb)
        rights.append(r.rgb)
        labels.append(lab)
    return np.stack(lefts), np.stack(rights), labels


def _stats(v):
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None, None
    return float(v.mean()), float(v.max())


def compare(results, labels, hand=None, views="both"):
    """Errors of pipeline results against ground-truth labels.

    Parameters
    ----------
    results : FrameResults (B frames)
    labels : list of B label dicts (:func:`grefit.synth.render_stereo`)
    views : "both" or "left"
        Which views a tip must be visible in to count as ``visible``: both
        for stereo, the left for mono mode (the right camera then plays no
        part: counting its view dropped a tip only it could not see).

    Returns
    -------
    dict with per-tip arrays: ``tip_err_mm`` (B, 5), ``angle_err_deg`` (B, 5, 4),
    ``det_err_px`` (B, 5), ``visible`` (B, 5) and ``found`` (B, 5).
    """
    gt_tips = np.stack([np.asarray(l["fingertips_cam"], dtype=float) for l in labels])
    gt_ang = np.stack([np.asarray(l["angles_deg"], dtype=float) for l in labels])
    gt_px = np.stack([np.asarray(l["pixels_left"], dtype=float) for l in labels])
    if views not in ("both", "left"):
        raise ValueError(f"views must be 'both' or 'left', got {views!r}")
    vis_left = np.stack([np.asarray(l["visible"], dtype=bool) for l in labels])
    vis = vis_left & (np.stack([np.asarray(l["visible_right"], dtype=bool) for l in labels])
                      if views == "both" else True)
    tip_err = 1000.0 * np.linalg.norm(results.tips_cam - gt_tips, axis=2)
    ang_err = np.stack([np.abs(results.angles_deg[:, finger_joint_index(f)] - gt_ang[:, finger_joint_index(f)])
                        for f in range(5)], axis=1)
    det_err = np.linalg.norm(results.detections_px - gt_px, axis=2)
    det_err = np.where(results.hand[:, None], det_err, np.nan)
    return {"tip_err_mm": tip_err, "angle_err_deg": ang_err, "det_err_px": det_err, "visible": vis,
            "visible_left": vis_left, "found": results.found}


def summarize(cmp, psom_err_mm, seconds, n_frames):
    """The evaluation summary (:data:`METRIC_KEYS` + counts + ``with_hidden``) from :func:`compare` output."""
    vis, found = cmp["visible"], cmp["found"]
    used = vis & found
    tip_mean, tip_max = _stats(cmp["tip_err_mm"][used])
    ang_mean, ang_max = _stats(cmp["angle_err_deg"][used])
    psom_mean, psom_max = _stats(psom_err_mm)
    det_mean, _ = _stats(cmp["det_err_px"][cmp["visible_left"]])
    hidden_posture = ~np.all(vis, axis=1)
    out = {
        "fingertip_mean_mm": tip_mean,
        "fingertip_max_mm": tip_max,
        "angle_mean_deg": ang_mean,
        "angle_max_deg": ang_max,
        "psom_stage_mean_mm": psom_mean,
        "psom_stage_max_mm": psom_max,
        "detection_mean_px": det_mean,
        "visible_fraction": float(vis.mean()) if vis.size else None,
        "frames_per_second": float(n_frames / seconds) if seconds > 0 else None,
        "n_postures": int(vis.shape[0]),
        "n_tips": int(vis.size),
        "n_visible_tips": int(vis.sum()),
        "n_measured": int(used.sum()),
        "n_missed": int((vis & ~found).sum()),
        "n_psom_tips": int(np.size(psom_err_mm)),
    }
    all_vis = ~hidden_posture
    m, x = _stats(cmp["tip_err_mm"][all_vis[:, None] & used])
    out["all_visible"] = {"n_postures": int(all_vis.sum()), "fingertip_mean_mm": m, "fingertip_max_mm": x}
    hv = hidden_posture[:, None]
    m, x = _stats(cmp["tip_err_mm"][hv & used])
    hm, hx = _stats(cmp["tip_err_mm"][~vis])
    out["with_hidden"] = {
        "n_postures": int(hidden_posture.sum()),
        "n_hidden_tips": int((~vis).sum()),
        "fingertip_mean_mm": m,          # their visible, measured tips
        "fingertip_max_mm": x,
        "hidden_tip_mean_mm": hm,        # the tips nobody could see: held / rest angles
        "hidden_tip_max_mm": hx,
        "hidden_tips_measured": int((~vis & found).sum()),
    }
    per = {}
    for f, name in enumerate(FINGERS):
        pm, px = _stats(cmp["tip_err_mm"][:, f][used[:, f]])
        per[name] = {"fingertip_mean_mm": pm, "fingertip_max_mm": px, "n": int(used[:, f].sum())}
    out["per_finger"] = per
    return out


def psom_stage_errors(posture, labels_or_tips_hand, hand):
    """Fingertip errors (mm, (N, 5)) of the PSOMs fed the true 3-D fingertips (hand frame)."""
    tips = np.asarray(labels_or_tips_hand, dtype=float)
    res = posture.solve(tips)
    return 1000.0 * np.linalg.norm(res.tips_hand - tips, axis=2)


def evaluate_postures(angles, rig, palm_pose, detector="cnn", mono=False, batch=32, style=None, progress=False,
                      hand=None, pipeline_options=None, per_tip=False):
    """Render ``angles`` (N, 20), run the pipeline from the pixels, and summarise.

    Parameters
    ----------
    angles : array_like, shape (N, 20) or (20,)
        Postures, degrees, within the hand's joint limits (``ValueError``
        naming the first joint outside them otherwise).
    detector : "cnn", "llm", "oracle" or a detector object
        ``oracle`` feeds the renderer's true fingertip pixels (visible tips
        only) instead of a detector: the stereo + PSOM stages alone.
    mono : bool
        Mono mode (the postures should then follow the tendon coupling).
    pipeline_options : dict, optional
        Keyword arguments of :class:`grefit.pipeline.Pipeline`.
    per_tip : bool
        Also return the per-tip arrays of :func:`compare` under ``per_tip``
        (numpy arrays: not part of the JSON summary), with the PSOM stage's
        errors as ``psom_err_mm`` (N, 5).

    Returns
    -------
    dict (see :func:`summarize`), plus ``detector``, ``mode``, ``stereo`` (``tips``, ``fused``,
    ``template`` or ``mono``) and ``refine``.
    """
    from .detect.common import Detections
    from .pipeline import Pipeline, load_detector

    hand = hand or HandModel()
    # a plain reshape read (40,) as two postures and (19,) was numpy's reshape error
    angles = np.asarray(hand._as_batch(angles, name="angles")[0], dtype=float)
    if len(angles) == 0:  # was numpy's "need at least one array to concatenate"
        raise ValueError("angles holds no postures (shape (0, 20))")
    out = np.flatnonzero(~hand.within_limits(angles))
    if len(out):  # the PSOMs search within the limits: such a posture's error measures the limits, not GREFIT
        raise ValueError(f"angles[{int(out[0])}]: {hand._outside_limits(angles[out[0]])}")
    batch = whole_number(batch, "batch")
    if batch < 1:  # 0 was range()'s 'arg 3 must not be zero'
        raise ValueError(f"batch must be >= 1, got {batch}")
    det_name = detector if isinstance(detector, str) else type(detector).__name__
    det = None
    if isinstance(detector, str):
        if detector != "oracle":
            det = load_detector(detector)
    else:
        det = detector
    pipe = Pipeline(rig, palm_pose, det, hand=hand, mono=mono, **(pipeline_options or {}))
    all_res, all_labels = [], []
    seconds = 0.0
    chunks = range(0, len(angles), batch)
    if progress:
        from tqdm import tqdm

        chunks = tqdm(chunks, desc="evaluate", unit="batch", mininterval=0.5)
    for s in chunks:
        a = angles[s:s + batch]
        lefts, rights, labels = render_pairs(a, rig, palm_pose, style, hand=hand)
        dets = right = None
        if det is None:  # the oracle: true pixels in both views
            dets, right = (Detections(xy=np.stack([l[f"pixels_{v}"] for l in labels]).astype(float),
                                      confidence=np.stack([l[key] for l in labels]).astype(float),
                                      hand=np.ones(len(labels), bool))
                           for v, key in (("left", "visible"), ("right", "visible_right")))
        if s == 0:  # warm-up, untimed: the first call traces the detector's graphs and loads compiled code
            pipe.process(np.arange(s, s + len(a)), lefts, rights, detections=dets, warm=False, right_detections=right)
        t0 = time.perf_counter()
        res = pipe.process(np.arange(s, s + len(a)), lefts, rights, detections=dets, warm=False,
                           right_detections=right)
        seconds += time.perf_counter() - t0
        all_res.append(res)
        all_labels.extend(labels)
    from .pipeline import FrameResults

    res = FrameResults(*(np.concatenate([getattr(r, k) for r in all_res]) for k in FrameResults.__dataclass_fields__))
    cmp = compare(res, all_labels, hand, views="left" if mono else "both")
    tips_hand = np.stack([np.asarray(l["fingertips_hand"], dtype=float) for l in all_labels])
    psom_err = psom_stage_errors(HandPosture(hand), tips_hand, hand)
    out = summarize(cmp, psom_err, seconds, len(angles))
    out["detector"] = det_name
    out["mode"] = "mono" if mono else "stereo"
    out["stereo"] = "mono" if mono else pipe.stereo_mode  # as process's summary.json: which disparity source
    out["refine"] = pipe.refine
    if per_tip:
        out["per_tip"] = dict(cmp, psom_err_mm=psom_err)
    return out
