"""The kinematic hand: 16 segments, 20 revolute joints, batched forward kinematics.

Conventions
-----------
* Angles are **degrees** at every public boundary; lengths are **metres**.
* A right hand. The **hand frame** has its origin at the wrist joint centre
  (the base of the middle-finger metacarpal), ``+y`` distal along the middle
  finger, ``+x`` radial (towards the thumb), ``+z = x × y`` palmar (the
  direction the palm faces). Flexion is positive towards the palm (``+z``).
* All angles zero is the flat open hand: fingers straight in the palm plane
  ``z = 0`` (fanned by a fixed rest splay), the thumb in the palm plane
  pointing 40° radially from the middle finger.
* Segments (16): 0 the palm (fixed in the hand frame), then per digit in
  :data:`FINGERS` order its three moving segments: the thumb's metacarpal,
  proximal and distal phalanx; a finger's proximal, middle and distal phalanx.
  Segment ``1 + 3·d + k`` is segment ``k`` of digit ``d``.
* Each segment frame sits at the segment's proximal joint centre, its local
  ``+y`` along the bone, local ``x`` the flexion axis and local ``+z`` the
  palmar side of the segment.

Joints
------
Four per digit, finger-major (:data:`JOINT_NAMES`). Fingers: ``mcp_abd`` (about
the segment's local ``z``; positive = abduction, away from the middle finger;
for the middle finger positive is radial), ``mcp_flex``, ``pip_flex``,
``dip_flex`` (about local ``x``). Thumb: ``cmc_abd`` (palmar abduction: the
metacarpal leaves the palm plane towards ``+z``), ``cmc_flex`` (the metacarpal
swings across the palm towards the fingers), ``mcp_flex`` and ``ip_flex``.

The thumb's flexion plane is tilted by :data:`THUMB_PRONATION_DEG` out of the
palm plane towards the palmar side, so that thumb flexion sweeps the tip
across in front of the palm (opposition).

Coupling (the natural-posture prior, :meth:`HandModel.couple`)
---------------------------------------------------------------
* fingers: ``dip_flex = 2/3 · pip_flex`` (Rijpkema & Girard 1991);
* thumb: ``ip_flex = THUMB_IP_PER_MCP · mcp_flex`` with
  :data:`THUMB_IP_PER_MCP` ``= 1`` (our modelling choice: the thumb's two
  distal joints flex together in a relaxed hand), clipped to the IP range.

Fingertip point
---------------
The fingertip of a digit is the far end of its distal segment on the bone
axis: ``tip = distal_frame · (0, l_distal, 0)``. The distal segment's
geometry (:mod:`grefit.mesh`) ends in a hemispherical cap whose pole is
exactly this point, so the fingertip lies on the skin surface at the extreme
end of the finger: the point a detector sees as the tip when the finger
points up or towards the camera. ``l_distal`` is the published distal length
(joint centre to the end of the finger).

Segment lengths are fractions of the hand length (Buchholz, Armstrong &
Goldstein 1992; REFERENCE.md): metacarpal / proximal / middle / distal. For
the thumb the first number (0.118) is the carpal offset from the wrist to the
thumb's CMC joint, followed by metacarpal, proximal and distal lengths.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping

import numpy as np

from ._arrays import float_array, is_real

__all__ = [
    "FINGERS",
    "JOINT_NAMES",
    "SEGMENT_NAMES",
    "N_JOINTS",
    "N_SEGMENTS",
    "THUMB_IP_PER_MCP",
    "DIP_PER_PIP",
    "THUMB_PRONATION_DEG",
    "HandModel",
    "segment_index",
]

FINGERS = ("thumb", "index", "middle", "ring", "little")
_THUMB_JOINTS = ("cmc_abd", "cmc_flex", "mcp_flex", "ip_flex")
_FINGER_JOINTS = ("mcp_abd", "mcp_flex", "pip_flex", "dip_flex")
_THUMB_SEGMENTS = ("metacarpal", "proximal", "distal")
_FINGER_SEGMENTS = ("proximal", "middle", "distal")

JOINT_NAMES = tuple(
    f"{f}_{j}" for f in FINGERS for j in (_THUMB_JOINTS if f == "thumb" else _FINGER_JOINTS)
)
SEGMENT_NAMES = ("palm",) + tuple(
    f"{f}_{s}" for f in FINGERS for s in (_THUMB_SEGMENTS if f == "thumb" else _FINGER_SEGMENTS)
)
N_JOINTS = 20
N_SEGMENTS = 16

# a key meant as a joint name: it begins with a digit's name (any case, any separator; "pinky" is the
# little finger's other name) or names a joint (mcp, pip, dip, cmc) or a motion at its end (flex, abd)
_JOINT_LIKE = re.compile(r"^(thumb|index|middle|ring|little|pinky).|mcp|pip|dip|cmc|(flex|abd)$")

DIP_PER_PIP = 2.0 / 3.0
#: hand lengths the model takes, mm: shorter ones are lengths in metres or centimetres (18.5 was a
#: finger-sized hand; a newborn's is about 60 mm), longer ones slips of the unit (tenths of a millimetre)
_MIN_HAND_MM, _MAX_HAND_MM = 50.0, 1000.0
THUMB_IP_PER_MCP = 1.0
THUMB_PRONATION_DEG = 35.0
_THUMB_REST_DEG = 40.0  # thumb metacarpal direction, radial from +y, at zero angles

# Buchholz et al. 1992 fractions of hand length (REFERENCE.md).
_PROPORTIONS = {
    "thumb": (0.118, 0.251, 0.196, 0.158),
    "index": (0.463, 0.245, 0.143, 0.097),
    "middle": (0.446, 0.266, 0.170, 0.108),
    "ring": (0.421, 0.244, 0.165, 0.107),
    "little": (0.414, 0.204, 0.117, 0.093),
}
# Segment radii at the proximal joint of each moving segment and at the tip,
# as fractions of hand length (a 185 mm hand: index 9.6 / 8.7 / 8.1 / 7.6 mm).
_RADII = {
    "thumb": (0.068, 0.058, 0.052, 0.046),
    "index": (0.052, 0.047, 0.044, 0.041),
    "middle": (0.054, 0.049, 0.046, 0.043),
    "ring": (0.050, 0.045, 0.042, 0.040),
    "little": (0.044, 0.040, 0.037, 0.035),
}
# Carpal base of each finger's metacarpal (x, as a fraction of hand length),
# the MCP's x position, and the fixed rest splay of the finger (degrees,
# positive radial) in the flat open hand.
_FINGER_BASE_X = {"index": 0.045, "middle": 0.0, "ring": -0.040, "little": -0.075}
_FINGER_MCP_X = {"index": 0.115, "middle": 0.0, "ring": -0.105, "little": -0.195}
_FINGER_SPLAY_DEG = {"index": 4.0, "middle": 0.0, "ring": -5.0, "little": -11.0}
# +1: positive mcp_abd is radial, -1: ulnar (abduction = away from the middle finger).
_ABD_SIGN = {"index": 1.0, "middle": 1.0, "ring": -1.0, "little": -1.0}
_THUMB_CMC_DIR_DEG = 55.0  # direction (radial from +y) of the carpal offset to the CMC
_THUMB_CMC_Z = 0.03  # palmar offset of the CMC, fraction of hand length

_LIMITS_DEG = {
    "thumb": ((0.0, 70.0), (-20.0, 50.0), (0.0, 60.0), (0.0, 80.0)),
    "index": ((-15.0, 15.0), (0.0, 90.0), (0.0, 110.0), (0.0, 90.0)),
    "middle": ((-15.0, 15.0), (0.0, 90.0), (0.0, 110.0), (0.0, 90.0)),
    "ring": ((-15.0, 15.0), (0.0, 90.0), (0.0, 110.0), (0.0, 90.0)),
    "little": ((-15.0, 15.0), (0.0, 90.0), (0.0, 110.0), (0.0, 90.0)),
}


def segment_index(finger, k):
    """Index (0 = palm) of segment ``k`` (0, 1, 2 = proximal to distal) of ``finger``; its rendered id is the index + 1."""
    return 1 + 3 * FINGERS.index(finger) + int(k)


def _rot(a, axis):
    """(N,) radians -> (N, 3, 3) rotations about ``axis`` (0 = x, 2 = z), right-handed."""
    i, j = {0: (1, 2), 2: (0, 1)}[axis]
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    R[..., j, j] = c
    return R


def _rot_x(a):
    """Rotation about x: ``+y`` turns towards ``+z`` (flexion)."""
    return _rot(a, 0)


def _rot_z(a):
    """Rotation about z: ``+y`` turns towards ``-x``."""
    return _rot(a, 2)


def _frame(R, p):
    """Rotation (..., 3, 3) and origin (..., 3) -> homogeneous (..., 4, 4)."""
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def _angles(angles_deg, name="angles_deg"):
    """(..., 20) finite degrees as a float array; ValueError / TypeError naming ``name`` otherwise."""
    a = float_array(angles_deg, name, "degrees")
    if a.ndim == 0 or a.shape[-1] != N_JOINTS:
        raise ValueError(f"{name} must have shape (..., {N_JOINTS}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or inf")
    return a


class HandModel:
    """A kinematic right hand scaled from its length.

    Parameters
    ----------
    hand_length_mm : float
        Wrist crease to the tip of the middle finger, millimetres (default 185).

    Attributes
    ----------
    joint_names : tuple of str
        The 20 joint names, finger-major (:data:`JOINT_NAMES`).
    limits_deg : ndarray, shape (20, 2)
        Lower and upper limit of each joint, degrees.
    segment_lengths : dict
        ``finger -> {segment name: metres}``; the thumb also has ``carpal``
        (wrist to CMC offset) and each finger ``metacarpal`` (inside the palm).
    radii : dict
        ``finger -> (4,)`` metres: segment radius at the three proximal joints
        and at the tip (used by :mod:`grefit.mesh`).
    """

    def __init__(self, hand_length_mm=185.0):
        if not is_real(hand_length_mm):  # float() took "185" and True
            raise TypeError(f"hand_length_mm must be a number of millimetres, got {hand_length_mm!r}")
        L = float(hand_length_mm)
        if not np.isfinite(L) or L <= 0:
            raise ValueError(f"hand_length_mm must be positive, got {hand_length_mm!r}")
        if not _MIN_HAND_MM <= L <= _MAX_HAND_MM:  # 0.185 (metres) built a hand a fifth of a millimetre long
            raise ValueError(f"hand_length_mm is in millimetres (an adult's is 180-190), got {hand_length_mm!r}: "
                             f"lengths outside {_MIN_HAND_MM:g}..{_MAX_HAND_MM:g} mm are refused (metres or "
                             f"centimetres given?)")
        self.hand_length_mm = L
        Lm = L / 1000.0
        self.joint_names = JOINT_NAMES
        self.segment_names = SEGMENT_NAMES
        self.limits_deg = np.array([lim for f in FINGERS for lim in _LIMITS_DEG[f]], dtype=float)
        self.segment_lengths = {}
        self.radii = {}
        self._base = {}  # finger -> (4, 4) base frame at its first moving joint
        self._lengths = {}  # finger -> (3,) moving segment lengths, metres
        for f in FINGERS:
            p = np.array(_PROPORTIONS[f]) * Lm
            self.radii[f] = np.array(_RADII[f]) * Lm
            if f == "thumb":
                self.segment_lengths[f] = dict(zip(("carpal",) + _THUMB_SEGMENTS, map(float, p)))
                self._base[f] = self._thumb_base(Lm, p[0])
            else:
                self.segment_lengths[f] = dict(zip(("metacarpal",) + _FINGER_SEGMENTS, map(float, p)))
                self._base[f] = self._finger_base(f, Lm, p[0])
            self._lengths[f] = p[1:].copy()

    # -- construction ------------------------------------------------------
    @staticmethod
    def _finger_base(f, Lm, metacarpal):
        bx, mx = _FINGER_BASE_X[f] * Lm, _FINGER_MCP_X[f] * Lm
        my = np.sqrt(metacarpal**2 - (mx - bx) ** 2)
        R = _rot_z(np.array(np.radians(-_FINGER_SPLAY_DEG[f])))
        return _frame(R, np.array([mx, my, 0.0]))

    @staticmethod
    def _thumb_base(Lm, carpal):
        d = np.radians(_THUMB_CMC_DIR_DEG)
        origin = np.array([carpal * np.sin(d), carpal * np.cos(d), _THUMB_CMC_Z * Lm])
        a, b = np.radians(_THUMB_REST_DEG), np.radians(THUMB_PRONATION_DEG)
        y = np.array([np.sin(a), np.cos(a), 0.0])
        across = np.array([-np.cos(a), np.sin(a), 0.0])  # in-plane, towards the fingers
        z = np.cos(b) * across + np.sin(b) * np.array([0.0, 0.0, 1.0])
        x = np.cross(y, z)
        return _frame(np.stack([x, y, z], axis=1), origin)

    # -- angle utilities ---------------------------------------------------
    def _as_batch(self, angles_deg, n=N_JOINTS, name="angles_deg"):
        a = float_array(angles_deg, name, "degrees")
        if a.ndim not in (1, 2) or a.shape[-1] != n:
            raise ValueError(f"{name} must have shape ({n},) or (B, {n}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} holds NaN or inf")
        single = a.ndim == 1
        return np.atleast_2d(a), single, a.shape[:-1]

    def clip(self, angles_deg):
        """Clip angles to the joint limits.

        Parameters
        ----------
        angles_deg : array_like, shape (..., 20)
            Joint angles, degrees.

        Returns
        -------
        ndarray, shape (..., 20)
            Angles within :attr:`limits_deg`.
        """
        a = _angles(angles_deg)
        return np.clip(a, self.limits_deg[:, 0], self.limits_deg[:, 1])

    def within_limits(self, angles_deg, tol_deg=1e-9):
        """(..., 20) degrees -> (...,) bool: every joint within its limits."""
        a = _angles(angles_deg)
        lo, hi = self.limits_deg[:, 0] - tol_deg, self.limits_deg[:, 1] + tol_deg
        return np.all((a >= lo) & (a <= hi), axis=-1)

    def _outside_limits(self, angles_deg, tol_deg=1e-9):
        """The first joint of one posture (20,) degrees outside its limits, as a message, or None.

        ("JOINT = v deg is outside its limits [lo, hi]": one wording for the API's and the CLI's refusals.)
        """
        a = _angles(angles_deg)
        lo, hi = self.limits_deg[:, 0], self.limits_deg[:, 1]
        bad = np.flatnonzero((a < lo - tol_deg) | (a > hi + tol_deg))
        if not len(bad):
            return None
        j = int(bad[0])
        # the value to its last digit: 90.0000001 read "90" beside the limit 90
        return f"{JOINT_NAMES[j]} = {float(a[j])!r} deg is outside its limits [{lo[j]:g}, {hi[j]:g}]"

    def couple(self, angles_deg):
        """Apply the joint coupling: DIP = 2/3 PIP, thumb IP = ``THUMB_IP_PER_MCP`` · MCP.

        Parameters
        ----------
        angles_deg : array_like, shape (..., 20)
            Joint angles, degrees; the DIP and thumb-IP entries are overwritten.

        Returns
        -------
        ndarray, shape (..., 20)
            Coupled angles (the coupled joints clipped to their limits).
        """
        a = np.array(_angles(angles_deg), dtype=float, copy=True)
        a[..., 3] = THUMB_IP_PER_MCP * a[..., 2]
        for d in range(1, 5):
            a[..., 4 * d + 3] = DIP_PER_PIP * a[..., 4 * d + 2]
        idx = [3, 7, 11, 15, 19]
        a[..., idx] = np.clip(a[..., idx], self.limits_deg[idx, 0], self.limits_deg[idx, 1])
        return a

    def is_coupled(self, angles_deg, tol_deg=1e-6):
        """(..., 20) degrees -> (...,) bool: the coupling holds within ``tol_deg``."""
        a = _angles(angles_deg)
        return np.all(np.abs(self.couple(a) - a) <= tol_deg, axis=-1)

    def angles_from_dict(self, mapping):
        """Joint-name -> degrees mapping to a (20,) vector (missing joints are 0).

        Keys that look like joint names must be joint names: a key that,
        ignoring case and separators, starts with a finger name (``index_…``,
        ``Index-PIP-flex``, ``pinky_…``) or holds ``mcp``, ``pip``, ``dip``,
        ``cmc`` or ends in ``flex`` / ``abd`` raises ``KeyError`` naming all
        such keys (with the nearest joint name), rather than being dropped as
        a 0. Other keys (``name``, ``comment``, a bare ``index``, …) are
        ignored. Values must be finite real numbers, numpy scalars included
        (``ValueError`` naming the joint otherwise); ``mapping`` must be a
        mapping (``TypeError`` otherwise).
        """
        if not isinstance(mapping, Mapping):  # a list of 20 angles was read as no joints at all: all zeros
            raise TypeError(f"mapping must map joint names to degrees (a dict), got {type(mapping).__name__}; "
                            "a (20,) array of angles needs no conversion")
        unknown = sorted(
            k for k in mapping
            if isinstance(k, str) and k not in JOINT_NAMES
            and _JOINT_LIKE.search(re.sub(r"[^a-z]", "", k.lower()))
        )
        if unknown:
            near = []
            for k in unknown:  # the nearest joint name, where the key names a digit
                s = re.sub(r"[^a-z]+", "_", k.lower()).strip("_").replace("pinky", "little")
                if s.startswith(FINGERS):
                    near += difflib.get_close_matches(s, JOINT_NAMES, n=1)
            hint = f" (nearest: {', '.join(near)})" if near else ""
            raise KeyError(f"unknown joint name(s): {', '.join(unknown)}{hint}")
        out = np.zeros(N_JOINTS)
        for j, name in enumerate(JOINT_NAMES):
            if name in mapping:
                v = mapping[name]
                # numpy scalars count (np.float32 and np.int64 are no Python float or int); float() first:
                # np.isfinite refuses a Python int past int64 with a TypeError, float() one past 1e308
                try:
                    f = float(v) if is_real(v) else np.nan
                except OverflowError:
                    f = np.inf
                if not np.isfinite(f):
                    shown = repr(v) if len(repr(v)) <= 40 else f"{repr(v)[:20]}... ({len(repr(v))} characters)"
                    raise ValueError(f"{name} must be a finite number of degrees, got {shown}")
                out[j] = f
        return out

    # -- forward kinematics ------------------------------------------------
    def _digit_chain(self, finger, a4_deg):
        """(N, 4) degrees of one digit -> segment frames (N, 3, 4, 4) and tips (N, 3)."""
        a = np.radians(a4_deg)
        n = a.shape[0]
        l1, l2, l3 = self._lengths[finger]
        if finger == "thumb":
            first = _rot_z(-a[:, 0]) @ _rot_x(a[:, 1])
        else:
            first = _rot_z(-_ABD_SIGN[finger] * a[:, 0]) @ _rot_x(a[:, 1])
        frames = np.empty((n, 3, 4, 4))
        T = self._base[finger] @ _frame(first, np.zeros((n, 3)))
        frames[:, 0] = T
        for k, (lk, ak) in enumerate(((l1, a[:, 2]), (l2, a[:, 3])), start=1):
            step = _frame(_rot_x(ak), np.broadcast_to([0.0, lk, 0.0], (n, 3)))
            T = T @ step
            frames[:, k] = T
        tip = frames[:, 2, :3, 3] + l3 * frames[:, 2, :3, 1]
        return frames, tip

    def finger_tip(self, finger, angles4_deg):
        """Fingertip of one digit from its four joint angles.

        Parameters
        ----------
        finger : str
            One of :data:`FINGERS`.
        angles4_deg : array_like, shape (4,) or (N, 4)
            The digit's joints in :data:`JOINT_NAMES` order, degrees (no
            coupling is applied: pass coupled angles for the natural prior).

        Returns
        -------
        ndarray, shape (3,) or (N, 3)
            Fingertip point in the hand frame, metres.
        """
        if finger not in FINGERS:
            raise ValueError(f"unknown finger {finger!r}; expected one of {', '.join(FINGERS)}")
        a, single, _ = self._as_batch(angles4_deg, 4, "angles4_deg")
        tip = self._digit_chain(finger, a)[1]
        return tip[0] if single else tip

    def forward(self, angles_deg):
        """Segment frames of the hand.

        Parameters
        ----------
        angles_deg : array_like, shape (20,) or (B, 20)
            Joint angles, degrees (used as given: no clipping or coupling).

        Returns
        -------
        ndarray, shape (B, 16, 4, 4)
            Homogeneous transforms segment -> hand frame (metres): index 0 the
            palm (identity), then segment ``1 + 3·digit + k``. ``B = 1`` for a
            single posture.
        """
        a, _, _ = self._as_batch(angles_deg)
        out = np.empty((a.shape[0], N_SEGMENTS, 4, 4))
        out[:, 0] = np.eye(4)
        for d, f in enumerate(FINGERS):
            out[:, 1 + 3 * d : 4 + 3 * d] = self._digit_chain(f, a[:, 4 * d : 4 * d + 4])[0]
        return out

    def fingertips(self, angles_deg):
        """Fingertip points of the five digits.

        Parameters
        ----------
        angles_deg : array_like, shape (20,) or (B, 20)
            Joint angles, degrees (used as given).

        Returns
        -------
        ndarray, shape (5, 3) or (B, 5, 3)
            Fingertips in :data:`FINGERS` order, hand frame, metres.
        """
        a, single, _ = self._as_batch(angles_deg)
        tips = np.stack(
            [self._digit_chain(f, a[:, 4 * d : 4 * d + 4])[1] for d, f in enumerate(FINGERS)], axis=1
        )
        return tips[0] if single else tips

    def keypoints(self, angles_deg):
        """21 keypoints: the wrist, then per digit its three joints and the tip.

        Parameters
        ----------
        angles_deg : array_like, shape (20,) or (B, 20)

        Returns
        -------
        ndarray, shape (21, 3) or (B, 21, 3)
            Hand frame, metres; row ``1 + 4·d + k`` is joint ``k`` (k = 3: tip)
            of digit ``d`` (thumb: CMC, MCP, IP, tip).
        """
        a, single, _ = self._as_batch(angles_deg)
        out = np.zeros((a.shape[0], 21, 3))
        for d, f in enumerate(FINGERS):
            frames, tip = self._digit_chain(f, a[:, 4 * d : 4 * d + 4])
            out[:, 1 + 4 * d : 4 + 4 * d] = frames[:, :, :3, 3]
            out[:, 4 + 4 * d] = tip
        return out[0] if single else out

    def describe(self):
        """A JSON-ready description: joints with limits, segments, hand length."""
        return {
            "joints": [
                {"name": n, "min_deg": float(lo), "max_deg": float(hi)}
                for n, (lo, hi) in zip(self.joint_names, self.limits_deg)
            ],
            "segments": {
                f: {k: round(v, 6) for k, v in self.segment_lengths[f].items()} for f in FINGERS
            },
            "segment_names": list(SEGMENT_NAMES),
            "hand_length_mm": self.hand_length_mm,
            "coupling": {"dip_per_pip": DIP_PER_PIP, "thumb_ip_per_mcp": THUMB_IP_PER_MCP},
            "units": {"angles": "degrees", "lengths": "metres"},
        }
