"""``psom demo``: one 3x3x3 network, built instantly, mapping both ways."""

from __future__ import annotations

import json

import numpy as np

from ._cli import check_seed
from ._nodes import chebyshev_nodes
from ._psom import PSOM


def add_arguments(parser):
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seed", type=int, default=0, help="seed of the test queries")


def _polar(s):
    """A curved 3-D sheet: (radius, angle, height) -> (x, y, z) in the plane."""
    r, a, h = s[:, 0], s[:, 1], s[:, 2]
    return np.c_[s, r * np.cos(a), r * np.sin(a), h + 0.2 * r * r]


def run(args):
    axes = [chebyshev_nodes(4, 1.0, 2.0), chebyshev_nodes(4, 0.0, 1.5), chebyshev_nodes(4, 0.0, 1.0)]
    net = PSOM.from_function(axes, _polar)
    rng = np.random.default_rng(check_seed(args.seed))
    S = rng.uniform([1.0, 0.0, 0.0], [2.0, 1.5, 1.0], (1000, 3))
    truth = _polar(S)
    fwd = net.complete(np.where([1, 1, 1, 0, 0, 0], truth, np.nan), [1, 1, 1, 0, 0, 0])
    inv = net.complete(np.where([0, 0, 0, 1, 1, 1], truth, np.nan), [0, 0, 0, 1, 1, 1])
    out = {
        "network": "4x4x4 PSOM, Chebyshev nodes, 64 samples of a polar map",
        "queries": len(S),
        "forward_max_error": float(np.abs(fwd.x[:, 3:] - truth[:, 3:]).max()),
        "inverse_max_error": float(np.abs(inv.x[:, :3] - truth[:, :3]).max()),
        "inverse_converged_fraction": float(inv.converged.mean()),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{out['network']}: {out['queries']} queries")
        print(f"  forward (r, angle, h) -> (x, y, z): max error {out['forward_max_error']:.2e}")
        print(f"  inverse (x, y, z) -> (r, angle, h): max error {out['inverse_max_error']:.2e}")
    return 0
