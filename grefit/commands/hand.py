"""``grefit hand``: the kinematic hand model, as text or JSON; optional mesh export."""

from __future__ import annotations

import json
import sys

from psom._cli import UsageError

from ._inputs import add_hand_length_argument, hand_from_args


def add_arguments(p):
    p.add_argument("--json", action="store_true", help="print joints, limits and segment lengths as JSON")
    add_hand_length_argument(p, "the hand described (and exported)")
    p.add_argument("--export", metavar="MESH", help="also write the posed mesh (.glb or .obj)")
    p.add_argument("--gesture", metavar="NAME", help="posture of the exported mesh (default open)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --export file")


def run(args):
    hand = hand_from_args(args)
    if args.gesture is not None:  # a misspelt name is an error with or without --export
        _gesture(args.gesture)
    desc = hand.describe()
    if args.export:
        _export(args, hand)
    elif args.gesture is not None:  # it poses the exported mesh only: say so rather than drop it silently
        print(f"grefit hand: note: --gesture {args.gesture} is ignored without --export", file=sys.stderr)
    if args.json:
        print(json.dumps(desc, indent=2))
        return 0
    print(f"kinematic hand, length {hand.hand_length_mm:g} mm: 16 segments, 20 joints (degrees)")
    for j in desc["joints"]:
        print(f"  {j['name']:<18} {j['min_deg']:7.1f} .. {j['max_deg']:6.1f}")
    print("segment lengths (mm):")
    for f, segs in desc["segments"].items():
        print(f"  {f:<7} " + "  ".join(f"{k} {v * 1000:.1f}" for k, v in segs.items()))
    c = desc["coupling"]
    print(f"coupling: DIP = {c['dip_per_pip']:.3f} x PIP, thumb IP = {c['thumb_ip_per_mcp']:g} x MCP")
    return 0


def _export(args, hand):
    from pathlib import Path

    from ..mesh import export_mesh
    from ..synth import GESTURES
    from ._inputs import check_writable

    gesture = _gesture("open" if args.gesture is None else args.gesture)  # not `or`: "" is no gesture, not the default
    path = Path(args.export)
    if path.suffix.lower() not in (".glb", ".obj"):
        raise UsageError(f"--export must end in .glb or .obj, got {path.name!r}")
    if not path.parent.is_dir():
        raise UsageError(f"folder does not exist: {path.parent}")
    check_writable([path], args.force)
    try:
        export_mesh(path, GESTURES[gesture], hand=hand)
    except OSError as e:  # a full disk or a folder that takes no files: written atomically, so nothing is left
        why = e.strerror or str(e)  # psom's atomic write already names the path
        raise UsageError(why if why.startswith("cannot write") else f"cannot write {path}: {why}") from None


def _gesture(name):
    """``name`` if it is one of :data:`grefit.synth.GESTURES`, else a UsageError listing them."""
    from ..synth import GESTURES

    if name not in GESTURES:
        raise UsageError(f"unknown gesture {name!r}; known: {', '.join(sorted(GESTURES))}")
    return name
