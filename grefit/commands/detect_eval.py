"""``grefit detect-eval``: fingertip detectors (CNN and the LLM baseline) on held-out renders."""

from __future__ import annotations

import json
import os

from psom._cli import UsageError


def add_arguments(p):
    from ..detect.evaluate import EVAL_SEED

    p.add_argument("--n", type=int, default=200, metavar="N", help="held-out frames to render (default 200)")
    p.add_argument("--seed", type=int, default=EVAL_SEED, metavar="S",
                   help=f"seed of the held-out renders (default {EVAL_SEED}; training used others)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--cnn", metavar="PATH", help="CNN weights (default data/detector_cnn.pt)")
    p.add_argument("--llm", metavar="PATH", help="LLM weights (default data/detector_llm.npz)")


def _load(cls, path, what):
    if path is not None and not os.path.isfile(path):
        raise UsageError(f"--{what}: {path} is a folder, not a weights file" if os.path.isdir(path)
                         else f"--{what}: no such file: {path}")
    try:
        return cls.load(path)
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None
    except ValueError as e:  # the loaders turn any unreadable file into one naming it and what it is not
        raise UsageError(f"--{what}: cannot read {what.upper()} weights: {e}") from None


def run(args):
    if args.n < 1:
        raise UsageError(f"--n must be at least 1, got {args.n}")
    if args.seed < 0:
        raise UsageError(f"--seed must be non-negative, got {args.seed}")
    from ..detect import CNNDetector, LLMDetector
    from ..detect.evaluate import evaluate

    detectors = [("cnn", _load(CNNDetector, args.cnn, "cnn")), ("llm-gabor", _load(LLMDetector, args.llm, "llm"))]
    try:
        report = evaluate(detectors, n=args.n, seed=args.seed, progress=not args.quiet)
    except MemoryError as e:  # the held-out renders are allocated up front: an --n far too large (a typing slip)
        raise UsageError(f"--n {args.n}: {e}") from None
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    w, h = report["image_size"]
    print(f"fingertip detection on {report['n_frames']} held-out renders ({w}x{h}, seed {report['seed']}), "
          "errors in pixels on visible tips")
    cols = ("mean_px", "median_px", "p95_px", "max_px", "miss_rate", "false_tip_rate", "hand_accuracy",
            "ms_per_frame", "ms_per_frame_batch16")
    print(f"{'detector':<10}" + "".join(f"{c:>22}" for c in cols))
    for r in report["detectors"]:
        cells = "".join(f"{'-' if r[c] is None else r[c]:>22}" for c in cols)
        print(f"{r['name']:<10}{cells}")
    return 0
