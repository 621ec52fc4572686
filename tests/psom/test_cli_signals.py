"""The commands' shared ``run_main``: SIGTERM cleans up as Ctrl-C does."""

import argparse
import os
import signal
import time

from psom._cli import run_main
from psom._io import atomic_path


def _parser(command):
    parser = argparse.ArgumentParser(prog="t")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("go").set_defaults(_run=command)
    return parser


def test_sigterm_removes_the_atomic_temporary_and_exits_143(tmp_path, capsys):
    # Python's default SIGTERM ended the process at once: the hidden temporaries stayed behind
    target = tmp_path / "out.txt"

    def command(args):
        with atomic_path(target) as tmp:
            with open(tmp, "w") as f:
                f.write("half")
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler raises at the next bytecode, long before this ends
        return 0

    t0 = time.perf_counter()
    assert run_main(_parser(command), ["go"]) == 143
    assert time.perf_counter() - t0 < 4
    assert list(tmp_path.iterdir()) == []
    assert capsys.readouterr().err.strip() == "terminated"
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # restored after the command


def test_a_handler_already_installed_is_left_alone(capsys):
    seen = []
    old = signal.signal(signal.SIGTERM, lambda s, f: seen.append(s))
    try:
        def command(args):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            return 0

        assert run_main(_parser(command), ["go"]) == 0 and seen == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, old)
