"""``grefit hand``: JSON description and mesh export."""

import json

from grefit.cli import main
from grefit.hand import JOINT_NAMES


def test_hand_json(capsys):
    assert main(["hand", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [j["name"] for j in d["joints"]] == list(JOINT_NAMES)
    assert all({"name", "min_deg", "max_deg"} <= set(j) for j in d["joints"])
    assert d["hand_length_mm"] == 185.0 and "index" in d["segments"]


def test_hand_mesh_export(tmp_path):
    import trimesh

    assert main(["hand", "--export", str(tmp_path / "h.glb"), "--gesture", "fist"]) == 0
    scene = trimesh.load(tmp_path / "h.glb")
    assert len(scene.geometry) == 16
    assert main(["hand", "--export", str(tmp_path / "h.obj")]) == 0
    assert (tmp_path / "h.obj").stat().st_size > 1000
    assert main(["hand", "--export", str(tmp_path / "h.glb")]) == 2  # exists, no --force


def test_hand_gesture_without_export_is_noted(capsys, tmp_path):
    # --gesture poses the exported mesh only: without --export it would have been dropped without a word
    assert main(["hand", "--json", "--gesture", "fist"]) == 0
    err = capsys.readouterr().err
    assert "--gesture fist is ignored without --export" in err
    assert main(["hand", "--json"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["hand", "--export", str(tmp_path / "h.obj"), "--gesture", "nosuch"]) == 2
    assert not (tmp_path / "h.obj").exists()


def test_hand_empty_gesture_is_refused_not_taken_for_the_default(capsys, tmp_path):
    # `args.gesture or "open"` exported the open hand for --gesture "" and returned 0
    assert main(["hand", "--export", str(tmp_path / "h.obj"), "--gesture", ""]) == 2
    assert "unknown gesture ''" in capsys.readouterr().err
    assert not (tmp_path / "h.obj").exists()


def test_hand_unknown_gesture_is_refused_without_export_too(capsys):
    # it was noted as ignored and the command returned 0: a misspelt name went unnoticed
    assert main(["hand", "--gesture", "fsit"]) == 2
    err = capsys.readouterr().err
    assert "unknown gesture 'fsit'" in err and len(err.strip().splitlines()) == 1


def test_commands_without_a_detector_do_not_load_torch():
    # every command's parser is built on each call: detect-eval's defaults once imported torch
    # (about 2 s before `grefit hand` answered, and a Ctrl-C then printed torch's traceback)
    import subprocess
    import sys

    code = ("import sys, grefit.cli\n"
            "assert grefit.cli.main(['hand', '--json']) == 0\n"
            "import grefit.detect\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n"
            "assert grefit.detect.Detections.__module__ == 'grefit.detect.common'\n"
            "assert 'torch' not in sys.modules\n"
            "assert 'cnn' in dir(grefit.detect) and 'importlib' not in dir(grefit.detect)\n"
            "assert grefit.detect.cnn.RESCALE_TOL > 0  # the submodules stay attributes (a review)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
