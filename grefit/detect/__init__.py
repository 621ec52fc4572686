"""Fingertip detection, stage 1 of GREFIT: a coarse-to-fine CNN and the paper's LLM baseline.

* :class:`CNNDetector` (default): whole image at 1/8 -> hand, visibility and
  coarse tips; full-resolution crops -> sub-pixel tips by soft-argmax.
* :class:`LLMDetector`: Gabor jets + Local Linear Map nets, coarse to fine.

Both load their committed weights from ``data/`` (``load(path=None)``) and
answer ``detect(images)`` with :class:`Detections`.
"""

from .cnn import CNNDetector
from .common import Detections
from .hierarchy import LLMDetector
from .llm import LocalLinearMap

__all__ = ["CNNDetector", "LLMDetector", "Detections", "LocalLinearMap"]
