"""The ``psom`` command: a thin layer over the library and its robot demos."""

from __future__ import annotations

import sys

from ._cli import OneLineParser, UsageError, build_parser, run_main

__all__ = ["main", "UsageError"]

# subcommand -> (module, one-line help); each module has add_arguments and run
COMMANDS = {
    "demo": ("psom._demo", "a short demonstration: one network mapping forward and backward"),
    "finger": ("psom.robots.finger_cli", "inverse kinematics of the hydraulic robot finger from n^3 samples"),
    "arm": ("psom.robots.arm_cli", "one network resolves a 4-DOF arm's redundancy five ways"),
}


def main(argv=None):
    return run_main(build_parser("psom", "Parameterized Self-Organizing Maps", COMMANDS, OneLineParser), argv)


if __name__ == "__main__":
    sys.exit(main())
