"""Fingertip detection, stage 1 of GREFIT: a coarse-to-fine CNN and the paper's LLM baseline.

* :class:`CNNDetector` (default): whole image at 1/4 -> hand, visibility and
  coarse tips; half-resolution crops round them -> mid-stage tips;
  full-resolution crops -> sub-pixel tips by soft-argmax (docs/detection.md).
* :class:`LLMDetector`: Gabor jets + Local Linear Map nets, coarse to fine.

Both load their committed weights from ``data/`` (``load(path=None)``) and
answer ``detect(images)`` with :class:`Detections`.
"""

import importlib as _importlib

__all__ = ["CNNDetector", "LLMDetector", "Detections", "LocalLinearMap"]

# name -> submodule; imported on first use (PEP 562), since the CNN's module
# loads torch (about 2 s): every grefit command reads its defaults from
# grefit.detect while building its argument parser
_SUBMODULE = {"CNNDetector": ".cnn", "Detections": ".common", "LLMDetector": ".hierarchy",
              "LocalLinearMap": ".llm"}


#: the submodules, reachable as attributes (grefit.detect.cnn) as when the package imported them eagerly
_SUBMODULES = ("cnn", "common", "data", "evaluate", "gabor", "hierarchy", "llm", "train")


def __getattr__(name):
    if name in _SUBMODULES:
        return _importlib.import_module(f".{name}", __name__)  # the import binds it in this namespace
    if name not in _SUBMODULE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(_importlib.import_module(_SUBMODULE[name], __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted((set(globals()) | set(__all__) | set(_SUBMODULES)) - {"_importlib"})
