"""Training and evaluation data for the fingertip detectors, rendered with domain randomisation.

One *scene* draws a posture (random coupled or free postures, or a named
gesture with noise), a palm placement around the default palm pose
(translation a few centimetres, rotation some tens of degrees) and the hand's
appearance (skin tone, light, shading).  The hand is rendered on a plain
background and composited (by the renderer's segment ids) over a background
drawn from a :class:`BackgroundPool` (the renderer's noise textures and
clutter, flipped, shifted and channel-swapped; plain colours; gradients), then
blurred and noised at random.  A fraction of the scenes has no hand at all
(the hand is placed behind the camera) to teach the "no hand" answer.  Tip
labels and visibility are those of :func:`grefit.synth.render_stereo`.

:func:`render_dataset` renders scenes once and keeps, per image, only what the
detectors train on: the whole image shrunk to 1/4 (coarse CNN stage) and to
1/8 (LLM level 0, the first coarse design), colour crops around each true tip
at full resolution (fine CNN stage, LLM level 2), grey crops at half
resolution (mid CNN stage, LLM level 1), and the labels.  The
arrays go to a cache folder (``/tmp`` by default) as ``.npy`` files that are
memory-mapped when read back.
"""

from __future__ import annotations

import hashlib
import json
import os
import time

import cv2
import numpy as np

from .cnn import COARSE_DOWN, DOWN, half_grey, shrink

__all__ = ["SceneSampler", "BackgroundPool", "composite", "tip_labels", "render_dataset", "load_dataset",
           "render_scene", "BIG", "HALF_BIG", "CACHE_ROOT"]

BIG = 96  # full-resolution colour crop kept around each true tip (fine CNN, finest LLM level)
HALF_BIG = 72  # half-resolution grey crop around each true tip (middle LLM level)
CACHE_ROOT = os.environ.get("GREFIT_DETECT_CACHE", "/tmp/grefit_detect_cache")
CACHE_VERSION = 3
N_BACKGROUNDS = 48


_HAND = []


def self_hand():
    """The default :class:`grefit.hand.HandModel` (made once)."""
    if not _HAND:
        from grefit.hand import HandModel

        _HAND.append(HandModel())
    return _HAND[0]


def _rotation(axis, angle_rad):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    R, _ = cv2.Rodrigues((axis * angle_rad).reshape(3, 1))
    return R


class SceneSampler:
    """Draws randomised scenes (posture, palm pose, appearance); all draws from ``rng``.

    Parameters
    ----------
    trans_m : float
        Palm translation, uniform in ``±trans_m`` along the camera's x and y
        and ``±1.5·trans_m`` in depth.
    rot_deg : float
        Palm rotation about a random axis, uniform in ``±rot_deg``.
    p_no_hand : float
        Fraction of scenes without a hand.
    p_right : float
        Fraction of scenes seen through the rig's right camera instead of the
        left.  The pipeline's default stereo mode detects the tips in both
        views, and the right view shows the hand a baseline further off the
        optical axis than any left-view palm placement: seen only from the
        left, the detector errs about twice as much there.
    """

    def __init__(self, trans_m=0.03, rot_deg=25.0, p_no_hand=0.06, p_right=0.0):
        from grefit.rig import default_palm_pose

        self.base = default_palm_pose()
        self.hand = self_hand()
        self.trans_m = float(trans_m)
        self.rot_deg = float(rot_deg)
        self.p_no_hand = float(p_no_hand)
        if not 0.0 <= float(p_right) <= 1.0:
            raise ValueError(f"p_right must lie in [0, 1], got {p_right}")
        self.p_right = float(p_right)

    def posture(self, rng):
        """Random coupled postures, free ones, or a named gesture with noise."""
        from grefit import synth

        u = rng.random()
        if u < 0.5:
            return synth.random_postures(1, rng, coupled=True)[0]
        if u < 0.7:
            return synth.random_postures(1, rng, coupled=False)[0]
        names = sorted(synth.GESTURES)
        g = np.asarray(synth.GESTURES[names[rng.integers(len(names))]], float)
        return self.hand.clip(g + rng.normal(0.0, 6.0, size=g.shape))

    def palm_pose(self, rng, no_hand=False):
        from grefit.rig import PalmPose

        R0, t0 = np.asarray(self.base.R, float), np.asarray(self.base.t, float)
        if no_hand:  # behind the camera: nothing of the hand is drawn
            return PalmPose(R0, np.array([0.0, 0.0, -1.0]))
        R = _rotation(rng.normal(size=3), np.radians(rng.uniform(-self.rot_deg, self.rot_deg))) @ R0
        dt = rng.uniform(-1.0, 1.0, 3) * self.trans_m * np.array([1.0, 1.0, 1.5])
        return PalmPose(R, t0 + dt)

    def style(self, rng):
        """Skin, light and shading of the hand (the background, blur and noise come in :func:`composite`)."""
        from grefit.render import RenderStyle

        return RenderStyle.random(rng, background="plain", blur_sigma=0.0, noise_sigma=0.0)

    def scene(self, rng):
        no_hand = rng.random() < self.p_no_hand
        return self.posture(rng), self.palm_pose(rng, no_hand), self.style(rng), no_hand

    def view(self, rng):
        """The camera of the next scene: ``"left"`` or ``"right"`` (no draw when ``p_right`` is 0)."""
        return "right" if self.p_right > 0 and rng.random() < self.p_right else "left"


class BackgroundPool:
    """Backgrounds drawn by the renderer (noise textures and clutter) plus plain colours and gradients.

    Each use flips and shifts a stored background at random, so a pool of a
    few dozen gives many different scenes.
    """

    def __init__(self, renderer, rig, n, rng):
        from grefit.render import RenderStyle
        from grefit.rig import PalmPose

        away = PalmPose(np.eye(3), np.array([0.0, 0.0, -1.0]))
        self.images = []
        for j in range(n):
            style = RenderStyle.random(rng, background=("noise", "clutter")[j % 2], blur_sigma=0.0, noise_sigma=0.0)
            self.images.append(renderer.render(np.zeros(20), rig, palm_pose=away, style=style).rgb)

    def draw(self, rng, size):
        w, h = size
        u = rng.random()
        if u < 0.2:  # plain colour
            return np.full((h, w, 3), rng.integers(0, 256, 3), np.uint8)
        if u < 0.3:  # linear gradient between two colours
            a, b = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
            d = rng.normal(size=2)
            ramp = (np.arange(w)[None, :] * d[0] + np.arange(h)[:, None] * d[1])
            ramp = (ramp - ramp.min()) / max(np.ptp(ramp), 1e-9)
            return (a + ramp[..., None] * (b - a)).astype(np.uint8)
        img = self.images[rng.integers(len(self.images))]
        if rng.random() < 0.5:
            img = img[:, ::-1]
        if rng.random() < 0.5:
            img = img[::-1]
        img = np.roll(img, (int(rng.integers(h)), int(rng.integers(w))), axis=(0, 1))
        if rng.random() < 0.3:  # swap colour channels
            img = img[..., rng.permutation(3)]
        return np.ascontiguousarray(img)


def composite(out, background, rng):
    """Hand render over ``background``, then Gaussian blur and sensor noise as :mod:`grefit.render` does."""
    img = np.where(out.ids[..., None] > 0, out.rgb, background)
    if rng.random() < 0.5:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.3, 1.2))
    sigma = rng.uniform(0.0, 6.0)
    if sigma > 0.5:
        img = np.clip(img.astype(np.float32) + rng.normal(0.0, sigma, img.shape).astype(np.float32), 0, 255)
        img = img.astype(np.uint8)
    return np.ascontiguousarray(img)


def tip_labels(angles, pose, rig, out, view="left"):
    """Tip pixels in ``view`` and their visibility, as :func:`grefit.synth.render_stereo` labels them."""
    from grefit.synth import fingertip_visibility

    tips_left = pose.apply(self_hand().fingertips(angles))
    tips_view = rig.to_view(tips_left, view)
    px = np.asarray(rig.project(tips_left, view), np.float64)
    return px, fingertip_visibility(tips_view, px, out.ids, out.depth)


def render_scene(sampler, rng, rig, renderer, backgrounds):
    """Render one randomised scene; returns (rgb (H, W, 3) uint8, tip pixels (5, 2), visible (5,), hand)."""
    angles, pose, style, no_hand = sampler.scene(rng)
    view = sampler.view(rng)
    out = renderer.render(angles, rig, view=view, palm_pose=pose, style=style)
    img = composite(out, backgrounds.draw(rng, rig.image_size), rng)
    if no_hand:
        return img, np.zeros((5, 2)), np.zeros(5, bool), False
    px, vis = tip_labels(angles, pose, rig, out, view)
    return img, px, vis, True


def _crop(img, center, size):
    """``size`` crop of ``img`` around ``center`` (x, y), kept inside the image; returns crop, origin."""
    h, w = img.shape[:2]
    x0 = int(np.clip(np.rint(center[0] - size / 2.0), 0, max(0, w - size)))
    y0 = int(np.clip(np.rint(center[1] - size / 2.0), 0, max(0, h - size)))
    return img[y0:y0 + size, x0:x0 + size], (x0, y0)


def _rig_key(rig):
    """A short digest of a rig's calibration (for the cache key of renders made through it)."""
    parts = [np.asarray(a, np.float64).round(9).tobytes() for a in (rig.K1, rig.D1, rig.K2, rig.D2, rig.R, rig.T)]
    return hashlib.sha1(b"".join(parts) + repr(rig.image_size).encode()).hexdigest()[:12]


def _sampler_key(sampler):
    """The scene sampler's settings that differ from the defaults (the defaults keep the earlier cycles' keys)."""
    default = SceneSampler()
    return {name: getattr(sampler, name) for name in ("trans_m", "rot_deg", "p_no_hand")
            if getattr(sampler, name) != getattr(default, name)}


def _cache_dir(n, seed, root, n_backgrounds, p_right=0.0, rig_key=None, sampler_key=None):
    spec = {"n": n, "seed": seed, "v": CACHE_VERSION, "big": BIG, "half_big": HALF_BIG}
    if sampler_key:  # renders with other palm placements or another share of empty scenes
        spec["sampler"] = sampler_key
    if rig_key is not None:  # renders through another rig than the default
        spec["rig"] = rig_key
    if n_backgrounds != N_BACKGROUNDS:
        spec["bg"] = n_backgrounds
    if p_right:  # keeps the keys of the left-only sets of earlier cycles
        spec["right"] = p_right
    key = json.dumps(spec, sort_keys=True)
    return os.path.join(root, "d" + hashlib.sha1(key.encode()).hexdigest()[:12])


def render_dataset(n, seed, root=None, log=None, sampler=None, n_backgrounds=N_BACKGROUNDS, rig=None):
    """Render ``n`` scenes from ``seed`` into the cache (skipped when already there); returns the folder.

    ``rig`` (default :func:`grefit.rig.default_rig`): the cameras the scenes
    are seen through, e.g. a user's own rig, so that the detector learns the
    views it will be given.
    """
    from grefit.render import Renderer
    from grefit.rig import default_rig

    root = CACHE_ROOT if root is None else root
    sampler = SceneSampler() if sampler is None else sampler
    folder = _cache_dir(n, seed, root, n_backgrounds, sampler.p_right, None if rig is None else _rig_key(rig),
                        _sampler_key(sampler))
    if os.path.exists(os.path.join(folder, "done.json")):
        return folder
    os.makedirs(folder, exist_ok=True)
    rig = default_rig() if rig is None else rig
    w, h = rig.image_size
    renderer = Renderer(width=w, height=h)
    rng = np.random.default_rng(seed)
    backgrounds = BackgroundPool(renderer, rig, n_backgrounds, rng)
    sw, sh = w // DOWN, h // DOWN

    def mm(name, shape, dtype):
        return np.lib.format.open_memmap(os.path.join(folder, name + ".npy"), mode="w+", dtype=dtype, shape=shape)

    small = mm("small", (n, sh, sw, 3), np.uint8)
    quarter = mm("quarter", (n, h // COARSE_DOWN, w // COARSE_DOWN, 3), np.uint8)
    crops = mm("crops", (n, 5, BIG, BIG, 3), np.uint8)
    crop_org = mm("crop_org", (n, 5, 2), np.int32)
    half = mm("half", (n, 5, HALF_BIG, HALF_BIG), np.uint8)
    half_org = mm("half_org", (n, 5, 2), np.int32)
    tips = mm("tips", (n, 5, 2), np.float32)
    visible = mm("visible", (n, 5), np.bool_)
    hand = mm("hand", (n,), np.bool_)
    t0 = time.time()
    for i in range(n):
        img, px, vis, has_hand = render_scene(sampler, rng, rig, renderer, backgrounds)
        no_hand = not has_hand
        small[i] = shrink(img[None])[0]
        quarter[i] = shrink(img[None], COARSE_DOWN)[0]
        inside = np.all(np.isfinite(px), 1) & (px[:, 0] > -0.5) & (px[:, 0] < w - 0.5) & (px[:, 1] > -0.5) & (px[:, 1] < h - 0.5)
        grey_half = half_grey(img[None])[0]  # exactly the mid stage's input at detection time
        for k in range(5):
            c = px[k] if (inside[k] and not no_hand) else np.array([w / 2, h / 2])
            crops[i, k], crop_org[i, k] = _crop(img, c, BIG)
            half[i, k], half_org[i, k] = _crop(grey_half, (c - 0.5) / 2.0, HALF_BIG)
        tips[i] = px
        visible[i] = vis & inside
        hand[i] = not no_hand
        if log is not None and (i + 1) % 500 == 0:
            log(f"rendered {i + 1}/{n} ({(time.time() - t0) / (i + 1) * 1000:.1f} ms each)")
    for a in (small, quarter, crops, crop_org, half, half_org, tips, visible, hand):
        a.flush()
    with open(os.path.join(folder, "done.json"), "w") as f:
        json.dump({"n": n, "seed": seed, "seconds": time.time() - t0, "image_size": [w, h]}, f)
    return folder


def load_dataset(folder):
    """The arrays of a cached dataset, memory-mapped, as a dict."""
    out = {}
    for name in ("small", "quarter", "crops", "crop_org", "half", "half_org", "tips", "visible", "hand"):
        out[name] = np.load(os.path.join(folder, name + ".npy"), mmap_mode="r")
    with open(os.path.join(folder, "done.json")) as f:
        out["meta"] = json.load(f)
    return out
