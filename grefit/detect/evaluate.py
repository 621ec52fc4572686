"""Held-out evaluation of the fingertip detectors on fresh renders.

The held-out frames come from :func:`grefit.synth.render_stereo` with the
renderer's own random styles (:meth:`grefit.render.RenderStyle.random`:
backgrounds, light, skin, noise, blur), postures of the training family and
the palm moderately moved around the default placement; a few frames have no
hand.  Only the left view (640×480 with the default rig) is detected.

Per detector:

* pixel errors (mean, median, 95th percentile, max) over the visible tips
  that the detector reports (hand found, confidence >= 0.5);
* ``miss_rate``: visible tips it does not report (None without visible tips);
* ``false_tip_rate``: hidden or out-of-image tips it reports as visible (None
  without such tips);
* ``hand_accuracy``: hand / no-hand decisions that are right;
* ``ms_per_frame``: wall time of ``detect`` on one frame (batch 1, median of
  the frames, at least :data:`MIN_TIMED_CALLS` calls after a warm-up), and
  ``ms_per_frame_batch16`` in batches of 16.
"""

from __future__ import annotations

import time

import numpy as np

from .common import Detections

__all__ = ["heldout_set", "detect_all", "reported", "reported_errors", "evaluate_detector", "evaluate", "EVAL_SEED"]

EVAL_SEED = 20260  # the training renders use other seeds (tools/train_detector.py: 0)
CONF_THRESHOLD = 0.5


def heldout_set(n, seed=EVAL_SEED, trans_m=0.02, rot_deg=15.0, p_no_hand=0.05, progress=False):
    """Render ``n`` held-out left views; returns (images (n, H, W, 3), tips (n, 5, 2), visible (n, 5), hand (n,)).

    ``progress``: a progress bar on stderr while rendering.
    """
    from grefit.render import Renderer, RenderStyle
    from grefit.rig import default_rig
    from grefit.synth import render_stereo

    from .data import SceneSampler

    rig = default_rig()
    renderer = Renderer(*rig.image_size)
    sampler = SceneSampler(trans_m=trans_m, rot_deg=rot_deg, p_no_hand=p_no_hand)
    rng = np.random.default_rng(seed)
    w, h = rig.image_size
    try:
        images = np.zeros((n, h, w, 3), np.uint8)
    except (MemoryError, ValueError):  # numpy's "array is too big" is a ValueError: both are the size of n
        raise MemoryError(f"{n} held-out frames of {w}x{h} need {n * h * w * 3 / 1e9:.3g} GB, "
                          "more than memory holds") from None
    tips = np.zeros((n, 5, 2))
    visible = np.zeros((n, 5), bool)
    hand = np.zeros(n, bool)
    frames = range(n)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc="render held-out", unit="frame", mininterval=0.5, leave=False)
    for i in frames:
        angles, pose, _, no_hand = sampler.scene(rng)
        style = RenderStyle.random(rng)
        left, _, label = render_stereo(angles, rig, pose, style=style, renderer=renderer, rng=rng)
        images[i] = left
        if not no_hand:
            tips[i] = label["pixels_left"]
            visible[i] = label["visible"]
            hand[i] = True
    return images, tips, visible, hand


#: least number of timed ``detect`` calls (a small set is gone over again: its median is then not one call's time)
MIN_TIMED_CALLS = 10


def _time_detect(detector, images, batch):
    """Median milliseconds per frame of ``detect`` over the frames, in batches of ``batch``.

    After three warm-up calls (the first traces the networks' graphs, the
    next ones let torch's executor specialise them: together seconds), at
    least :data:`MIN_TIMED_CALLS` calls are timed, going over a small set
    more than once.
    """
    for _ in range(3):  # warm-up (graph tracing and specialisation, allocations, primitive caches)
        detector.detect(images[:batch])
    starts = list(range(0, len(images) - batch + 1, batch))
    if starts:
        starts = starts * -(-MIN_TIMED_CALLS // len(starts))
    times = []
    for j in starts:
        t0 = time.perf_counter()
        detector.detect(images[j:j + batch])
        times.append((time.perf_counter() - t0) * 1000.0 / batch)
    return float(np.median(times)) if times else float("nan")


def detect_all(detector, images, batch=32):
    """``detector.detect`` over ``images`` in batches of ``batch`` -> one :class:`Detections`."""
    parts = [detector.detect(images[j:j + batch]) for j in range(0, len(images), batch)]
    return Detections(np.concatenate([p.xy for p in parts]), np.concatenate([p.confidence for p in parts]),
                      np.concatenate([p.hand for p in parts]))


def reported(det):
    """(n, 5) bool: the tips :class:`Detections` ``det`` reports (hand found, confidence >= :data:`CONF_THRESHOLD`)."""
    return det.hand[:, None] & (det.confidence >= CONF_THRESHOLD)


def reported_errors(det, tips, visible, hand):
    """Pixel errors (n, 5) of :class:`Detections` ``det`` against the true ``tips``: NaN except on the
    visible tips it :func:`reported`."""
    err = np.linalg.norm(det.xy - tips, axis=-1)
    return np.where(visible & hand[:, None] & reported(det), err, np.nan)


def evaluate_detector(name, detector, images, tips, visible, hand):
    """Scores of one detector on a held-out set (see the module docstring)."""
    det = detect_all(detector, images)
    ms1 = _time_detect(detector, images, 1)
    ms16 = _time_detect(detector, images, 16) if len(images) >= 16 else None
    rep = reported(det)
    vis = visible & hand[:, None]
    found = vis & rep
    e = np.linalg.norm(det.xy - tips, axis=-1)[found]
    n_vis = int(vis.sum())
    hidden = hand[:, None] & ~visible

    def stat(f):
        return round(float(f(e)), 3) if len(e) else None

    return {
        "name": name,
        "mean_px": stat(np.mean),
        "median_px": stat(np.median),
        "p95_px": stat(lambda a: np.percentile(a, 95)),
        "max_px": stat(np.max),
        "miss_rate": _rate((vis & ~rep).sum(), n_vis),
        "false_tip_rate": _rate((hidden & rep).sum(), hidden.sum()),
        "hand_accuracy": round(float((det.hand == hand).mean()), 4),
        "ms_per_frame": round(ms1, 3),
        "ms_per_frame_batch16": None if ms16 is None else round(ms16, 3),
        "n_visible_tips": n_vis,
    }


def _rate(count, total):
    """``count / total`` to 4 places; None where ``total`` is 0 (no tip of that kind: the rate is undefined, not 0)."""
    return round(float(count) / int(total), 4) if total else None


def evaluate(detectors, n=200, seed=EVAL_SEED, progress=False):
    """``detectors``: list of (name, detector).  Returns the ``detect-eval`` report dict.

    ``progress``: progress bars on stderr (rendering, then one step per detector).
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)  # the 2-core figures; the caller's setting is restored
    try:
        return _evaluate(detectors, n, seed, progress)
    finally:
        torch.set_num_threads(before)


def _evaluate(detectors, n, seed, progress):
    images, tips, visible, hand = heldout_set(n, seed, progress=progress)
    todo = detectors
    if progress:
        from tqdm import tqdm

        todo = tqdm(detectors, desc="evaluate detectors", unit="detector", leave=False)
    rows = [evaluate_detector(name, d, images, tips, visible, hand) for name, d in todo]
    return {"n_frames": int(n), "seed": int(seed), "image_size": [int(images.shape[2]), int(images.shape[1])],
            "detectors": rows}
