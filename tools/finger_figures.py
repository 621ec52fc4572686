"""Make the finger demo's figures and result tables in docs/ with one command.

    .venv/bin/python tools/finger_figures.py [--out docs] [--from-json docs/finger_compare.json] [--max-n 10] [--force]

Writes
  finger_fig7ab.png      the 3x3x3 training set in theta and in r with lattice lines (paper Fig. 7a-b)
  finger_fig7cde.png     the 10x10x10 grid set back-transformed by that PSOM in theta, c, r (Fig. 7c-e)
  finger_fig83.png       error, NRMS and time per query vs knots per axis, every method, random set (Fig. 8.3)
  finger_fig83_grid.png  the same on the joint-grid set
  finger_compare.json    the `psom finger --compare --json` table the figures and tables come from
and refreshes the generated tables in finger.md (between the finger-tables markers), and with
the repository's docs/ as --out the README's copy of them.
Existing figures and JSON are kept unless --force; every file is written atomically.

The comparison trains 3 MLPs x 3 seeds for every n: several minutes on two
cores.  --from-json reuses a saved table instead.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from psom._io import atomic_path  # noqa: E402
from psom.robots import finger as F  # noqa: E402
from psom.robots import finger_eval as E  # noqa: E402
from psom.robots.finger_cli import MAX_N_RANGE, summarise  # noqa: E402
from psom.robots.finger_plots import plot_backtransform, plot_error_vs_knots, plot_training_set  # noqa: E402
from tools._figures import add_force, check_out_dir, refuse_existing, require_range  # noqa: E402

FIGURES = ("finger_fig7ab.png", "finger_fig7cde.png", "finger_fig83.png", "finger_fig83_grid.png")
TABLE = "finger_compare.json"

START, END = "<!-- finger-tables:start -->", "<!-- finger-tables:end -->"
#: README.md composes its finger section from docs/finger.md (tests/test_docs.py checks they agree):
#: refreshing the repository's docs/finger.md refreshes the README's copy of the tables too
DOCS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs")
README = os.path.join(DOCS, "..", "README.md")


def _row(rows, test, method, n, nodes="equidistant", local=None):
    return next((r for r in rows if r["test"] == test and r["method"] == method and r["n"] == n
                 and r["nodes"] == nodes and r.get("local") == local), None)


MULTIWAY = (("forward_theta_to_r", "θ → r (forward kinematics)"), ("forward_theta_to_c", "θ → c"),
            ("inverse_r_to_theta", "r → θ (inverse; FK(θ′) vs r)"), ("inverse_r_to_c", "r → c"),
            ("pistons_c_to_r", "c → r (pistons to fingertip)"))


def multiway_table(cases):
    """Markdown: the multi-way errors of one network per case ((label, multiway dict), ...)."""
    out = ["**One network, several ways (grid set; mean / max error in mm)**", "",
           "| mapping | " + " | ".join(lab for lab, _ in cases) + " |", "|---|" + "---|" * len(cases)]
    for key, label in MULTIWAY:
        out.append(f"| {label} | " + " | ".join(f"{mw[key]['mean_error_mm']:.3g} / {mw[key]['max_error_mm']:.3g}"
                                               for _, mw in cases) + " |")
    return "\n".join(out) + "\n"


def tables(rows, summary):
    """Markdown tables of the results (for docs/finger.md)."""
    out = []
    baselines = ("rbf", "mlp-3-50-3", "mlp-3-100-3", "mlp-3-30-30-3")
    methods = [("psom", "equidistant", None), ("psom", "chebyshev", None), ("local-psom", "equidistant", 2)]
    methods += [(m, nodes, None) for nodes in ("equidistant", "chebyshev") for m in baselines]
    for test in ("grid", "random"):
        name = {"grid": "the 10×10×10 joint-grid set (1000 targets)", "random": "500 random reachable positions"}[test]
        out += [f"**3×3×3 (27 samples), {name}**", "",
                "| method | nodes | mean error mm | max error mm | % of workspace | NRMS θ | mean angle error ° | µs/query | training loss (floor) |",
                "|---|---|---|---|---|---|---|---|---|"]
        for method, nodes, local in methods:
            r = _row(rows, test, method, 3, nodes, local)
            if r is None:
                continue
            label = method + (f" {local}³ window" if local else "")
            loss = f"{r['training_loss']:.4f} ({r['training_loss_floor']:.4f})" if "training_loss" in r else "—"
            out.append(f"| {label} | {nodes} | {r['mean_error_mm']:.2f} | {r['max_error_mm']:.2f} | "
                       f"{r['relative_error_percent']:.2f} | {r['nrms']:.3f} | {r['mean_angle_error_deg']:.2f} | "
                       f"{r['us_per_query']:.1f} | {loss} |")
        s = summary.get(test, {})
        if "nrms_ratio" in s:
            out += ["", f"NRMS ratio best baseline / PSOM: **{s['nrms_ratio']:.1f}×** "
                        f"({s['best_baseline_nrms']['method']}; thesis Table 8.1, its best MLP 3-50-3: 11.6×); mean Cartesian "
                        f"error ratio: "
                        f"**{s['error_ratio']:.2f}×** ({s['best_baseline_error']['method']})."]
            c = s.get("chebyshev_3x3x3")
            if c:
                out += ["", f"On the Chebyshev samples (every baseline trained on the same 27 Chebyshev samples): "
                            f"NRMS ratio best baseline / PSOM **{c['nrms_ratio']:.1f}×** "
                            f"({c['best_baseline_nrms']['method']}); mean Cartesian error ratio "
                            f"**{c['error_ratio']:.2f}×** ({c['best_baseline_error']['method']})."]
        out.append("")
    ns = sorted({r["n"] for r in rows})
    out += ["**Mean Cartesian error (mm) / NRMS of θ against knots per axis, random set**", "",
            "| method | " + " | ".join(f"n={n}" for n in ns) + " |", "|---|" + "---|" * len(ns)]
    series = [("psom", "equidistant", None), ("psom", "chebyshev", None)]
    series += [("local-psom", nodes, k) for nodes in ("equidistant", "chebyshev") for k in E.LOCAL_WINDOWS]
    series += [(m, nodes, None) for m in baselines for nodes in ("equidistant", "chebyshev")]
    for method, nodes, local in series:
        cells = []
        for n in ns:
            r = _row(rows, "random", method, n, nodes, local)
            cells.append("—" if r is None else f"{r['mean_error_mm']:.3g} / {r['nrms']:.3g}")
        label = method + (f" {local}³" if local else "") + f" ({nodes[:4]})"
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    out += ["", "**Table 8.1 beside ours: NRMS of θ on the grid set / without the stretched-finger fold "
                "(θ3 < 5°); the thesis in brackets**", "",
            "| network | 3×3×3 | 4×4×4 | 5×5×5 |", "|---|---|---|---|"]
    for method in ("psom", "mlp-3-50-3", "mlp-3-100-3"):
        cells = []
        for n in (3, 4, 5):
            r = _row(rows, "grid", method, n)
            ours = "—" if r is None else f"{r['nrms']:.3f} / {r['nrms_off_fold']:.3f}"
            cells.append(f"{ours} ({E.PAPER['nrms'][method][n]})")
        out.append(f"| {method} | " + " | ".join(cells) + " |")
    out += ["", "**Time per query (µs, batch of 500 random targets) against n**", "",
            "| method | " + " | ".join(f"n={n}" for n in ns) + " |", "|---|" + "---|" * len(ns)]
    for method, nodes, local in [("psom", "equidistant", None)] + [("local-psom", "equidistant", k) for k in E.LOCAL_WINDOWS]:
        cells = []
        for n in ns:
            r = _row(rows, "random", method, n, nodes, local)
            cells.append("—" if r is None else f"{r['us_per_query']:.0f}")
        out.append(f"| {method}{f' {local}³' if local else ''} | " + " | ".join(cells) + " |")
    ch = summary.get("grid", {}).get("chebyshev_5_relative_error_percent")
    if ch is not None:
        out += ["", f"Chebyshev 5×5×5 PSOM on the grid set: relative error **{ch:.3f} %**."]
    return "\n".join(out) + "\n"


def refresh_markdown(path, text):
    """Replace the generated part of ``path`` between the markers (if the file has them)."""
    if not os.path.exists(path):
        return False
    doc = open(path, encoding="utf-8").read()
    if START not in doc or END not in doc:
        return False
    head, rest = doc.split(START, 1)
    _, tail = rest.split(END, 1)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write(head + START + "\n" + text + END + tail)
    return True


def _commit():
    """The git commit the table was made at (timings depend on the psom core's version)."""
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=os.path.dirname(os.path.abspath(__file__)))
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=DOCS, help="output folder (default: the repository's docs/, wherever it is run from)")
    ap.add_argument("--from-json", default=None, help="reuse a saved `psom finger --compare --json` table")
    ap.add_argument("--max-n", type=int, default=10)
    ap.add_argument("--mlp-iter", type=int, default=5000)
    add_force(ap, f"existing figures and {TABLE} in --out")
    args = ap.parse_args(argv)
    require_range(ap, args, max_n=MAX_N_RANGE, mlp_iter=(1, None))  # as psom finger --compare
    check_out_dir(ap, args.out)
    outputs = list(FIGURES) + ([] if args.from_json else [TABLE])
    refuse_existing(ap.prog, [os.path.join(args.out, name) for name in outputs], args.force)
    saved = None
    if args.from_json:  # read before any figure is drawn: a bad file left two figures that blocked the rerun
        try:
            with open(args.from_json, encoding="utf-8") as f:
                saved = json.load(f)
            if not isinstance(saved, dict) or not isinstance(saved.get("rows"), list):
                raise ValueError("no 'rows' list")
        except (OSError, ValueError) as e:
            ap.error(f"--from-json {args.from_json}: not a saved `psom finger --compare --json` table "
                     f"({getattr(e, 'strerror', None) or e})")
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()

    axes, W = F.training_set(3, "equidistant")
    plot_training_set(W, os.path.join(args.out, FIGURES[0]))
    row, theta, pistons = E.evaluate_psom(3, "equidistant", None, "grid", with_multiway=False, return_outputs=True)
    plot_backtransform(theta, pistons, F.tip(theta), os.path.join(args.out, FIGURES[1]),
                       grid_shape=(10, 10, 10), r_target=F.tip(E.test_joints("grid")),
                       title=f"10×10×10 grid set back-transformed by the 3×3×3 PSOM: mean error {row['mean_error_mm']:.2f} mm")
    print(f"Fig. 7a-e written ({time.perf_counter() - t0:.1f} s)")

    if saved is not None:
        data = saved
        rows = data["rows"]
    else:
        rows = E.compare(args.max_n, progress=lambda msg: print(msg, flush=True), mlp_iter=args.mlp_iter)
        data = {"rows": rows, "summary": summarise(rows), "seconds": time.perf_counter() - t0, "commit": _commit()}
        with atomic_path(os.path.join(args.out, TABLE)) as tmp, open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=0)
    summary = summarise(rows)
    plot_error_vs_knots(rows, os.path.join(args.out, FIGURES[2]), "random", paper=E.PAPER)
    plot_error_vs_knots(rows, os.path.join(args.out, FIGURES[3]), "grid", paper=E.PAPER)
    cases = []
    for n, nodes in ((3, "equidistant"), (5, "chebyshev")):
        mw = E.evaluate_psom(n, nodes, None, "grid")["multiway"]
        cases.append((f"{n}×{n}×{n} {nodes}", mw))
    text = tables(rows, summary) + "\n" + multiway_table(cases)
    md = os.path.join(args.out, "finger.md")
    if refresh_markdown(md, text):
        print(f"tables refreshed in {md}")
        if os.path.isdir(DOCS) and os.path.samefile(args.out, DOCS) and refresh_markdown(README, text):
            print(f"tables refreshed in {README}")
    else:
        print(text)
    print(f"done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
