"""Reading the user's files for the ``grefit`` commands: one-line errors (UsageError)."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import sys
from pathlib import Path

import numpy as np

from psom._cli import UsageError

from .._json import JsonObject, repeated_names
from ..hand import JOINT_NAMES, N_JOINTS, HandModel


#: the hand lengths (mm) ``--hand-length`` accepts: wrist crease to the middle fingertip, a small child's
#: hand to well beyond the largest adult's (the default 185 mm is :class:`~grefit.hand.HandModel`'s)
HAND_LENGTH_RANGE_MM = (100.0, 300.0)
DEFAULT_HAND_LENGTH_MM = 185.0


def add_hand_length_argument(p, what="the hand"):
    """Add ``--hand-length MM`` (default 185, the :class:`~grefit.hand.HandModel` default) to parser ``p``."""
    lo, hi = HAND_LENGTH_RANGE_MM
    p.add_argument("--hand-length", type=float, default=DEFAULT_HAND_LENGTH_MM, metavar="MM",
                   help=f"length of {what}, wrist crease to the middle fingertip, mm ({lo:g}..{hi:g}; default "
                        f"{DEFAULT_HAND_LENGTH_MM:g}); the segments scale with it")


def hand_from_args(args):
    """The :class:`~grefit.hand.HandModel` of ``args.hand_length``; UsageError outside :data:`HAND_LENGTH_RANGE_MM`."""
    L = float(getattr(args, "hand_length", DEFAULT_HAND_LENGTH_MM))
    lo, hi = HAND_LENGTH_RANGE_MM
    if not np.isfinite(L) or L <= 0:
        raise UsageError(f"--hand-length must be a finite, positive number of millimetres, got {L!r}")
    if not lo <= L <= hi:
        raise UsageError(f"--hand-length must lie in {lo:g}..{hi:g} mm (wrist crease to the middle fingertip), "
                         f"got {L!r}")
    return HandModel(L)


#: the largest image side (pixels) a rig file may give: Mesa's largest framebuffer, and beyond any camera's
#: sensor; a larger one (a typing slip: 64000 for 640) would fail deep in the renderer or in OpenCV's
#: rectification maps (tens of GB) instead
MAX_IMAGE_SIDE = 16384


#: below this share of the visible fingertips measured, process and evaluate say so in a note
FEW_MEASURED = 1 / 3


#: the frame rates the commands write: OpenCV's mp4v writer fails to open at 0.001 frames/s and below
FPS_RANGE = (0.01, 1000.0)


def check_fps(fps):
    """UsageError unless ``fps`` (``--fps``) lies in :data:`FPS_RANGE`; checked before any work is done."""
    lo, hi = FPS_RANGE
    if not (lo <= fps <= hi):  # also refuses nan
        raise UsageError(f"--fps must lie in [{lo:g}, {hi:g}], got {fps!r}")
    return fps


def check_mode_options(args):
    """``--refine``, ``--stereo`` and ``--no-right-check`` against ``--mono`` and each other (process, evaluate).

    An option the chosen mode does not use is refused rather than ignored;
    ``args.stereo`` (None where not given) is set to the default mode.
    """
    from ..stereo import DEFAULT_STEREO_MODE

    if args.refine < 0:
        raise UsageError(f"--refine must not be negative, got {args.refine}")
    if args.refine and args.mono:
        raise UsageError("--refine refines stereo measurements; it does not apply with --mono")
    if args.mono and args.stereo is not None:
        raise UsageError(f"--stereo {args.stereo} chooses how two views are matched; it does not apply with --mono")
    args.stereo = DEFAULT_STEREO_MODE if args.stereo is None else args.stereo
    if args.no_right_check and (args.mono or args.stereo != "template"):
        raise UsageError("--no-right-check turns off the right-view check of --stereo template's matches; "
                         f"it does not apply with {'--mono' if args.mono else '--stereo ' + args.stereo}")


def load_rig(path=None):
    """The rig at ``path`` (default ``data/rig.yaml``); bad files, or sides over :data:`MAX_IMAGE_SIDE`, raise UsageError."""
    from ..rig import DEFAULT_RIG_PATH, StereoRig

    try:
        rig = StereoRig.load(path or DEFAULT_RIG_PATH)
    except (OSError, ValueError) as e:
        raise UsageError(f"rig: {e}") from None
    if max(rig.image_size) > MAX_IMAGE_SIDE:
        raise UsageError(f"rig: {path or DEFAULT_RIG_PATH}: the image size {rig.width}x{rig.height} is larger than "
                         f"{MAX_IMAGE_SIDE} pixels on a side")
    return rig


def check_stereo_rig(rig, path=None):
    """UsageError unless the stereo stage can use ``rig``: its right camera must lie to the right of the left one.

    (After rectification the right camera's centre must be on the left camera's
    ``+x`` side: ``T`` of ``X_right = R X_left + T`` points along ``-x``.)  A
    rig with the cameras swapped, or one above the other, is refused here with
    one line rather than deep in :class:`grefit.stereo.TipStereo`.
    """
    from ..rig import DEFAULT_RIG_PATH
    from ..stereo import TipStereo

    try:
        TipStereo(rig, fallback_half=None)
    except ValueError as e:
        t = ", ".join(f"{v:g}" for v in rig.T)
        c = rig.camera_center("right")
        hint = "are the two cameras swapped?" if abs(c[0]) >= abs(c[1]) else "the cameras must sit side by side"
        raise UsageError(f"rig: {path or DEFAULT_RIG_PATH}: {e}; T = [{t}] m (X_right = R X_left + T): "
                         f"{hint}") from None
    return rig


def note_detector_size(rig, detector):
    """A note on stderr where the views differ in size from the renders the detectors were trained on.

    The committed detectors learnt fingertips in 640×480 views of the default
    rig (a hand about 35 cm away); other sizes change the hand's scale in
    pixels (the CNN resizes such views to the trained width; the LLM's finer
    levels do not), and far smaller views may find no hand at all.  Views smaller
    than the detector's crops (:func:`detector_min_side`) raise UsageError:
    the detector could not run on them at all.
    """
    from ..detect.common import TRAINED_SIZE as trained

    side = detector_min_side(detector)
    if side and min(rig.image_size) < side:
        raise UsageError(f"the {detector} detector needs views of at least {side}x{side} pixels (its crops), but "
                         f"the rig's are {rig.image_size[0]}x{rig.image_size[1]}")
    if detector in ("cnn", "llm") and tuple(rig.image_size) != trained:
        from ..detect.cnn import RESCALE_TOL

        if detector == "llm":
            how = "expect lower accuracy, or no hand found in much smaller ones"
        elif abs(rig.image_size[0] / trained[0] - 1.0) <= RESCALE_TOL:  # the CNN resizes only beyond this
            how = f"they are detected as they are (the width is within {RESCALE_TOL:.0%} of the trained one)"
        else:
            how = f"they are detected resized to {trained[0]} pixels wide (the default rig's field of view assumed)"
        print(f"note: the {detector} detector was trained on {trained[0]}x{trained[1]} views; these are "
              f"{rig.image_size[0]}x{rig.image_size[1]}: {how}", file=sys.stderr)


def note_detector_hand(hand, detector):
    """A note on stderr where the hand is longer or shorter than the detectors learnt fingertips on.

    The committed detectors were trained on renders of the default 185 mm
    hand; outside :data:`~grefit.detect.common.TRAINED_HAND_RANGE_MM` the
    CNN's pixel error grows and fewer tips pass the stereo checks.
    """
    from ..detect.common import TRAINED_HAND_RANGE_MM

    lo, hi = TRAINED_HAND_RANGE_MM
    L = hand.hand_length_mm
    if detector in ("cnn", "llm") and not lo <= L <= hi:
        print(f"note: the {detector} detector was trained on the {DEFAULT_HAND_LENGTH_MM:g} mm hand; at {L:g} mm "
              f"(outside {lo:g}..{hi:g}) expect larger fingertip errors and fewer tips measured", file=sys.stderr)


def detector_min_side(detector):
    """The smallest image side (pixels) the named detector runs on (its crops must fit); 0 for others."""
    if detector == "cnn":
        from ..detect.cnn import CROP, MID_CROP

        return max(CROP, 2 * MID_CROP)  # the sides CNNDetector.detect checks
    if detector == "llm":
        from ..detect.hierarchy import L1_CROP

        return 2 * L1_CROP  # LLMDetector.detect's check
    return 0


def load_palm_pose(path=None):
    """The palm pose at ``path`` (default ``data/palm_pose.json``); bad files raise UsageError."""
    from ..rig import DEFAULT_PALM_POSE_PATH, PalmPose

    try:
        pose = PalmPose.load(path or DEFAULT_PALM_POSE_PATH)
    except (OSError, ValueError) as e:
        raise UsageError(f"palm pose: {e}") from None
    if not pose.t[2] > 0:
        raise UsageError(f"palm pose: {path or DEFAULT_PALM_POSE_PATH}: the palm lies behind the left camera "
                         f"(t z = {pose.t[2]:g} m); it must be in front of it (t z > 0)")
    return pose


def posture_from_mapping(mapping, where, hand=None):
    """One (20,) posture from ``{joint name: degrees}`` (:meth:`HandModel.angles_from_dict`), within the limits."""
    hand = hand or HandModel()
    if not isinstance(mapping, dict):
        raise UsageError(f"{where}: expected an object mapping joint names to degrees")
    try:
        a = hand.angles_from_dict(mapping)
    except KeyError as e:
        raise UsageError(f"{where}: {e.args[0]}") from None
    except ValueError as e:
        raise UsageError(f"{where}: {e}") from None
    # after angles_from_dict: a misspelt joint name gets its nearest name there
    numbers = [v for v in mapping.values() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if not any(k in JOINT_NAMES for k in mapping) and (
            any(isinstance(k, str) and k.strip().isdigit() for k in mapping) or len(numbers) >= 4
            or any(isinstance(v, list) and len(v) >= 4 for v in mapping.values())):
        # {"0": 30, ...} or {"angles": [...]}: angles under no joint name were read as the flat open hand;
        # an open hand with a label or a frame number ({"name": "open", "frame": 0}) is one
        shown = ", ".join(repr(k) for k in list(mapping)[:3]) + (", ..." if len(mapping) > 3 else "")
        raise UsageError(f"{where}: no joint name among its keys ({shown}); expected names such as "
                         f"{JOINT_NAMES[0]!r} (grefit hand --json lists them)")
    check_limits(a, where, hand)
    return a


def check_limits(a, where, hand):
    """UsageError naming the first joint of ``a`` (20,) outside its limits."""
    outside = hand._outside_limits(a)
    if outside:
        raise UsageError(f"{where}: {outside}")


def load_postures_json(path, hand=None):
    """(N, 20) degrees from a JSON list of ``{joint name: degrees}`` objects."""
    path = Path(path)
    try:  # -sig: an editor's byte-order mark
        data = json.loads(path.read_text(encoding="utf-8-sig"), object_pairs_hook=JsonObject)
    except FileNotFoundError:
        raise UsageError(f"postures file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"cannot read postures file {path}: {e}") from None
    except (json.JSONDecodeError, RecursionError) as e:  # RecursionError: lists nested too deep for json
        raise UsageError(f"{path}: invalid JSON ({e})") from None
    if not isinstance(data, list) or not data:
        raise UsageError(f"{path}: expected a non-empty JSON list of posture objects")
    for i, p in enumerate(data):
        if getattr(p, "repeated", None):
            raise UsageError(f"{path}: posture {i}: {p.repeated[0]} appears more than once")
    return np.stack([posture_from_mapping(p, f"{path}: posture {i}", hand) for i, p in enumerate(data)])


def note_radians(angles, path):
    """A note on stderr where every angle of ``angles`` (N, 20) lies within ±π but not all are 0.

    The files hold degrees; radians pass the limits check (they are small
    degrees) and give a nearly open hand without a word, so a file that looks
    like radians is named, and used as given.  (The commands call it once
    their checks passed: a user's mistake stays one line on stderr.)
    """
    peak = float(np.max(np.abs(angles)))
    if 0 < peak <= np.pi:
        print(f"note: {path}: every angle lies within ±{np.pi:.4g} (largest {peak:g}): the angles are read as "
              "degrees (a nearly open hand looks so too); if they are radians, multiply by 180/pi", file=sys.stderr)


def load_angles_csv(path, hand=None):
    """Frames and (N, 20) degrees from a CSV with a ``frame`` column and the 20 joint columns.

    Rows are returned sorted by ``frame``.
    """
    path = Path(path)
    hand = hand or HandModel()
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:  # -sig: a spreadsheet's byte-order mark
            reader = csv.DictReader(fh)
            header = [h.strip() for h in (reader.fieldnames or [])]
            rows = [(reader.line_num, r) for r in reader]  # the file's line: DictReader skips blank lines
    except FileNotFoundError:
        raise UsageError(f"angles file not found: {path}") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise UsageError(f"cannot read angles CSV {path}: {e}") from None
    repeated = repeated_names(c for c in header if c)  # blank ones (trailing commas) are ignored
    if repeated:  # DictReader would keep the last of two like-named columns and drop the first silently
        raise UsageError(f"{path}: column {repeated[0]} appears more than once")
    missing = [c for c in ("frame",) + JOINT_NAMES if c not in header]
    unknown = [c for c in header if c not in ("frame",) + JOINT_NAMES]
    if missing:  # a misspelt joint shows as both: name the unknown columns beside the missing ones
        also = f" (unknown column(s): {', '.join(unknown)})" if unknown else ""
        raise UsageError(f"{path}: missing column(s): {', '.join(missing)}{also}")
    if not rows:
        raise UsageError(f"{path}: no rows")
    frames, angles = [], np.zeros((len(rows), N_JOINTS))
    for i, (line, row) in enumerate(rows):
        where = f"{path}: line {line}"
        # csv.DictReader keeps a ragged row: surplus values under None, absent ones as None
        if None in row or None in row.values():
            n = len(row) - (None in row) + len(row.get(None) or ()) - sum(v is None for v in row.values())
            raise UsageError(f"{where}: {n} values for the {len(header)} columns of the header")
        row = {k.strip(): v for k, v in row.items()}
        try:
            frame = float(row["frame"])
            angles[i] = [float(row[n]) for n in JOINT_NAMES]
        except (TypeError, ValueError):
            raise UsageError(f"{where}: non-numeric value") from None
        if not (np.isfinite(frame) and frame == int(frame) and frame >= 0):
            raise UsageError(f"{where}: frame must be a whole number >= 0, got {row['frame'].strip()}")
        frames.append(int(frame))
        if not np.all(np.isfinite(angles[i])):
            raise UsageError(f"{where}: non-finite angle")
        check_limits(angles[i], where, hand)
    order = np.argsort(frames, kind="stable")
    frames = np.asarray(frames)[order]
    repeated = frames[1:][np.diff(frames) == 0]
    if repeated.size:
        raise UsageError(f"{path}: frame {int(repeated[0])} appears more than once")
    if unknown:  # every joint is there: other columns (a time, a label) are left alone; noted once the rows passed
        print(f"note: {path}: ignoring column(s) {', '.join(unknown)}", file=sys.stderr)
    note_radians(angles, path)
    return frames, angles[order]


def make_out_dir(path):
    """Create the output folder ``path`` (and its parents); UsageError where that is not possible."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create the output folder {path}: {e.strerror or e}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write into the output folder {path}")
    return path


@contextlib.contextmanager
def out_dir_lock(path):
    """Hold the output folder ``path`` for this run: UsageError if another run holds it.

    An advisory ``flock`` on the folder itself: the kernel releases it when
    the holder ends, however it ends, so no lock file is left behind.  Two
    runs into one folder shared its checkpoint, and the second died with a
    traceback when the first removed it at its end.
    """
    import fcntl

    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UsageError(f"{path} is being written by another run (let it finish, or give another --out)") from None
        except OSError:  # a file system without locks (some network mounts): run unguarded, as before
            pass
        yield
    finally:
        os.close(fd)  # closing releases the lock


@contextlib.contextmanager
def signals_deferred():
    """Hold Ctrl-C and SIGTERM back while the block runs; they arrive when it ends.

    For a run's last step (its outputs renamed into place, then its
    checkpoint removed): a signal between the two reported an interrupted
    run whose outputs were complete and left the checkpoint, so the same
    command then refused to overwrite them.  Only in the main thread, where
    Python handles signals.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    # the handlers, not the signal mask: the kernel hands a process signal to any thread that does not
    # block it (torch's and numba's workers), and Python then acts on it in the main thread all the same
    old = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
           for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            if handler is not None:  # None: a handler from outside Python, which signal() cannot restore
                signal.signal(sig, handler)
        if caught:  # now as it would have been handled
            signal.raise_signal(caught[0])


def check_writable(paths, force):
    """UsageError if any path exists (unless ``force``) or is a directory."""
    for p in map(Path, paths):
        if p.is_dir():
            raise UsageError(f"{p} is a directory")
        if p.exists() and not force:
            raise UsageError(f"{p} exists (use --force to overwrite)")
