"""``--hand-length MM``: the commands' hand of another size, threaded through every stage."""

import csv
import json

import cv2
import numpy as np
import pytest

import grefit.posture as posture_mod
import grefit.render as render_mod
from grefit.cli import COMMANDS, main
from grefit.hand import FINGERS, JOINT_NAMES, HandModel
from grefit.rig import default_palm_pose, default_rig
from grefit.synth import GESTURES, render_stereo

from psom._cli import OneLineParser, build_parser


def run(args, capsys):
    rc = main(args)
    return rc, capsys.readouterr()


@pytest.fixture
def hand_spy(monkeypatch):
    """The hand lengths of every Renderer and HandPosture built while the test runs."""
    seen = {"renderer": set(), "posture": set()}
    for cls, key in ((render_mod.Renderer, "renderer"), (posture_mod.HandPosture, "posture")):
        orig = cls.__init__

        def init(self, *a, _orig=orig, _key=key, **kw):
            _orig(self, *a, **kw)
            seen[_key].add(float(self.hand.hand_length_mm))

        monkeypatch.setattr(cls, "__init__", init)
    return seen


# -- grefit hand ------------------------------------------------------------------

def test_hand_json_scales_the_segments(capsys):
    rc, cap = run(["hand", "--json"], capsys)
    base = json.loads(cap.out)
    rc2, cap = run(["hand", "--json", "--hand-length", "200"], capsys)
    assert rc == rc2 == 0
    d = json.loads(cap.out)
    assert base["hand_length_mm"] == 185.0 and d["hand_length_mm"] == 200.0
    assert d["joints"] == base["joints"]  # the limits do not depend on the size
    assert d["segments"].keys() == base["segments"].keys()
    for f in FINGERS:
        for k, v in base["segments"][f].items():
            assert d["segments"][f][k] == pytest.approx(v * 200 / 185, rel=1e-12)


@pytest.mark.parametrize("value", ["0", "-5", "nan", "inf", "-inf", "99", "301", "1e400"])
@pytest.mark.parametrize("command", ["hand", "evaluate", "synth", "render", "process"])
def test_bad_hand_length_is_one_line_exit_2(tmp_path, capsys, command, value):
    out = tmp_path / "out"
    argv = {
        "hand": ["hand", "--json"],
        "evaluate": ["evaluate", "--n", "2", "--detector", "oracle", "--quiet"],
        "synth": ["synth", str(out), "--frames", "2"],
        "render": ["render", str(tmp_path / "angles.csv"), "--out", str(tmp_path / "out.mp4")],
        "process": ["process", str(tmp_path / "l.mp4"), str(tmp_path / "r.mp4"), "--out", str(out), "--quiet"],
    }[command]
    rc, cap = run(argv + [f"--hand-length={value}"], capsys)
    lines = cap.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "--hand-length" in lines[0] and "Traceback" not in cap.err
    assert cap.out == "" and not out.exists() and not (tmp_path / "out.mp4").exists()


def test_non_numeric_hand_length_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["hand", "--hand-length", "big"])
    rc = e.value.code
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--hand-length" in err


@pytest.mark.parametrize("command", ["hand", "evaluate", "synth", "render", "process"])
def test_help_names_the_option(command):
    parser = build_parser("grefit", "", COMMANDS, OneLineParser)
    sub = parser._subparsers._group_actions[0].choices[command]
    text = sub.format_help()
    assert "--hand-length MM" in text and "default 185" in text


# -- the library: render_stereo(hand=...) -------------------------------------------

def test_render_stereo_takes_a_hand():
    rig, palm = default_rig(), default_palm_pose()
    big = HandModel(210)
    a = GESTURES["spread"]
    _, _, lab = render_stereo(a, rig, palm, hand=big)
    assert np.allclose(lab["fingertips_hand"], big.fingertips(a))
    renderer = render_mod.Renderer(*rig.image_size, hand=big)
    _, _, lab2 = render_stereo(a, rig, palm, renderer=renderer, hand=HandModel(210))  # an equal hand is fine
    assert np.allclose(lab2["pixels_left"], lab["pixels_left"])
    _, _, lab3 = render_stereo(a, rig, palm, renderer=renderer)  # default: the renderer's hand
    assert np.allclose(lab3["fingertips_hand"], lab["fingertips_hand"])
    with pytest.raises(ValueError, match="185 mm"):
        render_stereo(a, rig, palm, renderer=render_mod.Renderer(*rig.image_size), hand=big)


# -- grefit evaluate ------------------------------------------------------------------

def test_evaluate_oracle_with_another_hand(capsys, hand_spy):
    rc, cap = run(["evaluate", "--n", "2", "--detector", "oracle", "--hand-length", "160", "--json", "--quiet"],
                  capsys)
    assert rc == 0
    s = json.loads(cap.out)
    assert s["hand_length_mm"] == 160.0
    assert s["psom_stage_mean_mm"] < 0.5 and s["fingertip_mean_mm"] < 0.5
    assert hand_spy["renderer"] == {160.0} and hand_spy["posture"] == {160.0}
    rc, cap = run(["evaluate", "--n", "2", "--detector", "oracle", "--hand-length", "160", "--quiet"], capsys)
    assert rc == 0 and "hand 160 mm" in cap.out.splitlines()[0]


def test_evaluate_default_reports_185(capsys):
    rc, cap = run(["evaluate", "--n", "2", "--detector", "oracle", "--json", "--quiet"], capsys)
    assert rc == 0 and json.loads(cap.out)["hand_length_mm"] == 185.0
    rc, cap = run(["evaluate", "--n", "2", "--detector", "oracle", "--quiet"], capsys)
    assert rc == 0 and "hand " not in cap.out.splitlines()[0]  # the default's text is as it was


# -- grefit synth + process ----------------------------------------------------------------

@pytest.fixture(scope="module")
def clip210(tmp_path_factory):
    out = tmp_path_factory.mktemp("clip210")
    assert main(["synth", str(out), "--frames", "4", "--seed", "2", "--hand-length", "210"]) == 0
    return out


def process_args(clip, out, *extra):
    return ["process", str(clip / "left.mp4"), str(clip / "right.mp4"), "--rig", str(clip / "rig.yaml"),
            "--out", str(out), "--labels", str(clip / "labels.json"), "--quiet", *extra]


def fk_tip_errors_mm(clip, out, hand):
    """Forward kinematics of ``hand`` at the recovered angles against the labels' tips, on tips seen in both views."""
    doc = json.loads((clip / "labels.json").read_text())
    gt = np.array([f["fingertips_cam"] for f in doc["frames"]])
    vis = np.array([np.array(f["visible"]) & np.array(f["visible_right"]) for f in doc["frames"]])
    with open(out / "angles.csv", newline="") as fh:
        angles = np.array([[float(r[n]) for n in JOINT_NAMES] for r in csv.DictReader(fh)])
    tips = default_palm_pose().apply(hand.fingertips(angles).reshape(-1, 3)).reshape(-1, 5, 3)
    return 1000 * np.linalg.norm(tips - gt, axis=2)[vis]


def test_synth_records_the_hand_and_process_recovers_it(clip210, tmp_path, capsys, hand_spy):
    doc = json.loads((clip210 / "labels.json").read_text())
    assert doc["hand_length_mm"] == 210.0
    assert {"format", "n_frames", "fps", "seed", "rig", "videos", "joint_names", "fingers", "units", "fingertip",
            "frames"} <= set(doc) and doc["n_frames"] == 4
    big = HandModel(210)
    f0 = doc["frames"][0]
    assert np.allclose(f0["fingertips_hand"], big.fingertips(np.array(f0["angles_deg"])), atol=1e-6)

    out = tmp_path / "p210"
    rc, cap = run(process_args(clip210, out, "--hand-length", "210", "--render"), capsys)
    assert rc == 0 and "note:" not in cap.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["hand_length_mm"] == 210.0 and summary["mode"] == "stereo"
    err = fk_tip_errors_mm(clip210, out, big)
    assert err.size >= 10 and err.mean() < 0.5 and err.max() < 2.0
    assert hand_spy["posture"] == {210.0} and hand_spy["renderer"] == {210.0}  # PSOMs and reconstruction.mp4
    assert (out / "reconstruction.mp4").exists()

    # the same clip read with the default hand: a note, and far larger errors
    out = tmp_path / "p185"
    rc, cap = run(process_args(clip210, out), capsys)
    assert rc == 0 and "210 mm hand" in cap.err and len(cap.err.strip().splitlines()) == 1
    assert json.loads((out / "summary.json").read_text())["hand_length_mm"] == 185.0
    assert fk_tip_errors_mm(clip210, out, big).mean() > 5.0


def test_the_hand_length_is_part_of_the_resume_key(clip210, tmp_path, capsys):
    import grefit.commands.process as process_cmd

    parser = build_parser("grefit", "", COMMANDS, OneLineParser)
    out = tmp_path / "run"
    keys = {}
    for L in ("185", "210"):
        args = parser.parse_args(process_args(clip210, out, "--hand-length", L))
        _, _, reader, _, _, keys[L] = process_cmd.prepare(args)
        reader.close()
    assert keys["185"]["hand_length_mm"] == 185.0 and keys["210"]["hand_length_mm"] == 210.0
    assert {k: v for k, v in keys["185"].items() if k != "hand_length_mm"} == \
        {k: v for k, v in keys["210"].items() if k != "hand_length_mm"}

    out.mkdir()
    process_cmd.Checkpoint(out, keys["185"]).start()  # an interrupted run at 185 mm (no chunks yet)
    rc, cap = run(process_args(clip210, out, "--hand-length", "210"), capsys)
    assert rc == 2 and "interrupted run" in cap.err and not (out / "angles.csv").exists()

    # a checkpoint written before the key held a hand length was a run with the default hand
    old = {k: v for k, v in keys["185"].items() if k != "hand_length_mm"}
    (out / ".partial" / "key.json").write_text(json.dumps(old))
    assert process_cmd.Checkpoint(out, keys["185"]).matches()
    assert not process_cmd.Checkpoint(out, keys["210"]).matches()
    rc, cap = run(process_args(clip210, out, "--hand-length", "210", "--force"), capsys)
    assert rc == 0 and json.loads((out / "summary.json").read_text())["hand_length_mm"] == 210.0


# -- grefit render ----------------------------------------------------------------------

def test_render_draws_the_hand_of_the_given_length(tmp_path, capsys, hand_spy):
    path = tmp_path / "a.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("frame",) + JOINT_NAMES)
        w.writerow([0] + list(GESTURES["open"]))
    frames = {}
    for L in ("185", "240"):
        out = tmp_path / f"r{L}.mp4"
        rc, _ = run(["render", str(path), "--out", str(out), "--hand-length", L], capsys)
        assert rc == 0
        cap = cv2.VideoCapture(str(out))
        ok, frames[L] = cap.read()
        cap.release()
        assert ok
    assert hand_spy["renderer"] == {185.0, 240.0}
    skin = {L: int((np.abs(f.astype(int) - np.median(f.reshape(-1, 3), axis=0)).sum(axis=2) > 60).sum())
            for L, f in frames.items()}
    assert skin["240"] > 1.3 * skin["185"]  # a longer hand covers more of the view


def test_a_refused_hand_length_is_quoted_unrounded(capsys):
    # "got 300" for 300.0001, which looked like a value inside the range
    rc, cap = run(["hand", "--json", "--hand-length", "300.0001"], capsys)
    assert rc == 2 and "got 300.0001" in cap.err, cap.err
