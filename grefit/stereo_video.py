"""Reading stereo video: two files, or one side-by-side file, checked and decoded ahead.

:func:`open_stereo` checks what can be checked before any work is done (the
files exist and decode, the two views agree in frame size, frame rate and
length); :class:`StereoReader` then decodes frame pairs in a background
thread (OpenCV releases the GIL while decoding), so decoding overlaps with
the detector, and hands them out in batches.  A view that ends before the
length its container announced, or before the other view, raises
:class:`VideoError` at that point: the caller keeps what it has processed.

Frames are RGB ``(H, W, 3) uint8``.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = ["VideoError", "VideoInfo", "StereoReader", "open_stereo", "open_mono", "probe", "read_left_frames"]

# frame rates within this relative difference count as equal
_FPS_RTOL = 1e-3


class VideoError(ValueError):
    """An unreadable, truncated or inconsistent video (a user's mistake: one line)."""


@dataclass(frozen=True)
class VideoInfo:
    """What a video container says about itself."""

    path: str
    width: int
    height: int
    fps: float
    n_frames: int  # as announced by the container (-1: unknown)


def probe(path):
    """Open a video, decode its first frame, and return its :class:`VideoInfo`.

    Raises
    ------
    VideoError
        Missing, not a video OpenCV can decode, or without a single frame.
    """
    p = Path(path)
    if not p.exists():
        raise VideoError(f"video not found: {p}")
    if p.is_dir():
        raise VideoError(f"{p} is a folder, not a video")
    cap = cv2.VideoCapture(str(p))
    try:
        if not cap.isOpened():
            raise VideoError(f"cannot read video {p} (not a video OpenCV can decode, or truncated)")
        ok, frame = cap.read()
        if not ok or frame is None:
            raise VideoError(f"cannot read video {p}: no frame decodes (empty or truncated)")
        h, w = frame.shape[:2]
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        n = int(round(cap.get(cv2.CAP_PROP_FRAME_COUNT) or -1))
    finally:
        cap.release()
    if not np.isfinite(fps) or fps <= 0:
        fps = 0.0
    return VideoInfo(str(p), int(w), int(h), fps, n if n > 0 else -1)


def open_mono(path, start=0):
    """Check a single (left-view) video and return a :class:`StereoReader` that yields no right frames."""
    info = probe(path)
    return StereoReader([info.path], info, start=start, mono=True)


def open_stereo(left, right=None, side_by_side=False, start=0, mono=False):
    """Check the input video(s) and return a :class:`StereoReader`.

    Parameters
    ----------
    left : path
        The left view, or with ``side_by_side`` the one file holding both
        (left half | right half).
    right : path, optional
        The right view (not with ``side_by_side``).
    side_by_side : bool
    start : int
        First frame to deliver (frames before it are decoded and skipped).
    mono : bool
        With ``side_by_side``: deliver the left halves only (rights are None).

    Raises
    ------
    VideoError
        A one-line reason: unreadable, odd width for side-by-side, or the two
        views differ in size, frame rate or length.
    """
    if side_by_side:
        if right is not None:
            raise VideoError("--side-by-side takes one video file, not two")
        info = probe(left)
        if info.width % 2:
            raise VideoError(f"{left}: a side-by-side video needs an even width, got {info.width}")
        view = VideoInfo(info.path, info.width // 2, info.height, info.fps, info.n_frames)
        return StereoReader([info.path], view, side_by_side=True, start=start, mono=mono)
    if right is None:
        raise VideoError("need a right video (or --side-by-side for one file holding both views)")
    a, b = probe(left), probe(right)
    if (a.width, a.height) != (b.width, b.height):
        raise VideoError(f"left and right videos differ in frame size: {a.width}x{a.height} vs {b.width}x{b.height}")
    if a.fps and b.fps and abs(a.fps - b.fps) > _FPS_RTOL * max(a.fps, b.fps):
        raise VideoError(f"left and right videos differ in frame rate: {a.fps:g} vs {b.fps:g} fps")
    if a.n_frames > 0 and b.n_frames > 0 and a.n_frames != b.n_frames:
        raise VideoError(f"left and right videos differ in length: {a.n_frames} vs {b.n_frames} frames")
    return StereoReader([a.path, b.path], a, side_by_side=False, start=start)


class StereoReader:
    """Frame pairs of a checked stereo input, decoded ahead in a thread.

    Use :func:`open_stereo`.  Iterate :meth:`batches`, then :meth:`close`
    (or use it as a context manager).

    Attributes
    ----------
    info : VideoInfo
        Of one view (``width``, ``height`` per view).
    n_frames : int
        Announced length (-1: unknown).
    decode_seconds : float
        Time the decoding thread spent reading and converting frames.
    """

    def __init__(self, paths, info, side_by_side=False, start=0, prefetch=64, mono=False):
        self.paths = list(paths)
        self.mono = bool(mono)
        self.info = info
        self.n_frames = info.n_frames
        self.side_by_side = side_by_side
        self.start = int(start)
        self.decode_seconds = 0.0
        self._q = queue.Queue(maxsize=prefetch)
        self._stop = threading.Event()
        self._thread = None

    @property
    def size(self):
        return self.info.width, self.info.height

    @property
    def fps(self):
        return self.info.fps

    # -- decoding thread -----------------------------------------------------

    def _run(self):
        caps = [cv2.VideoCapture(p) for p in self.paths]
        try:
            if not all(c.isOpened() for c in caps):
                self._q.put(VideoError(f"cannot reopen video {self.paths}"))
                return
            i = 0
            w = self.info.width
            while not self._stop.is_set():
                t0 = time.perf_counter()
                frames = []
                for c in caps:
                    ok, f = (c.grab(), None) if i < self.start else c.read()
                    if i < self.start:
                        frames.append(None if not ok else True)
                    else:
                        frames.append(f if ok else None)
                ended = [f is None for f in frames]
                if all(ended):
                    self.decode_seconds += time.perf_counter() - t0
                    if 0 < self.n_frames and i < self.n_frames:
                        self._q.put(VideoError(
                            f"{self._name()} is truncated: it ended after {i} of the {self.n_frames} frames it announces"))
                    else:
                        self._q.put(None)
                    return
                if any(ended):
                    which = "left" if ended[0] else "right"
                    if 0 < self.n_frames and i < self.n_frames:  # shorter than its container says: damaged
                        name = os.path.basename(self.paths[ended.index(True)])
                        self._q.put(VideoError(f"{name} ({which} view) is truncated: it ended after {i} of the "
                                               f"{self.n_frames} frames it announces"))
                    else:
                        self._q.put(VideoError(
                            f"left and right videos differ in length: the {which} one ended after {i} frames"))
                    return
                if i >= self.start:
                    if self.side_by_side:
                        if frames[0].shape[1] != 2 * w:
                            self._q.put(VideoError(f"{self._name()}: frame {i} has another size than frame 0"))
                            return
                        left = np.ascontiguousarray(frames[0][:, :w])
                        pair = (cv2.cvtColor(left, cv2.COLOR_BGR2RGB),
                                None if self.mono else cv2.cvtColor(np.ascontiguousarray(frames[0][:, w:]), cv2.COLOR_BGR2RGB))
                    else:
                        pair = tuple(cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames)
                        if self.mono:
                            pair = (pair[0], None)
                    bad = [p is not None and p.shape[:2] != (self.info.height, w) for p in pair]
                    if any(bad):
                        self._q.put(VideoError(f"{self._name()}: frame {i} has another size than frame 0"))
                        return
                    self.decode_seconds += time.perf_counter() - t0
                    self._put((i, pair))
                else:
                    self.decode_seconds += time.perf_counter() - t0
                i += 1
        except cv2.error as e:  # a decoder failure mid-stream
            self._q.put(VideoError(f"{self._name()}: decoding failed ({str(e).strip().splitlines()[-1]})"))
        finally:
            for c in caps:
                c.release()

    def _put(self, item):
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def _name(self):
        return " / ".join(os.path.basename(p) for p in self.paths)

    # -- consumer ------------------------------------------------------------

    def batches(self, batch_size):
        """Yield ``(frame_indices (B,), lefts (B, H, W, 3), rights (B, H, W, 3))``.

        Raises :class:`VideoError` where the input turns out truncated or the
        views end at different frames (after the batches before it), and
        ValueError for a ``batch_size`` that is not a positive integer.
        """
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="stereo-decode", daemon=True)
            self._thread.start()
        idx, lefts, rights = [], [], []
        while True:
            item = self._q.get()
            if isinstance(item, Exception):
                if idx:
                    yield self._batch(idx, lefts, rights)
                raise item
            if item is None:
                break
            i, (l, r) = item
            idx.append(i)
            lefts.append(l)
            rights.append(r)
            if len(idx) == batch_size:
                yield self._batch(idx, lefts, rights)
                idx, lefts, rights = [], [], []
        if idx:
            yield self._batch(idx, lefts, rights)

    def _batch(self, idx, lefts, rights):
        return np.asarray(idx), np.stack(lefts), None if self.mono else np.stack(rights)

    def close(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def read_left_frames(path, side_by_side=False):
    """Yield the left view's RGB frames of a video (the whole frame, or its left half)."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise VideoError(f"cannot read video {path}")
        while True:
            ok, f = cap.read()
            if not ok:
                return
            rgb = cv2.cvtColor(f, cv2.COLOR_BGR2RGB)
            if side_by_side:
                rgb = np.ascontiguousarray(rgb[:, :rgb.shape[1] // 2])
            yield rgb
    finally:
        cap.release()
