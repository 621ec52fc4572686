"""``grefit process`` / ``evaluate`` / ``demo``: outputs, overwriting, resume, and the bad-input paths."""

import csv
import json
import shutil

import cv2
import numpy as np
import pytest

import grefit.commands.process as process_cmd
import grefit.pipeline as pipeline_mod
from grefit.cli import main
from grefit.detect.common import Detections
from grefit.hand import FINGERS, JOINT_NAMES

N = 12


class LabelDetector:
    """The clip's true tip pixels in frame order; optionally no hand in some frames, or an interrupt."""

    def __init__(self, labels_path, no_hand=(), interrupt_at=None, start=0):
        doc = json.loads(open(labels_path).read())
        self.xy = np.array([f["pixels_left"] for f in doc["frames"]], float)
        self.vis = np.array([f["visible"] for f in doc["frames"]], bool)
        self.xy_right = np.array([f["pixels_right"] for f in doc["frames"]], float)
        self.vis_right = np.array([f["visible_right"] for f in doc["frames"]], bool)
        self.no_hand = set(no_hand)
        self.interrupt_at = interrupt_at
        self.i = start

    def detect(self, images):
        b = len(images)
        if self.interrupt_at is not None and self.i >= self.interrupt_at:
            raise KeyboardInterrupt
        idx = np.arange(self.i, self.i + b)
        self.i += b
        hand = np.array([i not in self.no_hand for i in idx])
        self.last = idx, hand
        return Detections(self.xy[idx], self.vis[idx].astype(float) * hand[:, None], hand)

    def detect_pair(self, lefts, rights):
        left = self.detect(lefts)
        idx, hand = self.last
        return left, Detections(self.xy_right[idx], self.vis_right[idx].astype(float) * hand[:, None], hand)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    out = tmp_path_factory.mktemp("clip")
    assert main(["synth", str(out), "--frames", str(N), "--seed", "4"]) == 0
    return out


@pytest.fixture
def use_labels(monkeypatch, clip):
    def install(**kw):
        """Each run loads a fresh detector (its frame counter starts at ``start``)."""
        monkeypatch.setattr(pipeline_mod, "load_detector",
                            lambda name="cnn", path=None: LabelDetector(clip / "labels.json", **kw))

    install()
    return install


def run(args, capsys):
    rc = main(args)
    return rc, capsys.readouterr()


def process_args(clip, out, *extra):
    return ["process", str(clip / "left.mp4"), str(clip / "right.mp4"), "--rig", str(clip / "rig.yaml"),
            "--out", str(out), "--quiet", *extra]


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_process_writes_the_outputs(clip, tmp_path, use_labels, capsys):
    out = tmp_path / "run"
    rc, _ = run(process_args(clip, out, "--render"), capsys)
    assert rc == 0
    angles = read_csv(out / "angles.csv")
    assert len(angles) == N and list(angles[0]) == ["frame", *JOINT_NAMES]
    tips = read_csv(out / "fingertips.csv")
    assert len(tips) == 5 * N and list(tips[0]) == ["frame", "finger", "x", "y", "z", "confidence", "found"]
    assert [t["finger"] for t in tips[:5]] == list(FINGERS)
    z = np.array([float(t["z"]) for t in tips])
    assert np.all((z > 0.15) & (z < 0.6))
    s = json.loads((out / "summary.json").read_text())
    assert s["n_frames"] == N and s["mode"] == "stereo" and s["n_frames_without_hand"] == 0
    assert not (out / ".partial").exists()
    cap = cv2.VideoCapture(str(out / "reconstruction.mp4"))
    ok, frame = cap.read()
    assert ok and frame.shape == (480, 1280, 3)
    # accuracy against the clip's ground truth
    from grefit.commands.demo import clip_accuracy

    shutil.copy(clip / "labels.json", out / "labels.json")
    acc = clip_accuracy(out)
    assert acc["measured_tips"] >= 0.5 * acc["visible_tips"] and acc["fingertip_mean_mm"] < 6.0


def test_existing_outputs_need_force_and_survive_a_failure(clip, tmp_path, use_labels, capsys):
    out = tmp_path / "run"
    assert run(process_args(clip, out), capsys)[0] == 0
    before = (out / "angles.csv").read_bytes()
    rc, cap = run(process_args(clip, out), capsys)
    assert rc == 2 and "exists" in cap.err and "--force" in cap.err and len(cap.err.strip().splitlines()) == 1
    # --force with a bad rig: one-line error, the old outputs are kept
    (tmp_path / "bad.yaml").write_text("%YAML:1.0\nK1: 3\n")
    args = process_args(clip, out, "--force")
    args[args.index("--rig") + 1] = str(tmp_path / "bad.yaml")
    rc, cap = run(args, capsys)
    assert rc == 2 and len(cap.err.strip().splitlines()) == 1 and "Traceback" not in cap.err
    assert (out / "angles.csv").read_bytes() == before
    assert run(process_args(clip, out, "--force"), capsys)[0] == 0


def test_an_earlier_reconstruction_is_not_left_beside_new_angles(clip, tmp_path, use_labels, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "reconstruction.mp4").write_bytes(b"an earlier run's video")
    rc, cap = run(process_args(clip, out), capsys)  # without --render it would no longer match angles.csv
    assert rc == 2 and "reconstruction.mp4 exists" in cap.err and not (out / "angles.csv").exists()
    assert run(process_args(clip, out, "--force"), capsys)[0] == 0
    assert (out / "angles.csv").exists() and not (out / "reconstruction.mp4").exists()


def test_frames_without_a_hand_are_flagged_rows(clip, tmp_path, use_labels, capsys):
    use_labels(no_hand=(3, 4))
    out = tmp_path / "run"
    assert run(process_args(clip, out), capsys)[0] == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["frames_without_hand"] == [3, 4]
    tips = read_csv(out / "fingertips.csv")
    flagged = [t for t in tips if int(t["frame"]) in (3, 4)]
    assert len(flagged) == 10 and all(t["found"] == "0" and float(t["confidence"]) == 0 for t in flagged)
    angles = read_csv(out / "angles.csv")
    assert angles[3] | {"frame": "2"} == angles[2] and angles[4] | {"frame": "2"} == angles[2]


def test_interrupted_run_resumes(clip, tmp_path, use_labels, capsys, monkeypatch):
    monkeypatch.setattr(process_cmd, "CHUNK_FRAMES", 4)
    ref = tmp_path / "ref"
    assert run(process_args(clip, ref, "--batch", "4"), capsys)[0] == 0
    out = tmp_path / "run"
    use_labels(interrupt_at=8)
    rc, cap = run(process_args(clip, out, "--batch", "4"), capsys)
    assert rc == 130 and not (out / "angles.csv").exists()
    assert len(list((out / ".partial").glob("chunk_*.npz"))) == 2
    use_labels(start=8)  # the detector sees the remaining frames only
    args = [a for a in process_args(clip, out, "--batch", "4") if a != "--quiet"]  # with the progress output
    rc, cap = run(args, capsys)
    assert rc == 0 and "resuming at frame 8" in cap.out
    assert (out / "angles.csv").read_text() == (ref / "angles.csv").read_text()
    assert (out / "fingertips.csv").read_text() == (ref / "fingertips.csv").read_text()
    assert not (out / ".partial").exists()


def test_the_rate_is_the_loops_wall_time_and_survives_an_old_checkpoint(clip, tmp_path, use_labels, capsys,
                                                                          monkeypatch):
    out = tmp_path / "run"
    assert run(process_args(clip, out), capsys)[0] == 0
    s = json.loads((out / "summary.json").read_text())
    # summary.json rounds the seconds to 4 places: with the labels' fast detection that is a few per cent
    assert N / s["frames_per_second"] == pytest.approx(s["timings_s"]["wall_s"], abs=5e-5 + 1e-12)
    # a checkpoint from before the wall time was kept: the stages' seconds stand in for it
    monkeypatch.setattr(process_cmd, "CHUNK_FRAMES", 4)
    use_labels(interrupt_at=8)
    assert run(process_args(clip, out, "--batch", "4", "--force"), capsys)[0] == 130
    for path in (out / ".partial").glob("chunk_*.npz"):
        with np.load(path) as z:
            d = {k: z[k] for k in z.files if k != "wall_s"}
        np.savez(path, **d)
    use_labels(start=8)
    assert run(process_args(clip, out, "--batch", "4", "--force"), capsys)[0] == 0
    s = json.loads((out / "summary.json").read_text())
    t = s["timings_s"]
    assert "wall_s" not in t
    assert N / s["frames_per_second"] == pytest.approx(sum(t[k] for k in ("decode_s", "detect_s", "stereo_s",
                                                                          "psom_s", "refine_s")), abs=5 * 5e-5 + 1e-12)


def test_partial_of_other_inputs_needs_force(clip, tmp_path, use_labels, capsys):
    out = tmp_path / "run"
    (out / ".partial").mkdir(parents=True)
    (out / ".partial" / "key.json").write_text('{"format": "other"}')
    rc, cap = run(process_args(clip, out), capsys)
    assert rc == 2 and "interrupted run" in cap.err and "format" in cap.err and len(cap.err.strip().splitlines()) == 1
    assert run(process_args(clip, out, "--force"), capsys)[0] == 0


def test_a_second_run_into_a_busy_folder_is_refused(clip, tmp_path, use_labels, capsys):
    # two runs into one folder shared its checkpoint; the second died with a traceback when the first,
    # done, removed it. A run in another process holds the folder (flock, released however it ends)
    import subprocess
    import sys

    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDONLY); "
                               "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)", str(out)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        rc, cap = run(process_args(clip, out), capsys)
        assert rc == 2 and "being written by another run" in cap.err and len(cap.err.strip().splitlines()) == 1
        assert list(out.iterdir()) == []  # nothing written, no checkpoint started
    finally:
        holder.kill()
        holder.wait()
    assert run(process_args(clip, out), capsys)[0] == 0  # released with its holder


def write_frames(path, n, size=(640, 480), fps=30.0):
    from grefit.video import VideoSink

    with VideoSink(path, fps, size) as sink:
        for i in range(n):
            sink.write(np.full((size[1], size[0], 3), 40 + i, np.uint8))


@pytest.mark.parametrize("case", ["missing", "junk", "length", "size", "fps", "rig_size", "two_with_sbs",
                                  "no_right", "rig_missing", "out_is_file", "batch", "out_unwritable", "palm_behind"])
def test_bad_input_is_one_line_exit_2(clip, tmp_path, use_labels, capsys, case):
    left, right = clip / "left.mp4", clip / "right.mp4"
    args = None
    if case == "missing":
        left = tmp_path / "nope.mp4"
    elif case == "junk":
        right = tmp_path / "junk.mp4"
        right.write_bytes(b"\x00not a video" * 100)
    elif case == "length":
        right = tmp_path / "short.mp4"
        write_frames(right, N - 2)
    elif case == "size":
        right = tmp_path / "small.mp4"
        write_frames(right, N, size=(320, 240))
    elif case == "fps":
        right = tmp_path / "slow.mp4"
        write_frames(right, N, fps=15.0)
    elif case == "rig_size":
        left = tmp_path / "l.mp4"
        right = tmp_path / "r.mp4"
        write_frames(left, N, size=(320, 240))
        write_frames(right, N, size=(320, 240))
    if args is None:
        args = ["process", str(left), str(right), "--rig", str(clip / "rig.yaml"), "--out", str(tmp_path / "o"), "--quiet"]
    if case == "two_with_sbs":
        args.append("--side-by-side")
    elif case == "no_right":
        args = ["process", str(left), "--out", str(tmp_path / "o"), "--quiet"]
    elif case == "rig_missing":
        args[args.index("--rig") + 1] = str(tmp_path / "none.yaml")
    elif case == "out_is_file":
        (tmp_path / "o").write_text("x")
    elif case == "batch":
        args += ["--batch", "0"]
    elif case == "out_unwritable":
        (tmp_path / "plain_file").write_text("x")  # a folder cannot be made inside a file (root or not)
        args[args.index("--out") + 1] = str(tmp_path / "plain_file" / "o")
    elif case == "palm_behind":
        (tmp_path / "palm.json").write_text(json.dumps({"R": np.eye(3).tolist(), "t": [0.0, 0.0, -0.3]}))
        args += ["--palm", str(tmp_path / "palm.json")]
    rc, cap = run(args, capsys)
    assert rc == 2, cap.err
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("grefit process: error:") and "Traceback" not in cap.err
    if case != "out_is_file":
        assert not (tmp_path / "o" / "angles.csv").exists()
    if case == "palm_behind":  # refused before the output folder (and a checkpoint in it) was made
        assert not (tmp_path / "o").exists()


def test_side_by_side_and_mono(clip, tmp_path, use_labels, capsys):
    import cv2 as _cv2

    sbs = tmp_path / "sbs.mp4"
    from grefit.video import VideoSink

    capl, capr = _cv2.VideoCapture(str(clip / "left.mp4")), _cv2.VideoCapture(str(clip / "right.mp4"))
    with VideoSink(sbs, 30.0, (1280, 480)) as sink:
        while True:
            okl, fl = capl.read()
            okr, fr = capr.read()
            if not (okl and okr):
                break
            sink.write(_cv2.cvtColor(np.hstack([fl, fr]), _cv2.COLOR_BGR2RGB))
    out = tmp_path / "sbs_out"
    rc, _ = run(["process", str(sbs), "--side-by-side", "--rig", str(clip / "rig.yaml"), "--out", str(out), "--quiet"],
                capsys)
    assert rc == 0 and len(read_csv(out / "angles.csv")) == N
    use_labels()
    out2 = tmp_path / "mono_out"
    rc, _ = run(["process", str(clip / "left.mp4"), "--mono", "--rig", str(clip / "rig.yaml"), "--out", str(out2),
                 "--quiet"], capsys)
    assert rc == 0 and json.loads((out2 / "summary.json").read_text())["mode"] == "mono"
    # a right view given with --mono is not read, and the user is told so
    rc, cap = run(["process", str(clip / "left.mp4"), str(clip / "right.mp4"), "--mono", "--rig", str(clip / "rig.yaml"),
                   "--out", str(tmp_path / "mono_out2"), "--quiet"], capsys)
    assert rc == 0 and "--mono uses the left view alone" in cap.err and "right.mp4 is not read" in cap.err


def test_labels_instead_of_a_detector_and_demo(clip, tmp_path, capsys):
    out = tmp_path / "lab"
    rc, _ = run(process_args(clip, out, "--labels", str(clip / "labels.json")), capsys)
    assert rc == 0 and json.loads((out / "summary.json").read_text())["detector"] == "labels"
    (tmp_path / "short.json").write_text(json.dumps({"frames": json.loads((clip / "labels.json").read_text())["frames"][:5]}))
    rc, cap = run(process_args(clip, tmp_path / "lab2", "--labels", str(tmp_path / "short.json")), capsys)
    assert rc == 2 and "labels hold 5 frames" in cap.err
    doc = json.loads((clip / "labels.json").read_text())  # longer than the video: used, and said
    doc["frames"] = doc["frames"] + doc["frames"][:3]
    (tmp_path / "long.json").write_text(json.dumps(doc))
    rc, cap = run(process_args(clip, tmp_path / "lab3", "--labels", str(tmp_path / "long.json")), capsys)
    assert rc == 0 and "first" in cap.err and "are used" in cap.err, cap.err
    assert (tmp_path / "lab3" / "angles.csv").read_text() == (out / "angles.csv").read_text()
    # a detector beside the labels was dropped without a word
    rc, cap = run(process_args(clip, tmp_path / "lab4", "--labels", str(clip / "labels.json"), "--detector", "llm"), capsys)
    assert rc == 2 and "drop --detector llm" in cap.err and not (tmp_path / "lab4").exists()
    rc, cap = run(["demo", "--detector", "oracle", "--out", str(tmp_path / "demo"), "--frames", "10", "--n-eval", "4",
                   "--quiet"], capsys)
    assert rc == 0 and "fingertip error" in cap.out
    for name in ("left.mp4", "right.mp4", "labels.json", "angles.csv", "fingertips.csv", "summary.json",
                 "reconstruction.mp4"):
        assert (tmp_path / "demo" / name).exists()
    # a second demo may overwrite its own folder; a folder of the user's needs --force
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    rc, cap = run(["demo", "--detector", "oracle", "--out", str(mine), "--frames", "4", "--n-eval", "0", "--quiet"],
                  capsys)
    assert rc == 2 and "--force" in cap.err and sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    rc, cap = run(["demo", "--detector", "oracle", "--out", str(tmp_path / "demo"), "--frames", "4", "--n-eval", "0",
                   "--quiet", "--seed", "-2"], capsys)
    assert rc == 2 and "--seed" in cap.err


def test_evaluate_json_keys_and_bad_input(tmp_path, capsys):
    rc, cap = run(["evaluate", "--n", "6", "--detector", "oracle", "--json", "--quiet"], capsys)
    assert rc == 0
    s = json.loads(cap.out)
    for k in ("fingertip_mean_mm", "fingertip_max_mm", "angle_mean_deg", "angle_max_deg", "psom_stage_mean_mm",
              "psom_stage_max_mm", "detection_mean_px", "visible_fraction", "frames_per_second"):
        assert k in s
    assert s["n_postures"] == 6 and "with_hidden" in s
    rc, cap = run(["evaluate", "--n", "0"], capsys)
    assert rc == 2 and len(cap.err.strip().splitlines()) == 1
    (tmp_path / "p.json").write_text("[{\"index_pip_flex\": 500}]")
    rc, cap = run(["evaluate", "--postures", str(tmp_path / "p.json"), "--detector", "oracle"], capsys)
    assert rc == 2 and "outside its limits" in cap.err


def test_evaluate_json_names_the_stereo_mode_as_process_summary_does(capsys):
    # found by probing: --stereo fused and the default tips gave JSON with the same keys and values for
    # everything but the errors, so a saved summary could not tell which disparity source measured it
    got = {}
    for extra in ([], ["--stereo", "fused"], ["--stereo", "template"], ["--mono"]):
        rc, cap = run(["evaluate", "--n", "2", "--detector", "oracle", "--json", "--quiet"] + extra, capsys)
        assert rc == 0
        got[tuple(extra)] = json.loads(cap.out)["stereo"]
    assert got == {(): "tips", ("--stereo", "fused"): "fused", ("--stereo", "template"): "template",
                   ("--mono",): "mono"}


def test_a_run_resumed_with_other_labels_does_not_mix_them_in(clip, tmp_path, capsys, monkeypatch):
    # found by hand: an interrupted --labels run, resumed with another labels file, kept the first file's frames
    monkeypatch.setattr(process_cmd, "CHUNK_FRAMES", 4)
    doc = json.loads((clip / "labels.json").read_text())
    for f in doc["frames"]:  # other tips: every pixel 3 px to the left in both views
        f["pixels_left"] = (np.asarray(f["pixels_left"]) - [3.0, 0.0]).tolist()
        f["pixels_right"] = (np.asarray(f["pixels_right"]) - [3.0, 0.0]).tolist()
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    ref = tmp_path / "ref"
    assert run(process_args(clip, ref, "--batch", "4", "--labels", str(other)), capsys)[0] == 0
    detect = pipeline_mod.LabelsDetector.detect

    def interrupted(self, images):
        if self.i >= 8:
            raise KeyboardInterrupt
        return detect(self, images)

    out = tmp_path / "run"
    monkeypatch.setattr(pipeline_mod.LabelsDetector, "detect", interrupted)
    assert run(process_args(clip, out, "--batch", "4", "--labels", str(clip / "labels.json")), capsys)[0] == 130
    monkeypatch.setattr(pipeline_mod.LabelsDetector, "detect", detect)
    rc, cap = run(process_args(clip, out, "--batch", "4", "--labels", str(other)), capsys)
    assert rc == 2 and "interrupted run of other inputs" in cap.err and not (out / "angles.csv").exists()
    assert "differing: labels;" in cap.err  # the message names what differs (it named nothing)
    rc, cap = run(process_args(clip, out, "--batch", "8", "--labels", str(other)), capsys)
    assert rc == 2 and "differing: batch, labels;" in cap.err
    assert run(process_args(clip, out, "--batch", "4", "--labels", str(other), "--force"), capsys)[0] == 0
    assert (out / "angles.csv").read_text() == (ref / "angles.csv").read_text()


@pytest.mark.parametrize("case", ["missing", "junk", "short", "deep"])
def test_a_bad_labels_file_is_refused_before_anything_is_written(clip, tmp_path, capsys, case):
    path = tmp_path / "labels.json"
    if case == "junk":
        path.write_text("not json")
    elif case == "deep":  # lists nested past Python's recursion limit: json's RecursionError was a traceback
        path.write_text("[" * 100000 + "]" * 100000)
    elif case == "short":
        path.write_text(json.dumps({"frames": json.loads((clip / "labels.json").read_text())["frames"][:N - 1]}))
    out = tmp_path / "o"
    rc, cap = run(process_args(clip, out, "--labels", str(path)), capsys)
    assert rc == 2 and len(cap.err.strip().splitlines()) == 1 and str(path) in cap.err
    if case == "short":
        assert f"the labels hold {N - 1} frames, the video has {N}" in cap.err
    assert not out.exists()  # no output folder, no checkpoint in it


class SwappedViews(LabelDetector):
    """The clip's tips as the views swapped would show them: the right view's pixels in the left image."""

    def __init__(self, labels_path, **kw):
        super().__init__(labels_path, **kw)
        self.xy, self.xy_right = self.xy_right, self.xy
        self.vis, self.vis_right = self.vis_right, self.vis


def test_a_stereo_run_that_measures_nothing_says_so(clip, tmp_path, capsys, monkeypatch, use_labels):
    # found by hand: LEFT and RIGHT given the wrong way round (or one view twice) wrote rest-posture angles
    # for every frame, all flagged, with exit 0 and not a word
    rc, cap = run(process_args(clip, tmp_path / "right_way"), capsys)
    assert rc == 0 and "no fingertip was measured" not in cap.err
    monkeypatch.setattr(pipeline_mod, "load_detector", lambda name="cnn", path=None: SwappedViews(clip / "labels.json"))
    out = tmp_path / "swapped"
    rc, cap = run(process_args(clip, out), capsys)
    assert rc == 0
    tips = read_csv(out / "fingertips.csv")
    assert tips and all(t["found"] == "0" for t in tips)  # the premise: a stereo run that measured nothing
    assert f"the hand was seen in {N} frame(s) but no fingertip was measured" in cap.err
    assert "left.mp4 and " in cap.err and len(cap.err.strip().splitlines()) == 1


def test_an_interrupt_inside_a_batch_checkpoints_the_state_of_the_rows_it_keeps(clip, tmp_path, use_labels, capsys,
                                                                                monkeypatch):
    # found by reading run(): the checkpoint took the tracker's state at flush time, so an interrupt inside
    # pipe.process after the tracker had moved on (its rows not yet back) saved a state ahead of the saved rows
    from grefit.posture import PostureTracker

    monkeypatch.setattr(process_cmd, "CHUNK_FRAMES", 4)
    ref = tmp_path / "ref"
    assert run(process_args(clip, ref, "--batch", "2"), capsys)[0] == 0
    update, calls = PostureTracker.update, []

    def update_then_interrupt(self, *a, **k):
        res = update(self, *a, **k)
        calls.append(1)
        if len(calls) == 5:  # the warm-up, frames 0-1, 2-3 (checkpointed), 4-5 (pending), then 6-7
            raise KeyboardInterrupt
        return res

    monkeypatch.setattr(PostureTracker, "update", update_then_interrupt)
    out = tmp_path / "run"
    assert run(process_args(clip, out, "--batch", "2"), capsys)[0] == 130
    last = sorted((out / ".partial").glob("chunk_*.npz"))[-1]
    with np.load(last) as z:
        assert z["frames"].tolist() == [4, 5]
        np.testing.assert_array_equal(z["last_angles"], z["angles_deg"][-1])  # the state after frame 5, not 7
    monkeypatch.setattr(PostureTracker, "update", update)
    use_labels(start=6)
    assert run(process_args(clip, out, "--batch", "2"), capsys)[0] == 0
    assert (out / "angles.csv").read_text() == (ref / "angles.csv").read_text()
    assert (out / "fingertips.csv").read_text() == (ref / "fingertips.csv").read_text()


@pytest.mark.parametrize("damage", ["truncated", "empty", "fields_missing"])
def test_a_damaged_checkpoint_chunk_is_processed_again(clip, tmp_path, use_labels, capsys, monkeypatch, damage):
    # found by hand: a truncated chunk in DIR/.partial (a full disk, a copy cut short) ended the resumed run
    # in a zipfile.BadZipFile traceback
    monkeypatch.setattr(process_cmd, "CHUNK_FRAMES", 4)
    ref = tmp_path / "ref"
    assert run(process_args(clip, ref, "--batch", "4"), capsys)[0] == 0
    out = tmp_path / "run"
    use_labels(interrupt_at=8)
    assert run(process_args(clip, out, "--batch", "4"), capsys)[0] == 130
    chunk = out / ".partial" / "chunk_000000004.npz"
    if damage == "truncated":
        chunk.write_bytes(chunk.read_bytes()[:100])
    elif damage == "empty":
        chunk.write_bytes(b"")
    else:
        np.savez(chunk, frames=np.arange(4, 8))  # a readable npz without the results
    use_labels(start=4)  # the frames of the damaged chunk are detected again
    args = [a for a in process_args(clip, out, "--batch", "4") if a != "--quiet"]
    rc, cap = run(args, capsys)
    assert rc == 0 and "resuming at frame 4" in cap.out
    assert (out / "angles.csv").read_text() == (ref / "angles.csv").read_text()
    assert (out / "fingertips.csv").read_text() == (ref / "fingertips.csv").read_text()


def test_process_notes_a_hand_far_from_the_one_the_detectors_learnt(clip, tmp_path, use_labels, capsys):
    rc, cap = run(process_args(clip, tmp_path / "a", "--hand-length", "240"), capsys)
    assert rc == 0 and "trained on the 185 mm hand; at 240 mm" in cap.err
    # true pixels from a labels file: no detector, nothing to note
    rc, cap = run(process_args(clip, tmp_path / "b", "--hand-length", "240", "--labels", str(clip / "labels.json")),
                  capsys)
    assert rc == 0 and "trained on" not in cap.err


# -- found by a review of process on varied inputs ------------------------------------------------------

def test_a_run_that_finished_into_the_folder_while_this_one_started_is_not_overwritten(clip, tmp_path, use_labels,
                                                                                       capsys, monkeypatch):
    # the outputs were checked before the folder lock: a run holding the folder could finish into it meanwhile,
    # and this one then replaced its files without --force
    out = tmp_path / "run"
    import grefit.commands._inputs as inputs_mod
    real_lock = inputs_mod.out_dir_lock

    def lock_after_another_run(path):
        (path / "angles.csv").write_text("the other run's\n")
        return real_lock(path)

    monkeypatch.setattr(inputs_mod, "out_dir_lock", lock_after_another_run)
    rc, cap = run(process_args(clip, out), capsys)
    assert rc == 2 and "angles.csv exists (use --force" in cap.err
    assert (out / "angles.csv").read_text() == "the other run's\n"


def test_force_replaces_a_file_where_the_checkpoint_folder_goes(clip, tmp_path, use_labels, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / ".partial").write_text("junk")  # was a NotADirectoryError traceback from shutil.rmtree
    assert run(process_args(clip, out), capsys)[0] == 2
    rc, cap = run(process_args(clip, out, "--force"), capsys)
    assert rc == 0, cap.err
    assert len(read_csv(out / "angles.csv")) == N and not (out / ".partial").exists()


@pytest.mark.parametrize("where", ["checkpoint", "outputs"])
def test_a_full_disk_is_one_line_and_keeps_what_was_saved(clip, tmp_path, use_labels, capsys, monkeypatch, where):
    import errno

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(process_cmd, "CHUNK_FRAMES", 4)
    if where == "checkpoint":
        calls = []
        real_save = process_cmd.Checkpoint.save

        def save_once(self, *a):
            calls.append(1)
            return real_save(self, *a) if len(calls) == 1 else full()

        monkeypatch.setattr(process_cmd.Checkpoint, "save", save_once)
    else:
        monkeypatch.setattr(process_cmd, "write_outputs", full)
    out = tmp_path / "run"
    rc, cap = run(process_args(clip, out, "--batch", "4"), capsys)
    lines = cap.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "No space left on device" in lines[0], cap.err
    assert not (out / "angles.csv").exists()
    kept = len(list((out / ".partial").glob("chunk_*.npz")))
    assert kept == (1 if where == "checkpoint" else N // 4)
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != ".partial"]


def test_empty_out_and_the_side_by_side_size_message(clip, tmp_path, use_labels, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, cap = run(process_args(clip, ""), capsys)  # an empty shell variable wrote into the working folder
    assert rc == 2 and "--out must name a folder" in cap.err and list(tmp_path.iterdir()) == []
    rc, cap = run(["process", str(clip / "left.mp4"), "--side-by-side", "--rig", str(clip / "rig.yaml"),
                   "--out", str(tmp_path / "o"), "--quiet"], capsys)
    assert rc == 2 and "each half of the side-by-side video is 320x480" in cap.err, cap.err


def test_notes_a_clip_without_a_hand_and_one_whose_palm_does_not_fit(clip, tmp_path, use_labels, capsys):
    use_labels(no_hand=range(N))
    rc, cap = run(process_args(clip, tmp_path / "a"), capsys)
    assert rc == 0 and f"saw no hand in any of the {N} frame(s)" in cap.err
    use_labels()
    rc, cap = run(process_args(clip, tmp_path / "b"), capsys)
    assert rc == 0 and "note" not in cap.err  # the clip's own palm: most tips measured
    # the palm placed 3 cm off: most 3-D tips land beyond the fingers' reach and are refused
    palm = json.loads(open(clip / "labels.json").read())["frames"][0]["palm_pose"]
    palm["t"] = list(np.asarray(palm["t"]) + [0.03, 0.0, 0.0])
    (tmp_path / "palm.json").write_text(json.dumps({"R": palm["R"], "t": palm["t"]}))
    rc, cap = run(process_args(clip, tmp_path / "c", "--palm", str(tmp_path / "palm.json")), capsys)
    assert rc == 0 and "check that --palm" in cap.err, cap.err


def test_a_signal_while_the_outputs_are_renamed_leaves_them_complete_and_no_checkpoint(clip, tmp_path, use_labels,
                                                                                      capsys, monkeypatch):
    # a Ctrl-C between the outputs' rename and the checkpoint's removal said "interrupted" and kept .partial,
    # so the same command then refused to overwrite the complete outputs
    import os
    import signal

    real = process_cmd.write_outputs

    def write_then_interrupted(*a, **k):
        os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **k)

    monkeypatch.setattr(process_cmd, "write_outputs", write_then_interrupted)
    out = tmp_path / "run"
    rc, _ = run(process_args(clip, out), capsys)
    assert rc == 130  # the signal still counts, once the step is done
    assert len(read_csv(out / "angles.csv")) == N and (out / "summary.json").exists()
    assert not (out / ".partial").exists()


def test_the_reconstruction_video_marks_nothing_in_a_frame_without_a_hand(clip, tmp_path):
    # a held digit's red circle floated in the background, and frames without a hand were marked all the same
    from grefit.commands._inputs import load_palm_pose, load_rig
    from grefit.hand import HandModel

    hand = HandModel()
    n = 3
    angles = np.zeros((n, 20))
    tips_cam = load_palm_pose(None).apply(hand.fingertips(angles).reshape(-1, 3)).reshape(n, 5, 3)
    rows = {"angles_deg": angles, "found": np.ones((n, 5), bool), "frames": np.arange(n),
            "hand": np.array([False, True, True]), "tips_cam": tips_cam}
    out = tmp_path / "rec.mp4"
    assert process_cmd.render_video(out, str(clip / "left.mp4"), False, rows, load_rig(str(clip / "rig.yaml")),
                                    load_palm_pose(None), 30.0, progress=False, hand=hand) == n
    cap = cv2.VideoCapture(str(out))
    greens = []
    for _ in range(n):
        ok, frame = cap.read()
        b, g, r = (frame[:, :640, k].astype(int) for k in range(3))
        greens.append(int(((g > 170) & (r < 110) & (b < 130)).sum()))
    assert greens[0] == 0 and greens[1] > 20 and greens[2] > 20, greens


def test_a_batch_too_large_for_memory_is_one_line(clip, tmp_path, use_labels, capsys, monkeypatch):
    # numpy's MemoryError from stacking the batch was a 22-line traceback (a review: --batch 1500 under 4.5 GB)
    def no_room(self, *a, **k):
        raise MemoryError("Unable to allocate 1.29 GiB for an array with shape (1500, 480, 640, 3)")

    monkeypatch.setattr(pipeline_mod.Pipeline, "process", no_room)
    rc, cap = run(process_args(clip, tmp_path / "run", "--batch", "8"), capsys)
    lines = cap.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "--batch 8: out of memory" in lines[0], cap.err
