"""Stage 2 of GREFIT: fingertip positions -> the 20 joint angles, by five PSOMs.

Each digit has three free joints (abduction and two flexions; the thumb's
``cmc_abd``, ``cmc_flex`` and ``mcp_flex``); its last joint follows by the hand
model's coupling (DIP = 2/3 PIP, and the thumb's stated coupling).  A
``4 x 4 x 5`` PSOM per digit is built at once, with no training, from the hand
model's forward kinematics sampled on a grid over the three free joints with
the coupling applied (Nölker & Ritter; Walter 1997).  Its reference vectors
embed, per grid node,

=====  ==========================================================
0-2    the fingertip in the hand frame, millimetres
3-6    the digit's four joint angles, degrees (coupling applied)
7-9    (with a rig and palm pose) the point local stereo observes for the
       fingertip, hand frame, millimetres (see below)
10-11  (with a rig and palm pose) the fingertip's left-image pixel
12     (with a rig and palm pose) the tendon-coupling defect, percent
       (see :func:`mono_couple`)
=====  ==========================================================

A 3-D fingertip is the input (weights on 0-2), the angles are read off the
best match.  In mono mode the pixel (10-11) and a zero coupling defect (12)
are the inputs: a pixel is a ray, and the tendon coupling takes away the one
degree of freedom the ray leaves open (the paper's single-camera variant).

The stereo-observed point (7-9).  The fingertip is the pole of the distal
segment's spherical cap (radius ``r`` from the hand model).  A template
matched around it sees the cap's shaded surface (at the tip's depth) and the
cap's outline, an occluding contour whose disparity is that of the cap's
centre; the measured disparity lies between the two,
``d_obs = d_tip + k (d_centre - d_tip)`` with ``k`` calibrated on renders
(``tools/calibrate_tip_depth.py``, ``data/stereo_calibration.json``).  The
point on the tip's line of sight at ``d_obs`` is what stereo measures: the
PSOM embeds it, so that :meth:`HandPosture.solve_observed` maps stereo
measurements to angles without that bias (``k = 0``: plain fingertips).

Node placement: Chebyshev zeros per axis by default (REFERENCE.md: they damp
the Runge oscillation of the Lagrange basis at the border and cost nothing);
the search box is the node range widened on each axis to the joint limits
(bounded search; the angles are clipped to the limits afterwards only
against rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import psom

from ._arrays import flag_array, float_array, instance_of, is_real, is_whole
from .hand import JOINT_NAMES

__all__ = ["HandPosture", "PostureResult", "PostureTracker", "mono_couple", "finger_joint_index",
           "DEFAULT_NODES", "MONO_COUPLING", "SEARCH", "SEARCH_MONO", "REJECT_RESIDUAL", "FUSED_OBSERVED_WEIGHT"]

#: nodes per free joint: abduction x first flexion x second flexion (the paper's 4x4x5)
DEFAULT_NODES = (4, 4, 5)

#: The tendon coupling assumed in mono mode: the second free flexion (PIP;
#: thumb MCP) moves through the same fraction of its range as the first (MCP;
#: thumb CMC flexion).  This is our choice of the paper's "finger tendon
#: coupling that approximates the naturally relaxed hand" (its exact form is
#: not published).
MONO_COUPLING = "equal fraction of range: (q2 - lo2)/(hi2 - lo2) = (q1 - lo1)/(hi1 - lo1)"

# embedding layout
_TIP = slice(0, 3)
_ANG = slice(3, 7)
_OBS = slice(7, 10)
_PIX = slice(10, 12)
_CPL = 12

# component weights of the best-match search
_P_TIP = 1.0          # per mm
_P_PIX = 1.0          # per pixel
_P_CPL = 25.0         # per percent of the coupling defect (strong: 1 % ~ 5 px)

#: Best-match search settings.  The Levenberg-Marquardt loop runs batched until
#: its slowest query stops, so the iteration cap bounds the cost per batch: 10
#: iterations, a step tolerance of 1e-5 of the box and one restart give the
#: same mean fingertip error over 1000 random postures as 50 iterations, 1e-10
#: and four restarts (0.096 mm; max 0.30 mm both), about six times faster
#: (``tools/bench_posture.py``).
SEARCH = {"max_iter": 10, "tol": 1e-5, "max_restarts": 1, "restart_cost": 1e-6}

#: Mono mode: a pixel's line of sight can cross a digit's (coupled, 2-DOF)
#: workspace twice as the finger curls towards the camera, and the search
#: falls into the wrong branch more often: more iterations and restarts.
SEARCH_MONO = {"max_iter": 20, "tol": 1e-5, "max_restarts": 6, "restart_cost": 1e-6}

#: Residuals beyond which a measurement counts as a false match and is not
#: used (the digit holds its last angles), per input kind: millimetres for 3-D
#: input, pixels for mono.  Measured on renders: stereo tips with residuals
#: over 2 mm were wrong by 7-16 mm on average, those below by 1.7 mm.
REJECT_RESIDUAL = {"tip": 2.0, "observed": 2.0, "mono": 4.0}

#: :meth:`HandPosture.solve_fused`: the stereo-observed point's weight beside
#: the fingertip's.  Measured on 200 rendered postures (CNN tips in both views
#: and template stereo, where both measured): 0.25 gave 0.86 mm, 0.5 0.87 mm,
#: 1 0.92 mm, the fingertip alone 0.90 mm.
FUSED_OBSERVED_WEIGHT = 0.25

#: residual (mm) at which the posture confidence of a digit falls to exp(-1/2)
RESIDUAL_SIGMA_MM = 3.0
#: reprojection residual (px) at which the mono confidence falls to exp(-1/2)
RESIDUAL_SIGMA_PX = 3.0

#: Mono mode's second opinion: a digit's pixel often fits two flexions (the
#: tip's image path folds back as the finger curls towards the camera).  The
#: search is repeated from these fractions of the coupled flexion range (the
#: abduction kept); an answer that fits the pixel about as well (residual
#: under max(MONO_ALT_RESIDUAL_PX, 2x the first)) with a fingertip more than
#: MONO_ALT_SEPARATION_MM away marks the digit ``ambiguous`` and halves its
#: confidence.  On exact pixels of 200 postures drawn under the coupling this
#: flagged all of the 17 % of tips more than 5 mm off and 19 % of the others
#: (which had a second fit too, and were right by luck); the unflagged tips
#: erred 0.38 mm on average, 4.6 mm at most (seed 0; seed 1 left one of 171
#: wrong tips, 6.0 mm off, unflagged).
MONO_ALT_STARTS = np.linspace(0.0, 1.0, 7)
MONO_ALT_RESIDUAL_PX = 1.0
MONO_ALT_SEPARATION_MM = 5.0


def finger_joint_index(finger_index):
    """The four indices into the 20 angles of digit ``finger_index`` (finger-major order)."""
    return np.arange(4 * finger_index, 4 * finger_index + 4)


def _free_limits(limits_deg, finger_index):
    return np.asarray(limits_deg, dtype=float)[finger_joint_index(finger_index)[:3]]


def mono_couple(angles_deg, limits_deg):
    """Apply the mono-mode tendon coupling to full postures.

    The second free flexion of every digit is set from the first so that both
    move through the same fraction of their ranges (:data:`MONO_COUPLING`);
    the caller applies the hand model's own coupling (DIP/IP) afterwards.

    Parameters
    ----------
    angles_deg : (20,) or (B, 20)
    limits_deg : (20, 2)

    Returns
    -------
    angles : same shape, a copy
    """
    a = np.array(angles_deg, dtype=float, copy=True)
    lim = np.asarray(limits_deg, dtype=float)
    if a.ndim not in (1, 2) or a.shape[-1] != 20:  # 19 angles were coupled as if a digit's joints were there
        raise ValueError(f"angles_deg must have shape (20,) or (B, 20), got {a.shape}")
    if lim.shape != (20, 2):
        raise ValueError(f"limits_deg must have shape (20, 2), got {lim.shape}")
    for f in range(5):
        j1, j2 = finger_joint_index(f)[1:3]
        frac = (a[..., j1] - lim[j1, 0]) / (lim[j1, 1] - lim[j1, 0])
        a[..., j2] = lim[j2, 0] + frac * (lim[j2, 1] - lim[j2, 0])
    return a


@dataclass
class PostureResult:
    """What :meth:`HandPosture.solve` returns (a leading batch axis B).

    Attributes
    ----------
    angles_deg : (B, 20) float
        Joint angles, degrees, within the limits, coupling applied.
    tips_hand : (B, 5, 3) float
        The model's fingertips at ``angles_deg`` (forward kinematics), metres, hand frame.
    residual : (B, 5) float
        Distance of the measurement from the model's fingertip: millimetres for
        3-D input, pixels for mono input; NaN where no measurement was given.
        A measurement that was given but ``rejected`` keeps the residual that
        rejected it (``found`` False, confidence 0): how far off it was.
    confidence : (B, 5) float in [0, 1]
        ``exp(-residual^2 / 2 sigma^2)``, 0 where the tip was not found.
    found : (B, 5) bool
        A measurement was used; False: the digit kept its last angles (flagged).
    outside : (B, 5) bool
        The best match left the grid or was clipped to the joint limits.
    s : (B, 5, 3) float
        The best-match positions (the three free joints, degrees): the warm start of the next frame.
    rejected : (B, 5) bool
        A measurement was given but its residual exceeded
        :attr:`HandPosture.reject_residual`: treated as a false match, the
        digit held its last angles (``found`` is False).
    ambiguous : (B, 5) bool
        Mono mode only (False otherwise): another flexion of the digit fits
        its pixel about as well with a fingertip elsewhere (see
        :data:`MONO_ALT_STARTS`); its confidence is halved.
    """

    angles_deg: np.ndarray
    tips_hand: np.ndarray
    residual: np.ndarray
    confidence: np.ndarray
    found: np.ndarray
    outside: np.ndarray
    s: np.ndarray
    rejected: np.ndarray
    ambiguous: np.ndarray


class HandPosture:
    """Five per-digit PSOMs mapping fingertips to the 20 joint angles.

    Parameters
    ----------
    hand_model : grefit.hand.HandModel
        Provides ``finger_tip``, ``couple``, ``limits_deg``.
    nodes : (3,) ints, default (4, 4, 5)
        Grid nodes over abduction x first flexion x second flexion.
    node_kind : {"chebyshev", "equidistant"}
    margin : float, optional
        Search-box margin (fraction of each axis' node span).  Default: on
        each axis just enough for the box to reach the joint limits
        (Chebyshev zeros lie inside the range), so that the search ends
        within them; a wider box lets the best match stray where the
        interpolation is poorest, beyond the outer nodes, and be clipped
        back (0.1 gave single errors of 2.8 mm; one margin for all three
        axes 0.73 mm; the box at the limits 0.30 mm at most over 6 x 1000
        random postures).
    search : dict, optional
        Keyword arguments of :meth:`psom.PSOM.complete` (default :data:`SEARCH`).
    rig, palm_pose : optional
        A :class:`grefit.rig.StereoRig` and :class:`grefit.rig.PalmPose`
        (both or neither; ``ValueError`` for one alone): with both, the embedding also holds the stereo-observed point and the
        left-image pixel of the fingertip at this palm pose, and
        :meth:`solve_observed` and :meth:`solve_mono` become available.
    tip_depth_mix : float
        ``k`` of the stereo-observed point (0: the fingertip itself).

    Attributes
    ----------
    nets : list of 5 :class:`psom.PSOM`
        The per-digit networks, over the three free joints in degrees.
    net : :class:`psom.PSOM`
        The same five networks side by side: their grids coincide once each
        axis is normalised to its joint range (``u = (q - lo) / (hi - lo)``;
        the Lagrange basis is invariant under that affine map), so their
        reference vectors are stacked into one ``(4, 4, 5, 5 d)`` array and a
        batch of frames x digits is recalled in one call, each query weighing
        only its own digit's components.  That is exactly five separate PSOMs,
        at a fifth of the per-call overhead.
    fingers : tuple of the five digit names
    placed : bool
        Built with a rig and palm pose (observed-point and pixel embedding).
    """

    def __init__(self, hand_model, nodes=DEFAULT_NODES, node_kind="chebyshev", margin=None, rig=None, palm_pose=None,
                 search=None, tip_depth_mix=0.0):
        from .hand import FINGERS
        from .rig import PalmPose, StereoRig

        # 185 or None failed as "'int' object has no attribute 'limits_deg'"
        missing = [a for a in ("limits_deg", "finger_tip", "fingertips", "forward", "couple", "radii")
                   if not hasattr(hand_model, a)]
        if missing:
            raise TypeError(f"hand_model must be a grefit.hand.HandModel, got {type(hand_model).__name__} "
                            f"(no {', '.join(missing)})")
        instance_of(rig, StereoRig, "rig", optional=True)
        instance_of(palm_pose, PalmPose, "palm_pose", optional=True)
        if (rig is None) != (palm_pose is None):  # one of the two built an unplaced posture without a word
            raise ValueError("rig and palm_pose go together: give both (for solve_observed, solve_mono and "
                             "solve_fused) or neither")
        self.hand = hand_model
        self.search = dict(SEARCH if search is None else search)
        self.search_mono = dict(SEARCH_MONO if search is None else search)
        self.reject_residual = dict(REJECT_RESIDUAL)
        self.fingers = tuple(FINGERS)
        self.limits = np.asarray(hand_model.limits_deg, dtype=float)
        # whole numbers only: (4, 4, 5.5) was cut to (4, 4, 5) and the string "445" read as (4, 4, 5)
        if isinstance(nodes, (str, bytes)) or np.ndim(nodes) != 1 or len(nodes) != 3 or not all(
                is_whole(n) and n >= 2 for n in nodes):
            raise ValueError(f"nodes must be three whole counts >= 2, got {nodes!r}")
        self.nodes = tuple(int(n) for n in nodes)
        make = {"chebyshev": psom.chebyshev_nodes, "equidistant": psom.equidistant_nodes}.get(node_kind)
        if make is None:
            raise ValueError(f"node_kind must be 'chebyshev' or 'equidistant', got {node_kind!r}")
        self.node_kind = node_kind
        self.placed = rig is not None and palm_pose is not None
        self.rig, self.palm_pose = rig, palm_pose
        if not is_real(tip_depth_mix) or not np.isfinite(tip_depth_mix):
            raise ValueError(f"tip_depth_mix must be a finite number, got {tip_depth_mix!r}")
        self.tip_depth_mix = float(tip_depth_mix)
        if self.placed:
            rect = rig.rectify()
            self._R1 = np.asarray(rect.R1, dtype=float)
            self._fB = float(-rect.P2[0, 3])
            self._doff = float(rect.P1[0, 2] - rect.P2[0, 2])
        unit_axes = [make(n, 0.0, 1.0) for n in self.nodes]
        if margin is None:
            # per axis, so that the box is the joint limits on each: one margin for all (the 4-node axes')
            # let the 5-node axis stray beyond its limits, where the answer was clipped back afterwards and
            # a better one within them missed (bench_posture seed 3: 0.73 mm max, now 0.30)
            margin = np.array([float(a[0] / (a[-1] - a[0])) for a in unit_axes])
        elif not is_real(margin):  # "a" was float()'s error
            raise ValueError(f"margin must be a number (a fraction of each axis' node span), got {margin!r}")
        else:
            margin = float(margin)
        self.margin = margin
        self.nets = []
        for f in range(5):
            lim = _free_limits(self.limits, f)
            axes = [make(n, lo, hi) for n, (lo, hi) in zip(self.nodes, lim)]
            self.nets.append(psom.PSOM.from_function(axes, lambda s, _f=f: self._embed(_f, s), margin=margin))
        self.net = psom.PSOM(unit_axes, np.concatenate([n.weights for n in self.nets], axis=-1), margin=margin)
        self._lo = np.stack([_free_limits(self.limits, f)[:, 0] for f in range(5)])  # (5, 3)
        self._span = np.stack([np.diff(_free_limits(self.limits, f), axis=1)[:, 0] for f in range(5)])
        d = self.nets[0].d
        self.d = d
        self._p_tip = np.zeros(d)
        self._p_tip[_TIP] = _P_TIP
        if self.placed:
            self._p_obs = np.zeros(d)
            self._p_obs[_OBS] = _P_TIP
            self._p_mono = np.zeros(d)
            self._p_mono[_PIX] = _P_PIX
            self._p_mono[_CPL] = _P_CPL

    # -- construction -------------------------------------------------------

    def _full(self, f, free):
        """(N, 20) postures with digit f's three free joints set, coupled, within limits."""
        a = np.zeros((free.shape[0], 20))
        a[:, finger_joint_index(f)[:3]] = free
        return np.asarray(self.hand.couple(a), dtype=float)

    def digit_angles(self, f, free):
        """The four coupled angles (N, 4) of digit ``f`` from its three free joints (N, 3)."""
        return self._full(f, np.asarray(free, dtype=float))[:, finger_joint_index(f)]

    def _embed(self, f, free):
        ang = self.digit_angles(f, free)
        tip_mm = 1000.0 * np.asarray(self.hand.finger_tip(self.fingers[f], ang), dtype=float)
        cols = [tip_mm, ang]
        if self.placed:
            cols.append(1000.0 * self.observed_point(f, free, tip_mm / 1000.0))
            cols.append(self._pixels(tip_mm / 1000.0))
            lim = _free_limits(self.limits, f)
            frac = (free - lim[:, 0]) / (lim[:, 1] - lim[:, 0])
            cols.append(100.0 * (frac[:, 2:3] - frac[:, 1:2]))
        return np.concatenate(cols, axis=1)

    def observed_point(self, f, free, tips_hand_m):
        """The stereo-observed point (N, 3), metres, hand frame, of digit ``f``.

        Parameters
        ----------
        f : int, digit index
        free : (N, 3) the digit's three free joints, degrees
        tips_hand_m : (N, 3) the digit's fingertips at those angles, metres, hand frame
        """
        R = np.asarray(self.palm_pose.R, dtype=float)
        t = np.asarray(self.palm_pose.t, dtype=float).reshape(3)
        frames = np.asarray(self.hand.forward(self._full(f, free)), dtype=float)
        axis = frames[:, 1 + 3 * f + 2, :3, 1]  # the distal segment's bone direction
        r = float(np.asarray(self.hand.radii[self.fingers[f]])[-1])
        tip_c = tips_hand_m @ R.T + t
        cen_c = (tips_hand_m - r * axis) @ R.T + t
        z_tip = (tip_c @ self._R1.T)[:, 2]
        z_cen = (cen_c @ self._R1.T)[:, 2]
        d_tip = self._fB / z_tip + self._doff
        d_cen = self._fB / z_cen + self._doff
        d_obs = d_tip + self.tip_depth_mix * (d_cen - d_tip)
        z_obs = self._fB / (d_obs - self._doff)
        obs_c = tip_c * (z_obs / z_tip)[:, None]  # along the line of sight through the left camera centre
        return (obs_c - t) @ R

    def _pixels(self, tips_hand_m):
        R = np.asarray(self.palm_pose.R, dtype=float)
        t = np.asarray(self.palm_pose.t, dtype=float).reshape(3)
        cam = tips_hand_m @ R.T + t
        return np.asarray(self.rig.project(cam, view="left"), dtype=float)

    # -- recall -------------------------------------------------------------

    def solve(self, tips_hand, s0=None, found=None, prev_angles=None, max_restarts=None):
        """3-D fingertips (hand frame) -> joint angles.

        Parameters
        ----------
        tips_hand : (5, 3) or (B, 5, 3) float, metres, hand frame
            NaN rows count as not found.
        s0 : (5, 3) or (B, 5, 3), optional
            Warm start (a previous :attr:`PostureResult.s`).  Near the box's
            edge (a PIP near 0) a warm start, even from the true posture, can
            end in a worse fit than the cold start from the nearest node
            (0.6 % of 500 random postures' tips, up to 1.8 mm off): :class:`PostureTracker`
            runs both and keeps the better.
        found : (5,) or (B, 5) bool, optional
            Which tips were measured; the others keep ``prev_angles``.
        prev_angles : (20,) or (B, 20), optional
            Angles for the digits not found (default: the flat hand, 0 clipped to the limits).
        max_restarts : int, optional
            Overrides the search's ``max_restarts`` (:attr:`search`) for this call.

        Returns
        -------
        PostureResult (batched like the input)
        """
        x, single = _batch(tips_hand, (5, 3), "tips_hand")
        x_mm = 1000.0 * x
        return self._solve(x_mm, self._p_tip, _TIP, s0, found, prev_angles, single, mode="tip", max_restarts=max_restarts)

    def solve_observed(self, points_hand, s0=None, found=None, prev_angles=None, max_restarts=None):
        """Stereo-measured fingertips (hand frame, metres) -> joint angles.

        As :meth:`solve`, but the input is matched against the embedded
        stereo-observed point (7-9) instead of the fingertip; needs the rig
        and palm pose given at construction.  The residual is the distance,
        mm, of the measurement from the model's observed point.
        """
        if not self.placed:
            raise ValueError("solve_observed needs HandPosture(..., rig=..., palm_pose=...)")
        x, single = _batch(points_hand, (5, 3), "points_hand")
        return self._solve(1000.0 * x, self._p_obs, _OBS, s0, found, prev_angles, single, mode="observed",
                           max_restarts=max_restarts)

    def solve_mono(self, pixels_left, s0=None, found=None, prev_angles=None, max_restarts=None):
        """Left-image fingertip pixels -> joint angles, under the tendon coupling.

        Needs the rig and palm pose given at construction.  Parameters as for
        :meth:`solve` with ``pixels_left`` (5, 2) or (B, 5, 2) in pixels; the
        residual is the reprojection error in pixels.
        """
        if not self.placed:
            raise ValueError("mono mode needs HandPosture(..., rig=..., palm_pose=...)")
        x, single = _batch(pixels_left, (5, 2), "pixels_left")
        return self._solve(x, self._p_mono, _PIX, s0, found, prev_angles, single, mode="mono", max_restarts=max_restarts)

    def solve_fused(self, points_hand, s0=None, found=None, prev_angles=None, observed_weight=FUSED_OBSERVED_WEIGHT,
                    max_restarts=None):
        """Fingertips measured twice -> joint angles: one best match for both measurements.

        Each digit's query weighs the fingertip (components 0-2) and, where
        there is one, the stereo-observed point (7-9) of the same tip, so two
        measurements with partly independent errors (the tip located in both
        views; template stereo round the left-view tip) meet in one recall:
        one network, several inputs.  Needs the rig and palm pose given at
        construction.  The residual is the distance, mm, of the measured
        fingertip from the model's.

        Parameters
        ----------
        points_hand : (5, 6) or (B, 5, 6) float, metres, hand frame
            Per tip the fingertip (first three; NaN: not found) and the
            stereo-observed point (last three; NaN: none, the fingertip alone
            counts).
        observed_weight : float
            Weight of the observed point relative to the fingertip's.
        s0, found, prev_angles
            As for :meth:`solve`.
        """
        if not self.placed:
            raise ValueError("solve_fused needs a HandPosture built with rig and palm_pose")
        if not (np.isfinite(observed_weight) and observed_weight >= 0):
            raise ValueError(f"observed_weight must be a finite number >= 0, got {observed_weight!r}")
        x, single = _batch(points_hand, (5, 6), "points_hand")
        x = 1000.0 * x
        have_obs = np.all(np.isfinite(x[..., 3:]), axis=2)
        x[..., 3:] = np.where(have_obs[..., None], x[..., 3:], 0.0)
        p = np.broadcast_to(self._p_tip, x.shape[:2] + (self.d,)).copy()
        p[..., _OBS] = np.where(have_obs, observed_weight * _P_TIP, 0.0)[..., None]
        return self._solve(x, p, np.r_[_TIP.start:_TIP.stop, _OBS.start:_OBS.stop], s0, found, prev_angles, single,
                           mode="tip", max_restarts=max_restarts)

    def _solve(self, meas, p, cols, s0, found, prev_angles, single, mode, max_restarts=None):
        """The batched recall.  ``p``: component weights (d,), or per query (B, 5, d)."""
        search = dict(self.search_mono if mode == "mono" else self.search)
        if max_restarts is not None:  # validated by PSOM.complete
            search["max_restarts"] = max_restarts
        B = meas.shape[0]
        ok = np.all(np.isfinite(meas), axis=2)
        if found is not None:
            ok &= _like(found, B, (5,), "found", bool)
        if s0 is not None:
            s0 = _like(s0, B, (5, 3), "s0")
        if prev_angles is None:
            prev = np.broadcast_to(self.rest_angles(), (B, 20)).copy()
        else:
            prev = _like(prev_angles, B, (20,), "prev_angles").copy()
            if not np.all(np.isfinite(prev)):
                raise ValueError("prev_angles holds NaN or inf")
            # held digits return them as given, and PostureResult.angles_deg lie within the limits
            out = (prev < self.limits[:, 0] - 1e-6) | (prev > self.limits[:, 1] + 1e-6)
            if np.any(out):
                j = int(np.flatnonzero(out.any(axis=0))[0])
                raise ValueError(f"prev_angles must lie within the joint limits: {JOINT_NAMES[j]} is "
                                 f"{prev[out[:, j], j][0]:g} deg, outside [{self.limits[j, 0]:g}, {self.limits[j, 1]:g}]")
        d = self.d
        angles = prev.copy()
        s_out = np.full((B, 5, 3), np.nan)
        for f in range(5):
            jf = finger_joint_index(f)
            s_out[:, f] = angles[:, jf[:3]]
        residual = np.full((B, 5), np.nan)
        outside = np.zeros((B, 5), bool)
        free_all = np.full((B, 5, 3), np.nan)
        ambiguous = np.zeros((B, 5), bool)
        rows, fing = np.nonzero(ok)
        if rows.size:
            # one recall for all (frame, digit) queries: digit f's block of the stacked network
            q, P = self._queries(meas, p, cols, rows, fing)
            start = None
            if s0 is not None:
                u0 = (s0[rows, fing] - self._lo[fing]) / self._span[fing]
                start = np.where(np.isfinite(u0), u0, 0.5)
            res = self.net.complete(q, P, s0=start, **search)
            u = np.clip(res.s, 0.0, 1.0)
            clipped = np.any(u != res.s, axis=1)
            free = self._lo[fing] + u * self._span[fing]
            for f in range(5):
                sel = fing == f
                if np.any(sel):
                    r = rows[sel]
                    angles[r[:, None], finger_joint_index(f)[None, :]] = self.digit_angles(f, free[sel])
            s_out[rows, fing] = free
            free_all[rows, fing] = free
            outside[rows, fing] = res.outside | clipped
        tips = self.fingertips(angles)
        for f in range(5):
            rows = np.flatnonzero(ok[:, f])
            if rows.size == 0:
                continue
            if mode == "mono":
                residual[rows, f] = np.linalg.norm(self._pixels(tips[rows, f]) - meas[rows, f], axis=1)
                ambiguous[rows, f] = self._mono_second_fit(f, meas[rows, f], free_all[rows, f], tips[rows, f],
                                                           residual[rows, f], search)
            elif mode == "observed":
                obs = self.observed_point(f, free_all[rows, f], tips[rows, f])
                residual[rows, f] = np.linalg.norm(1000.0 * obs - meas[rows, f], axis=1)
            else:  # the fingertip (the first three columns; fused queries hold an observed point after them)
                residual[rows, f] = np.linalg.norm(1000.0 * tips[rows, f] - meas[rows, f, :3], axis=1)
        sigma = RESIDUAL_SIGMA_PX if mode == "mono" else RESIDUAL_SIGMA_MM
        limit = self.reject_residual.get(mode)
        rejected = ok & (residual > limit) if limit is not None else np.zeros_like(ok)
        if np.any(rejected):
            # a measurement the digit cannot reach is a false match: hold the digit instead
            for f in range(5):
                rows = np.flatnonzero(rejected[:, f])
                if rows.size:
                    jf = finger_joint_index(f)
                    angles[rows[:, None], jf[None, :]] = prev[rows[:, None], jf[None, :]]
                    s_out[rows, f] = prev[rows][:, jf[:3]]
            ok = ok & ~rejected
            tips = self.fingertips(angles)
        ambiguous &= ok
        conf = np.where(ok, np.exp(-0.5 * (np.nan_to_num(residual) / sigma) ** 2), 0.0)
        conf = np.where(ambiguous, 0.5 * conf, conf)
        fields = (angles, tips, residual, conf, ok, outside, s_out, rejected, ambiguous)
        return PostureResult(*(v[0] for v in fields)) if single else PostureResult(*fields)

    def _queries(self, meas, p, cols, rows, fing):
        """The stacked network's queries and weights, (M, 5 d) each, for the (frame, digit) pairs ``rows, fing``."""
        d, M = self.d, rows.size
        q = np.zeros((M, 5 * d))
        P = np.zeros((M, 5 * d))
        block = fing[:, None] * d + np.arange(d)[None, :]
        q[np.arange(M)[:, None], block[:, cols]] = meas[rows, fing]
        P[np.arange(M)[:, None], block] = p[None, :] if p.ndim == 1 else p[rows, fing]
        return q, P

    def _mono_second_fit(self, f, pixels, free, tips, residual, search):
        """Digit ``f``'s mono answers (M,) that another flexion fits as well: (M,) bool (see MONO_ALT_STARTS)."""
        M, K = pixels.shape[0], MONO_ALT_STARTS.size
        u = np.repeat((free - self._lo[f]) / self._span[f], K, axis=0)  # (M K, 3), the abduction kept
        u[:, 1:] = np.tile(MONO_ALT_STARTS, M)[:, None]
        meas = np.zeros((M * K, 5, 2))
        meas[:, f] = np.repeat(pixels, K, axis=0)
        q, P = self._queries(meas, self._p_mono, _PIX, np.arange(M * K), np.full(M * K, f))
        res = self.net.complete(q, P, s0=u, **{**search, "max_restarts": 0})
        alt = self._lo[f] + np.clip(res.s, 0.0, 1.0) * self._span[f]
        tip = np.asarray(self.hand.finger_tip(self.fingers[f], self.digit_angles(f, alt)), dtype=float)  # m
        fit = np.linalg.norm(self._pixels(tip) - np.repeat(pixels, K, axis=0), axis=1)
        apart = 1000.0 * np.linalg.norm(tip - np.repeat(tips, K, axis=0), axis=1)
        other = (fit < np.maximum(MONO_ALT_RESIDUAL_PX, 2.0 * np.repeat(residual, K))) & (apart > MONO_ALT_SEPARATION_MM)
        return other.reshape(M, K).any(axis=1)

    def fingertips(self, angles_deg):
        """Forward kinematics: (B, 20) degrees -> (B, 5, 3) metres, hand frame."""
        return np.asarray(self.hand.fingertips(np.asarray(angles_deg, dtype=float)), dtype=float).reshape(-1, 5, 3)

    def rest_angles(self):
        """The posture a digit holds before it was ever found: 0 clipped to the limits, coupled."""
        a = np.clip(np.zeros(20), self.limits[:, 0], self.limits[:, 1])
        return np.asarray(self.hand.couple(a[None, :]), dtype=float)[0]


class PostureTracker:
    """Frame-to-frame state over :class:`HandPosture`: warm starts and held digits.

    Each call takes a batch of consecutive frames.  Every digit of every
    frame is searched from two starts, and the smaller residual wins: the
    network's best-match node for the measurement (a cold start) and the best
    match that cold start reached in the frame before (the warm start, which
    keeps a digit on the branch it was on when a measurement could be matched
    two ways).  Two trials per query, as many as a warm start plus one
    restart; a measured digit both reject is searched once more with the
    mode's own restarts (:attr:`HandPosture.search`) before it is given up.
    All are fixed by the frame and the one
    before it, so the answers do not depend on how the frames are batched.
    A digit whose tip was not found in a frame keeps the angles it had in the
    frame before (``found`` False flags it).

    Parameters
    ----------
    posture : HandPosture
    mode : {"tip", "observed", "fused", "mono"}
        What the measurements are: 3-D fingertips (:meth:`HandPosture.solve`),
        stereo-observed points (:meth:`HandPosture.solve_observed`), both
        (:meth:`HandPosture.solve_fused`) or left-image pixels
        (:meth:`HandPosture.solve_mono`).
    """

    def __init__(self, posture, mode="tip"):
        self.posture = posture
        if mode not in ("tip", "observed", "fused", "mono"):
            raise ValueError(f"mode must be 'tip', 'observed', 'fused' or 'mono', got {mode!r}")
        self.mode = mode
        self.last_angles = posture.rest_angles()
        #: the previous frame's cold-start best matches (5, 3), NaN for digits not found; None before any frame
        self.last_s = None

    def state(self):
        """The tracker's state as plain arrays (for checkpoints)."""
        s = np.full((5, 3), np.nan) if self.last_s is None else self.last_s
        return {"last_angles": self.last_angles.copy(), "last_s": np.array(s)}

    def set_state(self, state):
        self.last_angles = np.asarray(state["last_angles"], dtype=float).copy()
        s = np.asarray(state["last_s"], dtype=float)
        self.last_s = None if np.all(np.isnan(s)) else s.copy()

    def update(self, measurements, found, mode=None):
        """Solve a batch of consecutive frames.

        Parameters
        ----------
        measurements : (B, 5, 3) metres hand frame ((B, 5, 6) fused), or (B, 5, 2) pixels in mono mode
            (one frame without the batch axis: an unbatched result)
        found : (B, 5) bool
        mode : str, optional
            What the measurements are, for this batch (default: the tracker's mode).

        Returns
        -------
        PostureResult
        """
        # one frame (5, k) is a batch of one, answered unbatched as HandPosture.solve does (it was a numpy
        # concatenate error)
        single = np.ndim(measurements) == 2
        if single:
            measurements = np.asarray(measurements)[None]
            found = np.asarray(found)[None] if np.ndim(found) == 1 else found
        found = flag_array(found, "found")
        solvers = {"tip": self.posture.solve, "observed": self.posture.solve_observed,
                   "fused": self.posture.solve_fused, "mono": self.posture.solve_mono}
        if (mode or self.mode) not in solvers:  # it was a bare KeyError
            raise ValueError(f"mode must be 'tip', 'observed', 'fused' or 'mono', got {mode!r}")
        solve = solvers[mode or self.mode]
        cold = solve(measurements, found=found, prev_angles=self.last_angles, max_restarts=0)
        B = cold.found.shape[0]
        own = np.where(cold.found[..., None], cold.s, np.nan)  # each frame's cold best match
        before = np.full((1, 5, 3), np.nan) if self.last_s is None else np.asarray(self.last_s, float)[None]
        s0 = np.concatenate([before, own[:-1]])
        res = cold
        warmable = found & np.all(np.isfinite(s0), axis=2)
        if np.any(warmable):
            warm = solve(measurements, s0=s0, found=warmable, prev_angles=self.last_angles, max_restarts=0)
            better = warmable & (np.nan_to_num(warm.residual, nan=np.inf) < np.nan_to_num(cold.residual, nan=np.inf))
            if np.any(better):
                res = _pick(cold, warm, better)
        # a measured digit both quick searches rejected gets the mode's full search (its restarts) before it
        # is given up: without it, process --mono on the exact pixels of 15 coupled postures held 11 of 63
        # visible tips (found 0) that solve_mono, and so grefit evaluate --mono, recovers
        retry = found & ~res.found
        if np.any(retry):
            full = solve(measurements, found=retry, prev_angles=self.last_angles)
            rescued = retry & full.found  # (the next frame's warm start stays the cold one: batching-independent)
            if np.any(rescued):
                res = _pick(res, full, rescued)
        # a digit not found (or rejected) in a frame holds the angles of its latest earlier frame
        found = res.found
        for f in range(5):
            hit = found[:, f]
            if hit.all():
                continue
            jf = finger_joint_index(f)
            idx = np.where(hit, np.arange(B), -1)
            idx = np.maximum.accumulate(idx)
            prev = np.where(idx[:, None] >= 0, res.angles_deg[np.maximum(idx, 0)][:, jf], self.last_angles[jf][None, :])
            res.angles_deg[:, jf] = prev
            res.s[:, f] = prev[:, :3]
        if not found.all():
            res.tips_hand[:] = self.posture.fingertips(res.angles_deg)
        self.last_angles = res.angles_deg[-1].copy()
        self.last_s = own[-1].copy()
        return PostureResult(*(getattr(res, k)[0] for k in PostureResult.__dataclass_fields__)) if single else res


def _pick(a, b, take_b):
    """Per (frame, digit) the fields of PostureResult ``b`` where ``take_b`` (B, 5), else ``a``'s (copies)."""
    out = {}
    for name in PostureResult.__dataclass_fields__:
        va, vb = getattr(a, name), getattr(b, name)
        if name == "angles_deg":
            mask = np.repeat(take_b, 4, axis=1)  # finger-major: four angles per digit
        elif va.ndim == 3:
            mask = take_b[..., None]
        else:
            mask = take_b
        out[name] = np.where(mask, vb, va)
    return PostureResult(**out)


def _batch(a, shape, name):
    x = float_array(a, name)  # complex input was solved on its real part with only numpy's warning
    if x.shape == shape:
        return x[None], True
    if x.ndim == len(shape) + 1 and x.shape[1:] == shape:
        return x, False
    raise ValueError(f"{name} must have shape {shape} or (B, {', '.join(map(str, shape))}), got {x.shape}")


def _like(a, B, shape, name, dtype=float):
    """An optional per-frame argument of shape ``shape`` or (B, *shape) broadcast to (B, *shape)."""
    if dtype is bool:
        x = flag_array(a, name)
    else:
        x = float_array(a, name) if dtype is float else np.asarray(a, dtype=dtype)
    if x.shape not in (shape, (1,) + shape, (B,) + shape):
        raise ValueError(f"{name} must have shape {shape} or (B, {', '.join(map(str, shape))}) with B = {B}, "
                         f"got {x.shape}")
    return np.broadcast_to(x, (B,) + shape)
