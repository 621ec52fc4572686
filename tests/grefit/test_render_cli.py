"""``grefit render``: posture CSV to video."""

import csv

import cv2
import numpy as np
import pytest

from grefit.cli import main
from grefit.hand import JOINT_NAMES
from grefit.rig import DEFAULT_RIG_PATH
from grefit.synth import GESTURES


def write_csv(path, rows, header=("frame",) + JOINT_NAMES):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


@pytest.mark.parametrize("view", ["left", "right", "orbit"])
def test_render_views(tmp_path, view):
    angles = [GESTURES["open"], GESTURES["fist"], GESTURES["point"], GESTURES["pinch"]]
    write_csv(tmp_path / "a.csv", [[i, *a] for i, a in enumerate(angles)])
    out = tmp_path / f"{view}.mp4"
    assert main(["render", str(tmp_path / "a.csv"), "--rig", str(DEFAULT_RIG_PATH), "--out", str(out), "--view", view]) == 0
    cap = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    assert len(frames) == 4 and frames[0].shape == (480, 640, 3)
    assert np.abs(frames[0].astype(int) - frames[1]).mean() > 1  # the postures differ


def test_render_bad_csv(tmp_path, capsys):
    write_csv(tmp_path / "a.csv", [[0, *np.zeros(19)]], header=("frame",) + JOINT_NAMES[:-1])
    assert main(["render", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o.mp4")]) == 2
    assert "missing column(s): little_dip_flex" in capsys.readouterr().err
    header = ("frame",) + tuple(n.replace("ring_pip_flex", "ring_pip") for n in JOINT_NAMES)
    write_csv(tmp_path / "b.csv", [[0, *np.zeros(20)]], header=header)
    assert main(["render", str(tmp_path / "b.csv"), "--out", str(tmp_path / "o.mp4")]) == 2
    err = capsys.readouterr().err
    assert "missing column(s): ring_pip_flex (unknown column(s): ring_pip)" in err
    for rows, message in (([[1.5, *np.zeros(20)]], "frame must be a whole number"),
                          ([[-1, *np.zeros(20)]], "frame must be a whole number"),
                          ([[0, *np.zeros(20)], [0, *np.zeros(20)]], "frame 0 appears more than once")):
        write_csv(tmp_path / "c.csv", rows)
        assert main(["render", str(tmp_path / "c.csv"), "--out", str(tmp_path / "o.mp4")]) == 2
        assert message in capsys.readouterr().err
    assert main(["render", str(tmp_path / "none.csv"), "--out", str(tmp_path / "o.mp4")]) == 2
    assert not (tmp_path / "o.mp4").exists()


def test_render_ignores_extra_columns(tmp_path, capsys):
    write_csv(tmp_path / "a.csv", [[0, *np.zeros(20), 0.0]], header=("frame",) + JOINT_NAMES + ("time_s",))
    assert main(["render", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o.mp4")]) == 0
    assert "ignoring column(s) time_s" in capsys.readouterr().err and (tmp_path / "o.mp4").exists()


def test_render_reads_a_spreadsheets_byte_order_mark(tmp_path, capsys):
    # Excel's "CSV UTF-8" starts with a BOM: the first column read as "\ufeffframe", "missing column(s): frame"
    write_csv(tmp_path / "a.csv", [[0, *GESTURES["fist"]], [1, *GESTURES["open"]]])
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "a.csv").read_bytes())
    assert main(["render", str(tmp_path / "bom.csv"), "--out", str(tmp_path / "o.mp4")]) == 0
    assert "ignoring" not in capsys.readouterr().err
    from grefit.commands._inputs import load_angles_csv

    frames, angles = load_angles_csv(tmp_path / "bom.csv")
    np.testing.assert_array_equal(frames, [0, 1])
    np.testing.assert_allclose(angles, [GESTURES["fist"], GESTURES["open"]])


@pytest.mark.parametrize("row, n", [([0, *np.zeros(20), 5.0], 22), ([0, *np.zeros(4)], 5)])
def test_render_refuses_a_ragged_row(tmp_path, capsys, row, n):
    # a surplus value was dropped silently; a short row was called "non-numeric"
    write_csv(tmp_path / "a.csv", [[0, *np.zeros(20)], row])
    assert main(["render", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"line 3: {n} values for the 21 columns of the header" in err, err
    assert not (tmp_path / "o.mp4").exists()


@pytest.mark.parametrize("mistake", ["out exists", "no rows", "non-numeric"])
def test_render_a_mistake_beside_an_ignored_column_is_one_line(tmp_path, capsys, mistake):
    # the "ignoring column(s)" note came before the rows' and the output's checks: a note and the error
    header = ("frame",) + JOINT_NAMES + ("time_s",)
    rows = {"out exists": [[0, *np.zeros(20), 0.0]], "no rows": [],
            "non-numeric": [[0, *np.zeros(19), "x", 0.0]]}[mistake]
    write_csv(tmp_path / "a.csv", rows, header=header)
    out = tmp_path / "o.mp4"
    if mistake == "out exists":
        out.write_bytes(b"mine")
    rc = main(["render", str(tmp_path / "a.csv"), "--out", str(out)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("grefit render: error:"), lines


@pytest.mark.parametrize("extra", ["thumb_cmc_abd", " thumb_cmc_abd", "frame"])
def test_render_refuses_a_repeated_column(tmp_path, capsys, extra):
    # csv.DictReader keeps the last of two like-named columns: the first one's angles were dropped silently
    write_csv(tmp_path / "a.csv", [[0, *np.zeros(20), 30.0]], header=("frame",) + JOINT_NAMES + (extra,))
    assert main(["render", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o.mp4")]) == 2
    assert f"column {extra.strip()} appears more than once" in capsys.readouterr().err
    assert not (tmp_path / "o.mp4").exists()


def test_render_notes_angles_that_look_like_radians(tmp_path, capsys):
    # the CSV holds degrees (process writes them): radians passed the limits and rendered a nearly open hand
    a = np.radians(GESTURES["fist"])
    write_csv(tmp_path / "a.csv", [[0, *a]])
    out = tmp_path / "o.mp4"
    assert main(["render", str(tmp_path / "a.csv"), "--rig", str(DEFAULT_RIG_PATH), "--out", str(out)]) == 0
    assert "a.csv: every angle lies within" in capsys.readouterr().err and out.exists()
    write_csv(tmp_path / "b.csv", [[0, *GESTURES["fist"]]])
    assert main(["render", str(tmp_path / "b.csv"), "--rig", str(DEFAULT_RIG_PATH), "--out", str(tmp_path / "p.mp4")]) == 0
    assert "radians" not in capsys.readouterr().err


def test_render_quiet_has_no_progress_bar(tmp_path, capsys):
    write_csv(tmp_path / "a.csv", [[0, *GESTURES["open"]], [1, *GESTURES["fist"]]])
    assert main(["render", str(tmp_path / "a.csv"), "--out", str(tmp_path / "a.mp4")]) == 0
    assert "render:" in capsys.readouterr().err  # the bar
    assert main(["render", str(tmp_path / "a.csv"), "--out", str(tmp_path / "b.mp4"), "--quiet"]) == 0
    assert "render:" not in capsys.readouterr().err


def test_a_bad_row_is_named_by_its_line_after_blank_lines(tmp_path, capsys):
    # DictReader skips blank lines: "row 7" for what the file held on line 9 (a review)
    from grefit.hand import JOINT_NAMES

    lines = ["frame," + ",".join(JOINT_NAMES)] + [f"{i}," + ",".join(["0"] * 20) for i in range(3)]
    lines += ["", ""] + [f"{i}," + ",".join(["0"] * 20) for i in range(3, 5)] + ["5,abc" + ",0" * 19]
    (tmp_path / "a.csv").write_text("\n".join(lines) + "\n")
    assert main(["render", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o.mp4")]) == 2
    assert "line 9: non-numeric value" in capsys.readouterr().err
