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
import signal
import sys
import tempfile
import threading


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


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread: the commands clean up as they do for Ctrl-C.

    Python's default for SIGTERM ends the process at once, so the hidden
    temporaries of an atomic write stayed behind and ``grefit process`` kept
    no checkpoint of its last chunk.
    """


def _catch_sigterm():
    """Turn SIGTERM into :class:`Terminated` for this process; return a function that restores the old handler.

    Only where SIGTERM has its default action (a handler the user or a host
    program installed is left alone) and only in the main thread.  A child
    process that inherits the handler (a fork) takes the default action.
    """
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        return lambda: None
    pid = os.getpid()

    def handler(signum, frame):
        if os.getpid() != pid:  # a forked worker: end as the default would
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise Terminated()

    signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, signal.SIG_DFL)


def run_main(parser, argv=None):
    """Parse ``argv`` and run the chosen command; return its exit status.

    Ctrl-C gives "interrupted" and status 130, SIGTERM "terminated" and 143
    (the shells' 128 + signal number), each after the command's clean-up.
    """
    args = parser.parse_args(argv)
    restore = _catch_sigterm()
    try:
        return int(args._run(args) or 0)
    except UsageError as e:
        print(f"{parser.prog} {args.command}: error: {e}", file=sys.stderr)
        return 2
    except Terminated:
        print("terminated", file=sys.stderr)
        return 128 + int(signal.SIGTERM)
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
    finally:
        restore()
