"""The ``grefit`` command: a thin layer over the library."""

from __future__ import annotations

import sys

from psom._cli import UsageError, build_parser, run_main

__all__ = ["main", "UsageError"]

# subcommand -> (module, one-line help); each module has add_arguments and run
COMMANDS = {
    "hand": ("grefit.commands.hand", "describe the kinematic hand model"),
    "synth": ("grefit.commands.synth", "write synthetic stereo video with ground truth"),
    "render": ("grefit.commands.render", "render a sequence of postures to video"),
    "detect-eval": ("grefit.commands.detect_eval", "evaluate the fingertip detectors on held-out renders"),
    "process": ("grefit.commands.process", "stereo video in, 20 joint angles per frame out"),
    "evaluate": ("grefit.commands.evaluate", "end-to-end accuracy on rendered postures"),
    "demo": ("grefit.commands.demo", "synthesise a clip, process it, write out/demo/"),
}


def main(argv=None):
    return run_main(build_parser("grefit", "GREFIT: hand posture from fingertips in stereo video", COMMANDS), argv)


if __name__ == "__main__":
    sys.exit(main())
