"""Batched completion throughput of psom against scipy.optimize.least_squares.

Two cases, both inverse kinematics on the robot demos' manifolds:

* a 4x4x5 PSOM in 7-D over the hydraulic finger (theta, r and one piston),
  queried with Cartesian targets r only: random reachable ones, ones near the
  workspace borders and ones near the singular fully adducted pose, where the
  discrete start is poor and restarts matter;
* a 5x5x5x5 PSOM in 10-D over the redundant arm, queried with r only.

The baseline solves each query on the very same manifold with
``scipy.optimize.least_squares`` (trust region reflective, analytic Jacobian,
the same box and the same discrete start node).  Prints one JSON line.

Usage: python tools/bench_psom.py [--queries N] [--baseline-queries M] [--seed S]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import psom  # noqa: E402
from psom.robots import arm, finger  # noqa: E402


def finger_case(n_queries, rng):
    """Fingertip targets: one third random, one third at the borders, one third near the singular pose."""
    net = finger.ik_psom_7d((4, 4, 5))
    r, theta = finger.ik_queries(n_queries, rng)
    nan = np.full((n_queries, 1), np.nan)
    return "finger 4x4x5 7-D", net, finger.IK_WEIGHTS_7D, np.c_[nan, nan, nan, r, nan], theta


def arm_case(n_queries, rng):
    """Tip targets of random joint angles within the arm's ranges."""
    net = arm.build_psom(5)
    lo, hi = np.asarray(arm.LIMITS).T
    theta = rng.uniform(lo, hi, (n_queries, 4))
    r = arm.forward(theta)
    p = np.zeros(net.d)
    p[4:7] = 1.0
    x = np.full((n_queries, net.d), np.nan)
    x[:, 4:7] = r
    return "arm 5x5x5x5 10-D", net, p, x, theta


def psom_rate(net, p, queries, repeats=3):
    net.complete(queries[:256], p)  # warm caches
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        res = net.complete(queries, p)
        best = min(best, time.perf_counter() - t)
    return len(queries) / best, res


def least_squares_rate(net, p, queries):
    """One scipy least_squares solve per query from the same discrete start."""
    cols = np.flatnonzero(p > 0)
    sq = np.sqrt(p[cols])
    lo, hi = net.box
    nodes = psom.grid_points(net.axes).reshape(-1, net.m)
    Wc = net.weights.reshape(-1, net.d)[:, cols]
    t = time.perf_counter()
    out = np.empty((len(queries), net.m))
    for i, q in enumerate(queries):
        xq = q[cols]
        start = nodes[np.argmin((((Wc - xq) * sq) ** 2).sum(1))]
        start = np.clip(start, lo + 1e-9, hi - 1e-9)
        r = least_squares(lambda s: sq * (net.manifold(s)[cols] - xq), start,
                          jac=lambda s: sq[:, None] * net.jacobian(s)[cols], bounds=(lo, hi),
                          xtol=1e-12, ftol=1e-12, gtol=1e-12)
        out[i] = r.x
    return len(queries) / (time.perf_counter() - t), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--queries", type=int, default=50_000)
    ap.add_argument("--baseline-queries", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from tools._figures import require_range

    require_range(ap, args, queries=(1, None), baseline_queries=(1, None), seed=(0, None))
    rng = np.random.default_rng(args.seed)
    out = {"cores": os.cpu_count()}
    for key, case in (("finger_7d", finger_case), ("arm_10d", arm_case)):
        name, net, p, queries, truth = case(args.queries, rng)
        rate, res = psom_rate(net, p, queries)
        base_rate, s_base = least_squares_rate(net, p, queries[: args.baseline_queries])
        cols = np.flatnonzero(p > 0)
        base_cost = (p[cols] * (net.manifold(s_base)[:, cols] - queries[: args.baseline_queries, cols]) ** 2).sum(1)
        out[key] = {
            "case": name,
            "queries": len(queries),
            "psom_per_second": round(rate),
            "least_squares_per_second": round(base_rate, 1),
            "ratio": round(rate / base_rate, 1),
            "psom_median_cost": float(np.median(res.cost)),
            "psom_restarted_fraction": float(np.mean(res.n_trials > 1)),
            "psom_converged_fraction": float(np.mean(res.converged)),
            "least_squares_median_cost": float(np.median(base_cost)),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
