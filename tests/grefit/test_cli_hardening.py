"""Bad-input paths of the ``grefit`` CLIs found by review: each a one-line error (exit 2) or a right answer."""

import json
import os
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

import grefit.evaluation as evaluation_mod
from grefit.cli import main
from grefit.hand import JOINT_NAMES
from grefit.pipeline import Pipeline
from grefit.rig import StereoRig, default_palm_pose, default_rig
from grefit.synth import GESTURES
from grefit.video import VideoSink


def run(args, capsys):
    rc = main(args)
    return rc, capsys.readouterr()


def one_line_error(cap, command):
    lines = cap.err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith(f"grefit {command}: error:") and "Traceback" not in cap.err


def write_rig(path, **changes):
    r = default_rig()
    d = dict(K1=r.K1, D1=r.D1, K2=r.K2, D2=r.D2, R=r.R, T=r.T, image_size=r.image_size)
    d.update(changes)
    StereoRig(**d).save(path)
    return path


def write_frames(path, n, size=(640, 480), fps=30.0):
    with VideoSink(path, fps, size) as sink:
        for i in range(n):
            sink.write(np.full((size[1], size[0], 3), 40 + i, np.uint8))


def n_frames_and_size(path):
    cap = cv2.VideoCapture(str(path))
    n, shape = 0, None
    while True:
        ok, f = cap.read()
        if not ok:
            break
        n, shape = n + 1, f.shape
    cap.release()
    return n, shape


# -- a rig whose right camera is on the left -----------------------------------------

def test_swapped_cameras_are_a_one_line_error(tmp_path, capsys):
    """``T`` pointing along +x (the cameras swapped) used to end in a ValueError traceback from TipStereo."""
    rig = write_rig(tmp_path / "swapped.yaml", T=-default_rig().T)
    rc, cap = run(["evaluate", "--n", "1", "--detector", "oracle", "--rig", str(rig), "--quiet"], capsys)
    assert rc == 2 and one_line_error(cap, "evaluate") and "swapped" in cap.err, cap.err
    left, right = tmp_path / "l.mp4", tmp_path / "r.mp4"
    write_frames(left, 2)
    write_frames(right, 2)
    out = tmp_path / "o"
    rc, cap = run(["process", str(left), str(right), "--rig", str(rig), "--out", str(out), "--quiet"], capsys)
    assert rc == 2 and one_line_error(cap, "process") and "right camera" in cap.err, cap.err
    assert not out.exists()  # refused before anything was written


# -- FFmpeg's own log lines ------------------------------------------------------------

def test_unreadable_video_error_is_one_line_on_the_real_stderr(tmp_path):
    """OpenCV's FFmpeg backend printed "moov atom not found" on fd 2 beside the one-line error (capsys misses it)."""
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00not a video" * 100)
    right = tmp_path / "r.mp4"
    write_frames(right, 2)
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENCV_FFMPEG")}
    p = subprocess.run([sys.executable, "-m", "grefit.cli", "process", str(junk), str(right), "--out",
                        str(tmp_path / "o"), "--quiet"], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("grefit process: error:") and "junk.mp4" in lines[0], p.stderr


# -- truncated views -------------------------------------------------------------------

def test_a_view_shorter_than_its_container_says_is_reported_truncated(tmp_path):
    """A damaged left view used to read "left and right videos differ in length", blaming the right one too."""
    from grefit.stereo_video import VideoError, open_stereo

    full = tmp_path / "full.avi"
    w = cv2.VideoWriter(str(full), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(8):
        w.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    w.release()
    data = full.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.55)])
    cap = cv2.VideoCapture(str(cut))
    announced = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    if announced != 8:
        pytest.skip(f"this OpenCV build does not announce the AVI's length ({announced})")
    reader = open_stereo(cut, full)
    with pytest.raises(VideoError, match=r"cut\.avi \(left view\) is truncated: it ended after \d of the 8 frames"):
        for _ in reader.batches(4):
            pass
    reader.close()


# -- odd image sizes -------------------------------------------------------------------

def test_video_sink_refuses_or_pads_odd_sizes(tmp_path):
    """OpenCV's mp4v writer silently cut a 65x49 frame to 64x48."""
    with pytest.raises(ValueError, match="even"):
        VideoSink(tmp_path / "a.mp4", 30.0, (65, 49))
    assert not list(tmp_path.iterdir())  # no temporary left behind
    with VideoSink(tmp_path / "b.mp4", 30.0, (65, 49), pad=True) as sink:
        for _ in range(3):
            sink.write(np.full((49, 65, 3), 120, np.uint8))
    n, shape = n_frames_and_size(tmp_path / "b.mp4")
    assert n == 3 and shape == (50, 66, 3)


def odd_rig(tmp_path):
    K = default_rig().K1.copy()
    K[0, 2], K[1, 2] = 320.0, 240.0
    return write_rig(tmp_path / "odd.yaml", K1=K, K2=K, image_size=(641, 481))


def test_synth_refuses_a_rig_of_odd_size(tmp_path, capsys):
    """synth wrote 640x480 videos beside a 641x481 rig.yaml, which process then refused."""
    out = tmp_path / "o"
    rc, cap = run(["synth", str(out), "--frames", "2", "--rig", str(odd_rig(tmp_path))], capsys)
    assert rc == 2 and one_line_error(cap, "synth") and "641x481" in cap.err, cap.err
    assert not out.exists()


def test_render_pads_an_odd_size_and_checks_fps(tmp_path, capsys):
    csv = tmp_path / "a.csv"
    csv.write_text("frame," + ",".join(JOINT_NAMES) + "\n" + "".join(
        f"{i}," + ",".join(f"{v:g}" for v in GESTURES[g]) + "\n" for i, g in enumerate(("open", "fist"))))
    out = tmp_path / "odd.mp4"
    rc, _ = run(["render", str(csv), "--rig", str(odd_rig(tmp_path)), "--out", str(out)], capsys)
    assert rc == 0
    n, shape = n_frames_and_size(out)
    assert n == 2 and shape == (482, 642, 3)  # not cut to 640x480
    # a frame rate the mp4 writer cannot open used to end in an OSError traceback
    rc, cap = run(["render", str(csv), "--out", str(tmp_path / "fast.mp4"), "--fps", "1e9"], capsys)
    assert rc == 2 and one_line_error(cap, "render") and "--fps" in cap.err, cap.err
    assert not (tmp_path / "fast.mp4").exists()
    # 0.001 frames/s passed the check and failed at the writer, after the frames were rendered
    for fps in ("0.001", "nan"):
        rc, cap = run(["render", str(csv), "--out", str(tmp_path / "slow.mp4"), "--fps", fps], capsys)
        assert rc == 2 and one_line_error(cap, "render") and "--fps must lie in [0.01, 1000]" in cap.err, cap.err
    assert run(["render", str(csv), "--out", str(tmp_path / "slow.mp4"), "--fps", "0.01"], capsys)[0] == 0


def test_synth_refuses_a_frame_rate_the_writer_cannot_open(tmp_path, capsys):
    # 0.001 frames/s failed at the video writer and left the empty folder synth had made
    out = tmp_path / "clip"
    rc, cap = run(["synth", str(out), "--frames", "2", "--fps", "0.001"], capsys)
    assert rc == 2 and one_line_error(cap, "synth") and "--fps must lie in [0.01, 1000]" in cap.err, cap.err
    assert not out.exists()


# -- synth --frames beside --postures -----------------------------------------------------

def test_synth_frames_may_repeat_the_postures_count(tmp_path, capsys):
    p = tmp_path / "p.json"
    p.write_text(json.dumps([{"name": "a", "index_pip_flex": 30}, {"name": "b"}]))
    rc, _ = run(["synth", str(tmp_path / "o"), "--postures", str(p), "--frames", "2"], capsys)
    assert rc == 0 and json.loads((tmp_path / "o" / "labels.json").read_text())["n_frames"] == 2
    rc, cap = run(["synth", str(tmp_path / "o2"), "--postures", str(p), "--frames", "3"], capsys)
    assert rc == 2 and one_line_error(cap, "synth") and "2 posture" in cap.err, cap.err
    assert not (tmp_path / "o2").exists()


# -- evaluate's frames per second -----------------------------------------------------------

def test_evaluate_fps_leaves_the_first_call_out(monkeypatch):
    """The first pipeline call (graph tracing, compiled code loading: seconds) set the fps of a small --n."""
    calls = []
    real = Pipeline.process

    def slow_first(self, *a, **kw):
        calls.append(1)
        if len(calls) == 1:
            time.sleep(1.0)
        return real(self, *a, **kw)

    monkeypatch.setattr(Pipeline, "process", slow_first)
    s = evaluation_mod.evaluate_postures(np.zeros((1, 20)), default_rig(), default_palm_pose(), detector="oracle")
    assert s["n_postures"] == 1 and s["frames_per_second"] > 2.0


# -- detect-eval ------------------------------------------------------------------------------

def test_detect_eval_empty_weights_file_is_a_one_line_error(tmp_path, capsys):
    """torch.load raised EOFError on an empty file, which the command did not catch (a traceback)."""
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    rc, cap = run(["detect-eval", "--n", "1", "--cnn", str(empty), "--quiet"], capsys)
    assert rc == 2 and one_line_error(cap, "detect-eval") and "empty.pt" in cap.err, cap.err


def test_detect_eval_weights_that_are_not_a_torch_file_are_a_one_line_error(tmp_path, capsys):
    # arbitrary bytes (a pickle opcode torch's safe loader refuses): an UnpicklingError traceback
    junk = tmp_path / "junk.pt"
    junk.write_bytes(bytes(range(256)) * 4)
    rc, cap = run(["detect-eval", "--n", "1", "--cnn", str(junk), "--quiet"], capsys)
    assert rc == 2 and one_line_error(cap, "detect-eval") and "junk.pt" in cap.err, cap.err
    assert "not a PyTorch weights file" in cap.err


@pytest.mark.parametrize("command, n", [("evaluate", 10 ** 13), ("evaluate", 10 ** 18),
                                        ("detect-eval", 10 ** 11), ("detect-eval", 10 ** 15)])
def test_an_n_too_large_for_memory_is_a_one_line_error(capsys, command, n):
    # a typing slip in --n: numpy's MemoryError ("Unable to allocate 146 TiB") or, past the largest array,
    # its ValueError ("array is too big") was a traceback; these sizes exceed any address space
    rc, cap = run([command, "--n", str(n), "--quiet"] + (["--detector", "oracle"] if command == "evaluate" else []),
                  capsys)
    assert rc == 2 and one_line_error(cap, command) and f"--n {n}" in cap.err and "memory" in cap.err, cap.err


def test_detector_timing_leaves_the_warm_up_out():
    """With --n 1 the batch-1 time was one call, the third: torch was still specialising its graphs then."""
    from grefit.detect.common import Detections
    from grefit.detect.evaluate import MIN_TIMED_CALLS, _time_detect

    class Slow:
        calls = 0

        def detect(self, images):
            self.calls += 1
            if self.calls <= 3:
                time.sleep(0.3)
            return Detections(np.zeros((len(images), 5, 2)), np.zeros((len(images), 5)), np.ones(len(images), bool))

    det = Slow()
    ms = _time_detect(det, np.zeros((1, 8, 8, 3), np.uint8), 1)
    assert ms < 100 and det.calls >= 3 + MIN_TIMED_CALLS


# -- the environment the CLI sets up --------------------------------------------------------------

def test_cli_bounds_the_openmp_spin_and_keeps_the_users_setting(monkeypatch):
    """libgomp's default spin made detection up to 30-50x slower when another process was busy on one of two cores."""
    import grefit.cli as cli

    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    cli.bounded_omp_spin()
    assert os.environ["GOMP_SPINCOUNT"] == cli.OMP_SPINCOUNT
    monkeypatch.setenv("GOMP_SPINCOUNT", "123")
    cli.bounded_omp_spin()
    assert os.environ["GOMP_SPINCOUNT"] == "123"
    monkeypatch.delenv("GOMP_SPINCOUNT")
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    cli.bounded_omp_spin()
    assert "GOMP_SPINCOUNT" not in os.environ
    # the command line itself: set before torch is loaded (libgomp reads it then)
    env = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    code = ("import os, sys; import grefit.cli as c; c.main(['hand', '--json']); "
            "sys.stderr.write(os.environ.get('GOMP_SPINCOUNT', '-'))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0 and p.stderr.strip().endswith(cli.OMP_SPINCOUNT), p.stderr


@pytest.mark.parametrize("argv", [["process"], ["evaluate", "--n", "abc"], ["synth"], ["bogus"], []])
def test_argparse_errors_are_one_line(capsys, argv):
    from grefit.cli import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("grefit") and "error:" in err and err.count("\n") == 1


def test_evaluate_notes_views_of_another_size_than_the_detectors_learnt(tmp_path, capsys):
    from grefit.cli import main

    r = default_rig()
    K = np.array(r.K1, float)
    K[:2] *= 1.25  # 800x600: the same field of view
    rig = write_rig(tmp_path / "big.yaml", K1=K, K2=K, image_size=(800, 600))
    assert main(["evaluate", "--n", "1", "--rig", str(rig), "--json", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "trained on 640x480 views; these are 800x600" in cap.err and "fingertip_mean_mm" in cap.out
    assert main(["evaluate", "--n", "1", "--json", "--quiet"]) == 0
    assert "trained on" not in capsys.readouterr().err


@pytest.mark.parametrize("length, detector, noted", [(140, "cnn", True), (240, "cnn", True), (160, "cnn", False),
                                                      (210, "cnn", False), (140, "oracle", False)])
def test_evaluate_notes_a_hand_far_from_the_one_the_detectors_learnt(capsys, length, detector, noted):
    # the CNN learnt the 185 mm hand: at 140 mm its pixel error was 2.4 px (1.4 at 160), said rather than silent
    from grefit.cli import main

    argv = ["evaluate", "--n", "1", "--hand-length", str(length), "--detector", detector, "--json", "--quiet"]
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert ("trained on the 185 mm hand" in cap.err) == noted and "fingertip_mean_mm" in cap.out
    if noted:
        assert f"at {length} mm" in cap.err and cap.err.count("\n") == 1


def test_views_smaller_than_the_detectors_crops_are_a_one_line_error(tmp_path, capsys):
    # 64x48 views: the CNN's 96-px and the LLM's 80-px crops do not fit; it was a traceback from the detector
    K = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    rig = write_rig(tmp_path / "tiny.yaml", K1=K, K2=K, image_size=(64, 48))
    for det, side in (("cnn", 96), ("llm", 80)):
        rc, cap = run(["evaluate", "--n", "1", "--rig", str(rig), "--quiet", "--detector", det], capsys)
        assert rc == 2 and one_line_error(cap, "evaluate") and f"at least {side}x{side}" in cap.err, cap.err
    write_frames(tmp_path / "l.mp4", 2, size=(64, 48))
    write_frames(tmp_path / "r.mp4", 2, size=(64, 48))
    out = tmp_path / "out"
    rc, cap = run(["process", str(tmp_path / "l.mp4"), str(tmp_path / "r.mp4"), "--rig", str(rig), "--out", str(out),
                   "--quiet"], capsys)
    assert rc == 2 and one_line_error(cap, "process") and "64x48" in cap.err, cap.err
    assert not out.exists()  # refused before anything is written
    # the true pixels need no crops: the oracle still runs on such views
    assert main(["evaluate", "--n", "1", "--rig", str(rig), "--quiet", "--detector", "oracle", "--json"]) == 0


@pytest.mark.parametrize("command", ["synth", "render", "evaluate", "process"])
def test_a_rig_of_absurd_size_is_a_one_line_error(tmp_path, capsys, monkeypatch, command):
    # image_width 100000 (a slip for 1000): a ValueError traceback from the renderer, or OpenCV's
    # "Failed to allocate 40000000000 bytes" while rectifying; now refused where the rig is read
    rig = tmp_path / "huge.yaml"  # written as text: StereoRig.save would build the (huge) rectification maps
    text = write_rig(tmp_path / "ok.yaml").read_text()
    rig.write_text(text.replace("image_width: 640", "image_width: 100000").replace("image_height: 480",
                                                                                   "image_height: 100000"))
    csv_path = tmp_path / "a.csv"
    csv_path.write_text("frame," + ",".join(JOINT_NAMES) + "\n0" + ",0" * 20 + "\n")
    write_frames(tmp_path / "l.mp4", 1)
    argv = {"synth": ["synth", str(tmp_path / "o"), "--quiet"], "render": ["render", str(csv_path), "--out",
                                                                          str(tmp_path / "v.mp4")],
            "evaluate": ["evaluate", "--n", "1", "--quiet"],
            "process": ["process", str(tmp_path / "l.mp4"), str(tmp_path / "l.mp4"), "--out", str(tmp_path / "p")]}
    argv = argv[command] + ["--rig", str(rig)]
    rc, cap = run(argv, capsys)
    assert rc == 2 and one_line_error(cap, command) and "100000x100000" in cap.err, cap.err
    if command in ("synth", "render"):  # past that check, the renderer's own limit is one line too
        import grefit.commands._inputs as inputs_mod

        monkeypatch.setattr(inputs_mod, "MAX_IMAGE_SIDE", 10 ** 6)
        rc, cap = run(argv, capsys)
        assert rc == 2 and one_line_error(cap, command) and "larger than this OpenGL can render" in cap.err, cap.err
    assert not (tmp_path / "o").exists() and not (tmp_path / "v.mp4").exists() and not (tmp_path / "p").exists()


@pytest.mark.parametrize("content", [None, "[]", "not json"])
def test_evaluate_bad_postures_file_with_n_is_one_line(tmp_path, capsys, content):
    # the note that --n is ignored came before the file was read: two lines for one mistake
    path = tmp_path / "postures.json"
    if content is not None:
        path.write_text(content)
    rc, cap = run(["evaluate", "--n", "2", "--postures", str(path), "--json", "--quiet"], capsys)
    assert rc == 2 and one_line_error(cap, "evaluate") and cap.out == ""



@pytest.mark.parametrize("command, case", [("process", "mono, missing rig"), ("process", "frames not the rig's size"),
                                           ("evaluate", "--n 0")])
def test_notes_wait_until_the_inputs_passed_their_checks(tmp_path, capsys, command, case):
    # the --mono and detector-size notes came before later checks: a mistake gave a note and the error
    r = default_rig()
    K = np.array(r.K1, float)
    K[:2] *= 1.25
    big = write_rig(tmp_path / "big.yaml", K1=K, K2=K, image_size=(800, 600))  # noted: not the trained 640x480
    write_frames(tmp_path / "l.mp4", 2)
    write_frames(tmp_path / "r.mp4", 2)
    l, r_ = str(tmp_path / "l.mp4"), str(tmp_path / "r.mp4")
    args = {"mono, missing rig": [l, r_, "--mono", "--rig", str(tmp_path / "missing.yaml")],
            "frames not the rig's size": [l, r_, "--rig", str(big)],   # 640x480 frames, an 800x600 rig
            "--n 0": ["--n", "0", "--rig", str(big)]}[case]
    extra = ["--out", str(tmp_path / "out")] if command == "process" else []
    rc, cap = run([command, *args, *extra, "--quiet"], capsys)
    assert rc == 2 and one_line_error(cap, command), cap.err


def test_evaluate_names_the_given_postures_off_the_coupling(tmp_path, capsys):
    # the PSOMs assume DIP = 2/3 PIP: a posture off it is recovered wrongly by construction, and says so
    coupled = {"name": "bent", "index_pip_flex": 60.0, "index_dip_flex": 40.0}
    off = {"name": "hooked", "index_pip_flex": 0.0, "index_dip_flex": 60.0}
    path = tmp_path / "postures.json"
    path.write_text(json.dumps([coupled, off]))
    rc, cap = run(["evaluate", "--postures", str(path), "--detector", "oracle", "--json", "--quiet"], capsys)
    assert rc == 0 and json.loads(cap.out)["n_postures"] == 2
    assert "1 of 2 postures" in cap.err and "(postures 1)" in cap.err and "coupling" in cap.err, cap.err
    path.write_text(json.dumps([coupled]))
    rc, cap = run(["evaluate", "--postures", str(path), "--detector", "oracle", "--json", "--quiet"], capsys)
    assert rc == 0 and cap.err == ""


@pytest.mark.parametrize("command", ["evaluate", "process"])
@pytest.mark.parametrize("options, words", [(["--mono", "--stereo", "fused"], "--stereo fused"),
                                            (["--mono", "--no-right-check"], "--mono"),
                                            (["--no-right-check"], "--stereo tips"),
                                            (["--stereo", "fused", "--no-right-check"], "--stereo fused")])
def test_options_the_mode_does_not_use_are_refused(tmp_path, capsys, command, options, words):
    # they were ignored without a word: --mono matches no views, the right check belongs to template stereo
    write_frames(tmp_path / "l.mp4", 2)
    argv = {"evaluate": ["evaluate", "--n", "1", "--quiet"],
            "process": ["process", str(tmp_path / "l.mp4"), str(tmp_path / "l.mp4"), "--out", str(tmp_path / "p")]}
    rc, cap = run(argv[command] + options, capsys)
    assert rc == 2 and one_line_error(cap, command) and words in cap.err and "does not apply" in cap.err, cap.err
    assert not (tmp_path / "p").exists()


def test_evaluate_review_findings(tmp_path, capsys):
    # a posture object with no joint name among its keys was evaluated as the flat open hand
    for doc in ([{str(j): 30 for j in range(20)}], [{"angles": [30] * 20}]):
        (tmp_path / "p.json").write_text(json.dumps(doc))
        rc, cap = run(["evaluate", "--postures", str(tmp_path / "p.json"), "--detector", "oracle", "--quiet"], capsys)
        assert rc == 2 and one_line_error(cap, "evaluate") and "no joint name among its keys" in cap.err, cap.err
    # a value just past a limit was shown rounded onto the limit
    (tmp_path / "p.json").write_text(json.dumps([{"index_mcp_flex": 90.0000001}]))
    rc, cap = run(["evaluate", "--postures", str(tmp_path / "p.json"), "--detector", "oracle", "--quiet"], capsys)
    assert rc == 2 and "index_mcp_flex = 90.0000001 deg" in cap.err, cap.err
    # the JSON names what it was computed from
    (tmp_path / "p.json").write_text(json.dumps([{"name": "open"}]))
    rc, cap = run(["evaluate", "--postures", str(tmp_path / "p.json"), "--detector", "oracle", "--quiet", "--json"],
                  capsys)
    assert rc == 0, cap.err
    s = json.loads(cap.out)
    assert s["inputs"]["postures"] == str(tmp_path / "p.json") and s["inputs"]["rig"] == "data/rig.yaml"


def test_evaluate_postures_names_an_empty_batch():
    import numpy as np

    from grefit.evaluation import evaluate_postures
    from grefit.rig import default_palm_pose, default_rig

    with pytest.raises(ValueError, match="angles holds no postures"):
        evaluate_postures(np.zeros((0, 20)), default_rig(), default_palm_pose(), detector="oracle")


def test_evaluate_notes_a_hand_outside_the_views_and_few_measured(tmp_path, capsys):
    # a hand wholly outside the views read "n/a" everywhere without a word (a review)
    (tmp_path / "palm.json").write_text(json.dumps({"R": [[1, 0, 0], [0, -1, 0], [0, 0, -1]],
                                                    "t": [0.6, 0.095, 0.37]}))
    rc, cap = run(["evaluate", "--n", "2", "--detector", "oracle", "--quiet", "--palm", str(tmp_path / "palm.json")],
                  capsys)
    assert rc == 0 and "no fingertip is visible in both views" in cap.err, cap.err
    rc, cap = run(["evaluate", "--n", "2", "--detector", "oracle", "--quiet"], capsys)
    assert rc == 0 and "note" not in cap.err


def test_evaluate_notes_few_measured_tips(capsys):
    from grefit.commands.evaluate import _note_few_measured

    _note_few_measured({"mode": "stereo", "n_visible_tips": 553, "n_measured": 12})
    assert "only 12 of the 553 visible tips were measured" in capsys.readouterr().err
    _note_few_measured({"mode": "mono", "n_visible_tips": 553, "n_measured": 400})
    assert capsys.readouterr().err == ""


def test_an_open_hand_with_a_label_and_a_frame_number_is_read(tmp_path, capsys):
    # the no-joint-name check refused {"name": "open", "frame": 0}, an open hand with its metadata (a review)
    (tmp_path / "p.json").write_text(json.dumps([{"name": "open", "frame": 0}, {"id": 7, "weight": 1.0}]))
    rc, cap = run(["evaluate", "--postures", str(tmp_path / "p.json"), "--detector", "oracle", "--quiet"], capsys)
    assert rc == 0, cap.err


def test_evaluate_names_the_case_where_nothing_was_measured(capsys):
    from grefit.commands.evaluate import _note_few_measured

    _note_few_measured({"mode": "stereo", "n_visible_tips": 20, "n_measured": 0})
    err = capsys.readouterr().err
    assert "none of the 20 visible tips was measured" in err and "those few" not in err
