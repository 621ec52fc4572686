"""Evaluating the finger's inverse kinematics: PSOMs, Local PSOMs and the baselines.

Test sets (as in the paper, sec. 3.1):

- ``grid``: the "banana", the fingertip positions of a 10 x 10 x 10 joint grid
  through the full joint ranges (joint limits included);
- ``random``: 500 random reachable positions (joints uniform in their ranges,
  seed 0).

A method gets the fingertip targets ``r`` and returns joint angles.  Metrics:

- ``mean_error_mm`` / ``max_error_mm``: the Cartesian error, the distance of
  the forward kinematics of the returned angles from the target;
- ``relative_error_percent``: the mean error in % of the maximum workspace
  length ``workspace_mm`` (:func:`psom.robots.finger.workspace_length`);
- ``nrms``: the normalised RMS error of the joint angles as the thesis defines
  it, ``sqrt(sum |theta' - theta|^2 / sum |theta - mean(theta)|^2)`` over the
  test points and the three joints (degrees);
- ``mean_angle_error_deg``: the mean absolute joint-angle error, over the
  points and the three joints;
- ``us_per_query``: wall time of the whole batch per query, microseconds.

- ``nrms_off_fold``: the same NRMS without the targets within
  :data:`FOLD_DEG` of the stretched distal pair (``theta_3 < 5 deg``): the
  workspace's outer shell is a fold of the kinematics (the 2x2 planar
  Jacobian loses rank at ``theta_3 = 0``), where a small Cartesian error
  means a large ``theta_3`` error; the grid set has a whole face there.

The joint-space metrics (``nrms``, ``mean_angle_error_deg``) leave out the
``singular_points``: targets closer than :data:`SINGULAR_LEVER_MM` to the
gyration axis, where the gyration angle is undefined (the fully adducted pose)
or nearly so: there any gyration angle reaches the target to within
2 mm x 15 deg = 0.5 mm.  The Cartesian metrics keep every point.
"""

from __future__ import annotations

import time

import numpy as np

from .._checks import integer
from . import finger as F

__all__ = [
    "TESTS", "SINGULAR_LEVER_MM", "FOLD_DEG", "PAPER", "INVERSE_P", "FORWARD_P", "PISTON_P",
    "test_joints", "metrics", "psom_inverse", "evaluate_psom", "multiway", "compare", "LOCAL_WINDOWS",
]

TESTS = ("grid", "random")
LOCAL_WINDOWS = (2, 3, 4)
SINGULAR_LEVER_MM = 2.0
FOLD_DEG = 5.0

#: Completion weights over (theta, c, r): inverse r -> (theta, c), forward theta -> (c, r), pistons c -> (theta, r).
INVERSE_P = np.r_[np.zeros(6), np.ones(3)]
FORWARD_P = np.r_[np.ones(3), np.zeros(6)]
PISTON_P = np.r_[np.zeros(3), np.ones(3), np.zeros(3)]

#: The paper's and the thesis' figures (REFERENCE.md): 3x3x3 PSOM mean error
#: 1.6 mm = 1.0 % of 160 mm; Table 8.1 NRMS of the inverse kinematics; the
#: ratio 0.72 / 0.062 = 11.6 of the best MLP's NRMS to the PSOM's at 3x3x3.
PAPER = {
    "mean_error_mm": 1.6,
    "relative_error_percent": 1.0,
    "workspace_mm": 160.0,
    "nrms": {
        "psom": {3: 0.062, 4: 0.037, 5: 0.004},
        "mlp-3-50-3": {3: 0.72, 4: 0.57, 5: 0.54},
        "mlp-3-100-3": {3: 0.86, 4: 0.64, 5: 0.51},
    },
    "nrms_ratio_3x3x3": 11.6,
}


def test_joints(test="grid", points=500, seed=0):
    """The true joint angles (deg) of a test set: ``grid`` (10^3) or ``random`` (``points``, seeded)."""
    if test == "grid":
        return F.grid_test_set(10)
    if test == "random":
        return F.random_test_set(integer(points, "points", 1), seed)   # named as this function's argument
    raise ValueError(f"test must be one of {TESTS}, got {test!r}")


def metrics(theta_pred, theta_true, seconds=None):
    """The paper's metrics of predicted joint angles against the true ones (see the module doc)."""
    theta_pred = np.asarray(theta_pred, dtype=float)
    theta_true = np.asarray(theta_true, dtype=float)
    if theta_pred.shape != theta_true.shape or theta_true.ndim != 2 or len(theta_true) == 0:
        raise ValueError(f"theta_pred and theta_true must both have shape (N, 3), N >= 1, "
                         f"got {theta_pred.shape} and {theta_true.shape}")
    r_true = F.tip(theta_true)
    err = np.linalg.norm(F.tip(theta_pred) - r_true, axis=1)
    ok = F.lever_arm(r_true) >= SINGULAR_LEVER_MM
    d = theta_pred[ok] - theta_true[ok]
    off = ok & (theta_true[:, 2] >= FOLD_DEG)
    ws = F.workspace_length()
    return {
        "test_points": int(len(theta_true)),
        "mean_error_mm": float(err.mean()),
        "max_error_mm": float(err.max()),
        "workspace_mm": ws,
        "relative_error_percent": float(100.0 * err.mean() / ws),
        "max_relative_error_percent": float(100.0 * err.max() / ws),
        "nrms": _nrms(theta_pred[ok], theta_true[ok]),
        # None where every target is singular (no joint-space error defined), as nrms
        "mean_angle_error_deg": float(np.abs(d).mean()) if d.size else None,
        "nrms_off_fold": _nrms(theta_pred[off], theta_true[off]),
        "us_per_query": None if seconds is None else float(1e6 * seconds / len(theta_true)),
        "singular_points": int((~ok).sum()),
    }


def _nrms(pred, true):
    """RMS error over the RMS deviation of the targets from their mean; None where the targets do not spread."""
    spread = float(np.sum((true - true.mean(axis=0)) ** 2)) if len(true) else 0.0
    return float(np.sqrt(np.sum((pred - true) ** 2) / spread)) if spread > 0 else None


def _timed(fn, repeats=1):
    best, out = np.inf, None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _query(values, p, name):
    """The (..., 9) completion queries with ``values`` (shape (k,) or (N, k)) in the k components ``p`` selects."""
    cols = np.flatnonzero(p)
    v = np.asarray(values, dtype=float)
    if v.ndim not in (1, 2) or v.shape[-1] != len(cols):
        # a single (3,) target used to broadcast into three identical queries
        raise ValueError(f"{name} must have shape ({len(cols)},) or (N, {len(cols)}), got {v.shape}")
    x = np.full(v.shape[:-1] + (9,), np.nan)
    x[..., cols] = v
    return x


def psom_inverse(net, r):
    """Inverse kinematics by completion: fingertip targets (mm), (3,) or (N, 3) -> CompletionResult.

    ``.x`` holds (theta, c, r'), (9,) or (N, 9): one result per target.
    """
    return net.complete(_query(r, INVERSE_P, "r"), INVERSE_P)


def multiway(net, theta_true):
    """The very same network mapping three ways, each with its error (mm).

    - forward ``theta -> r`` (and c): fingertip error against the true kinematics;
    - inverse ``r -> (theta, c)``: Cartesian error of the returned angles, and
      the error of the returned pistons against the true ones (non-singular
      targets only: at the singular pose the gyration piston is undefined too);
    - pistons ``c -> r``: fingertip error.
    """
    theta_true = np.atleast_2d(np.asarray(theta_true, dtype=float))
    r_true, c_true = F.tip(theta_true), F.pistons(theta_true)
    ok = F.lever_arm(r_true) >= SINGULAR_LEVER_MM

    def stats(e):  # None for an empty set (every target at the singular pose: no pistons to compare)
        if e.size == 0:
            return {"mean_error_mm": None, "max_error_mm": None}
        return {"mean_error_mm": float(e.mean()), "max_error_mm": float(e.max())}

    fwd = net.complete(_query(theta_true, FORWARD_P, "theta_true"), FORWARD_P).x
    inv = psom_inverse(net, r_true).x
    pst = net.complete(_query(c_true, PISTON_P, "c"), PISTON_P).x
    inv_tip = np.linalg.norm(F.tip(inv[:, F.THETA]) - r_true, axis=1)
    inv_c = np.linalg.norm(inv[:, F.PISTONS] - c_true, axis=1)[ok]
    return {
        "forward_theta_to_r": stats(np.linalg.norm(fwd[:, F.TIP] - r_true, axis=1)),
        "forward_theta_to_c": stats(np.linalg.norm(fwd[:, F.PISTONS] - c_true, axis=1)),
        "inverse_r_to_theta": stats(inv_tip),
        "inverse_r_to_c": stats(inv_c),
        "pistons_c_to_r": stats(np.linalg.norm(pst[:, F.TIP] - r_true, axis=1)),
    }


def evaluate_psom(n=3, nodes="equidistant", local=None, test="grid", points=500, seed=0,
                  repeats=1, with_multiway=True, net=None, return_outputs=False):
    """One PSOM (``local=None``) or Local PSOM row of the table, as a dict.

    ``n`` is the nodes per joint of the training grid (an int, or three ints
    for a grid of other counts per joint, as :func:`~psom.robots.finger.node_axes`).

    Returns the row (``method``, ``n``, ``nodes``, ``local``, ``test`` and the
    :func:`metrics`, plus ``converged_fraction`` and ``outside_fraction`` of
    the completions, ``build_ms`` and, with ``with_multiway``, ``multiway``).
    The ``net`` is built unless given.  With ``return_outputs`` the result is
    ``(row, theta, pistons)``: the joint angles and pistons the network returned.
    """
    theta_true = test_joints(test, points, seed)
    r = F.tip(theta_true)
    t0 = time.perf_counter()
    if net is None:
        net = F.build_psom(n, nodes, local)
    build = time.perf_counter() - t0
    res, seconds = _timed(lambda: psom_inverse(net, r), repeats)
    theta = res.x[:, F.THETA]
    row = {"method": "psom" if local is None else "local-psom",
           "n": int(n) if np.ndim(n) == 0 else [int(k) for k in n],   # n x n x n, or nodes per joint
           "nodes": nodes, "local": None if local is None else int(local), "test": test}
    row.update(metrics(theta, theta_true, seconds))
    row["converged_fraction"] = float(np.mean(res.converged))
    row["outside_fraction"] = float(np.mean(res.outside))
    row["build_ms"] = 1e3 * build
    if with_multiway:
        row["multiway"] = multiway(net, theta_true)
    return (row, theta, res.x[:, F.PISTONS]) if return_outputs else row


def compare(max_n=10, tests=TESTS, points=500, seed=0, mlp_iter=5000, seeds=(0, 1, 2), repeats=5, progress=None,
            workers=None):
    """The whole table behind Walter's Fig. 8.3 and Table 8.1, n = 3 ... max_n.

    Rows, for every n and test set: the full PSOM (equidistant and Chebyshev),
    the Local PSOM with windows 2, 3, 4 (where they fit; both node kinds), the
    RBF interpolator and the three MLPs (each on both node kinds' samples:
    every baseline sees exactly the samples of the PSOM it is set beside).  The timings are the best of ``repeats`` runs.
    ``progress`` (callable taking a string) hears of each step.  The MLPs,
    most of the work, train first, in ``workers`` processes
    (:func:`~psom.robots.finger_baselines.fit_mlps`), so that nothing runs
    beside the timed queries.
    """
    from .finger_baselines import MLP_ARCHITECTURES, fit_mlps, fit_rbf

    say = progress or (lambda msg: None)
    cases = {t: test_joints(t, points, seed) for t in tests}
    samples = {}  # (n, nodes) -> the training tuples, (N, 9): every baseline's data
    for n in range(3, int(max_n) + 1):
        for nodes in F.NODE_KINDS:
            W = F.training_set(n, nodes)[1]
            samples[n, nodes] = W.reshape(-1, W.shape[-1])
    keys = [(n, nodes, name) for (n, nodes) in samples for name in MLP_ARCHITECTURES]
    jobs = [(name, samples[n, nodes][:, F.TIP], samples[n, nodes][:, F.THETA]) for n, nodes, name in keys]
    count = iter(range(1, len(jobs) + 1))
    trained = fit_mlps(jobs, seeds=seeds, max_iter=mlp_iter, workers=workers,
                       done=lambda m: say(f"MLP {next(count)}/{len(jobs)} trained ({m.name}, loss "
                                          f"{m.info['training_loss']:.3g} in {m.info['train_seconds']:.1f} s)"))
    mlps = dict(zip(keys, trained))
    rows = []
    for n in range(3, int(max_n) + 1):
        for nodes in F.NODE_KINDS:
            for local in (None,) + LOCAL_WINDOWS:
                if local is not None and local > n:
                    continue
                net = F.build_psom(n, nodes, local)
                for t in tests:
                    rows.append(evaluate_psom(n, nodes, local, t, points, seed, repeats, with_multiway=False, net=net))
        say(f"n={n}: PSOMs done")
        for nodes in F.NODE_KINDS:
            W = samples[n, nodes]
            models = [fit_rbf(W[:, F.TIP], W[:, F.THETA])] + [mlps[n, nodes, name] for name in MLP_ARCHITECTURES]
            for model in models:
                for t in tests:
                    theta_true = cases[t]
                    r = F.tip(theta_true)
                    theta, seconds = _timed(lambda: model.predict(r), repeats)
                    row = {"method": model.name, "n": n, "nodes": nodes, "local": None, "test": t}
                    row.update(metrics(theta, theta_true, seconds))
                    row.update({k: v for k, v in model.info.items() if k != "train_seconds"})
                    row["train_seconds"] = model.info["train_seconds"]
                    rows.append(row)
    return rows
