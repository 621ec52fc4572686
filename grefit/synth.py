"""Synthetic postures, trajectories and rendered stereo pairs with ground truth.

* :func:`random_postures`: uniform within the joint limits, optionally coupled
  (DIP = 2/3 PIP, thumb IP = MCP; :meth:`HandModel.couple`).
* :data:`GESTURES`: named postures (coupled, within limits).
* :func:`smooth_trajectory`: smooth random motion for video: key postures
  (random or gestures) every 0.6–1.4 s, joined per joint by monotone cubic
  (PCHIP) interpolation, so the path stays inside the limits and honours the
  coupling.
* :func:`render_stereo`: both views of a rig plus the label of the frame.

Visibility of a fingertip in a view (:func:`fingertip_visibility`): the tip
projects inside the image and, within one pixel of its projection, no
segment other than the tip's own cap lies in front of it.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from ._arrays import generator, instance_of, whole_number
from .hand import FINGERS, JOINT_NAMES, N_JOINTS, HandModel, segment_index

__all__ = [
    "GESTURES",
    "random_postures",
    "smooth_trajectory",
    "render_stereo",
    "render_stereo_views",
    "fingertip_visibility",
    "label_to_json",
    "gesture",
]

_HAND = HandModel()


def gesture(**joints):
    """A coupled (20,) posture from ``joint_name=degrees`` (missing joints 0).

    Finger shortcuts: ``<finger>=(abd, mcp, pip)`` sets a finger's MCP
    abduction and flexion and its PIP (DIP follows by coupling);
    ``thumb=(cmc_abd, cmc_flex, mcp)`` likewise (IP follows).
    """
    a = np.zeros(N_JOINTS)
    unknown = sorted(k for k in joints if k not in FINGERS and k not in JOINT_NAMES)
    if unknown:  # was "tuple.index(x): x not in tuple"
        raise ValueError(f"gesture: unknown joint or finger name(s) {', '.join(unknown)}; "
                         f"use a finger ({', '.join(FINGERS)}) or a joint name such as index_pip_flex")
    for key, val in joints.items():
        if key in FINGERS:
            d = FINGERS.index(key)
            a[4 * d : 4 * d + 3] = val
        else:
            a[JOINT_NAMES.index(key)] = val
    return _HAND.couple(a)


_FIST_FINGER = (0.0, 90.0, 100.0)
_THUMB_OVER = (30.0, 45.0, 45.0)

GESTURES = {
    "open": gesture(),
    "spread": gesture(thumb=(10.0, -20.0, 0.0), index=(15.0, 0, 0), middle=(8.0, 0, 0), ring=(15.0, 0, 0), little=(15.0, 0, 0)),
    "relaxed": gesture(thumb=(15.0, 10.0, 15.0), index=(0, 20.0, 25.0), middle=(0, 25.0, 30.0), ring=(0, 30.0, 35.0), little=(0, 35.0, 40.0)),
    "fist": gesture(thumb=_THUMB_OVER, index=_FIST_FINGER, middle=_FIST_FINGER, ring=_FIST_FINGER, little=_FIST_FINGER),
    "point": gesture(thumb=_THUMB_OVER, index=(0, 0, 0), middle=_FIST_FINGER, ring=_FIST_FINGER, little=_FIST_FINGER),
    "victory": gesture(thumb=_THUMB_OVER, index=(12.0, 0, 0), middle=(12.0, 0, 0), ring=_FIST_FINGER, little=_FIST_FINGER),
    "pinch": gesture(thumb=(26.0, 27.0, 23.0), index=(2.0, 46.0, 49.0), middle=(0, 30.0, 40.0), ring=(0, 35.0, 45.0), little=(0, 40.0, 50.0)),
    "ok": gesture(thumb=(26.0, 27.0, 23.0), index=(2.0, 46.0, 49.0), middle=(5.0, 5.0, 5.0), ring=(8.0, 5.0, 5.0), little=(12.0, 5.0, 5.0)),
    "thumbs_up": gesture(thumb=(20.0, -15.0, 0.0), index=_FIST_FINGER, middle=_FIST_FINGER, ring=_FIST_FINGER, little=_FIST_FINGER),
}


def _count(n, name):
    """``n`` as a count >= 0; ``ValueError`` naming ``name`` otherwise (2.5 was cut to 2, -1 a numpy error)."""
    n = whole_number(n, name)
    if n < 0:
        raise ValueError(f"{name} must be >= 0, got {n!r}")
    return n


def random_postures(n, rng, coupled=True, hand=None):
    """Random postures, uniform within the joint limits.

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator or int
        The random source, or its seed.
    coupled : bool
        Apply :meth:`HandModel.couple` (the DIP and thumb-IP angles then
        follow PIP and thumb MCP instead of being drawn).
    hand : HandModel, optional

    Returns
    -------
    ndarray, shape (n, 20)
        Degrees.
    """
    hand = hand or _HAND
    n, rng = _count(n, "n"), generator(rng)
    lo, hi = hand.limits_deg[:, 0], hand.limits_deg[:, 1]
    try:
        a = rng.uniform(lo, hi, size=(n, N_JOINTS))
    except (MemoryError, ValueError):  # numpy's "array is too big" is a ValueError: both are the size of n
        raise MemoryError(f"{n} postures need {n * N_JOINTS * 8 / 1e9:.3g} GB, more than memory holds") from None
    return hand.couple(a) if coupled else a


def smooth_trajectory(n_frames, rng, fps=30.0, hand=None, p_gesture=0.35, key_interval_s=(0.6, 1.4)):
    """A smooth random posture sequence for video.

    Parameters
    ----------
    n_frames : int
    rng : numpy.random.Generator or int
        The random source, or its seed.
    fps : float
        Frames per second (sets how many frames lie between key postures).
    hand : HandModel, optional
    p_gesture : float
        Probability that a key posture is a named gesture (with ±5° noise)
        rather than a uniform random posture.
    key_interval_s : (float, float)
        Range of the time between key postures, seconds.

    Returns
    -------
    ndarray, shape (n_frames, 20)
        Degrees; coupled and within the limits at every frame.
    """
    hand = hand or _HAND
    n_frames, rng = _count(n_frames, "n_frames"), generator(rng)
    try:
        fps, lo_s, hi_s, p_gesture = float(fps), *map(float, key_interval_s), float(p_gesture)
    except (TypeError, ValueError):
        raise ValueError(f"fps, key_interval_s (two seconds) and p_gesture must be numbers, "
                         f"got {fps!r}, {key_interval_s!r}, {p_gesture!r}") from None
    if not 0 < fps < np.inf:  # 0 divided by zero, a negative rate gave one key posture for the whole path
        raise ValueError(f"fps must be positive, got {fps!r}")
    if not 0 < lo_s <= hi_s < np.inf:  # a zero interval never reached the end: an endless loop
        raise ValueError(f"key_interval_s must be (shortest, longest) seconds with 0 < shortest <= longest, "
                         f"got {key_interval_s!r}")
    if not 0 <= p_gesture <= 1:
        raise ValueError(f"p_gesture must be a probability in [0, 1], got {p_gesture!r}")
    key_interval_s = (lo_s, hi_s)
    if n_frames == 0:
        return np.zeros((0, N_JOINTS))
    duration = (n_frames - 1) / float(fps)
    times = [0.0]
    while times[-1] < duration:
        times.append(times[-1] + rng.uniform(*key_interval_s))
    names = sorted(GESTURES)
    keys = []
    for _ in times:
        if rng.random() < p_gesture:
            g = GESTURES[names[rng.integers(len(names))]]
            keys.append(hand.clip(hand.couple(g + rng.normal(0.0, 5.0, N_JOINTS))))
        else:
            keys.append(random_postures(1, rng, coupled=True, hand=hand)[0])
    t = np.arange(n_frames) / float(fps)
    if len(times) == 1:
        path = np.repeat(np.asarray(keys), n_frames, axis=0)
    else:
        path = PchipInterpolator(np.asarray(times), np.asarray(keys), axis=0)(t)
    return hand.clip(hand.couple(path))


def fingertip_visibility(tips_view, pixels, ids, depth, tol_m=0.004, radius_px=1, hand=None):
    """Per-fingertip visibility from a view's id and depth buffers.

    A tip is visible when it projects inside the image and some pixel within
    ``radius_px`` of its projection shows either something farther away than
    the tip (background included) or the tip's own distal segment no more
    than its cap's diameter (+ ``tol_m``) in front of it: the fingertip
    itself is what the camera sees there, even when the cap's pole faces
    away. Any other segment in front hides it.

    Parameters
    ----------
    tips_view : array_like, shape (5, 3)
        Fingertips in this view's camera frame, metres.
    pixels : array_like, shape (5, 2)
        Their projections ``(u, v)`` in this view.
    ids, depth : ndarray, shape (H, W)
        Rendered segment ids and depth (camera Z, metres, ``inf`` background).
    tol_m : float
        Depth tolerance, metres.
    radius_px : int
        Half-size of the square neighbourhood searched around the pixel.
    hand : HandModel, optional
        Source of the tip radii (default 185 mm hand).

    Returns
    -------
    ndarray, shape (5,) bool
    """
    hand = hand or _HAND
    h, w = ids.shape
    vis = np.zeros(5, bool)
    for d, f in enumerate(FINGERS):
        z = float(tips_view[d][2])
        if not np.all(np.isfinite(pixels[d])) or z <= 0:  # behind the camera: no pixel (NaN, a cast warning)
            continue
        u, v = np.rint(pixels[d]).astype(int)
        if not (0 <= u < w and 0 <= v < h):
            continue
        ys, xs = slice(max(v - radius_px, 0), v + radius_px + 1), slice(max(u - radius_px, 0), u + radius_px + 1)
        win_id, win_z = ids[ys, xs], depth[ys, xs]
        own = (win_id == segment_index(f, 2) + 1) & (win_z >= z - 2.0 * hand.radii[f][3] - tol_m)
        vis[d] = bool(np.any(own | (win_z > z + tol_m)))
    return vis


def _renderer_for(rig, renderer, hand):
    """``renderer``, or a new one of ``rig``'s size for ``hand``; ValueError where the two hands differ."""
    from .render import Renderer
    from .rig import StereoRig

    instance_of(rig, StereoRig, "rig")
    instance_of(hand, HandModel, "hand", optional=True)  # 150 failed deep in grefit.mesh
    if renderer is None:
        return Renderer(*rig.image_size, hand=hand)
    instance_of(renderer, Renderer, "renderer", optional=True)
    if hand is not None and hand is not renderer.hand and \
            not np.isclose(float(hand.hand_length_mm), float(renderer.hand.hand_length_mm)):
        raise ValueError(f"the renderer draws a {renderer.hand.hand_length_mm:g} mm hand, "
                         f"but hand is {hand.hand_length_mm:g} mm")
    return renderer


def render_stereo_views(angles_deg, rig, palm_pose, style=None, renderer=None, rng=None, hand=None):
    """Render both views and the label; returns :class:`~grefit.render.RenderOutput` objects.

    Parameters
    ----------
    angles_deg : array_like, shape (20,)
        Degrees, used as given.
    rig : StereoRig
    palm_pose : PalmPose or None
        Hand frame -> left camera frame (None: ``data/palm_pose.json``).
    style : RenderStyle, optional
    renderer : Renderer, optional
        Reused if given (one is created, with the process's shared GL context, otherwise).
    rng : numpy.random.Generator or int, optional
        Sensor-noise source (or its seed).
    hand : HandModel, optional
        The hand rendered and labelled.  Default: the renderer's hand (the
        185 mm hand for a new renderer).  With both ``renderer`` and ``hand``
        given, their hand lengths must agree (``ValueError`` otherwise).

    Returns
    -------
    left, right : RenderOutput
    label : dict
        See :func:`render_stereo`.
    """
    from .rig import PalmPose, default_palm_pose

    renderer = _renderer_for(rig, renderer, hand)
    # a plain reshape answered a dict, a string or 19 angles with numpy's conversion and reshape errors
    a = renderer.hand._as_batch(angles_deg)[0]
    if a.shape[0] != 1:
        raise ValueError(f"angles_deg must have shape (20,): one posture per stereo pair, got {np.shape(angles_deg)}")
    angles = a[0]
    # None as Renderer.render; it was an AttributeError after both views were rendered
    palm_pose = instance_of(palm_pose, PalmPose, "palm_pose", optional=True) or default_palm_pose()
    if rng is not None:  # one generator for both views: a seed passed on would give them the same noise
        rng = generator(rng)
    left = renderer.render(angles, rig, "left", palm_pose, style, rng=rng)
    right = renderer.render(angles, rig, "right", palm_pose, style, rng=rng)
    tips_hand = renderer.hand.fingertips(angles)
    tips_cam = palm_pose.apply(tips_hand)
    px_l, px_r = rig.project(tips_cam, "left"), rig.project(tips_cam, "right")
    label = {
        "angles_deg": angles.copy(),
        "fingertips_cam": tips_cam,
        "fingertips_hand": tips_hand,
        "pixels_left": px_l,
        "pixels_right": px_r,
        "visible": fingertip_visibility(tips_cam, px_l, left.ids, left.depth, hand=renderer.hand),
        "visible_right": fingertip_visibility(
            rig.to_view(tips_cam, "right"), px_r, right.ids, right.depth, hand=renderer.hand
        ),
        "palm_pose": {"R": palm_pose.R.copy(), "t": palm_pose.t.copy()},
    }
    return left, right, label


def render_stereo(angles_deg, rig, palm_pose, style=None, renderer=None, rng=None, hand=None):
    """Render a stereo pair with its ground truth.

    Parameters
    ----------
    angles_deg : array_like, shape (20,)
        Joint angles, degrees (used as given).
    rig : StereoRig
    palm_pose : PalmPose or None
        Hand frame -> left camera frame (None: ``data/palm_pose.json``).
    style : RenderStyle, optional
    renderer : Renderer, optional
    rng : numpy.random.Generator or int, optional
    hand : HandModel, optional
        The hand rendered and labelled (default: the renderer's, else the
        185 mm hand; see :func:`render_stereo_views`).

    Returns
    -------
    left_rgb, right_rgb : ndarray, shape (H, W, 3) uint8
    label : dict
        ``angles_deg`` (20,) degrees; ``fingertips_cam`` (5, 3) metres,
        left camera frame; ``fingertips_hand`` (5, 3) metres, hand frame;
        ``pixels_left``, ``pixels_right`` (5, 2) pixels (``cv2.projectPoints``);
        ``visible``, ``visible_right`` (5,) bool; ``palm_pose``
        ``{"R": (3, 3), "t": (3,)}`` hand -> left camera.
    """
    left, right, label = render_stereo_views(angles_deg, rig, palm_pose, style, renderer, rng, hand=hand)
    return left.rgb, right.rgb, label


def label_to_json(label, frame=None):
    """A label dict with arrays turned into (rounded) lists, ready for ``json.dump``."""
    out = {} if frame is None else {"frame": int(frame)}
    for k, v in label.items():
        if isinstance(v, dict):
            out[k] = {kk: np.asarray(vv).round(7).tolist() for kk, vv in v.items()}
        elif isinstance(v, np.ndarray) and v.dtype == bool:
            out[k] = v.tolist()
        else:
            out[k] = np.asarray(v).round(7).tolist() if isinstance(v, np.ndarray) else v
    return out
