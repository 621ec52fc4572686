"""Write data/sample_postures.json: the named gestures of grefit.synth.GESTURES.

The file is in the postures format that ``grefit synth --postures`` and
``grefit evaluate --postures`` read: a JSON list of objects mapping joint
names to degrees; each object also carries its gesture's ``name`` (ignored by
the readers).  All 20 joints are written, the coupled DIP and thumb IP angles
included, rounded to 0.001 degrees.

Usage: python tools/make_sample_postures.py [--out data/sample_postures.json] [--force]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from grefit.hand import JOINT_NAMES  # noqa: E402
from grefit.rig import atomic_write  # noqa: E402
from grefit.synth import GESTURES  # noqa: E402

DEFAULT_OUT = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "data", "sample_postures.json"))


def sample_postures():
    """The gestures as a list of ``{"name": ..., joint: degrees}`` dicts, in GESTURES order."""
    return [{"name": name, **{j: round(float(a), 3) for j, a in zip(JOINT_NAMES, angles)}}
            for name, angles in GESTURES.items()]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=DEFAULT_OUT, help="output JSON (default data/sample_postures.json)")
    p.add_argument("--force", action="store_true", help="replace an existing file that differs")
    args = p.parse_args(argv)
    from tools._figures import check_out_file

    check_out_file(p, args.out, True, (".json",))  # a folder or a file where a folder should be; --force below
    text = json.dumps(sample_postures(), indent=1) + "\n"
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    if os.path.exists(args.out):
        with open(args.out) as fh:
            if fh.read() == text:
                print(f"{args.out} is up to date")
                return 0
        if not args.force:
            print(f"make_sample_postures: {args.out} exists and differs; pass --force to replace it", file=sys.stderr)
            return 2
    atomic_write(args.out, lambda tmp: Path(tmp).write_text(text))
    print(f"wrote {len(GESTURES)} postures to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
