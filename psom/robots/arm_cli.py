"""``psom arm``: one 5x5x5x5 PSOM resolves a 4-DOF arm's redundancy five ways.

Tracks a slanted ellipse with the arm tip in each mode (lazy, angle, coupled,
flat, top), each soft goal with fixed and with decaying weights, beside a
damped-least-squares inverse kinematics with null-space projection of the same
goal; reports the errors on the exact forward kinematics of the returned
angles.  Lengths in metres, angles in degrees (``c8`` in rad^2).
"""

from __future__ import annotations

import json
import sys

from .._cli import UsageError, check_figure, finite_json
from . import arm

MODE_CHOICES = arm.MODES + ("all",)
SCHEDULE_CHOICES = arm.SCHEDULES + ("both",)


#: angle mode's joint and angle (degrees) unless --joint / --angle say otherwise
DEFAULT_JOINT, DEFAULT_ANGLE = "4", "75"


def add_arguments(parser):
    parser.add_argument("--mode", default="all", metavar="|".join(MODE_CHOICES),
                        help="which redundancy resolution to run (default: all)")
    parser.add_argument("--schedule", default="both", metavar="|".join(SCHEDULE_CHOICES),
                        help="soft-goal weights fixed, decaying to 0 during the search, or both (default: both)")
    parser.add_argument("--points", default="120", metavar="N", help="points on the ellipse (default 120, at least 8)")
    parser.add_argument("--joint", metavar="J", help="angle mode: the given joint, 2, 3 or 4 (default 4)")
    parser.add_argument("--angle", metavar="DEG", help="angle mode: its angle in degrees (default 75)")
    parser.add_argument("--nodes", default="chebyshev", metavar="|".join(arm.NODE_KINDS),
                        help="node placement per joint axis (default chebyshev)")
    parser.add_argument("--no-baseline", action="store_true", help="skip the damped-least-squares baseline")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--figure", metavar="PNG", help="write a stroboscopic figure of every run to PNG")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --figure file")


def _choice(value, choices, name):
    if value not in choices:
        raise UsageError(f"--{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


def _number(value, name, kind=float):
    try:
        return kind(value)
    except ValueError:
        raise UsageError(f"--{name} must be {'an integer' if kind is int else 'a number'}, got {value!r}") from None


def _parse(args):
    mode = _choice(args.mode, MODE_CHOICES, "mode")
    schedule = _choice(args.schedule, SCHEDULE_CHOICES, "schedule")
    nodes = _choice(args.nodes, arm.NODE_KINDS, "nodes")
    points = _number(args.points, "points", int)
    if not 8 <= points <= 100_000:
        raise UsageError(f"--points must lie in 8..100000, got {points}")
    given = [f"--{name}" for name in ("joint", "angle") if getattr(args, name) is not None]
    if mode not in ("angle", "all") and given:  # they were checked, and then dropped without a word
        print(f"psom arm: note: {' and '.join(given)} appl{'y' if len(given) > 1 else 'ies'} to angle mode only: "
              f"ignored in {mode} mode",
              file=sys.stderr)
        args.joint = args.angle = None
    joint = _number(DEFAULT_JOINT if args.joint is None else args.joint, "joint", int)
    if joint not in (2, 3, 4):
        raise UsageError(f"--joint must be 2, 3 or 4, got {joint}")
    angle = _number(DEFAULT_ANGLE if args.angle is None else args.angle, "angle")
    lo, hi = arm._ranges_deg()[joint - 1]
    if not lo <= angle <= hi:  # the value as given: 100.0001 read "100" beside the limit 100
        raise UsageError(f"--angle {args.angle or DEFAULT_ANGLE} lies outside theta{joint}'s range [{lo:g}, {hi:g}] deg")
    figure = args.figure
    if figure is not None:
        check_figure(figure, args.force)
    if mode == "lazy" and schedule != "both":  # lazy mode has no soft goal to schedule (both: the default)
        print(f"psom arm: note: lazy mode has no soft goal, --schedule {schedule} does not apply (schedule: none)",
              file=sys.stderr)
    modes = arm.MODES if mode == "all" else (mode,)
    schedules = arm.SCHEDULES if schedule == "both" else (schedule,)
    return modes, schedules, points, joint, angle, nodes, figure


def _residual(value, unit):
    if value is None:
        return "-"
    return f"{value:.4f} {unit}" if unit == "rad^2" else f"{value:.2f} {unit}"


def _print_table(report):
    net = report["network"]
    print(f"arm: links {report['arm']['links']} m, reach {report['arm']['reach']:.2f} m; "
          f"PSOM {'x'.join(map(str, net['shape']))} ({net['nodes']} nodes), "
          f"FK approximation {1e3 * net['fk_error_mean']:.2f} mm mean, {1e3 * net['fk_error_max']:.2f} mm max")
    print(f"path: ellipse of {report['path']['points']} points; errors on the exact kinematics of the returned angles")
    print(f"{'mode':8s} {'schedule':10s} {'mean err':>9s} {'% reach':>8s} {'max err':>9s} "
          f"{'goal residual':>14s} {'where attainable':>22s} {'travel':>8s} {'ms/pt':>6s}")
    for row in report["modes"] + report["baseline"]:
        unit = row["secondary_unit"]
        feas = "-" if row.get("feasible_fraction") is None else "attainable nowhere"
        if row.get("secondary_residual_feasible") is not None:
            feas = f"{_residual(row['secondary_residual_feasible'], unit)} ({100 * row['feasible_fraction']:.0f}% pts)"
        print(f"{row['mode']:8s} {row['schedule']:10s} {1e3 * row['mean_position_error']:6.3f} mm "
              f"{100 * row['mean_position_error_fraction']:7.3f}% {1e3 * row['max_position_error']:6.2f} mm "
              f"{_residual(row['secondary_residual'], unit):>14s} {feas:>22s} "
              f"{row['joint_travel']:4.0f} deg {row['ms_per_point']:6.1f}")
    for row in report["modes"] + report["baseline"]:
        if "lazy_feasible_residuals" in row:
            print(f"lazy ({row['schedule']}) where each goal is attainable: "
                  + ", ".join(f"{m} {v:.4g}" for m, v in row["lazy_feasible_residuals"].items()))


def run(args):
    modes, schedules, points, joint, angle, nodes, figure = _parse(args)
    report, tracks, path = arm.experiment(modes, schedules, points, joint, angle, nodes,
                                          baseline=not args.no_baseline)
    if figure is not None:
        from .arm_plot import report_figure

        report_figure(report, tracks, path, figure)
        report["figure"] = figure
    if args.json:
        print(json.dumps(finite_json(report)))
    else:
        _print_table(report)
        if figure is not None:
            print(f"figure: {figure}")
    return 0
