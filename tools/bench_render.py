"""Rendering speed: median milliseconds per 640x480 view, RGB + depth + ids read back to numpy.

Renders random coupled postures of the default hand through the default rig
(alternating left and right views, plain background, no noise or blur: the
cost of the renderer itself) after a warm-up, and prints one JSON line with
the median, 10th and 90th percentiles, the triangle count, the one-off
context and set-up time and the GL renderer string. Target: median <= 10 ms.

Usage: python tools/bench_render.py [--views N] [--seed S] [--style plain|noise|clutter]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from grefit.render import Renderer, RenderStyle, gl_context  # noqa: E402
from grefit.rig import default_palm_pose, default_rig  # noqa: E402
from grefit.synth import random_postures  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=200, help="timed views (default 200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--style", choices=("plain", "noise", "clutter"), default="plain")
    args = ap.parse_args(argv)
    from tools._figures import require_range

    require_range(ap, args, views=(1, None), seed=(0, None))
    rig, palm = default_rig(), default_palm_pose()
    t0 = time.perf_counter()
    ctx = gl_context()
    renderer = Renderer(*rig.image_size)
    setup_ms = (time.perf_counter() - t0) * 1e3
    style = RenderStyle(background=args.style)
    postures = random_postures(args.views + 10, np.random.default_rng(args.seed))
    times = []
    for i, a in enumerate(postures):
        view = ("left", "right")[i % 2]
        t = time.perf_counter()
        out = renderer.render(a, rig, view, palm, style)
        dt = time.perf_counter() - t
        assert out.rgb.shape == (rig.height, rig.width, 3) and out.depth.shape == out.ids.shape
        if i >= 10:  # warm-up
            times.append(dt * 1e3)
    t = np.array(times)
    print(json.dumps({
        "bench": "render 640x480 view (rgb+depth+ids to numpy)",
        "views": len(t),
        "median_ms": round(float(np.median(t)), 2),
        "p10_ms": round(float(np.percentile(t, 10)), 2),
        "p90_ms": round(float(np.percentile(t, 90)), 2),
        "target_ms": 10.0,
        "triangles": renderer.n_triangles,
        "setup_ms": round(setup_ms, 1),
        "gl_renderer": ctx.info.get("GL_RENDERER", "?"),
        "cpus": os.cpu_count(),
        "style": args.style,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
