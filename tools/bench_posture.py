"""PSOM stage of GREFIT: accuracy and speed of the five 4x4x5 finger PSOMs.

True 3-D fingertips of random coupled postures (uniform within the limits)
are fed into the PSOMs (``HandPosture.solve``); the recovered angles are put
through the forward kinematics and compared with the true fingertips.  Rows:
node placement (Chebyshev zeros / equidistant) x search settings.

    .venv/bin/python tools/bench_posture.py [--n 1000] [--seed 0] [--batch 32] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

SETTINGS = {
    "default": None,
    "thorough": {"max_iter": 50, "tol": 1e-10, "max_restarts": 4, "restart_cost": 1e-8},
}


def run(n, seed, batch):
    from grefit.evaluation import random_test_postures
    from grefit.hand import HandModel
    from grefit.posture import SEARCH, HandPosture

    hand = HandModel()
    angles = random_test_postures(n, seed, hand)
    tips = hand.fingertips(angles)
    rows = []
    for kind in ("chebyshev", "equidistant"):
        for name, search in SETTINGS.items():
            t0 = time.perf_counter()
            hp = HandPosture(hand, node_kind=kind, search=search)
            t_build = time.perf_counter() - t0
            hp.solve(tips[:batch])  # warm-up (the compiled search is built on first use)
            t0 = time.perf_counter()
            out = [hp.solve(tips[s:s + batch]) for s in range(0, n, batch)]
            t = time.perf_counter() - t0
            got = np.concatenate([o.tips_hand for o in out])
            ang = np.concatenate([o.angles_deg for o in out])
            e = 1000.0 * np.linalg.norm(got - tips, axis=2)
            rows.append({
                "nodes": kind, "search": name if search else "default", "search_settings": search or SEARCH,
                "fingertip_mean_mm": float(e.mean()), "fingertip_max_mm": float(e.max()),
                "angle_mean_deg": float(np.abs(ang - angles).mean()), "build_ms": 1000 * t_build,
                "ms_per_frame": 1000 * t / n,
            })
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description="accuracy and speed of the finger PSOMs")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from tools._figures import require_range

    require_range(ap, args, n=(1, None), batch=(1, None), seed=(0, None))
    rows = run(args.n, args.seed, args.batch)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{args.n} random coupled postures, batch {args.batch}")
    print(f"{'nodes':<12}{'search':<10}{'mean mm':>9}{'max mm':>9}{'angle deg':>10}{'build ms':>10}{'ms/frame':>10}")
    for r in rows:
        print(f"{r['nodes']:<12}{r['search'][:9]:<10}{r['fingertip_mean_mm']:>9.3f}{r['fingertip_max_mm']:>9.3f}"
              f"{r['angle_mean_deg']:>10.3f}{r['build_ms']:>10.1f}{r['ms_per_frame']:>10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
