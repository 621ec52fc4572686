"""Best-match search on targets far off the manifold, against scipy's least_squares.

    .venv/bin/python tools/bench_search_far.py [--seed 0] [--json]

The figures of the psom section's paragraphs "Targets off the manifold" and
"Units of the axes" (README, docs/psom.md):

* pan-tilt: the line of sight of a pan-tilt head (6x6 equidistant grid,
  inputs the unit vector); the ray (2, 0, 0), and 300 normal targets
  (sigma 1.5), compared with least_squares from psom's own answer;
* 2-link: a planar 2-link arm (links 0.4 and 0.3 m, 5x5 Chebyshev grid),
  20 000 tip targets uniform in [-0.9, 0.9]^2, which it reaches only in part;
* scara: a SCARA arm (theta1, theta2, prismatic d3 of 0.2 m, theta4; a
  5x6x3x4 equidistant grid; inputs the tip in metres and cos, sin of the tool
  angle), 100 targets one node spread per input off the manifold, once with
  d3 in metres and once in millimetres, compared with the best of
  least_squares from psom's answer and from three random starts.

"Above least_squares" counts the targets whose psom cost exceeds the
reference's by more than 1e-6 of it (as tests/psom/test_hardening.py asks),
"of them conv." those of them that psom flagged converged;
"worst excess" is the largest excess as a fraction of the input components'
spread.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import psom  # noqa: E402


def pan_tilt(S):
    """(B, 2) pan, tilt in rad -> (B, 3) unit line of sight."""
    return np.c_[np.cos(S[:, 1]) * np.cos(S[:, 0]), np.cos(S[:, 1]) * np.sin(S[:, 0]), np.sin(S[:, 1])]


def two_link(S):
    """(B, 2) joint angles in rad -> (B, 4): the angles and the tip (x, y) in m."""
    a, b = S[:, 0], S[:, 1]
    return np.c_[S, 0.4 * np.cos(a) + 0.3 * np.cos(a + b), 0.4 * np.sin(a) + 0.3 * np.sin(a + b)]


def scara(S, d3_scale=1.0):
    """(B, 4) theta1, theta2 (rad), d3 (m / d3_scale), theta4 (rad) -> (B, 9): s, the tip (m), cos, sin of the tool angle."""
    t1, t2, d3, t4 = S.T
    x = 0.35 * np.cos(t1) + 0.25 * np.cos(t1 + t2)
    y = 0.35 * np.sin(t1) + 0.25 * np.sin(t1 + t2)
    phi = t1 + t2 + t4
    return np.c_[S, x, y, 0.4 - d3 / d3_scale, np.cos(phi), np.sin(phi)]


def reference_cost(net, x, p, starts):
    """The lowest weighted cost least_squares reaches on ``net``'s manifold and box from ``starts``."""
    cols = np.flatnonzero(p > 0)
    sq = np.sqrt(p[cols])
    lo, hi = net.box
    best = np.inf
    for s0 in starts:
        r = least_squares(lambda s: sq * (net.manifold(s)[cols] - x[cols]), np.clip(s0, lo, hi),
                          jac=lambda s: sq[:, None] * net.jacobian(s)[cols], bounds=(lo, hi),
                          xtol=1e-14, ftol=1e-14, gtol=1e-14)
        best = min(best, 2.0 * r.cost)
    return best


def compare(net, X, p, rng, n_random_starts):
    """psom against least_squares on targets X (n, d): converged share, count above, mean iterations."""
    res = net.complete(X, p)
    lo, hi = net.box
    ref = np.array([reference_cost(net, X[i], p, [res.s[i]] + list(rng.uniform(lo, hi, (n_random_starts, net.m))))
                    for i in range(len(X))])
    spread = float(p @ net.weights.reshape(-1, net.d).var(0))
    above = res.cost > ref * (1 + 1e-6) + 1e-12 * spread
    return {"targets": len(X), "converged": float(res.converged.mean()), "above_least_squares": int(above.sum()),
            "converged_above_least_squares": int((res.converged & above).sum()),
            "worst_excess": float(((res.cost - ref) / spread).max()), "mean_iterations": float(res.n_iter.mean())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    from tools._figures import require_range

    require_range(ap, args, seed=(0, None))
    rng = np.random.default_rng(args.seed)
    out = {}

    net = psom.PSOM.from_function([np.linspace(-1, 1, 6), np.linspace(-0.5, 0.5, 6)], pan_tilt)
    p = np.ones(3)
    ray = net.complete(np.array([2.0, 0.0, 0.0]), p)
    out["pan_tilt_ray"] = {"pan": float(ray.s[0]), "tilt": float(ray.s[1]), "cost": float(ray.cost),
                           "converged": bool(ray.converged), "iterations": int(ray.n_iter)}
    out["pan_tilt"] = compare(net, rng.normal(scale=1.5, size=(300, 3)), p, rng, 0)

    net = psom.PSOM.from_function([psom.chebyshev_nodes(5, 0, 1.5), psom.chebyshev_nodes(5, 0.2, 2.0)], two_link)
    T = rng.uniform(-0.9, 0.9, (20000, 2))
    res = net.complete(np.c_[np.full((len(T), 2), np.nan), T], [0, 0, 1, 1])
    out["two_link"] = {"targets": len(T), "converged": float(res.converged.mean()),
                       "mean_iterations": float(res.n_iter.mean())}

    E = psom.equidistant_nodes
    p = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1.0])
    for key, scale in (("scara_d3_m", 1.0), ("scara_d3_mm", 1000.0)):
        axes = [E(5, -1.5, 1.5), E(6, 0.2, 2.4), E(3, 0.0, 0.2 * scale), E(4, -1.5, 1.5)]
        net = psom.PSOM.from_function(axes, lambda S, k=scale: scara(S, k))
        lo_n, hi_n = np.array([a[0] for a in axes]), np.array([a[-1] for a in axes])
        X = net.manifold(rng.uniform(lo_n, hi_n, (100, 4)))
        spread = np.sqrt(net.weights.reshape(-1, net.d)[:, p > 0].var(0))
        X[:, p > 0] += spread * rng.normal(size=(100, int((p > 0).sum())))
        out[key] = compare(net, np.where(p > 0, X, np.nan), p, rng, 3)

    if args.json:
        print(json.dumps(out))
        return 0
    r = out["pan_tilt_ray"]
    print(f"pan-tilt ray (2, 0, 0): pan {r['pan']:.2e}, tilt {r['tilt']:.2e}, cost {r['cost']:.6f}, "
          f"converged {r['converged']}, {r['iterations']} iterations")
    print(f"{'case':<14} {'targets':>7} {'converged':>9} {'above ls':>8} {'of them conv.':>13} {'worst excess':>12} "
          f"{'iterations':>10}")
    for key in ("pan_tilt", "two_link", "scara_d3_m", "scara_d3_mm"):
        c = out[key]
        above = c.get("above_least_squares", "-")
        conv_above = c.get("converged_above_least_squares", "-")
        worst = f"{c['worst_excess']:.2e}" if "worst_excess" in c else "-"
        print(f"{key:<14} {c['targets']:>7} {100 * c['converged']:>8.2f}% {above:>8} {conv_above:>13} {worst:>12} "
              f"{c['mean_iterations']:>10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
