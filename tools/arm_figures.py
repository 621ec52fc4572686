"""The arm's stroboscopic figures (the paper's Fig. 10) and results table for docs/arm.md.

    .venv/bin/python tools/arm_figures.py [--out docs] [--points 120] [--force]

Runs every mode and schedule once on the ellipse (about 15-30 s on 2 cores),
writes docs/arm_fixed.png (lazy + the four goals with fixed weights),
docs/arm_decay.png (lazy + the four goals with decaying weights) and
docs/arm_baseline.png (the damped-least-squares null-space baseline), and
prints the Markdown table of docs/arm.md.  Existing figures are kept unless
--force; each is written atomically.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from psom.robots import arm  # noqa: E402
from psom.robots.arm_plot import panels_figure  # noqa: E402
from tools._figures import add_force, check_out_dir, refuse_existing, require_range  # noqa: E402

FIGURES = ("arm_fixed.png", "arm_decay.png", "arm_baseline.png")


def _title(row):
    sched = {"none": "", "fixed": ", fixed p", "decay": ", decaying p(t)", "null-space": ", DLS null-space"}[row["schedule"]]
    head = f"{row['mode']}{sched}\nerror {100 * row['mean_position_error_fraction']:.3f} % of reach"
    if row["secondary_residual"] is None:
        return head
    unit = row["secondary_unit"]
    res = f"{row['secondary_residual']:.4f} {unit}" if unit == "rad^2" else f"{row['secondary_residual']:.2f} {unit}"
    return f"{head}\n{row['secondary_goal'].split(' =')[0]} residual {res}"


def _cell(value, unit, digits=2):
    if value is None:
        return "–"
    return f"{value:.4f}" if unit == "rad^2" else f"{value:.{digits}f}"


def markdown_table(report):
    lazy = next(r for r in report["modes"] if r["mode"] == "lazy")["lazy_feasible_residuals"]
    lines = [
        "| mode | weights | mean error (mm) | mean / max (% of reach) | goal | goal residual, mean | "
        "where attainable (share of points) | lazy there | joint travel (deg) | ms / point |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in report["modes"] + report["baseline"]:
        unit = row["secondary_unit"]
        goal = row["secondary_goal"].split(",")[0] if row["secondary_goal"] else "–"
        feas = "–"
        if row.get("secondary_residual_feasible") is not None:
            feas = f"{_cell(row['secondary_residual_feasible'], unit, 3)} ({100 * row['feasible_fraction']:.0f} %)"
        there = _cell(lazy.get(row["mode"]), unit) if row["mode"] in lazy else "–"
        lines.append(
            f"| {row['mode']} | {row['schedule']} | {1e3 * row['mean_position_error']:.3f} | "
            f"{100 * row['mean_position_error_fraction']:.3f} / {100 * row['max_position_error_fraction']:.3f} | "
            f"{goal} | {_cell(row['secondary_residual'], unit)} | {feas} | {there} | "
            f"{row['joint_travel']:.0f} | {row['ms_per_point']:.1f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs"))
    ap.add_argument("--points", type=int, default=120)
    add_force(ap, "existing figures in --out")
    args = ap.parse_args(argv)
    require_range(ap, args, points=(8, 100_000))  # as psom arm --points
    check_out_dir(ap, args.out)
    refuse_existing(ap.prog, [os.path.join(args.out, name) for name in FIGURES], args.force)
    os.makedirs(args.out, exist_ok=True)
    report, tracks, path = arm.experiment(n_points=args.points)
    rows = {(r["mode"], r["schedule"]): r for r in report["modes"] + report["baseline"]}
    goals = ("angle", "coupled", "flat", "top")
    sets = dict(zip(FIGURES, ([("lazy", "none")] + [(m, "fixed") for m in goals],
                              [("lazy", "none")] + [(m, "decay") for m in goals],
                              [(m, "null-space") for m in arm.MODES])))
    for name, keys in sets.items():
        fname = os.path.join(args.out, name)
        panels_figure([(_title(rows[k]), tracks[k].theta) for k in keys], path, fname, ncols=len(keys),
                      panel_size=2.9, dpi=75)
        print(f"wrote {os.path.normpath(fname)} ({os.path.getsize(fname) // 1024} KiB)")
    net = report["network"]
    print(f"\nnetwork: {net['shape']} {net['nodes']}, FK approximation {1e3 * net['fk_error_mean']:.3f} mm mean, "
          f"{1e3 * net['fk_error_max']:.3f} mm max; path {report['path']['points']} points\n")
    print(markdown_table(report))
    manifold = {k: r.get("mean_manifold_position_error") for k, r in rows.items() if "mean_manifold_position_error" in r}
    print("\nmean position error on the network itself (m): "
          + ", ".join(f"{m}/{s} {v:.1e}" for (m, s), v in manifold.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
