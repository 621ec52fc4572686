"""``grefit process``: stereo video in, 20 joint angles per frame out.

``grefit process LEFT.mp4 RIGHT.mp4 --rig RIG.yaml --out DIR`` (or one
side-by-side file with ``--side-by-side``) writes

* ``DIR/angles.csv``: a ``frame`` column and the 20 joint angles, degrees;
* ``DIR/fingertips.csv``: ``frame, finger, x, y, z`` (left camera frame,
  metres), ``confidence`` (0: not found in that frame, the digit holds its
  last angles) and ``found`` (0/1);
* ``DIR/summary.json``: inputs, options, counts, frames without a hand, timings;
* with ``--render``, ``DIR/reconstruction.mp4``: the left input (detected tips
  marked) beside the rendered reconstruction.

Every output is written to a temporary file and renamed into place at the
end; existing outputs are not overwritten without ``--force``.  Progress is
checkpointed in ``DIR/.partial`` (chunks of results plus the tracking state):
the same command run again after an interruption resumes where it stopped.

``--hand-length MM`` (default 185) is the length of the hand in the video:
the finger PSOMs, the posture limits, the reconstruction render and the
resume key use that hand, and ``summary.json`` records it as
``hand_length_mm``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

from psom._cli import UsageError

from ..stereo import DEFAULT_STEREO_MODE, STEREO_MODES
from ._inputs import DEFAULT_HAND_LENGTH_MM, add_hand_length_argument, hand_from_args

OUTPUTS = ("angles.csv", "fingertips.csv", "summary.json")
VIDEO = "reconstruction.mp4"
PARTIAL = ".partial"
PARTIAL_FORMAT = "grefit-partial-1"
#: frames per checkpoint chunk (a multiple of the batch is used)
CHUNK_FRAMES = 128


def add_arguments(p):
    p.add_argument("left", metavar="LEFT.mp4", help="left view (or, with --side-by-side, the one file holding both)")
    p.add_argument("right", metavar="RIGHT.mp4", nargs="?", help="right view")
    p.add_argument("--side-by-side", action="store_true", help="one video whose left/right halves are the two views")
    p.add_argument("--rig", metavar="RIG.yaml", help="stereo rig, OpenCV FileStorage YAML (default data/rig.yaml)")
    p.add_argument("--palm", metavar="PALM.json", help="palm placement hand -> left camera (default data/palm_pose.json)")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder (created if missing)")
    p.add_argument("--render", action="store_true", help="also write reconstruction.mp4 (input beside the rendered hand)")
    p.add_argument("--mono", action="store_true", help="left view only: 2-D fingertips under the tendon coupling")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs (and discard a foreign partial run)")
    p.add_argument("--detector", choices=("cnn", "llm"), default=None, help="fingertip detector (default cnn)")
    p.add_argument("--labels", metavar="LABELS.json",
                   help="instead of a detector, the true tip pixels of a grefit synth labels.json (tests the stereo "
                        "and PSOM stages alone)")
    p.add_argument("--refine", type=int, default=0, metavar="N",
                   help="rounds of analysis-by-synthesis refinement of the stereo fingertips (default 0; each "
                        "renders the estimate in both views: more accurate, several times slower)")
    p.add_argument("--no-right-check", action="store_true",
                   help="with --stereo template: skip the right-view check of the matches (the detector's quick "
                        "passes on the right images; a little faster, more false matches)")
    p.add_argument("--stereo", choices=STEREO_MODES, default=None,
                   help="disparity source: tips = the detector's tips in both views, triangulated; template = "
                        "template matching round the left tip along the epipolar line; fused = both, weighed in "
                        "one PSOM query per finger (default " + DEFAULT_STEREO_MODE + ")")
    add_hand_length_argument(p, "the hand in the video (its finger PSOMs, limits and rendered reconstruction)")
    p.add_argument("--batch", type=int, default=32, metavar="N", help="frames per batch (default 32)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


# -- inputs -------------------------------------------------------------------

def _file_key(path):
    p = Path(path).resolve()
    st = p.stat()
    return {"path": str(p), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _digest(obj):
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def _rig_key(rig, palm):
    arrays = [rig.K1, rig.D1, rig.K2, rig.D2, rig.R, rig.T, palm.R, palm.t]
    return _digest([np.round(np.asarray(a, dtype=float), 12).tolist() for a in arrays] + [list(rig.image_size)])


def prepare(args):
    """Check every input before anything is written; return the pieces of the run."""
    from ..stereo_video import VideoError
    from ._inputs import check_mode_options, check_stereo_rig, load_palm_pose, load_rig, note_detector_hand, note_detector_size

    if args.batch < 1:
        raise UsageError(f"--batch must be positive, got {args.batch}")
    hand = hand_from_args(args)
    check_mode_options(args)
    if args.labels and args.detector is not None:  # it was dropped without a word
        raise UsageError(f"--labels stands in for the detector; drop --detector {args.detector}")
    args.detector = args.detector or "cnn"
    if args.side_by_side and args.right:
        raise UsageError("--side-by-side takes one video file, not two")
    if not args.side_by_side and not args.right and not args.mono:
        raise UsageError("need LEFT.mp4 RIGHT.mp4 (or one file with --side-by-side, or --mono for the left view alone)")
    rig = load_rig(args.rig)
    if not args.mono:
        check_stereo_rig(rig, args.rig)
    palm = load_palm_pose(args.palm)
    if not args.out.strip():  # an empty shell variable: the outputs went into the working folder
        raise UsageError(f"--out must name a folder, got {args.out!r}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a folder")
    try:
        reader = _open(args, 0)
    except VideoError as e:
        raise UsageError(str(e)) from None
    if reader.size != tuple(rig.image_size):
        what = "each half of the side-by-side video is" if args.side_by_side else "the video frames are"
        raise UsageError(f"{what} {reader.size[0]}x{reader.size[1]} but the rig is calibrated for "
                         f"{rig.image_size[0]}x{rig.image_size[1]}")
    labels = _load_labels(args, reader)
    outputs = list(OUTPUTS) + ([VIDEO] if args.render else [])
    _check_outputs(out, args.force)
    # notes only once every check passed: a user's mistake stays one line on stderr
    note_detector_size(rig, None if args.labels else args.detector)
    note_detector_hand(hand, None if args.labels else args.detector)
    if args.mono and (args.right or args.side_by_side):
        # said, not silent: the user may have expected the right view to count
        print(f"note: --mono uses the left view alone; {'the right half of ' + args.left if args.side_by_side else args.right}"
              " is not read", file=sys.stderr)
    if labels is not None and 0 < reader.n_frames < len(labels.xy):  # a trimmed clip, or another clip's labels?
        print(f"note: {args.labels} holds {len(labels.xy)} frames, the video {reader.n_frames}: its first "
              f"{reader.n_frames} are used", file=sys.stderr)
    inputs = [args.left] + ([args.right] if args.right else [])
    key = {
        "format": PARTIAL_FORMAT,
        "inputs": [_file_key(p) for p in inputs],
        "side_by_side": bool(args.side_by_side),
        "mono": bool(args.mono),
        "detector": "labels" if args.labels else args.detector,
        "rig": _rig_key(rig, palm),
        "batch": int(args.batch),
        "refine": int(args.refine),
        "right_check": not args.no_right_check,
        "stereo": "mono" if args.mono else args.stereo,
        "hand_length_mm": hand.hand_length_mm,
        # the labels stand in for the detector: a resumed run must not mix another file's frames in
        "labels": _file_key(args.labels) if labels is not None else None,
    }
    return rig, palm, reader, out, outputs, key


def _check_outputs(out, force):
    """UsageError where an output of a run into ``out`` is a folder, or exists and ``force`` is not given.

    Without --render an earlier run's reconstruction.mp4 would be left beside
    angles it does not show: it counts as an output too (removed with --force).
    """
    for name in list(OUTPUTS) + [VIDEO]:
        q = out / name
        if q.is_dir():
            raise UsageError(f"{q} is a folder")
        if q.exists() and not force:
            raise UsageError(f"{q} exists (use --force to overwrite)")


# -- checkpoints --------------------------------------------------------------

class Checkpoint:
    """``DIR/.partial``: the run's key, result chunks and tracking state."""

    FIELDS = ("frames", "angles_deg", "tips_cam", "confidence", "found", "hand")

    def __init__(self, folder, key):
        self.dir = Path(folder) / PARTIAL
        self.key = key

    def matches(self):
        return not self.differences()

    def differences(self):
        """The key's entries in which the stored run differs from this one (["key.json"] if unreadable)."""
        try:
            stored = json.loads((self.dir / "key.json").read_text())
        except (OSError, ValueError):
            return ["key.json"]
        if not isinstance(stored, dict):
            return ["key.json"]
        stored.setdefault("hand_length_mm", DEFAULT_HAND_LENGTH_MM)  # checkpointed before --hand-length existed
        if stored.get("detector") != "labels":  # before the labels file was keyed: no labels, nothing to key
            stored.setdefault("labels", None)
        return [k for k in sorted(set(stored) | set(self.key)) if stored.get(k) != self.key.get(k)]

    def exists(self):
        return self.dir.exists()

    def start(self):
        self.dir.mkdir(parents=True, exist_ok=True)
        from ..rig import atomic_write

        text = json.dumps(self.key, indent=1)
        atomic_write(self.dir / "key.json", lambda tmp: Path(tmp).write_text(text))

    def discard(self):
        if self.dir.is_dir() and not self.dir.is_symlink():
            shutil.rmtree(self.dir)
        elif self.dir.exists() or self.dir.is_symlink():  # a file (or link) in its place: --force removes it
            self.dir.unlink()

    def chunks(self):
        return sorted(self.dir.glob("chunk_*.npz"))

    def load(self):
        """All saved results (dict of arrays, frames ascending), the last state, summed timings."""
        parts, state, times = [], None, {}
        expect = 0
        for path in self.chunks():
            d = self._read_chunk(path)
            if d is None or int(d["frames"][0]) != expect:
                break  # a gap or a damaged chunk: keep the contiguous prefix only (the rest is processed again)
            parts.append({k: d[k] for k in self.FIELDS})
            state = {"last_angles": d["last_angles"], "last_s": d["last_s"]}
            for k in ("decode_s", "detect_s", "stereo_s", "psom_s", "refine_s"):
                if k in d:
                    times[k] = times.get(k, 0.0) + float(d[k])
            # a chunk from before the loop's wall time was kept makes the sum unknown (NaN)
            times["wall_s"] = times.get("wall_s", 0.0) + float(d.get("wall_s", np.nan))
            expect = int(d["frames"][-1]) + 1
        if not parts:
            return None, None, times
        return {k: np.concatenate([p[k] for p in parts]) for k in self.FIELDS}, state, times

    def _read_chunk(self, path):
        """A chunk's arrays, or None where it is damaged (truncated, not an npz, fields missing or empty)."""
        try:
            with np.load(path) as z:
                d = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile):
            return None
        need = self.FIELDS + ("last_angles", "last_s")
        if any(k not in d for k in need) or len(d["frames"]) == 0:
            return None
        return d

    def save(self, rows, state, times):
        from ..rig import atomic_write

        first = int(rows["frames"][0])
        arrays = {k: np.asarray(rows[k]) for k in self.FIELDS}
        arrays.update({k: np.asarray(v) for k, v in state.items()})
        arrays.update({k: np.asarray(float(v)) for k, v in times.items()})
        atomic_write(self.dir / f"chunk_{first:09d}.npz", lambda tmp: np.savez(tmp, **arrays))


# -- outputs ------------------------------------------------------------------

def write_outputs(out, rows, summary, hand, extra_files=()):
    """Write the CSVs and summary to temporaries, then rename them (and ``extra_files``) into place."""
    from ..hand import FINGERS

    names = hand.joint_names
    tmp_files = []

    def tmp_path(name):
        p = out / f".{name}.tmp"
        tmp_files.append((p, out / name))
        return p

    try:
        with open(tmp_path("angles.csv"), "w", newline="") as fh:
            fh.write("frame," + ",".join(names) + "\n")
            for fr, a in zip(rows["frames"], rows["angles_deg"]):
                fh.write(f"{int(fr)}," + ",".join(f"{v:.4f}" for v in a) + "\n")
        with open(tmp_path("fingertips.csv"), "w", newline="") as fh:
            fh.write("frame,finger,x,y,z,confidence,found\n")
            for fr, tips, conf, found in zip(rows["frames"], rows["tips_cam"], rows["confidence"], rows["found"]):
                for f, name in enumerate(FINGERS):
                    x, y, z = tips[f]
                    fh.write(f"{int(fr)},{name},{x:.6f},{y:.6f},{z:.6f},{conf[f]:.4f},{int(bool(found[f]))}\n")
        with open(tmp_path("summary.json"), "w") as fh:
            json.dump(summary, fh, indent=2)
            fh.write("\n")
        for src, dst in list(extra_files):
            tmp_files.append((Path(src), out / dst))
        for src, dst in tmp_files:
            os.replace(src, dst)
    except BaseException:
        for src, _ in tmp_files:
            if src.exists() and src.parent == out and src.name.startswith("."):
                src.unlink()
        raise


def render_video(path, left_video, side_by_side, rows, rig, palm, fps, progress=True, hand=None):
    """The left input beside the rendered reconstruction (of ``hand``, default 185 mm) at ``path``.

    On the input, the model's fingertips at the recovered angles: a green
    circle where the tip was measured in that frame, a small red cross where
    its digit holds earlier angles (or the rest posture's, before its first
    measurement); a frame without a hand says so and marks nothing.
    """
    import cv2

    from ..render import Renderer
    from ..stereo_video import read_left_frames
    from ..video import VideoSink

    w, h = rig.image_size
    renderer = Renderer(w, h, hand=hand)
    it = zip(read_left_frames(left_video, side_by_side), rows["angles_deg"], rows["found"], rows["frames"],
             rows["hand"])
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(rows["frames"]), desc="render", unit="frame", mininterval=0.5)
    n = 0
    tips_px = rig.project(rows["tips_cam"].reshape(-1, 3), "left").reshape(-1, 5, 2)
    fps = fps if 0 < fps <= 1000 else 30.0  # a container's odd rate (0, or 90000 time-base ticks): mp4v refuses it
    with VideoSink(path, fps, (2 * w, h), pad=True) as sink:  # an odd height is padded by a row
        for i, (frame, angles, found, fr, seen) in enumerate(it):
            view = renderer.render(angles, rig, "left", palm).rgb
            left = np.ascontiguousarray(frame)
            for f in range(5 if seen else 0):  # a held digit's circle floated where no tip was (a review)
                if not np.all(np.isfinite(tips_px[i, f])):  # a tip at or behind the camera has no pixel
                    continue
                u, v = (int(c) for c in np.round(tips_px[i, f]))
                if found[f]:
                    cv2.circle(left, (u, v), 5, (40, 220, 60), 2, lineType=cv2.LINE_AA)
                else:
                    cv2.drawMarker(left, (u, v), (230, 40, 40), cv2.MARKER_TILTED_CROSS, 7, 1, cv2.LINE_AA)
            label = f"frame {int(fr)}" + ("" if seen else ": no hand")
            cv2.putText(left, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
            sink.write(np.hstack([left, view]))
            n += 1
    return n


def build_summary(args, key, rows, times, reader, hand):
    from ..hand import FINGERS

    frames = rows["frames"]
    n = len(frames)
    no_hand = frames[~rows["hand"]].astype(int).tolist()
    found = rows["found"]
    work = sum(times.get(k, 0.0) for k in ("detect_s", "stereo_s", "psom_s", "refine_s"))
    return {
        "format": "grefit-process-1",
        "inputs": [k["path"] for k in key["inputs"]],
        "side_by_side": key["side_by_side"],
        "mode": "mono" if key["mono"] else "stereo",
        "detector": key["detector"],
        "refine": key["refine"],
        "right_check": key["right_check"],
        "stereo": key["stereo"],
        "hand_length_mm": hand.hand_length_mm,
        "n_frames": int(n),
        "video_fps": reader.fps,
        "frames_without_hand": no_hand,
        "n_frames_without_hand": len(no_hand),
        "found_fraction": {name: float(found[:, f].mean()) if n else None for f, name in enumerate(FINGERS)},
        "mean_confidence": {name: float(rows["confidence"][:, f].mean()) if n else None for f, name in enumerate(FINGERS)},
        "timings_s": {k: round(v, 4) for k, v in times.items() if np.isfinite(v)},
        "frames_per_second": _rate(n, times, work),
        "units": {"angles": "degrees", "fingertips": "metres, left camera frame"},
        "joint_names": list(hand.joint_names),
        "outputs": ["angles.csv", "fingertips.csv", "summary.json"] + ([VIDEO] if args.render else []),
    }


def _rate(n, times, work):
    """Stereo pairs per second of the processing loop (decoding overlapped; the warm-up batch left out).

    A checkpoint written before the loop's wall time was kept holds only
    the stages' seconds: their sum, with decoding, stands in for it.
    """
    wall = times.get("wall_s", 0.0)
    if n and np.isfinite(wall) and wall > 0:
        return float(n / wall)
    return float(n / (work + times.get("decode_s", 0.0))) if n and work > 0 else None


# -- the command ----------------------------------------------------------------

def run(args):
    from ..pipeline import LabelsDetector, Pipeline, load_detector
    from ..stereo_video import VideoError
    from ._inputs import make_out_dir, out_dir_lock, signals_deferred

    rig, palm, reader, out, outputs, key = prepare(args)
    try:
        detector = None if args.labels else load_detector(args.detector)
    except (FileNotFoundError, ValueError, ImportError) as e:
        raise UsageError(f"detector: {e}") from None
    if args.refine or args.render:
        from ..render import RenderError, gl_context

        try:
            gl_context()
        except RenderError as e:
            raise UsageError(str(e)) from None
    hand = hand_from_args(args)
    pipe = Pipeline(rig, palm, detector, hand=hand, mono=args.mono, refine=args.refine,
                    right_check=not args.no_right_check, stereo_mode=args.stereo)
    make_out_dir(out)
    with out_dir_lock(out):  # a second run into this folder would share its checkpoint
        # again, now that the folder is ours: a run that held it since prepare() may have finished into it
        _check_outputs(out, args.force)
        ckpt = Checkpoint(out, key)
        differ = ckpt.differences() if ckpt.exists() else []
        if differ:
            if not args.force:
                raise UsageError(f"{ckpt.dir} holds an interrupted run of other inputs or options (differing: "
                                 f"{', '.join(differ)}; use --force to discard it)")
            ckpt.discard()
        resumed, state, times = ckpt.load() if ckpt.exists() else (None, None, {})
        ckpt.start()
        if state is not None:
            pipe.tracker.set_state(state)
        start = 0 if resumed is None else int(resumed["frames"][-1]) + 1
        if args.labels:
            pipe.detector = LabelsDetector(args.labels, start=start)  # read and checked in prepare()
            _note_labels_hand(args, pipe.detector, hand)
        if resumed is not None and not args.quiet:
            print(f"resuming at frame {start} ({ckpt.dir})")
        rows = {k: [resumed[k]] if resumed is not None else [] for k in Checkpoint.FIELDS}
        reader.close()
        reader = _reopen(args, start)
        # (FrameResults, the tracking state after them) per batch, appended in one step: an interrupt inside
        # pipe.process, after its tracker moved on but before its rows came back, cannot checkpoint a state ahead
        pending = []
        chunk_times = {"decode_s": 0.0, "detect_s": 0.0, "stereo_s": 0.0, "psom_s": 0.0, "refine_s": 0.0, "wall_s": 0.0}
        last_decode = 0.0
        last_wall = None  # set after the warm-up: the one-time start-up is not part of the rate

        def flush():
            nonlocal last_decode, last_wall
            if not pending:
                return
            part = {k: np.concatenate([getattr(res, k) for res, _ in pending]) for k in Checkpoint.FIELDS}
            chunk_times["decode_s"] = reader.decode_seconds - last_decode
            last_decode = reader.decode_seconds
            now = time.perf_counter()
            chunk_times["wall_s"] = now - last_wall
            last_wall = now
            try:
                ckpt.save(part, pending[-1][1], chunk_times)
            except OSError as e:  # a full disk: one line; the chunks saved before are kept for a rerun
                pending.clear()
                raise UsageError(f"cannot write the checkpoint in {ckpt.dir}: {e.strerror or e}") from None
            for k in Checkpoint.FIELDS:
                rows[k].append(part[k])
            pending.clear()
            for k, v in chunk_times.items():
                times[k] = times.get(k, 0.0) + v
                chunk_times[k] = 0.0

        bar = None
        if not args.quiet:
            from tqdm import tqdm

            bar = tqdm(total=reader.n_frames if reader.n_frames > 0 else None, initial=start, desc="process",
                       unit="frame", mininterval=0.5)
        per_chunk = max(1, CHUNK_FRAMES // args.batch) * args.batch
        try:
            for idx, lefts, rights in reader.batches(args.batch):
                if last_wall is None:  # traces the detector's graphs, loads the compiled search; then forgotten
                    pipe.warm_up(lefts, None if args.mono else rights)
                    last_wall = time.perf_counter()
                t = pipe.times
                before = (t.detect, t.stereo, t.psom, t.refine)
                res = pipe.process(idx, lefts, None if args.mono else rights)
                chunk_times["detect_s"] += t.detect - before[0]
                chunk_times["stereo_s"] += t.stereo - before[1]
                chunk_times["psom_s"] += t.psom - before[2]
                chunk_times["refine_s"] += t.refine - before[3]
                pending.append((res, pipe.tracker.state()))
                if sum(len(r.frames) for r, _ in pending) >= per_chunk:
                    flush()
                if bar is not None:
                    bar.update(len(idx))
        except VideoError as e:
            flush()
            raise UsageError(f"{e} (the {sum(len(f) for f in rows['frames'])} frames before it are kept in {ckpt.dir})") from None
        except ValueError as e:  # a labels file shorter than the video
            if not args.labels:
                raise
            flush()
            raise UsageError(str(e)) from None
        except MemoryError as e:  # a --batch too large for the machine: numpy's traceback (a review: --batch 1500)
            flush()
            raise UsageError(f"--batch {args.batch}: out of memory ({e}); a smaller --batch needs less "
                             f"(about 2 MB per frame of the batch; default 32); the frames done so far are kept "
                             f"in {ckpt.dir}") from None
        except BaseException:
            flush()
            raise
        finally:
            if bar is not None:
                bar.close()
            reader.close()
        flush()
        if not rows["frames"]:
            raise UsageError("the video holds no frames")
        all_rows = {k: np.concatenate(v) for k, v in rows.items()}
        _note_nothing_measured(args, all_rows)
        _note_few_measured(args, all_rows)
        extra = []
        if args.render:
            vid = ckpt.dir / VIDEO
            if not vid.exists():
                t0 = time.perf_counter()
                try:  # a full disk: one line; the checkpoint keeps the results for a rerun
                    render_video(vid, args.left, args.side_by_side, all_rows, rig, palm, reader.fps,
                                 progress=not args.quiet, hand=hand)
                except OSError as e:
                    raise UsageError(f"cannot write the reconstruction: {e.strerror or e} "
                                     f"(the results are kept in {ckpt.dir})") from None
                times["render_s"] = time.perf_counter() - t0
            extra.append((vid, VIDEO))
        summary = build_summary(args, key, all_rows, times, reader, hand)
        with signals_deferred():  # the outputs and the checkpoint's removal go together
            try:
                write_outputs(out, all_rows, summary, hand, extra)
            except OSError as e:  # a full disk: one line; nothing half-written is left, the checkpoint is kept
                raise UsageError(f"cannot write the outputs in {out}: {e.strerror or e} "
                                 f"(the results are kept in {ckpt.dir})") from None
            stale = out / VIDEO
            if not args.render and stale.is_file():  # only with --force (see prepare): an earlier run's video
                stale.unlink()
                if not args.quiet:
                    print(f"removed {stale}: an earlier run's reconstruction (this run did not --render)")
            ckpt.discard()
        if not args.quiet:
            print(f"wrote {len(all_rows['frames'])} frames to {out}/ ({', '.join(summary['outputs'])})")
        return 0


def _load_labels(args, reader):
    """The ``--labels`` file as a LabelsDetector (None without one), checked against the video's length.

    Read in :func:`prepare`, before the output folder and its checkpoint are
    made: a missing, malformed or short labels file is refused with nothing
    written.
    """
    if not args.labels:
        return None
    from ..pipeline import LabelsDetector

    try:
        labels = LabelsDetector(args.labels)
    except ValueError as e:
        raise UsageError(str(e)) from None
    n = len(labels.xy)
    if n < reader.n_frames:  # n_frames is -1 where the container announces no length: checked as it runs
        raise UsageError(f"{args.labels}: the labels hold {n} frames, the video has {reader.n_frames}")
    return labels


def _note_nothing_measured(args, rows):
    """A note on stderr where the hand was seen but no fingertip measured in any frame of a stereo run.

    Every row is then flagged (``found = 0``) and the angles are the rest
    posture's: what the views swapped, or one view given twice, give (their
    disparities are negative or zero, outside the working depth range), and
    a palm placement far from the video's (the tips land outside the depth
    range it sets, or beyond their fingers' reach).
    """
    seen = rows["hand"]
    if args.mono or not seen.any() or rows["found"][seen].any():
        return
    views = "the halves of the side-by-side video" if args.side_by_side else f"{args.left} and {args.right}"
    print(f"note: the hand was seen in {int(seen.sum())} frame(s) but no fingertip was measured in stereo in any: "
          f"are {views} the rig's left and right views, in that order, and two different views, and does --palm "
          f"(the palm placement) fit this video?", file=sys.stderr)


def _note_few_measured(args, rows):
    """A note on stderr where no frame shows a hand, or few of the fingertips in the frames with one were measured.

    Rows are then flagged rather than refused (``found = 0``: the angles are
    held, the rest posture's before a digit's first measurement).  Few
    measured tips in frames with a hand is what a palm placement or rig
    that does not fit the video gives: the 3-D tips land beyond their
    fingers' reach and the posture PSOMs refuse most of them (a clip of
    mostly closed fists hides many tips, too).
    """
    from ._inputs import FEW_MEASURED

    seen = rows["hand"]
    if not seen.any():
        print(f"note: the detector saw no hand in any of the {len(seen)} frame(s): every row is flagged "
              f"(found = 0) and the angles are the rest posture's", file=sys.stderr)
        return
    share = float(rows["found"][seen].mean())
    if 0 < share < FEW_MEASURED:  # none at all has its own note (_note_nothing_measured)
        print(f"note: only {100 * share:.0f} % of the fingertips in the {int(seen.sum())} frame(s) with a hand "
              f"were measured: unless the hand is mostly closed, check that --palm (the palm placement) and "
              f"--rig fit this video", file=sys.stderr)


def _note_labels_hand(args, labels, hand):
    """A note on stderr where ``--labels`` were rendered with another hand length than ``--hand-length``."""
    import sys

    L = labels.hand_length_mm
    if L is not None and not np.isclose(L, hand.hand_length_mm):
        print(f"note: {args.labels} was rendered with a {L:g} mm hand, but --hand-length is "
              f"{hand.hand_length_mm:g} mm: expect large errors (pass --hand-length {L:g})", file=sys.stderr)


def _open(args, start):
    from ..stereo_video import open_mono, open_stereo

    if args.side_by_side:
        return open_stereo(args.left, side_by_side=True, start=start, mono=args.mono)
    if args.mono:
        return open_mono(args.left, start=start)
    return open_stereo(args.left, args.right, start=start)


def _reopen(args, start):
    from ..stereo_video import VideoError

    try:
        return _open(args, start)
    except VideoError as e:
        raise UsageError(str(e)) from None
