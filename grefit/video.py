"""Video files: mp4 (``mp4v``) writing with an atomic rename, and reading back.

Frames are RGB ``(H, W, 3) uint8`` at this module's boundary (OpenCV's BGR
order stays inside).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

__all__ = ["VideoSink", "read_video", "count_frames"]


class VideoSink:
    """Write RGB frames to an mp4 file; the file appears only on a clean :meth:`close`.

    Parameters
    ----------
    path : str or Path
        Destination ``.mp4`` (an existing file is replaced on success).
    fps : float
        Frame rate.
    size : (int, int)
        ``(width, height)`` of every frame.
    pad : bool
        mp4v holds only even frame sizes (OpenCV's FFmpeg writer would
        silently cut an odd width or height down by a pixel).  With ``pad``,
        frames of an odd ``size`` are padded by one repeated last column /
        row; without it, an odd ``size`` raises ValueError.

    Use as a context manager: on an exception the partial file is removed
    and ``path`` is left untouched.
    """

    def __init__(self, path, fps, size, pad=False):
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self.file_size = tuple(v + v % 2 for v in self.size)  # (width, height) in the file
        if self.file_size != self.size and not pad:
            raise ValueError(f"mp4v video needs an even frame width and height, got {self.size[0]}x{self.size[1]}")
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".mp4", dir=self.path.parent)
        os.close(fd)
        self._writer = cv2.VideoWriter(self._tmp, cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"mp4v"), float(fps),
                                       self.file_size)
        if not self._writer.isOpened():
            os.unlink(self._tmp)
            raise OSError(f"cannot open an mp4v video writer for {self.path}")
        self.n_frames = 0

    def write(self, rgb):
        """Append one frame, (H, W, 3) uint8 RGB."""
        rgb = np.asarray(rgb)
        if rgb.shape != (self.size[1], self.size[0], 3) or rgb.dtype != np.uint8:
            raise ValueError(f"frame must be ({self.size[1]}, {self.size[0]}, 3) uint8, got {rgb.shape} {rgb.dtype}")
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        if self.file_size != self.size:
            dw, dh = self.file_size[0] - self.size[0], self.file_size[1] - self.size[1]
            bgr = cv2.copyMakeBorder(bgr, 0, dh, 0, dw, cv2.BORDER_REPLICATE)
        self._writer.write(bgr)
        self.n_frames += 1

    def close(self):
        """Finish the file and move it into place; OSError (the partial file removed) if it came out unreadable.

        OpenCV's writer does not report a failed write: on a full disk (or
        past a file-size limit) the truncated file, lacking its index, was
        renamed into place and the command said it had written the frames.
        """
        self._writer.release()
        cap = cv2.VideoCapture(self._tmp, cv2.CAP_FFMPEG) if self.n_frames else None
        try:
            frames = 0 if cap is None or not cap.isOpened() else int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        finally:
            if cap is not None:
                cap.release()
        if self.n_frames and frames <= 0:  # (an empty video is one OpenCV cannot open either)
            os.unlink(self._tmp)
            raise OSError(f"could not write {self.path}: the video came out unreadable (is the disk full?)")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self._tmp, 0o666 & ~umask)
        os.replace(self._tmp, self.path)

    def abort(self):
        """Drop the partial file."""
        self._writer.release()
        if os.path.exists(self._tmp):
            os.unlink(self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def read_video(path):
    """Yield the frames of a video file as RGB (H, W, 3) uint8.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing file, or one OpenCV cannot open as video.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video not found: {path}")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"cannot read video: {path}")
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def count_frames(path):
    """Number of frames decoded from a video file (by reading them all)."""
    return sum(1 for _ in read_video(path))
