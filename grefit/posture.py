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
7-8    (mono only) the fingertip's left-image pixel at the reference palm pose
9      (mono only) the tendon-coupling defect, percent (see :func:`mono_couple`)
=====  ==========================================================

A 3-D fingertip is the input (weights on 0-2), the angles are read off the
best match.  In mono mode the pixel (7-8) and a zero coupling defect (9) are
the inputs: a pixel is a ray, and the tendon coupling takes away the one
degree of freedom the ray leaves open (the paper's single-camera variant).

Node placement: Chebyshev zeros per axis by default (REFERENCE.md: they damp
the Runge oscillation of the Lagrange basis at the border and cost nothing);
the search box is the node range widened by ``margin`` of its span, which
covers the joint limits, and the angles are clipped to the limits afterwards
(bounded search).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import psom

__all__ = ["HandPosture", "PostureResult", "PostureTracker", "mono_couple", "finger_joint_index",
           "DEFAULT_NODES", "MONO_COUPLING", "SEARCH"]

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
_PIX = slice(7, 9)
_CPL = 9

# component weights of the best-match search
_P_TIP = 1.0          # per mm
_P_PIX = 1.0          # per pixel
_P_CPL = 25.0         # per percent of the coupling defect (strong: 1 % ~ 5 px)

#: Best-match search settings.  The Levenberg-Marquardt loop runs batched until
#: its slowest query stops, so the iteration cap bounds the cost per batch: 20
#: iterations and a step tolerance of 1e-6 of the box (1e-4 degrees) change
#: no fingertip by more than 1e-3 mm against 50 and 1e-10 (measured over 1000
#: random postures), at a quarter of the time.
SEARCH = {"max_iter": 20, "tol": 1e-6, "max_restarts": 2, "restart_cost": 1e-6}

#: residual (mm) at which the posture confidence of a digit falls to exp(-1/2)
RESIDUAL_SIGMA_MM = 3.0
#: reprojection residual (px) at which the mono confidence falls to exp(-1/2)
RESIDUAL_SIGMA_PX = 3.0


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
        3-D input, pixels for mono input; NaN where no measurement was used.
    confidence : (B, 5) float in [0, 1]
        ``exp(-residual^2 / 2 sigma^2)``, 0 where the tip was not found.
    found : (B, 5) bool
        A measurement was used; False: the digit kept its last angles (flagged).
    outside : (B, 5) bool
        The best match left the grid or was clipped to the joint limits.
    s : (B, 5, 3) float
        The best-match positions (the three free joints, degrees): the warm start of the next frame.
    """

    angles_deg: np.ndarray
    tips_hand: np.ndarray
    residual: np.ndarray
    confidence: np.ndarray
    found: np.ndarray
    outside: np.ndarray
    s: np.ndarray


class HandPosture:
    """Five per-digit PSOMs mapping fingertips to the 20 joint angles.

    Parameters
    ----------
    hand_model : grefit.hand.HandModel
        Provides ``finger_tip``, ``couple``, ``limits_deg``.
    nodes : (3,) ints, default (4, 4, 5)
        Grid nodes over abduction x first flexion x second flexion.
    node_kind : {"chebyshev", "equidistant"}
    margin : float
        Search-box margin (fraction of each axis' node span).
    search : dict, optional
        Keyword arguments of :meth:`psom.PSOM.complete` (default :data:`SEARCH`).
    rig, palm_pose : optional
        A :class:`grefit.rig.StereoRig` and :class:`grefit.rig.PalmPose`: with
        both, the embedding also holds the left-image pixel of the fingertip
        at this palm pose, and :meth:`solve_mono` becomes available.

    Attributes
    ----------
    nets : list of 5 :class:`psom.PSOM`
    fingers : tuple of the five digit names
    """

    def __init__(self, hand_model, nodes=DEFAULT_NODES, node_kind="chebyshev", margin=0.1, rig=None, palm_pose=None,
                 search=None):
        from .hand import FINGERS

        self.hand = hand_model
        self.search = dict(SEARCH if search is None else search)
        self.fingers = tuple(FINGERS)
        self.limits = np.asarray(hand_model.limits_deg, dtype=float)
        if len(nodes) != 3 or any(int(n) < 2 for n in nodes):
            raise ValueError(f"nodes must be three counts >= 2, got {nodes!r}")
        self.nodes = tuple(int(n) for n in nodes)
        make = {"chebyshev": psom.chebyshev_nodes, "equidistant": psom.equidistant_nodes}.get(node_kind)
        if make is None:
            raise ValueError(f"node_kind must be 'chebyshev' or 'equidistant', got {node_kind!r}")
        self.node_kind = node_kind
        self.mono = rig is not None and palm_pose is not None
        self.rig, self.palm_pose = rig, palm_pose
        self.nets = []
        for f in range(5):
            lim = _free_limits(self.limits, f)
            axes = [make(n, lo, hi) for n, (lo, hi) in zip(self.nodes, lim)]
            self.nets.append(psom.PSOM.from_function(axes, lambda s, _f=f: self._embed(_f, s), margin=margin))
        d = self.nets[0].d
        self._p_tip = np.zeros(d)
        self._p_tip[_TIP] = _P_TIP
        if self.mono:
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
        if self.mono:
            cols.append(self._pixels(tip_mm / 1000.0))
            lim = _free_limits(self.limits, f)
            frac = (free - lim[:, 0]) / (lim[:, 1] - lim[:, 0])
            cols.append(100.0 * (frac[:, 2:3] - frac[:, 1:2]))
        return np.concatenate(cols, axis=1)

    def _pixels(self, tips_hand_m):
        R = np.asarray(self.palm_pose.R, dtype=float)
        t = np.asarray(self.palm_pose.t, dtype=float).reshape(3)
        cam = tips_hand_m @ R.T + t
        return np.asarray(self.rig.project(cam, view="left"), dtype=float)

    # -- recall -------------------------------------------------------------

    def solve(self, tips_hand, s0=None, found=None, prev_angles=None):
        """3-D fingertips (hand frame) -> joint angles.

        Parameters
        ----------
        tips_hand : (5, 3) or (B, 5, 3) float, metres, hand frame
            NaN rows count as not found.
        s0 : (5, 3) or (B, 5, 3), optional
            Warm start (a previous :attr:`PostureResult.s`).
        found : (5,) or (B, 5) bool, optional
            Which tips were measured; the others keep ``prev_angles``.
        prev_angles : (20,) or (B, 20), optional
            Angles for the digits not found (default: the flat hand, 0 clipped to the limits).

        Returns
        -------
        PostureResult (batched like the input)
        """
        x, single = _batch(tips_hand, (5, 3), "tips_hand")
        x_mm = 1000.0 * x
        return self._solve(x_mm, self._p_tip, _TIP, s0, found, prev_angles, single, mono=False)

    def solve_mono(self, pixels_left, s0=None, found=None, prev_angles=None):
        """Left-image fingertip pixels -> joint angles, under the tendon coupling.

        Needs the rig and palm pose given at construction.  Parameters as for
        :meth:`solve` with ``pixels_left`` (5, 2) or (B, 5, 2) in pixels; the
        residual is the reprojection error in pixels.
        """
        if not self.mono:
            raise ValueError("mono mode needs HandPosture(..., rig=..., palm_pose=...)")
        x, single = _batch(pixels_left, (5, 2), "pixels_left")
        return self._solve(x, self._p_mono, _PIX, s0, found, prev_angles, single, mono=True)

    def _solve(self, meas, p, cols, s0, found, prev_angles, single, mono):
        B = meas.shape[0]
        ok = np.all(np.isfinite(meas), axis=2)
        if found is not None:
            ok &= np.broadcast_to(np.asarray(found, dtype=bool).reshape((-1, 5)), (B, 5))
        if s0 is not None:
            s0 = np.broadcast_to(np.asarray(s0, dtype=float).reshape((-1, 5, 3)), (B, 5, 3))
        if prev_angles is None:
            prev = np.broadcast_to(self.rest_angles(), (B, 20)).copy()
        else:
            prev = np.broadcast_to(np.asarray(prev_angles, dtype=float).reshape((-1, 20)), (B, 20)).copy()
        d = self.nets[0].d
        angles = prev.copy()
        s_out = np.full((B, 5, 3), np.nan)
        for f in range(5):
            jf = finger_joint_index(f)
            s_out[:, f] = angles[:, jf[:3]]
        residual = np.full((B, 5), np.nan)
        outside = np.zeros((B, 5), bool)
        for f, net in enumerate(self.nets):
            rows = np.flatnonzero(ok[:, f])
            if rows.size == 0:
                continue
            q = np.zeros((rows.size, d))
            q[:, cols] = meas[rows, f]
            start = None if s0 is None else s0[rows, f]
            res = net.complete(q, p, s0=start, **self.search)
            lim = _free_limits(self.limits, f)
            free = np.clip(res.s, lim[:, 0], lim[:, 1])
            clipped = np.any(free != res.s, axis=1)
            angles[rows[:, None], finger_joint_index(f)[None, :]] = self.digit_angles(f, free)
            s_out[rows, f] = free
            outside[rows, f] = res.outside | clipped
        tips = self.fingertips(angles)
        for f in range(5):
            rows = np.flatnonzero(ok[:, f])
            if rows.size == 0:
                continue
            if mono:
                residual[rows, f] = np.linalg.norm(self._pixels(tips[rows, f]) - meas[rows, f], axis=1)
            else:
                residual[rows, f] = np.linalg.norm(1000.0 * tips[rows, f] - meas[rows, f], axis=1)
        sigma = RESIDUAL_SIGMA_PX if mono else RESIDUAL_SIGMA_MM
        conf = np.where(ok, np.exp(-0.5 * (np.nan_to_num(residual) / sigma) ** 2), 0.0)
        out = PostureResult(angles, tips, residual, conf, ok, outside, s_out)
        if single:
            out = PostureResult(*(v[0] for v in (angles, tips, residual, conf, ok, outside, s_out)))
        return out

    def fingertips(self, angles_deg):
        """Forward kinematics: (B, 20) degrees -> (B, 5, 3) metres, hand frame."""
        return np.asarray(self.hand.fingertips(np.asarray(angles_deg, dtype=float)), dtype=float).reshape(-1, 5, 3)

    def rest_angles(self):
        """The posture a digit holds before it was ever found: 0 clipped to the limits, coupled."""
        a = np.clip(np.zeros(20), self.limits[:, 0], self.limits[:, 1])
        return np.asarray(self.hand.couple(a[None, :]), dtype=float)[0]


class PostureTracker:
    """Frame-to-frame state over :class:`HandPosture`: warm starts and held digits.

    Each call takes a batch of consecutive frames.  The best matches of the
    previous frame (for a batch, the last frame before it) are the warm start;
    a digit whose tip was not found in a frame keeps the angles it had in the
    frame before (``found`` False flags it).

    Parameters
    ----------
    posture : HandPosture
    mono : bool
        Feed pixels to :meth:`HandPosture.solve_mono` instead of 3-D tips.
    """

    def __init__(self, posture, mono=False):
        self.posture = posture
        self.mono = bool(mono)
        self.last_angles = posture.rest_angles()
        self.last_s = None

    def state(self):
        """The tracker's state as plain arrays (for checkpoints)."""
        s = np.full((5, 3), np.nan) if self.last_s is None else self.last_s
        return {"last_angles": self.last_angles.copy(), "last_s": np.array(s)}

    def set_state(self, state):
        self.last_angles = np.asarray(state["last_angles"], dtype=float).copy()
        s = np.asarray(state["last_s"], dtype=float)
        self.last_s = None if np.all(np.isnan(s)) else s.copy()

    def update(self, measurements, found):
        """Solve a batch of consecutive frames.

        Parameters
        ----------
        measurements : (B, 5, 3) metres hand frame, or (B, 5, 2) pixels in mono mode
        found : (B, 5) bool

        Returns
        -------
        PostureResult
        """
        found = np.asarray(found, dtype=bool)
        solve = self.posture.solve_mono if self.mono else self.posture.solve
        res = solve(measurements, s0=self.last_s, found=found, prev_angles=self.last_angles)
        # a digit not found in a frame holds the angles of its latest earlier frame
        B = found.shape[0]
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
        self.last_s = res.s[-1].copy()
        return res


def _batch(a, shape, name):
    try:
        x = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of numbers") from None
    if x.shape == shape:
        return x[None], True
    if x.ndim == len(shape) + 1 and x.shape[1:] == shape:
        return x, False
    raise ValueError(f"{name} must have shape {shape} or (B, {', '.join(map(str, shape))}), got {x.shape}")
