"""The ``grefit`` command: a thin layer over the library."""

from __future__ import annotations

import os
import sys

from psom._cli import OneLineParser, UsageError, build_parser, run_main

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


def quiet_video_logs():
    """Keep FFmpeg's and OpenCV's own log lines off stderr, beside the command's one-line error.

    OpenCV's FFmpeg backend prints "moov atom not found", "Error at MB: ..."
    when it meets an unreadable or damaged video, and OpenCV itself
    "[ERROR:0@...] ... Failed to initialize VideoWriter"; the commands report
    those failures in their own words.  OpenCV reads ``OPENCV_LOG_LEVEL`` when
    it is imported and ``OPENCV_FFMPEG_LOGLEVEL`` when it first opens a
    video, so this takes effect if called before either; a user's own
    settings (``OPENCV_LOG_LEVEL``, ``OPENCV_FFMPEG_LOGLEVEL``,
    ``OPENCV_FFMPEG_DEBUG``) are left alone.
    """
    if "OPENCV_FFMPEG_LOGLEVEL" not in os.environ and "OPENCV_FFMPEG_DEBUG" not in os.environ:
        os.environ["OPENCV_FFMPEG_LOGLEVEL"] = "-8"  # AV_LOG_QUIET
    os.environ.setdefault("OPENCV_LOG_LEVEL", "FATAL")


#: libgomp's spin count before a waiting thread sleeps, unless the user sets one (see :func:`bounded_omp_spin`)
OMP_SPINCOUNT = "1000"


def bounded_omp_spin():
    """Let torch's OpenMP threads spin only briefly before they sleep (``GOMP_SPINCOUNT``).

    By default libgomp spins 300 000 times (milliseconds) at each barrier.
    With two threads on two cores and another process busy on one of them,
    the detector's thread that spins holds the core its partner needs.
    Measured at batch 1 with a busy loop on one core: 43-55 ms a frame with
    the default, 27-31 ms with 1 000 spins; with another test run busy on
    the machine, 0.7-1.1 s against about 20 ms (``grefit evaluate --n 32``
    9 frames/s, against 31 with 10 000 spins and 67 with 1 000 or
    ``OMP_WAIT_POLICY=PASSIVE``).  On the idle machine 1 000 spins measured
    the same as the default within the noise (``tools/bench_pipeline.py``
    72-75 pairs/s either way): they still cover the hand-over between
    back-to-back parallel regions.  libgomp reads
    the variable when torch loads it, so this takes effect if called before
    torch is imported; a user's own ``GOMP_SPINCOUNT`` or ``OMP_WAIT_POLICY``
    is left alone.
    """
    if "GOMP_SPINCOUNT" not in os.environ and "OMP_WAIT_POLICY" not in os.environ:
        os.environ["GOMP_SPINCOUNT"] = OMP_SPINCOUNT


def main(argv=None):
    quiet_video_logs()
    bounded_omp_spin()
    return run_main(build_parser("grefit", "GREFIT: hand posture from fingertips in stereo video", COMMANDS, OneLineParser), argv)


if __name__ == "__main__":
    sys.exit(main())
