"""Shared pieces of the fingertip detectors: the result type and input checks."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

__all__ = ["Detections", "as_batch", "DATA_DIR", "N_TIPS", "TRAINED_SIZE", "TRAINED_HAND_RANGE_MM"]

N_TIPS = 5
#: (width, height) of the views the committed detectors learnt from (the default rig's renders)
TRAINED_SIZE = (640, 480)
#: hand lengths (mm) within which the CNN's error stays near that of the 185 mm hand it learnt from
#: (``grefit evaluate --n 60 --hand-length L``: detection 1.41 px at 160 mm and 0.95 px at 210, against 2.44 px
#: at 140 and 1.78 px at 230, with fewer tips measured)
TRAINED_HAND_RANGE_MM = (160.0, 210.0)
# the committed weights live in the repository's data/ folder
DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "data")


@dataclass
class Detections:
    """Fingertips found in a batch of images.

    Attributes
    ----------
    xy : (B, 5, 2) float
        Pixel coordinates in the input image (x right, y down, pixel centres
        at integers), finger order ``grefit.hand.FINGERS``.
    confidence : (B, 5) float in [0, 1]
        How sure the detector is that each tip is visible where it says.
    hand : (B,) bool
        Whether a hand is in the image at all; where False, ``xy`` is
        meaningless and ``confidence`` is 0.
    """

    xy: np.ndarray
    confidence: np.ndarray
    hand: np.ndarray

    def __len__(self):
        return len(self.hand)


def as_batch(images, min_size=1):
    """``(H, W, 3)`` or ``(B, H, W, 3)`` uint8 RGB -> contiguous ``(B, H, W, 3)`` uint8.

    ``ValueError`` naming ``images`` for other shapes or dtypes and for images
    smaller than ``min_size`` pixels on a side (where the detector's crops
    would not fit).
    """
    if images is None or isinstance(images, (str, bytes, os.PathLike)):  # a path is no image: read it first
        raise TypeError(f"images must be an (H, W, 3) uint8 RGB array or a batch of them, got "
                        f"{type(images).__name__} (read files with cv2.imread and convert BGR to RGB)")
    if isinstance(images, (list, tuple)) and len(images) == 0:  # as the empty (0, H, W, 3) array: no frames
        return np.zeros((0, min_size, min_size, 3), np.uint8)
    try:
        a = np.asarray(images)
    except ValueError:  # a ragged list: images of different sizes
        raise ValueError("images must be one (H, W, 3) image or a batch of images of one size, "
                         "got a list of arrays of different shapes") from None
    shape = a.shape  # as given: a grey (480, 640, 1) image was reported as (1, 480, 640, 1)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[-1] != 3:
        if a.ndim == 4 and a.shape[1] == 3 and a.shape[-1] != 3:
            hint = " (channels first: transpose to channels last, e.g. np.moveaxis(images, -3, -1))"
        elif a.ndim in (2, 4):
            hint = " (grey or RGBA images: convert to RGB, e.g. cv2.cvtColor)"
        else:
            hint = ""
        raise ValueError(f"images must be (H, W, 3) or (B, H, W, 3) RGB, got shape {shape}{hint}")
    if a.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {a.dtype}")
    h, w = a.shape[1:3]
    if min(h, w) < min_size:
        raise ValueError(f"images must be at least {min_size}x{min_size} pixels, got {w}x{h}")
    return np.ascontiguousarray(a)
