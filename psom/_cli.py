"""Shared plumbing of the ``psom`` and ``grefit`` commands.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; a user error raises :class:`UsageError`: one line on
stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import tempfile


class UsageError(Exception):
    """A user's mistake: printed as one line, exit status 2."""


def check_seed(seed, option="--seed"):
    """UsageError unless ``seed`` is a non-negative integer (numpy's generators take no others)."""
    if seed < 0:
        raise UsageError(f"{option} must be non-negative, got {seed}")
    return seed


def finite_json(obj):
    """``obj`` with every non-finite float replaced by None, so that the JSON printed is standard JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    return obj


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line on stderr (exit status 2), like :class:`UsageError`'s.

    ``--help`` still prints the full usage; only the error path drops it.
    Subparsers made by :meth:`add_subparsers` are of this class too.
    """

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def check_figure(path, force=False, option="--figure"):
    """UsageError unless ``path`` names a .png file that can be written (checked before any work is done).

    An existing file is overwritten only with ``force`` (the commands' ``--force``).
    """
    if not path.lower().endswith(".png"):
        raise UsageError(f"{option} must name a .png file, got {path!r}")
    if os.path.isdir(path):
        raise UsageError(f"{option}: {path!r} is a directory, not a file")
    if os.path.exists(path) and not force:
        raise UsageError(f"{option}: {path!r} exists (use --force to overwrite)")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        what = "is a file, not a folder" if os.path.exists(folder) else "does not exist"
        raise UsageError(f"{option}: folder {folder} {what}")
    if not os.access(folder, os.W_OK | os.X_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise UsageError(f"{option}: {path!r} is not writable")
    try:  # os.access says yes to root and knows nothing of read-only mounts: try the folder itself
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise UsageError(f"{option}: folder {folder} is not writable ({e.strerror or type(e).__name__})") from None
    return path


def build_parser(prog, description, commands, parser_class=argparse.ArgumentParser):
    """An argparse parser with one subparser per importable command module.

    ``parser_class`` (e.g. :class:`OneLineParser`) is used for the parser and its subparsers.
    """
    parser = parser_class(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (modname, help_) in commands.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name != modname:
                raise
            continue
        p = sub.add_parser(name, help=help_, description=help_)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def run_main(parser, argv=None):
    """Parse ``argv`` and run the chosen command; return its exit status."""
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except UsageError as e:
        print(f"{parser.prog} {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``... | head``): not an error of ours
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
