"""The GREFIT pipeline: stereo frames -> fingertips -> 20 joint angles.

Per batch of consecutive frames (batched where it pays):

1. detect  -- the fingertip detector on the left images, one batched call;
2. stereo  -- local disparity at each detected tip (:class:`grefit.stereo.TipStereo`,
   all tips of the batch at once), triangulated and moved into the hand frame
   by the palm placement;
3. PSOM    -- the five finger PSOMs (:class:`grefit.posture.HandPosture`),
   each batched over the frames, warm-started from the previous frame; a tip
   that was not found keeps its digit's last angles and is flagged.

Mono mode skips stage 2: the left-image pixels go to the PSOMs' pixel
embedding under the tendon coupling (:meth:`HandPosture.solve_mono`).

:func:`load_detector` turns a detector name into a detector; a "detector" is
anything with ``detect(images) -> Detections`` (:mod:`grefit.detect`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .posture import HandPosture, PostureTracker
from .stereo import TipStereo, depth_range_for, to_camera, to_hand

__all__ = ["Pipeline", "FrameResults", "load_detector", "load_stereo_calibration", "DETECTORS", "palm_centre_hand",
           "STEREO_CALIBRATION_PATH"]

#: detector names accepted by :func:`load_detector`
DETECTORS = ("cnn", "llm")

#: the calibrated stereo measurement model (tools/calibrate_tip_depth.py)
STEREO_CALIBRATION_PATH = Path(__file__).resolve().parent.parent / "data" / "stereo_calibration.json"

#: least detector confidence for a tip to count as found
MIN_DETECTION_CONFIDENCE = 0.5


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
        Posture residual (mm; pixels in mono mode), NaN where not found.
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
    frames: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self):
        return {"detect_s": self.detect, "stereo_s": self.stereo, "psom_s": self.psom, "frames": self.frames}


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
    mono : bool
        Left view only (2-D fingertips, tendon coupling).
    stereo_options : dict, optional
        Keyword arguments of :class:`TipStereo`.
    posture : HandPosture, optional
        Reuse prebuilt PSOMs (they are built in milliseconds anyway); it must
        have been built with this rig and palm pose.
    tip_depth_mix : float, optional
        The stereo measurement model's ``k`` (:mod:`grefit.posture`); default
        from ``data/stereo_calibration.json``.
    """

    def __init__(self, rig, palm_pose, detector=None, hand=None, mono=False, stereo_options=None, posture=None,
                 tip_depth_mix=None):
        from .hand import HandModel

        self.rig = rig
        self.palm_pose = palm_pose
        self.detector = detector
        self.hand = hand or HandModel()
        self.mono = bool(mono)
        calib = load_stereo_calibration()
        if posture is None:
            k = calib["tip_depth_mix"] if tip_depth_mix is None else float(tip_depth_mix)
            posture = HandPosture(self.hand, rig=rig, palm_pose=palm_pose, tip_depth_mix=k)
        elif not posture.placed:
            raise ValueError("the pipeline needs a HandPosture built with its rig and palm_pose")
        self.posture = posture
        self.mode = "mono" if self.mono else "observed"
        self.tracker = PostureTracker(posture, mode=self.mode)
        opts = {"depth_range": depth_range_for(palm_pose)}
        opts.update(calib.get("stereo_options", {}))
        opts.update(stereo_options or {})
        self.stereo = None if self.mono else TipStereo(rig, **opts)
        centre = to_camera(palm_centre_hand(self.hand)[None, :], palm_pose)
        self.palm_centre_px = np.asarray(rig.project(centre, "left"), dtype=float)[0]
        self.times = StageTimes()

    def reset(self):
        """Forget the frame-to-frame state (warm starts, held angles)."""
        self.tracker = PostureTracker(self.posture, mode=self.mode)

    def process(self, frames, lefts, rights=None, detections=None, warm=True):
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

        Returns
        -------
        FrameResults
        """
        lefts = np.asarray(lefts)
        B = lefts.shape[0]
        frames = np.asarray(frames).reshape(B)
        t0 = time.perf_counter()
        if detections is None:
            if self.detector is None:
                raise ValueError("no detector: pass detections or construct the Pipeline with one")
            detections = self.detector.detect(lefts)
        t1 = time.perf_counter()
        xy = np.asarray(detections.xy, dtype=float).reshape(B, 5, 2)
        det_conf = np.asarray(detections.confidence, dtype=float).reshape(B, 5)
        hand_seen = np.asarray(detections.hand, dtype=bool).reshape(B)
        det_ok = hand_seen[:, None] & (det_conf >= MIN_DETECTION_CONFIDENCE) & np.all(np.isfinite(xy), axis=2)
        if self.mono:
            meas = xy
            found = det_ok
            st_conf = np.ones((B, 5))
            t2 = time.perf_counter()
        else:
            if rights is None:
                raise ValueError("stereo mode needs the right images")
            m = self.stereo.measure(lefts, np.asarray(rights), xy, valid=det_ok, inward_px=self.palm_centre_px)
            t2 = time.perf_counter()
            found = det_ok & m.ok
            meas = to_hand(m.points_cam, self.palm_pose)
            st_conf = m.confidence
        if warm:
            res = self.tracker.update(meas, found)
        else:
            solve = self.posture.solve_mono if self.mono else self.posture.solve_observed
            res = solve(meas, found=found)
        t3 = time.perf_counter()
        found = res.found  # less the measurements the PSOMs rejected as false matches
        tips_cam = to_camera(res.tips_hand, self.palm_pose)
        if self.mono:
            measured = np.where(found[..., None], tips_cam, np.nan)
        else:
            measured = np.where(found[..., None], m.points_cam, np.nan)
        conf = np.where(found, det_conf * st_conf * res.confidence, 0.0)
        self.times.detect += t1 - t0
        self.times.stereo += t2 - t1
        self.times.psom += t3 - t2
        self.times.frames += B
        return FrameResults(frames, res.angles_deg, tips_cam, conf, found, hand_seen, measured, xy, res.residual)
