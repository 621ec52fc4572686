"""``grefit synth``: videos that OpenCV reads back, labels, overwriting rules, bad input."""

import json

import cv2
import numpy as np
import pytest

from grefit.cli import main
from grefit.hand import JOINT_NAMES
from grefit.rig import StereoRig, default_rig


def n_frames(path):
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def test_synth_60_frames(tmp_path, capsys):
    out = tmp_path / "clip"
    assert main(["synth", str(out), "--frames", "60", "--seed", "3"]) == 0
    assert n_frames(out / "left.mp4") == 60 and n_frames(out / "right.mp4") == 60
    doc = json.loads((out / "labels.json").read_text())
    assert doc["n_frames"] == 60 and len(doc["frames"]) == 60
    assert doc["joint_names"] == list(JOINT_NAMES)
    f0 = doc["frames"][0]
    assert np.asarray(f0["pixels_left"]).shape == (5, 2) and len(f0["visible"]) == 5
    rig = StereoRig.load(out / "rig.yaml")
    np.testing.assert_array_equal(rig.K1, default_rig().K1)
    # the first decoded frame is the rendered frame up to mp4 compression
    from grefit.render import Renderer
    from grefit.rig import PalmPose

    lab = f0
    img = Renderer().render(np.array(lab["angles_deg"]), rig, "left", PalmPose(**lab["palm_pose"])).rgb
    cap = cv2.VideoCapture(str(out / "left.mp4"))
    frame = cv2.cvtColor(cap.read()[1], cv2.COLOR_BGR2RGB)
    cap.release()
    assert cv2.PSNR(frame, img) > 30
    assert not list(out.glob(".*"))  # no temporary files left behind
    # an existing output is kept without --force
    before = (out / "labels.json").read_bytes()
    assert main(["synth", str(out), "--frames", "2"]) == 2
    assert "exists" in capsys.readouterr().err
    assert (out / "labels.json").read_bytes() == before


def test_synth_postures_one_frame_each(tmp_path):
    postures = [{"name": "curl", "index_mcp_flex": 60, "index_pip_flex": 80}, {"name": "open"}, {"thumb_cmc_abd": 30}]
    p = tmp_path / "p.json"
    p.write_text(json.dumps(postures))
    out = tmp_path / "o"
    assert main(["synth", str(out), "--postures", str(p), "--force"]) == 0
    doc = json.loads((out / "labels.json").read_text())
    assert len(doc["frames"]) == 3 and n_frames(out / "left.mp4") == 3
    a = np.array(doc["frames"][0]["angles_deg"])
    assert a[JOINT_NAMES.index("index_pip_flex")] == 80 and a[JOINT_NAMES.index("index_dip_flex")] == 0
    assert np.all(np.array(doc["frames"][1]["angles_deg"]) == 0)


@pytest.mark.parametrize(
    "content, words",
    [
        ('[{"name": "x", "index_pip": 10, "thumb_flex": 3}]', ["index_pip", "thumb_flex"]),
        ('[{"index_pip_flex": 300}]', ["index_pip_flex", "limits"]),
        ('[{"name": "x", "Index_PIP_flex": 40}]', ["Index_PIP_flex", "nearest: index_pip_flex"]),
        ('{"index_pip_flex": 3', ["invalid JSON"]),
        ('[{"index_pip_flex": "ten"}]', ["index_pip_flex"]),
        ("[]", ["non-empty"]),
        # json keeps the last of two like-named keys: the first angle was dropped silently
        ('[{"index_pip_flex": 10, "index_pip_flex": 50}]', ["posture 0", "index_pip_flex", "more than once"]),
        # whole numbers past int64 reach Python as ints that np.isfinite cannot take: a TypeError traceback
        ('[{"index_pip_flex": 1' + "0" * 30 + '}]', ["posture 0", "index_pip_flex", "limits"]),
        ('[{"index_pip_flex": 1' + "0" * 400 + '}]', ["posture 0", "index_pip_flex", "finite number"]),
    ],
)
def test_bad_postures_are_one_line_errors(tmp_path, capsys, content, words):
    p = tmp_path / "p.json"
    p.write_text(content)
    assert main(["synth", str(tmp_path / "o"), "--postures", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and all(w in err for w in words), err
    assert not (tmp_path / "o" / "left.mp4").exists()


@pytest.mark.parametrize("content", ["x: [\n", "%YAML:1.0\n---\nK1: 3\n"])
def test_bad_rig_is_a_one_line_error(tmp_path, capsys, content):
    bad = tmp_path / "bad.yaml"
    bad.write_text(content)
    assert main(["synth", str(tmp_path / "o"), "--rig", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.yaml" in err
    assert main(["synth", str(tmp_path / "o"), "--rig", str(tmp_path / "none.yaml")]) == 2
    assert "not found" in capsys.readouterr().err


def _rig_with(tmp_path, **changes):
    rig = default_rig()
    K1, T = rig.K1.copy(), rig.T.copy()
    if "f" in changes:
        K1[0, 0] = K1[1, 1] = changes["f"]
    if "T" in changes:
        T = np.asarray(changes["T"], float)
    path = tmp_path / "degenerate.yaml"
    text = tmp_path / "ok.yaml"
    rig.save(text)
    # edit the written file, as a user would: the class itself refuses such rigs
    fs = cv2.FileStorage(str(text), cv2.FILE_STORAGE_READ)
    out = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name in ("K1", "D1", "K2", "D2", "R", "T"):
        m = fs.getNode(name).mat()
        out.write(name, {"K1": K1, "T": T.reshape(3, 1)}.get(name, m))
    out.write("image_width", 640)
    out.write("image_height", 480)
    out.release()
    fs.release()
    return path


@pytest.mark.parametrize("change, words", [({"f": 0.0}, ("K1", "focal")), ({"T": [0, 0, 0]}, ("baseline",))])
def test_degenerate_rig_is_refused_before_anything_is_written(tmp_path, capsys, change, words):
    bad = _rig_with(tmp_path, **change)
    assert main(["synth", str(tmp_path / "o"), "--frames", "2", "--rig", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and all(w in err for w in words), err
    assert not (tmp_path / "o").exists()
    with pytest.raises(ValueError, match=words[0]):
        StereoRig.load(bad)


def test_palm_behind_the_camera_and_negative_seed_are_refused(tmp_path, capsys):
    palm = tmp_path / "palm.json"
    palm.write_text(json.dumps({"R": [[1, 0, 0], [0, -1, 0], [0, 0, -1]], "t": [0.0, 0.1, -0.37]}))
    assert main(["synth", str(tmp_path / "o"), "--frames", "2", "--palm", str(palm)]) == 2
    assert "behind the left camera" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "o"), "--frames", "2", "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option, value", [("--noise", "nan"), ("--noise", "inf"), ("--blur", "nan"), ("--noise", "-1")])
def test_non_finite_noise_and_blur_are_one_line_errors(tmp_path, capsys, option, value):
    # NaN or inf passed the negative check and reached RenderStyle's ValueError: a traceback, and an empty
    # output folder left behind (before RenderStyle checked its fields, NaN noise rendered garbage frames)
    assert main(["synth", str(tmp_path / "o"), "--frames", "2", option, value]) == 2
    err = capsys.readouterr().err
    assert option in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_synth_quiet_has_no_progress_bar(tmp_path, capsys):
    assert main(["synth", str(tmp_path / "a"), "--frames", "2"]) == 0
    assert "synth" in capsys.readouterr().err  # the bar
    assert main(["synth", str(tmp_path / "b"), "--frames", "2", "--quiet"]) == 0
    assert "synth:" not in capsys.readouterr().err


@pytest.mark.parametrize("option", ["--postures", "--palm"])
@pytest.mark.parametrize("command", ["synth", "evaluate"])
def test_json_nested_too_deep_is_a_one_line_error(tmp_path, capsys, command, option):
    # lists nested past Python's recursion limit: json raises RecursionError, which was a traceback
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100000 + "]" * 100000)
    args = [str(tmp_path / "o")] if command == "synth" else ["--detector", "oracle"]
    assert main([command, *args, option, str(deep), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"grefit {command}: error:") and "deep.json" in err, err
    assert not (tmp_path / "o").exists()


def test_posture_and_palm_files_may_start_with_a_byte_order_mark(tmp_path):
    # Notepad's UTF-8 starts with a BOM: json refused it ("Unexpected UTF-8 BOM"), exit 2
    from grefit.rig import DEFAULT_PALM_POSE_PATH, PalmPose

    p, palm = tmp_path / "p.json", tmp_path / "palm.json"
    p.write_bytes(b"\xef\xbb\xbf" + json.dumps([{"name": "x", "index_pip_flex": 45}]).encode())
    palm.write_bytes(b"\xef\xbb\xbf" + DEFAULT_PALM_POSE_PATH.read_bytes())
    np.testing.assert_array_equal(PalmPose.load(palm).t, PalmPose.load(DEFAULT_PALM_POSE_PATH).t)
    out = tmp_path / "o"
    assert main(["synth", str(out), "--postures", str(p), "--palm", str(palm), "--quiet"]) == 0
    a = json.loads((out / "labels.json").read_text())["frames"][0]["angles_deg"]
    assert a[JOINT_NAMES.index("index_pip_flex")] == 45


@pytest.mark.parametrize("command", ["synth", "evaluate"])
def test_postures_that_look_like_radians_are_noted(tmp_path, capsys, command):
    # the files hold degrees: radians (a fist's flexions 1.2-1.6) passed the limits and gave a nearly open hand
    # without a word; the note names the file, the angles are used as given
    rad = {"name": "fist in radians", "index_mcp_flex": 1.57, "index_pip_flex": 1.6, "index_dip_flex": 1.07}
    for i, (posture, noted) in enumerate([(rad, True), ({**rad, "index_mcp_flex": 60}, False)]):
        p = tmp_path / f"p{i}.json"
        p.write_text(json.dumps([posture]))
        args = [str(tmp_path / f"o{i}")] if command == "synth" else ["--detector", "oracle", "--json"]
        assert main([command, *args, "--postures", str(p), "--quiet"]) == 0
        err = capsys.readouterr().err
        assert (f"{p}: every angle lies within" in err and "radians" in err) == noted, err


def _limited(argv, limit_bytes):
    """Run ``grefit argv`` in a child whose files may not grow past ``limit_bytes`` (a disk that fills up)."""
    import resource
    import subprocess
    import sys

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-m", "grefit.cli", *argv], capture_output=True, text=True, preexec_fn=limit,
                          timeout=300)


def test_a_disk_that_fills_up_is_a_one_line_error_and_leaves_no_broken_files(tmp_path):
    # OpenCV's writers fail silently: synth said "wrote 10 frames" over truncated, unreadable videos (and an
    # empty rig file); hand --export and the labels were tracebacks
    r = _limited(["synth", str(tmp_path / "clip"), "--frames", "10", "--quiet"], 20_000)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "came out unreadable" in r.stderr, r.stderr
    assert not [p.name for p in (tmp_path / "clip").iterdir() if not p.name.startswith(".")]
    r = _limited(["hand", "--export", str(tmp_path / "hand.glb")], 50_000)
    assert r.returncode == 2 and r.stderr.startswith("grefit hand: error: cannot write") and r.stderr.count("\n") == 1
    assert not (tmp_path / "hand.glb").exists()


def test_a_rig_file_that_could_not_be_written_whole_is_an_os_error(tmp_path, monkeypatch):
    import cv2 as cv

    class Silent:  # a FileStorage that writes nothing, as OpenCV's does on a full disk
        def __init__(self, *a):
            pass

        def __getattr__(self, name):
            return lambda *a, **k: None

    rig = default_rig()
    rig.rectify()
    monkeypatch.setattr(cv, "FileStorage", Silent)
    with pytest.raises(OSError, match="could not write"):
        rig.save(tmp_path / "rig.yaml")
    assert not (tmp_path / "rig.yaml").exists()


def test_sigterm_during_synth_leaves_no_temporaries(tmp_path):
    # SIGTERM (a job scheduler's stop) left the hidden temporary videos; Ctrl-C already removed them
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "clip"
    child = subprocess.Popen([sys.executable, "-m", "grefit.cli", "synth", str(out), "--frames", "2000", "--quiet"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out.exists() and any(p.name.startswith(".") for p in out.iterdir())):
        assert child.poll() is None and time.monotonic() < deadline, "synth ended before writing"
        time.sleep(0.05)
    time.sleep(0.5)  # frames going into the temporaries
    child.send_signal(signal.SIGTERM)
    err = child.communicate(timeout=60)[1]
    assert child.returncode == 143 and err.strip().splitlines()[-1] == "terminated", err[-2000:]
    assert not out.exists() or [p.name for p in out.iterdir()] == []
