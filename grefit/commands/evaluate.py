"""``grefit evaluate``: end-to-end accuracy of the pipeline on rendered postures.

Renders postures (random, uniform within the limits with the coupling, or
the given ones) with the rig and palm placement, runs the pipeline from the
pixels and compares with the ground truth (:mod:`grefit.evaluation`).
``--json`` prints the summary as one JSON object with the keys
``fingertip_mean_mm fingertip_max_mm angle_mean_deg angle_max_deg
psom_stage_mean_mm psom_stage_max_mm detection_mean_px visible_fraction
frames_per_second`` plus counts, ``all_visible``, ``with_hidden`` (postures
with hidden fingertips, reported apart), ``per_finger``, ``stereo`` (the disparity source, as
``process``'s summary.json names it) and ``hand_length_mm``
(the hand rendered, whose PSOMs recover it: ``--hand-length``, default 185).
"""

from __future__ import annotations

import json
import sys

from psom._cli import UsageError, check_seed

from ..stereo import DEFAULT_STEREO_MODE, STEREO_MODES
from ._inputs import DEFAULT_HAND_LENGTH_MM, add_hand_length_argument, hand_from_args


def add_arguments(p):
    p.add_argument("--n", type=int, default=None, metavar="N", help="random postures (default 1000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--rig", metavar="RIG.yaml", help="stereo rig (default data/rig.yaml)")
    p.add_argument("--palm", metavar="PALM.json", help="palm placement (default data/palm_pose.json)")
    p.add_argument("--postures", metavar="POSTURES.json", help="evaluate these postures instead (synth format)")
    p.add_argument("--detector", choices=("cnn", "llm", "oracle"), default="cnn",
                   help="fingertip detector; oracle = the renderer's true tip pixels (default cnn)")
    p.add_argument("--mono", action="store_true", help="mono mode (random postures then follow the tendon coupling)")
    p.add_argument("--refine", type=int, default=0, metavar="N", help="analysis-by-synthesis rounds (default 0)")
    p.add_argument("--no-right-check", action="store_true",
                   help="with --stereo template: skip the right-view check of the matches")
    p.add_argument("--stereo", choices=STEREO_MODES, default=None,
                   help="disparity source: tips = the detector's tips in both views, triangulated; template = "
                        "template matching round the left tip along the epipolar line; fused = both, weighed in "
                        "one PSOM query per finger (default " + DEFAULT_STEREO_MODE + ")")
    p.add_argument("--background", choices=("plain", "noise", "clutter"), default="plain", help="render background")
    add_hand_length_argument(p, "the hand rendered and reconstructed (its PSOMs and limits)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _fmt(v, unit=""):
    return "n/a" if v is None else f"{v:.3f}{unit}"


def _hand_note(s):
    """``, hand L mm`` for a hand other than the default one (the default's line stays as it was)."""
    L = s.get("hand_length_mm")
    return "" if L is None or L == DEFAULT_HAND_LENGTH_MM else f", hand {L:g} mm"


def format_summary(s):
    """A short human-readable table of an evaluation summary."""
    lines = [
        f"postures {s['n_postures']} ({s['mode']}{', refine ' + str(s['refine']) if s.get('refine') else ''}, "
        f"detector {s['detector']}{_hand_note(s)}), tips visible in "
        f"{'the left view' if s['mode'] == 'mono' else 'both views'} "
        f"{s['n_visible_tips']}/{s['n_tips']} ({_fmt(s['visible_fraction'])}), measured {s['n_measured']}, missed {s['n_missed']}",
        f"fingertip error   mean {_fmt(s['fingertip_mean_mm'], ' mm')}   max {_fmt(s['fingertip_max_mm'], ' mm')}",
        f"angle error       mean {_fmt(s['angle_mean_deg'], ' deg')}   max {_fmt(s['angle_max_deg'], ' deg')}",
        f"PSOM stage        mean {_fmt(s['psom_stage_mean_mm'], ' mm')}   max {_fmt(s['psom_stage_max_mm'], ' mm')}"
        f"   ({s['n_psom_tips']} true 3-D tips)",
        f"detection         mean {_fmt(s['detection_mean_px'], ' px')}",
        f"throughput        {_fmt(s['frames_per_second'], ' frames/s')} (detect + stereo + PSOM)",
        f"with hidden tips  {s['with_hidden']['n_postures']} postures, {s['with_hidden']['n_hidden_tips']} hidden tips "
        f"(their visible tips: mean {_fmt(s['with_hidden']['fingertip_mean_mm'], ' mm')})",
    ]
    return "\n".join(lines)


#: degrees a given posture may stray from the coupling the PSOMs assume before the note names it
COUPLING_NOTE_TOL_DEG = 1.0


def _note_uncoupled(angles, hand, mono, path):
    """A note on stderr naming the given postures the posture PSOMs cannot recover.

    The PSOMs map a fingertip to angles under the hand's coupling (DIP = 2/3
    PIP, thumb IP from MCP; in mono mode also the tendon coupling of the two
    flexions): a posture off it has no exact answer, so its errors are large
    by construction, not by a fault of the measurement.
    """
    import numpy as np

    from ..posture import mono_couple

    expected = hand.couple(mono_couple(angles, hand.limits_deg) if mono else angles)
    off = np.flatnonzero(np.max(np.abs(expected - angles), axis=-1) > COUPLING_NOTE_TOL_DEG)
    if len(off):
        which = ", ".join(str(int(i)) for i in off[:5]) + (", ..." if len(off) > 5 else "")
        coupling = "mono mode's tendon coupling" if mono else "the coupling (DIP = 2/3 PIP, thumb IP from MCP)"
        print(f"grefit evaluate: note: {len(off)} of {len(angles)} postures of {path} do not follow {coupling} "
              f"that the posture PSOMs assume (postures {which}): expect large errors there, in the PSOM stage too "
              f"(a tip off the coupling is refused, and its digit falls back to the rest posture)", file=sys.stderr)


def _note_few_measured(s):
    """A note on stderr where no tip was visible, or few of the visible ones were measured.

    The means are then over a few tips only (an independent review: a palm
    turned 60 deg, beyond the detector's training, read 1.15 mm from 12 of
    553 visible tips without a word).
    """
    from ._inputs import FEW_MEASURED

    views = "the left view" if s["mode"] == "mono" else "both views"
    if s["n_visible_tips"] == 0:
        print(f"grefit evaluate: note: no fingertip is visible in {views} in any posture: does the hand lie "
              f"outside the views (check --rig and --palm)?", file=sys.stderr)
    elif s["n_measured"] == 0:
        print(f"grefit evaluate: note: none of the {s['n_visible_tips']} visible tips was measured: no fingertip "
              f"or angle figure (is the rig or palm placement far from the detector's training?)", file=sys.stderr)
    elif s["n_measured"] < FEW_MEASURED * s["n_visible_tips"]:
        print(f"grefit evaluate: note: only {s['n_measured']} of the {s['n_visible_tips']} visible tips were "
              f"measured: the figures describe those few (is the rig or palm placement far from the detector's "
              f"training, or the hand mostly closed?)", file=sys.stderr)


def run(args):
    import numpy as np

    from ..evaluation import evaluate_postures, random_test_postures
    from ..render import RenderError, RenderStyle
    from ._inputs import check_mode_options, check_stereo_rig, load_palm_pose, load_postures_json, load_rig, note_detector_hand, note_detector_size, note_radians

    check_seed(args.seed)
    hand = hand_from_args(args)
    rig, palm = load_rig(args.rig), load_palm_pose(args.palm)
    if not args.mono:
        check_stereo_rig(rig, args.rig)
    check_mode_options(args)
    if args.postures:
        angles = load_postures_json(args.postures, hand)
    else:
        args.n = 1000 if args.n is None else args.n
        if args.n <= 0:
            raise UsageError(f"--n must be positive, got {args.n}")
        try:
            angles = random_test_postures(args.n, args.seed, hand, mono=args.mono)
        except MemoryError as e:  # the postures are drawn up front: an --n far too large (a typing slip)
            raise UsageError(f"--n {args.n}: {e}") from None
    # notes only once every check passed: a user's mistake stays one line on stderr
    note_detector_size(rig, args.detector)
    note_detector_hand(hand, args.detector)
    if args.postures and args.n is not None:  # the file decides; say so rather than drop the option silently
        print(f"grefit evaluate: note: --n {args.n} is ignored: every posture of {args.postures} is evaluated",
              file=sys.stderr)
    if args.postures:
        note_radians(np.asarray(angles), args.postures)
        _note_uncoupled(np.asarray(angles), hand, args.mono, args.postures)
    style = RenderStyle(background=args.background, seed=args.seed)
    try:
        summary = evaluate_postures(np.asarray(angles), rig, palm, detector=args.detector, mono=args.mono,
                                    style=style, progress=not args.quiet, hand=hand,
                                    pipeline_options={"refine": args.refine,
                                                      "right_check": not args.no_right_check,
                                                      "stereo_mode": args.stereo})
    except FileNotFoundError as e:
        raise UsageError(f"detector: {e}") from None
    except RenderError as e:
        raise UsageError(str(e)) from None
    summary["hand_length_mm"] = hand.hand_length_mm
    _note_few_measured(summary)
    # what the figures came from: a saved summary is traceable to its rig and postures
    summary["inputs"] = {"postures": args.postures, "n": None if args.postures else args.n,
                         "seed": args.seed, "rig": args.rig or "data/rig.yaml",
                         "palm": args.palm or "data/palm_pose.json", "background": args.background}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0
