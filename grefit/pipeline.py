"""The GREFIT pipeline: stereo frames -> fingertips -> 20 joint angles.

Per batch of consecutive frames (batched where it pays):

1. detect  -- the fingertip detector, one batched call per view: on the left
   and the right images (``stereo_mode="tips"``, the default), or on the left
   images and, for the right-view check, its quick passes on the right ones
   (``stereo_mode="template"``);
2. stereo  -- the disparity at each detected tip (:class:`grefit.stereo.TipStereo`,
   all tips of the batch at once): the difference of the tip's rectified x in
   the two views, on one epipolar row (``tips``), or template matching round
   the left-view tip (``template``; with the right-view check the match must
   lie within ``RIGHT_CHECK_PX`` of the disparity between the tip's
   detections in the two views: the commonest false match, a neighbouring
   finger's tip further along the epipolar line, is then out of reach);
   triangulated and moved into the hand frame by the palm placement;
3. PSOM    -- the five finger PSOMs (:class:`grefit.posture.HandPosture`),
   each batched over the frames, warm-started from the previous frame, fed
   the 3-D fingertip (``tips``) or the point template stereo observes beside
   it (``template``); a tip that was not found keeps its digit's last angles
   and is flagged.

Mono mode skips stage 2: the left-image pixels go to the PSOMs' pixel
embedding under the tendon coupling (:meth:`HandPosture.solve_mono`).

:func:`load_detector` turns a detector name into a detector; a "detector" is
anything with ``detect(images) -> Detections`` (:mod:`grefit.detect`).  For
``tips`` it runs on both views, or ``detect_pair(lefts, rights)`` does, where
the detector has it (:class:`LabelsDetector`); for ``template`` one that also
has ``detect_right(images)`` (the same tips in the right view, for the check;
the CNN's coarse and mid stages) gets the right-view check.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from psom._threads import single_threaded

from ._arrays import instance_of, whole_number
from .posture import HandPosture, PostureTracker
from .stereo import DEFAULT_STEREO_MODE, STEREO_MODES, TipStereo, depth_range_for, to_camera, to_hand

__all__ = ["Pipeline", "FrameResults", "LabelsDetector", "load_detector", "load_stereo_calibration", "DETECTORS",
           "palm_centre_hand", "STEREO_CALIBRATION_PATH", "STEREO_MODES", "DEFAULT_STEREO_MODE"]

#: detector names accepted by :func:`load_detector`
DETECTORS = ("cnn", "llm")

#: the calibrated stereo measurement model (tools/calibrate_tip_depth.py)
STEREO_CALIBRATION_PATH = Path(__file__).resolve().parent.parent / "data" / "stereo_calibration.json"

#: Refinement by synthesis: the rendered estimate's fingertip neighbourhood
#: (grey, ``2 * REFINE_HALF + 1`` pixels square) is searched in each camera image
#: within ``REFINE_SEARCH`` pixels of where the model puts the tip, and must be
#: found with a normalised correlation of at least ``REFINE_MIN_SCORE``.
REFINE_HALF = 10
REFINE_SEARCH = 10
REFINE_MIN_SCORE = 0.7
#: With two or more rounds, the last one may move a tip by at most this many
#: pixels: an estimate that has not converged onto the image by then is a false
#: match.  Measured on 300 rendered postures with two rounds (CNN tips): 1 px kept
#: 470 tips at 0.74 mm mean (max 6.7), 2 px 761 at 0.83 mm (max 7.4), 4 px 875
#: at 1.0 mm (max 45).
REFINE_MAX_FINAL_SHIFT = 2.0

#: least detector confidence for a tip to count as found
MIN_DETECTION_CONFIDENCE = 0.5

#: Right-view check: the stereo match must lie within this many pixels of the
#: disparity between the tip's left and right detections.  Measured on 300
#: rendered postures (CNN, right view by its coarse and mid stages): without
#: the check 1041 tips measured at 1.98 mm mean (99th percentile 16 mm); 6 px
#: 1111 at 1.81 mm (9.4); 4 px 1047 at 1.66 mm (6.4); 3 px 916 at 1.56 mm (5.5).
RIGHT_CHECK_PX = 4.0



def load_detector(name="cnn", path=None):
    """A fingertip detector by name (``cnn`` or ``llm``), with its committed weights.

    Raises
    ------
    FileNotFoundError
        The weights are missing (the message says how to make them).
    ValueError
        Unknown name.
    """
    if name == "cnn":
        from .detect import CNNDetector

        return CNNDetector.load(path)
    if name == "llm":
        from .detect import LLMDetector

        return LLMDetector.load(path)
    raise ValueError(f"unknown detector {name!r}; choose one of {', '.join(DETECTORS)}")


class LabelsDetector:
    """The true fingertip pixels of a ``grefit synth`` labels.json, in frame order.

    Not a detector: it stands in for one to measure the stereo and PSOM
    stages alone (``grefit process --labels``, ``grefit demo --detector oracle``,
    benchmarks).  Tips not visible in the left view get confidence 0.

    Parameters
    ----------
    path : labels.json of ``grefit synth``
    start : int
        Frame number (>= 0) of the first image it will be given.

    Attributes
    ----------
    hand_length_mm : float or None
        The hand length the labels record (``grefit synth --hand-length``;
        None in labels written before it was recorded).
    """

    def __init__(self, path, start=0):
        import json

        from .detect.common import Detections

        self._detections = Detections
        try:
            doc = json.loads(Path(path).read_text())
            frames = doc["frames"]
            self.xy = np.array([f["pixels_left"] for f in frames], dtype=float).reshape(-1, 5, 2)
            self.visible = np.array([f["visible"] for f in frames], dtype=bool).reshape(-1, 5)
            right = all("pixels_right" in f and "visible_right" in f for f in frames)
            self.xy_right = np.array([f["pixels_right"] for f in frames], dtype=float).reshape(-1, 5, 2) if right else None
            self.visible_right = (np.array([f["visible_right"] for f in frames], dtype=bool).reshape(-1, 5)
                                  if right else None)
            L = doc.get("hand_length_mm")
            self.hand_length_mm = None if L is None else float(L)
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as e:  # Recursion: JSON nested too deep
            raise ValueError(f"{path}: not a grefit synth labels file ({type(e).__name__}: {e})") from None
        # -1 gave the first image the last frame's labels (numpy's negative index), 1.5 was cut to 1
        self.i = whole_number(start, "start")
        if self.i < 0:
            raise ValueError(f"start must be a frame number >= 0, got {start!r}")
        self._last = np.zeros(0, int)

    def detect(self, images):
        b = np.asarray(images).reshape(-1, *np.shape(images)[-3:]).shape[0]
        idx = np.arange(self.i, self.i + b)
        if b and idx[-1] >= len(self.xy):  # (an empty batch was an IndexError)
            raise ValueError(f"the labels hold {len(self.xy)} frames, the video has more")
        self.i += b  # after the check: a refused call leaves the next frame where it was
        self._last = idx
        return self._detections(self.xy[idx], self.visible[idx].astype(float), np.ones(b, bool))

    def detect_right(self, images):
        """The right-view tips of the frames of the last :meth:`detect` call (None: the labels lack them)."""
        if self.xy_right is None:
            return None
        idx = self._last
        return self._detections(self.xy_right[idx], self.visible_right[idx].astype(float), np.ones(len(idx), bool))

    def detect_pair(self, lefts, rights):
        """The labelled tips of the next frames in both views (for ``stereo_mode='tips'``)."""
        left = self.detect(lefts)
        right = self.detect_right(rights)
        if right is None:
            raise ValueError("the labels hold no right-view pixels (pixels_right, visible_right), which "
                             "stereo_mode 'tips' needs; use the template stereo instead")
        return left, right


def load_stereo_calibration(path=None):
    """The stereo measurement model: ``{"tip_depth_mix": k, "stereo_options": {...}, ...}``.

    Written by ``tools/calibrate_tip_depth.py`` to ``data/stereo_calibration.json``.
    """
    import json

    path = STEREO_CALIBRATION_PATH if path is None else path
    with open(path) as fh:
        doc = json.load(fh)
    if not isinstance(doc, dict) or not isinstance(doc.get("tip_depth_mix"), (int, float)):
        raise ValueError(f"{path}: expected a JSON object with a numeric 'tip_depth_mix'")
    return doc


def _placement_differs(posture, rig, palm_pose):
    """What of ``rig`` and ``palm_pose`` ("rig", "palm_pose") differs from those ``posture`` was built with; "" if none."""
    if posture.rig is not rig:
        a, b = posture.rig, rig
        if tuple(a.image_size) != tuple(b.image_size) or not all(
                np.shape(getattr(a, k)) == np.shape(getattr(b, k)) and np.allclose(getattr(a, k), getattr(b, k))
                for k in ("K1", "D1", "K2", "D2", "R", "T")):
            return "rig"
    if posture.palm_pose is not palm_pose and not (
            np.allclose(posture.palm_pose.R, palm_pose.R) and np.allclose(posture.palm_pose.t, palm_pose.t)):
        return "palm_pose"
    return ""


def _hand_length(hand):
    return float(getattr(hand, "hand_length_mm", float("nan")))


def palm_centre_hand(hand):
    """The palm's centre in the hand frame (metres): the mean of the wrist and the four MCP joints."""
    kp = np.asarray(hand.keypoints(np.zeros(20)), dtype=float)
    return kp[[0, 5, 9, 13, 17]].mean(axis=0)


@dataclass
class FrameResults:
    """Per-frame output of :meth:`Pipeline.process` (a leading batch axis B).

    Attributes
    ----------
    frames : (B,) int
    angles_deg : (B, 20) float
    tips_cam : (B, 5, 3) float
        The model's fingertips at ``angles_deg``, left camera frame, metres.
    confidence : (B, 5) float in [0, 1]
        Detector x stereo x posture confidence; 0 where the tip was not found.
    found : (B, 5) bool
        The tip was measured in this frame (False: held from an earlier frame).
    hand : (B,) bool
        The detector saw a hand.
    measured_cam : (B, 5, 3) float
        The raw measured fingertips (stereo, or in mono mode the PSOM's
        reconstruction), left camera frame; NaN where not found.
    detections_px : (B, 5, 2) float
        The detector's left-image tip pixels.
    residual : (B, 5) float
        Posture residual (mm; pixels in mono mode), NaN where no tip was measured;
        where a measured tip was refused (``found`` False, confidence 0), the residual that refused it.
    """

    frames: np.ndarray
    angles_deg: np.ndarray
    tips_cam: np.ndarray
    confidence: np.ndarray
    found: np.ndarray
    hand: np.ndarray
    measured_cam: np.ndarray
    detections_px: np.ndarray
    residual: np.ndarray


@dataclass
class StageTimes:
    """Seconds spent per stage (summed over calls) and frames processed."""

    detect: float = 0.0
    stereo: float = 0.0
    psom: float = 0.0
    refine: float = 0.0
    frames: int = 0

    def as_dict(self):
        return {"detect_s": self.detect, "stereo_s": self.stereo, "psom_s": self.psom, "refine_s": self.refine,
                "frames": self.frames}


class Pipeline:
    """Frames in, joint angles out.

    Parameters
    ----------
    rig : grefit.rig.StereoRig
    palm_pose : grefit.rig.PalmPose
        Hand frame -> left camera; assumed fixed over the video.
    detector : object with ``detect(images)``, optional
        Needed unless detections are passed to :meth:`process`.
    hand : grefit.hand.HandModel, optional
        Default: the hand ``posture`` was built for, else the 185 mm hand.
        The PSOMs, the palm centre and the refinement's renders all use it.
    mono : bool
        Left view only (2-D fingertips, tendon coupling).
    stereo_options : dict, optional
        Keyword arguments of :class:`TipStereo`.
    posture : HandPosture, optional
        Reuse prebuilt PSOMs (they are built in milliseconds anyway); it must
        have been built with this rig and palm pose, and for ``hand`` (a
        ``ValueError`` names the two hand lengths otherwise).
    tip_depth_mix : float, optional
        The stereo measurement model's ``k`` (:mod:`grefit.posture`); default
        from ``data/stereo_calibration.json``.
    refine : int
        Rounds of analysis-by-synthesis refinement of the fingertips (0: none;
        each round renders the estimate in both views).  See :meth:`_refine`.
    right_check : bool
        Template stereo: check each match against the tip's detection in the
        right view (:data:`RIGHT_CHECK_PX`), where the detector offers
        ``detect_right`` or right detections are passed to :meth:`process`.
    stereo_mode : {"tips", "fused", "template"}
        Where the disparity comes from (see :data:`STEREO_MODES`): ``tips``
        locates every tip in both views with the detector and triangulates
        the pair (:meth:`TipStereo.triangulate_pairs`); ``template`` matches
        a template round the left-view tip along the epipolar line
        (:meth:`TipStereo.measure`); ``fused`` does both and gives the PSOMs
        the two measurements of each tip in one query
        (:meth:`HandPosture.solve_fused`).
    """

    def __init__(self, rig, palm_pose, detector=None, hand=None, mono=False, stereo_options=None, posture=None,
                 tip_depth_mix=None, refine=0, right_check=True, stereo_mode=DEFAULT_STEREO_MODE):
        from .hand import HandModel
        from .rig import PalmPose, StereoRig

        # each was an AttributeError from deep inside (HandPosture, depth_range_for, the first process call)
        instance_of(rig, StereoRig, "rig")
        instance_of(palm_pose, PalmPose, "palm_pose")
        instance_of(posture, HandPosture, "posture", optional=True)
        instance_of(hand, HandModel, "hand", optional=True)
        if detector is not None and not callable(getattr(detector, "detect", None)):
            raise TypeError(f"detector must have a detect(images) method, got {type(detector).__name__}")
        self.rig = rig
        self.palm_pose = palm_pose
        self.detector = detector
        if hand is None:  # the hand the given PSOMs were built for, else the default 185 mm hand
            hand = posture.hand if posture is not None else HandModel()
        elif posture is not None and not np.isclose(_hand_length(posture.hand), _hand_length(hand), equal_nan=True):
            raise ValueError(f"the HandPosture was built for a {_hand_length(posture.hand):g} mm hand, "
                             f"the pipeline's hand is {_hand_length(hand):g} mm")
        self.hand = hand
        self.mono = bool(mono)
        calib = load_stereo_calibration()
        if posture is None:
            k = calib["tip_depth_mix"] if tip_depth_mix is None else float(tip_depth_mix)
            posture = HandPosture(self.hand, rig=rig, palm_pose=palm_pose, tip_depth_mix=k)
        elif not posture.placed:
            raise ValueError("the pipeline needs a HandPosture built with its rig and palm_pose")
        else:
            # its pixel and stereo-observed embeddings hold that rig's and pose's projections: another's
            # would give mono and template answers wrong by centimetres without a word
            differ = _placement_differs(posture, rig, palm_pose)
            if differ:
                raise ValueError(f"the HandPosture was built for another {differ} than the pipeline's; "
                                 "build it with HandPosture(hand, rig=rig, palm_pose=palm_pose)")
        self.posture = posture
        if stereo_mode not in STEREO_MODES:
            raise ValueError(f"stereo_mode must be one of {', '.join(STEREO_MODES)}, got {stereo_mode!r}")
        self.stereo_mode = stereo_mode
        self.two_view = stereo_mode in ("tips", "fused") and not self.mono
        self.mode = "mono" if self.mono else {"tips": "tip", "fused": "fused", "template": "observed"}[stereo_mode]
        self.tracker = PostureTracker(posture, mode=self.mode)
        # depth_range_for's reach is a 185 mm hand's (with room to spare): a longer hand reaches further
        reach = 0.22 * max(1.0, _hand_length(self.hand) / 185.0) if np.isfinite(_hand_length(self.hand)) else 0.22
        opts = {"depth_range": depth_range_for(palm_pose, reach=reach)}
        opts.update(calib.get("stereo_options", {}))
        opts.update(stereo_options or {})
        self.stereo = None if self.mono else TipStereo(rig, **opts)
        centre = to_camera(palm_centre_hand(self.hand)[None, :], palm_pose)
        self.palm_centre_px = np.asarray(rig.project(centre, "left"), dtype=float)[0]
        self.times = StageTimes()
        self.refine = whole_number(refine, "refine")  # 1.5 rounds were cut to 1
        if self.refine < 0:
            raise ValueError(f"refine must be >= 0, got {refine!r}")
        self.right_check = bool(right_check)
        self._renderer = None

    def _refine(self, lefts, rights, first, found):
        """Analysis by synthesis: align the rendered estimate with the images, ``refine`` times.

        Each round renders the current estimate in both views, cuts the
        neighbourhood of each model fingertip out of the renders, and finds it
        in the camera images near the model tip (normalised correlation,
        sub-pixel peak).  The shift moves the model tip's pixel in each view
        onto the real tip's: the two corrected pixels are triangulated and the
        PSOMs (fingertip input) give the next estimate.  Where the estimate is
        right the render looks like the image and the shift is zero; this
        removes the bias of the local template stereo (:mod:`grefit.posture`)
        and much of the detector's pixel error.  A tip whose neighbourhood is
        not found in both views is not found.

        Returns hand-frame fingertips (B, 5, 3), the mask of usable ones, and
        the same points in the left camera frame.
        """
        from .render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(*self.rig.image_size, hand=self.hand)
        B = lefts.shape[0]
        angles = first.angles_deg.copy()
        ok = found.copy()
        points = np.full((B, 5, 3), np.nan)
        for rnd in range(self.refine):
            model_cam = to_camera(self.posture.fingertips(angles), self.palm_pose)
            pix = {}
            for view, images in (("left", lefts), ("right", rights)):
                p_model = self.rig.project(model_cam.reshape(-1, 3), view).reshape(B, 5, 2)
                # only the tips' neighbourhoods are compared: render just the box round them
                windows = [_tip_window(p_model[b], ok[b], self.rig.image_size) for b in range(B)]
                synth = [None if win is None else self._renderer.render(a, self.rig, view, self.palm_pose,
                                                                         window=win, depth=False).rgb
                         for a, win in zip(angles, windows)]
                shift, score = _align(images, synth, p_model, ok, [win and win[:2] for win in windows])
                ok = ok & (score >= REFINE_MIN_SCORE)
                if rnd == self.refine - 1 and self.refine > 1:
                    # by the last round the estimate has converged onto the image, or it never will
                    ok &= np.hypot(shift[..., 0], shift[..., 1]) <= REFINE_MAX_FINAL_SHIFT
                pix[view] = p_model + shift
            points = np.full((B, 5, 3), np.nan)
            if np.any(ok):
                rl = self.stereo.rectify_points(pix["left"][ok])
                rr = self.stereo.rectify_points(pix["right"][ok], view="right")
                points[ok] = self.stereo.triangulate(rl, rl[:, 0] - rr[:, 0])
            step = self.posture.solve(to_hand(points, self.palm_pose), found=ok, prev_angles=angles)
            ok = ok & step.found
            angles = step.angles_deg
        points[~ok] = np.nan
        return to_hand(points, self.palm_pose), ok, points

    def reset(self):
        """Forget the frame-to-frame state (warm starts, held angles)."""
        self.tracker = PostureTracker(self.posture, mode=self.mode)

    def warm_up(self, lefts, rights=None):
        """Run one batch through every stage and forget it: the state is as before.

        The first call of a process traces the detector's graphs and loads
        the compiled PSOM search (about a second on 2 cores); calling this
        first keeps that one-time cost out of :attr:`times` (and so out of a
        throughput figure).  The tracker's state and :attr:`times` are
        restored, and the batch goes to a shallow copy of the detector (its
        networks shared, so they are warmed), which leaves a detector that
        counts frames (:class:`LabelsDetector`) where it was.
        """
        state, times, detector = self.tracker.state(), replace(self.times), self.detector
        try:
            warm = copy.copy(detector)
        except Exception:  # noqa: BLE001 - a detector that cannot be copied is not warmed up: nothing is lost
            return
        try:
            self.detector = warm
            self.process(np.arange(len(lefts)), lefts, rights)
        finally:
            self.detector = detector
            self.tracker.set_state(state)
            self.times = times

    def _detect_views(self, lefts, rights, detections=None):
        """The tips in both views for ``stereo_mode='tips'``: (left, right) :class:`Detections`.

        A detector with ``detect_pair(lefts, rights)`` does both at once;
        otherwise ``detect`` runs on each view (``detections``, when given,
        stand for the left view's).
        """
        if detections is None and hasattr(self.detector, "detect_pair"):
            return self.detector.detect_pair(lefts, rights)
        left = self.detector.detect(lefts) if detections is None else detections
        return left, self.detector.detect(rights)

    def _disparity_limits(self, xy, det_ok, right):
        """Per tip the disparity range (B, 5, 2) the right-view detections allow; NaN: no limit."""
        B = xy.shape[0]
        lim = np.full((B, 5, 2), np.nan)
        if right is None:
            return lim
        rxy = np.asarray(right.xy, dtype=float).reshape(B, 5, 2)
        ok = (det_ok & np.asarray(right.hand, dtype=bool).reshape(B)[:, None]
              & (np.asarray(right.confidence, dtype=float).reshape(B, 5) >= MIN_DETECTION_CONFIDENCE)
              & np.all(np.isfinite(rxy), axis=2))
        if np.any(ok):
            rl = self.stereo.rectify_points(xy[ok])
            rr = self.stereo.rectify_points(rxy[ok], view="right")
            d = rl[:, 0] - rr[:, 0]
            lim[ok] = np.c_[d - RIGHT_CHECK_PX, d + RIGHT_CHECK_PX]
        return lim

    def process(self, frames, lefts, rights=None, detections=None, warm=True, right_detections=None):
        """Process a batch of consecutive frames.

        Parameters
        ----------
        frames : (B,) int
            Frame numbers (carried into the results).
        lefts, rights : (B, H, W, 3) uint8 RGB
            ``rights`` is not needed in mono mode.
        detections : Detections, optional
            Precomputed detections of ``lefts`` (else the detector runs).
        warm : bool
            Carry state from the previous call (False: every frame on its own,
            as for independent test postures).
        right_detections : Detections, optional
            The same tips in ``rights`` for the right-view check (else the
            detector's ``detect_right`` runs, where it has one).

        Returns
        -------
        FrameResults
        """
        # numpy's BLAS and numba's threads would busy-wait on the cores the detector needs next
        # (psom._threads): on 2 cores tools/bench_pipeline.py ran 95-100 pairs/s with BLAS threads, 119-126 without
        with single_threaded():
            return self._process(frames, lefts, rights, detections, warm, right_detections)

    def _check_images(self, images, name):
        """``images`` as a (B, H, W, 3) uint8 array of the rig's size; ValueError naming ``name`` otherwise."""
        try:
            a = np.asarray(images)
        except ValueError:
            raise ValueError(f"{name} must be a (B, H, W, 3) uint8 array, got a list of images of different sizes") from None
        if a.ndim != 4 or a.shape[-1] != 3:
            raise ValueError(f"{name} must have shape (B, H, W, 3) (a batch of RGB images), got {a.shape}")
        if a.dtype != np.uint8:
            raise ValueError(f"{name} must be uint8 images, got {a.dtype}")
        if (a.shape[2], a.shape[1]) != tuple(self.rig.image_size):
            raise ValueError(f"{name} are {a.shape[2]}x{a.shape[1]} but the rig is "
                             f"{self.rig.image_size[0]}x{self.rig.image_size[1]}")
        return a

    def _process(self, frames, lefts, rights, detections, warm, right_detections):
        lefts = self._check_images(lefts, "lefts")
        B = lefts.shape[0]
        frames = np.asarray(frames)
        if frames.ndim > 1 or frames.size != B:
            raise ValueError(f"frames must have shape (B,) = ({B},), one number per image, got {frames.shape}")
        frames = frames.reshape(B)
        if not self.mono and rights is not None:
            rights = self._check_images(rights, "rights")
            if rights.shape[0] != B:
                raise ValueError(f"lefts and rights must hold as many images, got {B} and {rights.shape[0]}")
        for name, d in (("detections", detections), ("right_detections", right_detections)):
            if d is not None:
                _check_detections(d, B, name)
        t0 = time.perf_counter()
        if self.two_view and rights is None:
            raise ValueError("stereo mode needs the right images")
        if (detections is None or (self.two_view and right_detections is None)) and self.detector is None:
            raise ValueError("no detector: pass detections (and, for stereo_mode='tips', right_detections) "
                             "or construct the Pipeline with one")
        if self.two_view and right_detections is None:
            detections, right_detections = self._detect_views(lefts, np.asarray(rights), detections)
        elif detections is None:
            detections = self.detector.detect(lefts)
        if (self.right_check and not self.mono and not self.two_view and rights is not None
                and right_detections is None and hasattr(self.detector, "detect_right")):
            right_detections = self.detector.detect_right(np.asarray(rights))
        t1 = time.perf_counter()
        if B == 0:  # nothing to measure: empty results, the tracker's state unchanged
            return FrameResults(frames, np.zeros((0, 20)), np.zeros((0, 5, 3)), np.zeros((0, 5)), np.zeros((0, 5), bool),
                                np.zeros(0, bool), np.zeros((0, 5, 3)), np.zeros((0, 5, 2)), np.zeros((0, 5)))
        xy = np.asarray(detections.xy, dtype=float).reshape(B, 5, 2)
        det_conf = np.asarray(detections.confidence, dtype=float).reshape(B, 5)
        hand_seen = np.asarray(detections.hand, dtype=bool).reshape(B)
        det_ok = hand_seen[:, None] & (det_conf >= MIN_DETECTION_CONFIDENCE) & np.all(np.isfinite(xy), axis=2)
        if self.mono:
            meas = xy
            found = det_ok
            st_conf = np.ones((B, 5))
            t2 = time.perf_counter()
        elif self.two_view:
            rxy = np.asarray(right_detections.xy, dtype=float).reshape(B, 5, 2)
            r_conf = np.asarray(right_detections.confidence, dtype=float).reshape(B, 5)
            r_ok = np.asarray(right_detections.hand, dtype=bool).reshape(B)[:, None] & (r_conf >= MIN_DETECTION_CONFIDENCE)
            m = self.stereo.triangulate_pairs(xy, rxy, valid=det_ok & r_ok)
            found = det_ok & m.ok
            meas = to_hand(m.points_cam, self.palm_pose)
            st_conf = np.where(m.ok, r_conf, 0.0)
            if self.mode == "fused":  # template stereo too, its match held near the two-view disparity
                lim = np.full((B, 5, 2), np.nan)
                lim[found] = m.disparity[found][:, None] + [-RIGHT_CHECK_PX, RIGHT_CHECK_PX]
                tm = self.stereo.measure(lefts, np.asarray(rights), xy, valid=found, inward_px=self.palm_centre_px,
                                         disparity_range=lim)
                meas = np.concatenate([meas, to_hand(tm.points_cam, self.palm_pose)], axis=2)
            t2 = time.perf_counter()
        else:
            if rights is None:
                raise ValueError("stereo mode needs the right images")
            limits = self._disparity_limits(xy, det_ok, right_detections) if self.right_check else None
            m = self.stereo.measure(lefts, np.asarray(rights), xy, valid=det_ok, inward_px=self.palm_centre_px,
                                    disparity_range=limits)
            t2 = time.perf_counter()
            found = det_ok & m.ok
            meas = to_hand(m.points_cam, self.palm_pose)
            st_conf = m.confidence
        mode = self.mode
        t_ref = 0.0
        if self.refine and not self.mono:
            # a first estimate, then analysis by synthesis: corrected 3-D fingertips in tip mode
            # (from the nodes alone: a warm start shared by the whole batch would tie the answers to the batching)
            prev = self.tracker.last_angles if warm else None
            solve_first = {"tip": self.posture.solve, "fused": self.posture.solve_fused,
                           "observed": self.posture.solve_observed}[self.mode]
            first = solve_first(meas, found=found, prev_angles=prev)
            tr = time.perf_counter()
            meas, found, points = self._refine(lefts, np.asarray(rights), first, found & first.found)
            t_ref = time.perf_counter() - tr
            mode = "tip"
        if warm:
            res = self.tracker.update(meas, found, mode=mode)
        else:
            solve = {"mono": self.posture.solve_mono, "observed": self.posture.solve_observed,
                     "fused": self.posture.solve_fused, "tip": self.posture.solve}[mode]
            res = solve(meas, found=found)
        t3 = time.perf_counter()
        found = res.found  # less the measurements the PSOMs rejected as false matches
        tips_cam = to_camera(res.tips_hand, self.palm_pose)
        if self.mono:
            measured = np.where(found[..., None], tips_cam, np.nan)
        elif self.refine:
            measured = np.where(found[..., None], points, np.nan)
        else:
            measured = np.where(found[..., None], m.points_cam, np.nan)
        conf = np.where(found, det_conf * st_conf * res.confidence, 0.0)
        self.times.detect += t1 - t0
        self.times.stereo += t2 - t1
        self.times.psom += t3 - t2 - t_ref
        self.times.refine += t_ref
        self.times.frames += B
        return FrameResults(frames, res.angles_deg, tips_cam, conf, found, hand_seen, measured, xy, res.residual)


def _check_detections(d, B, name):
    """``d`` must be Detections-like for B frames: xy (B, 5, 2), confidence (B, 5), hand (B,)."""
    try:
        shapes = tuple(np.shape(getattr(d, k)) for k in ("xy", "confidence", "hand"))
    except AttributeError:
        raise TypeError(f"{name} must be grefit.detect.Detections (xy, confidence, hand), "
                        f"got {type(d).__name__}") from None
    if shapes != ((B, 5, 2), (B, 5), (B,)):
        raise ValueError(f"{name} must hold {B} frames (xy (B, 5, 2), confidence (B, 5), hand (B,)) like the images, "
                         f"got xy {shapes[0]}, confidence {shapes[1]}, hand {shapes[2]}")


def _tip_window(p_model, mask, image_size, half=REFINE_HALF):
    """The box (x0, y0, width, height) holding the ``half`` neighbourhoods of the ``mask``ed tips, or None."""
    p = p_model[mask & np.all(np.isfinite(p_model), axis=1)]
    if not len(p):
        return None
    w, h = image_size
    lo = np.clip(np.floor(p.min(axis=0)).astype(int) - half - 1, 0, [w - 1, h - 1])
    hi = np.clip(np.ceil(p.max(axis=0)).astype(int) + half + 2, 1, [w, h])  # > lo: lo <= size - 1, hi >= 1
    return int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1])


def _align(images, synth, p_model, mask, origins=None, half=REFINE_HALF, search=REFINE_SEARCH):
    """Where the rendered neighbourhood of each model tip lies in the camera image.

    The correlation peak of the render's neighbourhood within ``search``
    pixels, then Lucas-Kanade to a fraction of a pixel (:func:`_lk_translation`).

    Parameters
    ----------
    images : (B, H, W, 3) uint8, camera images of one view
    synth : (B, H, W, 3) uint8 renders of that view, or a list of B windows of them (None: not rendered)
    p_model : (B, 5, 2) the model tips' pixels in that view
    mask : (B, 5) bool, the tips to align
    origins : list of B (x0, y0), optional
        Where each window of ``synth`` starts in the image (default: whole renders).

    Returns
    -------
    shift : (B, 5, 2) pixels to add to ``p_model`` (NaN where not aligned)
    score : (B, 5) the peak normalised correlation (-1 where not aligned)
    """
    import cv2

    B, H, W = images.shape[:3]
    shift = np.full((B, 5, 2), np.nan)
    score = np.full((B, 5), -1.0)
    m = half + search
    which, wins, tmpls, starts = [], [], [], []
    for b, f in zip(*np.nonzero(mask)):
        if not np.all(np.isfinite(p_model[b, f])) or synth[b] is None:
            continue
        u, v = np.round(p_model[b, f]).astype(int)
        if not (m <= u < W - m and m <= v < H - m):
            continue
        x0, y0 = (0, 0) if origins is None else origins[b]
        tmpl = synth[b][v - y0 - half:v - y0 + half + 1, u - x0 - half:u - x0 + half + 1]
        if tmpl.shape[:2] != (2 * half + 1, 2 * half + 1):
            continue
        tmpl = cv2.cvtColor(tmpl, cv2.COLOR_RGB2GRAY)
        if float(tmpl.std()) < 1.0:
            continue
        win = cv2.cvtColor(images[b, v - m:v + m + 1, u - m:u + m + 1], cv2.COLOR_RGB2GRAY)
        r = cv2.matchTemplate(win, tmpl, cv2.TM_CCOEFF_NORMED)
        _, best, _, (jx, jy) = cv2.minMaxLoc(r)
        d = [0.0, 0.0]
        if 0 < jx < r.shape[1] - 1:
            d[0] = _vertex(r[jy, jx - 1], r[jy, jx], r[jy, jx + 1])
        if 0 < jy < r.shape[0] - 1:
            d[1] = _vertex(r[jy - 1, jx], r[jy, jx], r[jy + 1, jx])
        which.append((b, f))
        wins.append(win)
        tmpls.append(tmpl)
        starts.append((jx - search + d[0], jy - search + d[1]))
        score[b, f] = best
    if which:
        bi, fi = np.array(which).T
        shift[bi, fi] = _lk_translation(np.stack(wins), np.stack(tmpls), np.array(starts), search)
    return shift, score


def _lk_translation(wins, tmpls, off, search, iters=6):
    """Sub-pixel shifts of templates in image windows: Lucas-Kanade with gain and bias, all at once.

    Parameters
    ----------
    wins : (T, 2 m + 1, 2 m + 1) uint8, image windows centred on the model tips (``m = half + search``)
    tmpls : (T, n, n) uint8, the rendered neighbourhoods (``n = 2 half + 1``)
    off : (T, 2) float, starting shifts (the correlation peaks)

    Returns
    -------
    (T, 2) shifts, within ``search``.  The windows are resampled by Keys'
    cubic convolution (a parabola through the correlation peak is biased
    towards whole pixels); the model ``tmpl = a S + b`` is linearised in the
    shift.
    """
    from .stereo import _cubic_shift

    T, n = tmpls.shape[:2]
    m = (wins.shape[1] - 1) // 2
    wins = wins.astype(np.float64)
    t = tmpls.reshape(T, -1).astype(np.float64)
    off = np.asarray(off, dtype=np.float64).copy()
    ar = np.arange(T)[:, None, None]
    taps = np.arange(-2, n + 3)  # the cubic taps of the template's grid with a margin of 1 (for gradients)
    size = wins.shape[1]
    ones = np.ones((T, n * n))
    active = np.ones(T, bool)  # templates still moving
    for _ in range(iters):
        pos = m - (n - 1) / 2.0 + off  # where the template's first pixel sits in the window
        i0 = np.floor(pos).astype(int)
        a = pos - i0
        xs = np.clip(i0[:, 0, None] + taps[None, :], 0, size - 1)
        ys = np.clip(i0[:, 1, None] + taps[None, :], 0, size - 1)
        block = wins[ar, ys[:, :, None], xs[:, None, :]]  # (T, n + 5, n + 5)
        k = n + 2
        ax, ay = a[:, 0, None, None], a[:, 1, None, None]
        bx = _cubic_shift(block, ax, k, axis=2)  # (T, n + 5, n + 2)
        S3 = _cubic_shift(bx, ay, k, axis=1)  # (T, n + 2, n + 2)
        S = S3[:, 1:-1, 1:-1].reshape(T, -1)
        gx = 0.5 * (S3[:, 1:-1, 2:] - S3[:, 1:-1, :-2]).reshape(T, -1)
        gy = 0.5 * (S3[:, 2:, 1:-1] - S3[:, :-2, 1:-1]).reshape(T, -1)
        A = np.stack([S, ones, gx, gy], axis=1)  # (T, 4, P)
        M = A @ np.swapaxes(A, 1, 2) + 1e-9 * np.eye(4)
        sol = np.linalg.solve(M, (A @ t[:, :, None]))[..., 0]
        gain = sol[:, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.where((gain > 1e-3)[:, None], sol[:, 2:] / gain[:, None], 0.0)
        # tmpl(x) ~ a S(x) + a grad S . step: the template sits at off + step
        step = np.clip(np.nan_to_num(step), -1.0, 1.0)
        off = np.clip(off + np.where(active[:, None], step, 0.0), -search, search)
        # each template stops on its own small step: a batch-wide test moved a converged one on until the
        # slowest of the batch converged, so its shift depended on the frames batched with it
        active &= np.abs(step).max(axis=1) >= 1e-3
        if not np.any(active):
            break
    return off


def _vertex(lo, c, hi):
    """Sub-pixel offset of a parabola's vertex through three samples around a maximum."""
    den = lo - 2.0 * c + hi
    return float(np.clip(0.5 * (lo - hi) / den, -0.5, 0.5)) if den < 0 else 0.0
