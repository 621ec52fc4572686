"""Stroboscopic 3-D figures of the arm tracking its ellipse (the paper's Fig. 10), matplotlib Agg."""

from __future__ import annotations

import numpy as np

from .._io import atomic_path
from . import arm

__all__ = ["draw_track", "panels_figure", "report_figure"]

#: Colours of column, link 2, link 3 (the middle segment: "flat" keeps it
#: horizontal) and link 4 (the distal segment: "top" keeps it vertical).
LINK_COLOURS = ("0.55", "#4c72b0", "#dd8452", "#c44e52")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_track(ax, theta, path, title="", every=None, strobes=12):
    """Draw the arm at every ``every``-th pose of ``theta`` (rad, (N, 4)) and the target ``path`` (m)."""
    theta = np.asarray(theta, dtype=float)
    n = len(theta)
    every = every or max(1, n // strobes)
    closed = np.vstack([path, path[:1]])
    ax.plot(*closed.T, color="k", lw=1.0, ls="--", zorder=1)
    pts = arm.joint_points(theta)
    for i in range(0, n, every):
        for k, colour in enumerate(LINK_COLOURS):
            seg = pts[i, k:k + 2]
            ax.plot(*seg.T, color=colour, lw=1.6 if k else 2.5, alpha=0.75, solid_capstyle="round")
    tips = pts[:, -1]
    ax.plot(*np.vstack([tips, tips[:1]]).T, color="#55a868", lw=1.2)
    ax.set_title(title, fontsize=8, pad=0)
    limits = _limits(np.vstack([pts.reshape(-1, 3), path]))
    for setter, (lo, hi) in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), limits):
        setter(lo, hi)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.2)
    ax.view_init(elev=12, azim=-78)
    ax.tick_params(labelsize=6, pad=0)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(_locator(limits[0, 1] - limits[0, 0]))


#: The view box (m) of the default arm and path; a larger arm widens it.
VIEW_BOX = ((0.0, 0.7), (-0.35, 0.35), (0.0, 0.7))


def _limits(points):
    """Axis limits (m) holding :data:`VIEW_BOX` and every point: a cube, as the box aspect is 1:1:1.

    Fixed limits alone cut off an arm of other link lengths (or a path placed elsewhere).
    """
    box = np.array(VIEW_BOX, dtype=float)
    lo = np.minimum(box[:, 0], np.nanmin(points, axis=0))
    hi = np.maximum(box[:, 1], np.nanmax(points, axis=0))
    if np.all(lo == box[:, 0]) and np.all(hi == box[:, 1]):
        return box                      # the default arm: the README's view, unchanged
    half, mid = (hi - lo).max() / 2.0, (lo + hi) / 2.0
    return np.stack([mid - half, mid + half], axis=1)


def _locator(span=0.7):
    from matplotlib.ticker import MaxNLocator, MultipleLocator

    return MultipleLocator(0.2) if span <= 0.7 + 1e-9 else MaxNLocator(4)  # 0.2 m ticks in the default view


def panels_figure(panels, path, fname, ncols=None, title=None, panel_size=2.6, dpi=80):
    """A grid of :func:`draw_track` panels; ``panels`` is a list of ``(title, theta)`` (None: empty cell)."""
    plt = _pyplot()
    ncols = ncols or len(panels)
    nrows = -(-len(panels) // ncols)
    fig = plt.figure(figsize=(panel_size * ncols, panel_size * nrows + (0.35 if title else 0.0)))
    for i, (name, theta) in enumerate(panels):
        if theta is None:
            continue
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="3d")
        draw_track(ax, theta, path, name)
    if title:
        fig.suptitle(title, fontsize=10)
    # a column of panels needs more room between rows for the two-line titles
    hspace = 0.22 if ncols >= 3 else 0.32
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.03, top=0.80 if title else 0.84, wspace=0.0, hspace=hspace)
    with atomic_path(fname) as tmp:  # a figure half written is never left at ``fname``
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return fname


def _panel_title(row):
    err = 100 * row["mean_position_error_fraction"]
    if row["secondary_residual"] is None:
        return f"{row['mode']} ({row['schedule']})\nmean err {err:.3f}% of reach"
    unit = row["secondary_unit"]
    res = f"{row['secondary_residual']:.4f} {unit}" if unit == "rad^2" else f"{row['secondary_residual']:.2f} {unit}"
    return f"{row['mode']} ({row['schedule']})\nerr {err:.3f}%, goal residual {res}"


def report_figure(report, tracks, path, fname):
    """One figure of every run in ``report``: a row per schedule (fixed, decay, null-space baseline), a column per mode."""
    modes = list(dict.fromkeys(r["mode"] for r in report["modes"] + report["baseline"]))
    rows = []
    for sched in ("fixed", "decay", "null-space"):
        line = []
        for m in modes:
            key = (m, "none" if (m == "lazy" and sched != "null-space") else sched)
            row = next((r for r in report["modes"] + report["baseline"]
                        if (r["mode"], r["schedule"]) == key), None)
            if m == "lazy" and sched == "decay":
                row = None          # lazy mode has no goal to schedule: shown once
            line.append((_panel_title(row), tracks[key].theta) if row is not None else (None, None))
        if any(th is not None for _, th in line):
            rows.extend(line)
    # one or two modes: larger panels (one mode at the default size was a 208 px wide strip)
    few = len(modes) < 3
    return panels_figure(rows, path, fname, ncols=len(modes), panel_size=3.6 if few else 2.6, dpi=120 if few else 80)
