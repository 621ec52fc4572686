"""Batched completion throughput of psom against scipy.optimize.least_squares.

Two cases, both inverse kinematics on the robot demos' manifolds:

* a 4x4x5 PSOM in 7-D over the hydraulic finger (theta, r and one piston),
  queried with Cartesian targets r only: random reachable ones, ones near the
  workspace borders and ones near the singular fully adducted pose, where the
  discrete start is poor;
* a 5x5x5x5 PSOM in 10-D over the redundant arm, queried with r only.

The baseline solves each query on the very same manifold with
``scipy.optimize.least_squares`` (trust region reflective, analytic Jacobian,
the loosest tolerance of 1e-8, 1e-10, 1e-12 that ends, on a pilot of the
queries, no less accurate than psom, or the tightest where none does
(:func:`baseline_tolerance`); the same box and the
same discrete start node, kept 1e-9 inside the box where psom moves a
border node a third of a node interval inwards), on ``--baseline-queries``
of the queries spread evenly over the set, so that every kind of query
counts in its share (the first ones alone were all of the finger's random
third).  Prints one JSON line.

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


#: least_squares tolerances tried, loosest first (scipy's default is 1e-8)
TOLERANCES = (1e-8, 1e-10, 1e-12)


def baseline_tolerance(net, p, queries, psom_cost, pilot=20):
    """The loosest of :data:`TOLERANCES` at which least_squares ends, on a pilot of the queries, at a median
    cost no higher than psom's on them: the baseline as accurate as psom, and not more (1e-12 drove it on to
    costs near 1e-27 on the finger, psom's end near 1e-20; 1e-8 left the arm at 1e-15, psom's at 1e-28).
    Returns ``(tol, reached)``; where none reaches psom's cost (the arm), the tightest and False."""
    cols = np.flatnonzero(p > 0)
    q = queries[:pilot]
    target = float(np.median(psom_cost[:pilot]))
    for tol in TOLERANCES:
        _, s = least_squares_rate(net, p, q, tol)
        if np.median((p[cols] * (net.manifold(s)[:, cols] - q[:, cols]) ** 2).sum(1)) <= target:
            return tol, True
    return TOLERANCES[-1], False  # none is as accurate: the tightest (the JSON says so)


def least_squares_rate(net, p, queries, tol=1e-8):
    """One scipy least_squares solve per query from the same discrete start, at tolerance ``tol``."""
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
                          jac=lambda s: sq[:, None] * net.jacobian(s)[cols], bounds=(lo, hi), xtol=tol, ftol=tol, gtol=tol)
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
        sample = np.unique(np.linspace(0, len(queries) - 1, min(args.baseline_queries, len(queries))).astype(int))
        tol, reached = baseline_tolerance(net, p, queries[sample], res.cost[sample])
        base_rate, s_base = least_squares_rate(net, p, queries[sample], tol)
        cols = np.flatnonzero(p > 0)
        base_cost = (p[cols] * (net.manifold(s_base)[:, cols] - queries[sample][:, cols]) ** 2).sum(1)
        out[key] = {
            "case": name,
            "queries": len(queries),
            "psom_per_second": round(rate),
            "least_squares_per_second": round(base_rate, 1),
            "ratio": round(rate / base_rate, 1),
            "psom_median_cost": float(np.median(res.cost)),
            "psom_restarted_fraction": float(np.mean(res.n_trials > 1)),
            "psom_converged_fraction": float(np.mean(res.converged)),
            "least_squares_tolerance": tol,
            "least_squares_as_accurate_as_psom": reached,
            "least_squares_median_cost": float(np.median(base_cost)),
            "psom_median_cost_of_baseline_sample": float(np.median(res.cost[sample])),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
