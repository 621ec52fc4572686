"""Figures of the finger demo (matplotlib, Agg): the paper's Fig. 7a-e and Walter's Fig. 8.3.

- :func:`plot_training_set`: an n x n x n training set in joint space and in
  Cartesian space, neighbours joined by lattice lines (Fig. 7a-b);
- :func:`plot_backtransform`: a test set back-transformed by the inverse
  kinematics, in joint, piston and Cartesian space (Fig. 7c-e);
- :func:`plot_error_vs_knots`: error against knots per axis for every method
  of a ``--compare`` table (Fig. 8.3), with NRMS and time per query.
"""

from __future__ import annotations

import numpy as np

from .._io import atomic_path

__all__ = ["plot_training_set", "plot_backtransform", "plot_error_vs_knots"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _lattice(ax, P, **kw):
    """Join the neighbours of a (k1, k2, k3, 3) point lattice along each grid direction."""
    kw = {"color": "0.3", "lw": 0.5, **kw}
    for axis in range(3):
        lines = np.moveaxis(P, axis, 2).reshape(-1, P.shape[axis], 3)
        for line in lines:
            ax.plot(line[:, 0], line[:, 1], line[:, 2], **kw)


def _axes3d(fig, pos, title, labels):
    ax = fig.add_subplot(*pos, projection="3d")
    ax.set_title(title, fontsize=9)
    for setter, lab in zip((ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), labels):
        setter(lab, fontsize=7, labelpad=-2)
    ax.tick_params(labelsize=6, pad=-1)
    return ax


def _true_aspect(ax, P):
    """Equal scales on the three axes (Cartesian panels show the real shape)."""
    ax.set_box_aspect(np.maximum(np.ptp(P, axis=0), 1e-9))


THETA_LABELS = ("gyration θ1 (°)", "flexion θ2 (°)", "distal θ3 (°)")
PISTON_LABELS = ("c1 (mm)", "c2 (mm)", "c3 (mm)")
TIP_LABELS = ("x (mm)", "y (mm)", "z (mm)")


def _save(fig, path, dpi=90, colors=64):
    """Save as PNG, reduced to a ``colors`` palette (a few hundred kB become tens)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    _pyplot().close(fig)
    buf.seek(0)
    with atomic_path(path) as tmp:  # a figure half written is never left at ``path``
        Image.open(buf).convert("RGB").quantize(colors=colors).save(tmp, format="png", optimize=True)


def plot_training_set(weights, path, nodes="equidistant"):
    """Fig. 7a-b: a (n, n, n, 9) training set in theta and in r, with its lattice lines."""
    plt = _pyplot()
    W = np.asarray(weights)
    n = W.shape[0]
    fig = plt.figure(figsize=(8.0, 3.8))
    for i, (sl, labels, title) in enumerate(((slice(0, 3), THETA_LABELS, f"(a) joint angles θ, {n}×{n}×{n} {nodes}"),
                                            (slice(6, 9), TIP_LABELS, "(b) fingertip r: the coarse 'banana'"))):
        ax = _axes3d(fig, (1, 2, i + 1), title, labels)
        P = W[..., sl]
        if i == 1:
            _true_aspect(ax, P.reshape(-1, 3))
        _lattice(ax, P)
        ax.scatter(*P.reshape(-1, 3).T, s=10, c="C3", depthshade=False)
    fig.tight_layout()
    _save(fig, path)


def plot_backtransform(theta, pistons, r, path, title="", grid_shape=None, r_target=None):
    """Fig. 7c-e: inverse-kinematics results in theta, c and r' = FK(theta).

    ``grid_shape`` (k, k, k) draws lattice lines through the results (the
    grid test set); without it the points are scattered.  ``r_target`` adds
    the targets, lightly, to the Cartesian panel.
    """
    plt = _pyplot()
    fig = plt.figure(figsize=(11.0, 3.8))
    panels = ((theta, THETA_LABELS, "(c) joint angles θ"), (pistons, PISTON_LABELS, "(d) piston positions c"),
              (r, TIP_LABELS, "(e) Cartesian r′ = FK(θ)"))
    for i, (P, labels, sub) in enumerate(panels):
        ax = _axes3d(fig, (1, 3, i + 1), sub, labels)
        P = np.asarray(P)
        if i == 2:
            _true_aspect(ax, P if r_target is None else np.asarray(r_target))
        if i == 2 and r_target is not None:
            ax.scatter(*np.asarray(r_target).T, s=1, c="C0", alpha=0.25, depthshade=False)
        if grid_shape is not None:
            _lattice(ax, P.reshape(tuple(grid_shape) + (3,)), color="C3", lw=0.4)
        else:
            ax.scatter(*P.T, s=2, c="C3", depthshade=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def _series(rows, test):
    """{label: (ns, rows)} for the rows of one test set, in a stable order."""
    out = {}
    for row in rows:
        if row["test"] != test:
            continue
        label = f"{row['method']} {row['nodes'][:4]}"  # every method on both node kinds' samples
        if row.get("local"):
            label += f" {row['local']}³"
        out.setdefault(label, []).append(row)
    return {k: sorted(v, key=lambda r: r["n"]) for k, v in out.items()}


_COLORS = {"psom": "C0", "rbf": "C4", "mlp-3-50-3": "C5", "mlp-3-100-3": "C6", "mlp-3-30-30-3": "C7"}
_LOCAL_COLORS = {2: "C1", 3: "C2", 4: "C3"}


def _style(row):
    """(colour, line style, marker): a colour per method, solid equidistant, dashed Chebyshev."""
    if row["method"] == "local-psom":
        color = _LOCAL_COLORS.get(row["local"], "C8")
    else:
        color = _COLORS.get(row["method"], "C9")
    cheb = row["nodes"] == "chebyshev"
    marker = {"psom": "o", "local-psom": "s", "rbf": "^"}.get(row["method"], "x")
    return color, "--" if cheb else ("-" if row["method"].endswith("psom") else ":"), marker


def plot_error_vs_knots(rows, path, test="random", paper=None):
    """Fig. 8.3: mean Cartesian error, NRMS and time per query against knots per axis.

    ``paper`` (the :data:`psom.robots.finger_eval.PAPER` dict) adds Table 8.1's NRMS points.
    """
    plt = _pyplot()
    series = _series(rows, test)
    fig, axs = plt.subplots(1, 3, figsize=(12.0, 4.0))
    for label, rs in series.items():
        ns = [r["n"] for r in rs]
        color, ls, marker = _style(rs[0])
        for ax, key in zip(axs, ("mean_error_mm", "nrms", "us_per_query")):
            ax.plot(ns, [r[key] for r in rs], ls=ls, color=color, marker=marker, ms=3.5, lw=1.0, label=label)
    if paper is not None:
        for name, marker in (("psom", "*"), ("mlp-3-50-3", "P"), ("mlp-3-100-3", "X")):
            pts = paper["nrms"][name]
            axs[1].plot(list(pts), list(pts.values()), marker, color="k", ms=7, ls="none",
                        label=f"thesis Table 8.1: {name}")
    titles = ("mean Cartesian error (mm)", "NRMS of θ", "time per query (µs, batch)")
    all_n = sorted({r["n"] for rs in series.values() for r in rs} | ({3, 4, 5} if paper else set()))
    for ax, t in zip(axs, titles):
        ax.set_xticks(all_n)
        ax.set_yscale("log")
        ax.set_xlabel("knots per axis n")
        ax.set_title(t, fontsize=9)
        ax.grid(True, which="both", lw=0.3)
        ax.tick_params(labelsize=7)
    axs[2].legend(fontsize=6, ncol=2, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    if paper is not None:
        axs[1].legend(handles=axs[1].get_legend_handles_labels()[0][-3:], fontsize=6, loc="lower left")
    name = {"random": "500 random reachable positions", "grid": "10×10×10 joint-grid set"}[test]
    fig.suptitle(f"Finger inverse kinematics vs knots per axis ({name})", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
