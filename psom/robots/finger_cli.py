"""``psom finger``: inverse kinematics of the hydraulic robot finger from n^3 samples.

    psom finger [--n N] [--nodes equidistant|chebyshev] [--local K] [--test grid|random] [--json] [--figure PNG [--force]]
    psom finger --compare [--test grid|random] [--max-n N] [--json]

The first form builds one PSOM (or Local PSOM) from the n x n x n training set
and back-transforms a test set; the second runs every method (PSOMs, Local
PSOMs, MLPs, RBF) for n = 3 ... max-n, the table behind Walter's Fig. 8.3.
"""

from __future__ import annotations

import json
import sys
import time

from .._cli import UsageError, check_figure, check_seed, finite_json

# the issue's tables run n = 3 ... 10; 2 (multilinear) and up to 15 are allowed as well
N_RANGE = (2, 15)
MAX_N_RANGE = (3, 12)


def add_arguments(parser):
    parser.add_argument("--n", type=int, default=None, help="nodes per joint of the training grid, 2..15 (default 3)")
    parser.add_argument("--nodes", choices=("equidistant", "chebyshev"), default=None,
                        help="node placement in joint space (default equidistant)")
    parser.add_argument("--local", type=int, default=None, metavar="K",
                        help="a Local PSOM with a K x K x K window (default: the full PSOM)")
    parser.add_argument("--test", choices=("grid", "random"), default=None,
                        help="test set: the 10x10x10 joint-grid 'banana' or random reachable positions "
                             "(default grid; with --compare both)")
    parser.add_argument("--points", type=int, default=None, help="random test positions (default 500)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the random test set (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--figure", metavar="PNG", default=None,
                        help="write the back-transformed test set in theta, c and r (Fig. 7c-e)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --figure file")
    parser.add_argument("--compare", action="store_true",
                        help="the whole table: every method for n = 3 ... --max-n (takes minutes: MLP training)")
    parser.add_argument("--max-n", type=int, default=None, help="with --compare: the largest n, 3..12 (default 10)")
    parser.add_argument("--mlp-iter", type=int, default=None,
                        help="with --compare: L-BFGS iteration cap per MLP and seed (default 5000)")
    parser.add_argument("--workers", type=int, default=None,
                        help="with --compare: processes that train the MLPs (default: the CPUs, at most 2); "
                             "the same models whatever the number")
    parser.add_argument("--quiet", action="store_true",
                        help="with --compare: no progress messages on stderr (shown even with --json)")


def _check(args):
    if args.compare:
        given = [f"--{k}" for k in ("n", "nodes", "local", "figure") if getattr(args, k) is not None]
        if given:
            raise UsageError(f"--compare runs every method and n; drop {', '.join(given)}")
        args.max_n = 10 if args.max_n is None else args.max_n
        args.mlp_iter = 5000 if args.mlp_iter is None else args.mlp_iter
        if not MAX_N_RANGE[0] <= args.max_n <= MAX_N_RANGE[1]:
            raise UsageError(f"--max-n must lie in {MAX_N_RANGE[0]}..{MAX_N_RANGE[1]}, got {args.max_n}")
        if args.mlp_iter < 1:
            raise UsageError(f"--mlp-iter must be >= 1, got {args.mlp_iter}")
        if args.workers is not None and not 1 <= args.workers <= 64:
            raise UsageError(f"--workers must lie in 1..64, got {args.workers}")
    else:
        if args.workers is not None:
            raise UsageError("--workers goes with --compare (only its MLP training runs in worker processes)")
        # accepted and ignored before: a single evaluation has no MLPs, no n range and no progress messages
        alone = [f"--{k.replace('_', '-')}" for k in ("max_n", "mlp_iter") if getattr(args, k) is not None]
        alone += ["--quiet"] if args.quiet else []
        if alone:
            raise UsageError(f"{' and '.join(alone)} {'goes' if len(alone) == 1 else 'go'} with --compare "
                             "(a single evaluation trains no MLPs and prints no progress)")
        args.n = 3 if args.n is None else args.n
        args.nodes = args.nodes or "equidistant"
        if not N_RANGE[0] <= args.n <= N_RANGE[1]:
            raise UsageError(f"--n must lie in {N_RANGE[0]}..{N_RANGE[1]}, got {args.n}")
        if args.local is not None and not 2 <= args.local <= args.n:
            raise UsageError(f"--local must lie in 2..n (n={args.n}), got {args.local}")
        if args.figure is not None:
            check_figure(args.figure, args.force)
    # the random test set's options mean nothing to the grid test set alone: say so (after every check)
    ignored = [f"--{k}" for k in ("points", "seed") if getattr(args, k) is not None]
    args.points = 500 if args.points is None else args.points
    args.seed = 0 if args.seed is None else args.seed
    check_seed(args.seed)
    if not 1 <= args.points <= 100_000:
        raise UsageError(f"--points must lie in 1..100000, got {args.points}")
    if ignored and (args.test or ("random" if args.compare else "grid")) == "grid":
        print(f"note: {' and '.join(ignored)} set the random test set; ignored with the grid test set",
              file=sys.stderr)


def run(args):
    _check(args)
    return _compare(args) if args.compare else _single(args)


def _single(args):
    from . import finger_eval as E

    test = args.test or "grid"
    # best of 3 batches: the first call also pays the core's one-off start-up (compiled search)
    row, theta, pistons = E.evaluate_psom(args.n, args.nodes, args.local, test, args.points, args.seed,
                                          repeats=3, return_outputs=True)
    paper = {"mean_error_mm_3x3x3": E.PAPER["mean_error_mm"],
             "relative_error_percent_3x3x3": E.PAPER["relative_error_percent"],
             "workspace_mm": E.PAPER["workspace_mm"], "nrms_table_8_1_psom": E.PAPER["nrms"]["psom"].get(args.n)}
    row["paper"] = paper
    if args.figure:
        from . import finger as F
        from .finger_plots import plot_backtransform

        truth = E.test_joints(test, args.points, args.seed)
        kind = f"local {args.local}³ " if args.local else ""
        plot_backtransform(theta, pistons, F.tip(theta), args.figure, grid_shape=(10, 10, 10) if test == "grid" else None,
                           r_target=F.tip(truth),
                           title=f"{args.n}×{args.n}×{args.n} {args.nodes} {kind}PSOM, {test} test set: "
                                 f"mean error {row['mean_error_mm']:.2f} mm")
        row["figure"] = args.figure
    if args.json:
        print(json.dumps(finite_json(row)))
        return 0
    kind = f"Local PSOM ({args.local}x{args.local}x{args.local} window)" if args.local else "PSOM"
    print(f"{args.n}x{args.n}x{args.n} {args.nodes} {kind}: {row['test_points']} {test} test positions")
    print(f"  mean Cartesian error {row['mean_error_mm']:.3f} mm = {row['relative_error_percent']:.3f} % of the "
          f"{row['workspace_mm']:.1f} mm workspace (max {row['max_error_mm']:.3f} mm)")
    nrms, off = (("n/a" if v is None else f"{v:.4f}") for v in (row["nrms"], row["nrms_off_fold"]))
    angle = "n/a" if row["mean_angle_error_deg"] is None else f"{row['mean_angle_error_deg']:.3f}"
    print(f"  NRMS of theta {nrms} ({off} off the stretched-finger fold), mean angle error {angle} deg "
          f"({row['singular_points']} near-singular targets judged in Cartesian space only)")
    print(f"  {row['us_per_query']:.1f} us per query (batch), {100 * row['converged_fraction']:.1f} % converged")
    mw = row["multiway"]
    print("  the same network, other ways (mean / max error):")
    for key, label in (("forward_theta_to_r", "theta -> r"), ("forward_theta_to_c", "theta -> c"),
                       ("inverse_r_to_c", "r -> c"), ("pistons_c_to_r", "c -> r")):
        cells = ("n/a" if v is None else f"{v:.4f}" for v in (mw[key]["mean_error_mm"], mw[key]["max_error_mm"]))
        print(f"    {label:11s} {' / '.join(cells)} mm")
    t81 = paper["nrms_table_8_1_psom"]
    print(f"  paper (TUM finger): 3x3x3 PSOM {paper['mean_error_mm_3x3x3']} mm = {paper['relative_error_percent_3x3x3']} % "
          f"of {paper['workspace_mm']:.0f} mm" + (f"; Table 8.1 PSOM NRMS at n={args.n}: {t81}" if t81 else ""))
    if args.figure:
        print(f"  figure: {args.figure}")
    return 0


def _compare(args):
    from . import finger_eval as E

    tests = (args.test,) if args.test else E.TESTS
    t0 = time.perf_counter()
    # stderr, so that the progress shows through the many minutes of MLP training even with --json
    progress = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    rows = E.compare(args.max_n, tests, args.points, args.seed, mlp_iter=args.mlp_iter, progress=progress,
                     workers=args.workers)
    summary = summarise(rows)
    if args.json:
        print(json.dumps(finite_json({"rows": rows, "summary": summary, "seconds": time.perf_counter() - t0})))
        return 0
    for test in tests:
        print(format_table(rows, test))
        print()
    for line in summary_lines(summary):
        print(line)
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


def _key(row):
    # every method runs on both node kinds' samples: without the kind two MLP rows would share one label
    lab = f"{row['method']} {row['nodes'][:4]}"
    if row.get("local"):
        lab += f" {row['local']}^3"
    return lab


def format_table(rows, test, key="mean_error_mm", fmt="{:8.3f}"):
    """A text table: one line per method, one column per n (``key`` of each row)."""
    rs = [r for r in rows if r["test"] == test]
    ns = sorted({r["n"] for r in rs})
    rank = {"psom": 0, "local-psom": 1, "rbf": 2}
    order = sorted(rs, key=lambda r: (rank.get(r["method"], 3), r["nodes"] != "equidistant", r.get("local") or 0))
    labels = list(dict.fromkeys(_key(r) for r in order))
    cell = {(_key(r), r["n"]): r for r in rs}
    out = [f"{test} test set: mean Cartesian error (mm) | NRMS of theta, per knots per axis n",
           f"{'method':22s}" + "".join(f"{'n=' + str(n):>18s}" for n in ns)]
    for lab in labels:
        line = f"{lab:22s}"
        for n in ns:
            r = cell.get((lab, n))
            nrms = "n/a" if r is None or r["nrms"] is None else f"{r['nrms']:7.4f}"
            line += f"{'':>18s}" if r is None else f"{fmt.format(r[key]):>9s} |{nrms:>7s}"
        out.append(line)
    return "\n".join(out)


def _against_baselines(rs, nodes):
    """The 3x3x3 PSOM on ``nodes`` samples against every baseline trained on the same samples (rows of one test)."""
    ps = next((r for r in rs if r["method"] == "psom" and r["n"] == 3 and r["nodes"] == nodes), None)
    base = [r for r in rs if r["n"] == 3 and r["method"] not in ("psom", "local-psom") and r["nodes"] == nodes]
    if not (ps and base):
        return {}
    # NRMS is None where the test targets do not spread (one point): no NRMS ranking or ratio then
    with_nrms = [r for r in base if r["nrms"] is not None]
    best_nrms = min(with_nrms, key=lambda r: r["nrms"]) if with_nrms else None
    best_err = min(base, key=lambda r: r["mean_error_mm"])
    return {
        "psom_3x3x3_mean_error_mm": ps["mean_error_mm"], "psom_3x3x3_nrms": ps["nrms"],
        "psom_3x3x3_relative_error_percent": ps["relative_error_percent"],
        "best_baseline_nrms": None if best_nrms is None else {"method": best_nrms["method"], "nrms": best_nrms["nrms"]},
        "best_baseline_error": {"method": best_err["method"], "mean_error_mm": best_err["mean_error_mm"]},
        "nrms_ratio": None if best_nrms is None or not ps["nrms"] else best_nrms["nrms"] / ps["nrms"],
        "error_ratio": best_err["mean_error_mm"] / ps["mean_error_mm"],
        "baselines": sorted({r["method"] for r in base}),
    }


def summarise(rows):
    """The done-when figures of the 3x3x3 comparison and the n = 5 Chebyshev and Local PSOM checks.

    Per test set: the equidistant (the paper's) 27 samples at the top level,
    the Chebyshev 27 samples under ``chebyshev_3x3x3``; each compares the
    PSOM with every baseline trained on the same samples.
    """
    from .finger_eval import PAPER

    out = {}
    for test in sorted({r["test"] for r in rows}):
        rs = [r for r in rows if r["test"] == test]
        s = _against_baselines(rs, "equidistant")
        if s:
            s["paper_nrms_ratio"] = PAPER["nrms_ratio_3x3x3"]
        cheb = _against_baselines(rs, "chebyshev")
        if cheb:
            s["chebyshev_3x3x3"] = cheb
        ch5 = next((r for r in rs if r["method"] == "psom" and r["n"] == 5 and r["nodes"] == "chebyshev"), None)
        if ch5:
            s["chebyshev_5_relative_error_percent"] = ch5["relative_error_percent"]
        for k in (2, 3, 4):
            loc = sorted((r for r in rs if r["method"] == "local-psom" and r["local"] == k and r["nodes"] == "equidistant"),
                         key=lambda r: r["n"])
            if loc:
                s[f"local_{k}_us_per_query_by_n"] = {r["n"]: r["us_per_query"] for r in loc}
        out[test] = s
    return out


def _fmt(value, spec):
    return "n/a" if value is None else format(value, spec)


def summary_lines(summary):
    lines = []
    for test, s in summary.items():
        # an NRMS is None where the test targets do not spread (one point): printed as n/a
        if "nrms_ratio" in s:
            best = s["best_baseline_nrms"] or {"nrms": None, "method": "n/a"}
            lines.append(
                f"{test}: 3x3x3 PSOM {s['psom_3x3x3_mean_error_mm']:.2f} mm ({s['psom_3x3x3_relative_error_percent']:.2f} %), "
                f"NRMS {_fmt(s['psom_3x3x3_nrms'], '.3f')}; best baseline NRMS {_fmt(best['nrms'], '.3f')} "
                f"({best['method']}): ratio {_fmt(s['nrms_ratio'], '.1f')}x (paper {s['paper_nrms_ratio']:g}x); "
                f"error ratio {s['error_ratio']:.1f}x vs {s['best_baseline_error']['method']}")
        c = s.get("chebyshev_3x3x3")
        if c:
            best = c["best_baseline_nrms"] or {"method": "n/a"}
            lines.append(
                f"{test}: on the Chebyshev 27 samples: PSOM {c['psom_3x3x3_mean_error_mm']:.2f} mm, NRMS "
                f"{_fmt(c['psom_3x3x3_nrms'], '.3f')}; NRMS ratio {_fmt(c['nrms_ratio'], '.1f')}x vs {best['method']}, "
                f"error ratio {c['error_ratio']:.1f}x vs {c['best_baseline_error']['method']}")
        if "chebyshev_5_relative_error_percent" in s:
            lines.append(f"{test}: Chebyshev 5x5x5 PSOM relative error {s['chebyshev_5_relative_error_percent']:.3f} %")
        for k in (2, 3, 4):
            t = s.get(f"local_{k}_us_per_query_by_n")
            if t:
                lines.append(f"{test}: Local PSOM {k}^3 us/query by n: " + ", ".join(f"{n}:{v:.0f}" for n, v in t.items()))
    return lines
