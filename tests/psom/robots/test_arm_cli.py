"""``psom arm``: the JSON report's fields and one-line errors (exit 2) for bad input."""

import json

import pytest

from psom.cli import main

FIELDS = ("mode", "schedule", "mean_position_error", "max_position_error", "reach",
          "secondary_residual", "joint_travel")


def test_json_report_fields(capsys):
    assert main(["arm", "--mode", "flat", "--schedule", "both", "--points", "12", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [(r["mode"], r["schedule"]) for r in out["modes"]] == [("flat", "fixed"), ("flat", "decay")]
    assert [(r["mode"], r["schedule"]) for r in out["baseline"]] == [("flat", "null-space")]
    for row in out["modes"] + out["baseline"]:
        for f in FIELDS:
            assert f in row, f
        assert row["reach"] == pytest.approx(0.85)
        assert 0 <= row["mean_position_error"] <= row["max_position_error"] < 0.1     # metres
        assert row["secondary_unit"] == "deg" and row["secondary_residual"] >= 0
        assert row["joint_travel"] > 0 and row["points"] == 12
    assert out["network"]["shape"] == [5, 5, 5, 5] and out["network"]["dimension"] == 10


def test_lazy_row_has_no_goal_and_schedule_none(capsys):
    assert main(["arm", "--mode", "lazy", "--schedule", "decay", "--points", "10", "--no-baseline", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (row,) = out["modes"]
    assert row["schedule"] == "none" and row["secondary_residual"] is None
    assert out["baseline"] == []
    assert set(row["lazy_feasible_residuals"]) == {"angle", "coupled", "flat", "top"}


def test_table_and_figure(tmp_path, capsys):
    png = tmp_path / "arm.png"
    assert main(["arm", "--mode", "top", "--schedule", "decay", "--points", "10", "--figure", str(png)]) == 0
    text = capsys.readouterr().out
    assert "top" in text and "null-space" in text and str(png) in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_existing_figure_needs_force(tmp_path, capsys):
    png = tmp_path / "arm.png"
    png.write_bytes(b"mine")
    argv = ["arm", "--mode", "lazy", "--points", "8", "--no-baseline", "--figure", str(png)]
    assert main(argv) == 2
    assert "exists (use --force" in capsys.readouterr().err and png.read_bytes() == b"mine"
    assert main(argv + ["--force"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["arm.png"]  # no temporary file left beside it


@pytest.mark.parametrize("argv, message", [
    (["--mode", "sideways"], "--mode must be one of"),
    (["--schedule", "sometimes"], "--schedule must be one of"),
    (["--points", "many"], "--points must be an integer"),
    (["--points", "3"], "--points must lie in 8..100000"),
    (["--joint", "1"], "--joint must be 2, 3 or 4"),
    (["--angle", "abc"], "--angle must be a number"),
    (["--joint", "3", "--angle", "150"], "outside theta3's range"),
    (["--nodes", "random"], "--nodes must be one of"),
    (["--figure", "arm.jpg"], "--figure must name a .png"),
    (["--figure", "/no/such/folder/arm.png"], "does not exist"),
])
def test_bad_input_exits_2_with_one_line(argv, message, capsys):
    assert main(["arm", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1 and err.startswith("psom arm: error:")


def test_angle_options_outside_angle_mode_are_noted_not_checked(capsys):
    # --angle 200 in flat mode was refused for theta4's range, --angle 30 dropped without a word (a review)
    assert main(["arm", "--mode", "flat", "--points", "8", "--no-baseline", "--angle", "200", "--json"]) == 0
    assert "--angle applies to angle mode only: ignored in flat mode" in capsys.readouterr().err
    assert main(["arm", "--mode", "lazy", "--points", "8", "--no-baseline", "--joint", "2", "--angle", "30",
                 "--json"]) == 0
    assert "--joint and --angle apply to angle mode only" in capsys.readouterr().err
    # the refused value as given, not rounded onto the limit
    assert main(["arm", "--mode", "angle", "--joint", "3", "--angle", "100.0001"]) == 2
    assert "--angle 100.0001 lies outside theta3's range [0, 100] deg" in capsys.readouterr().err


def test_lazy_mode_notes_any_schedule_it_ignores(capsys):
    # --schedule decay was noted, --schedule fixed dropped without a word (a review)
    assert main(["arm", "--mode", "lazy", "--schedule", "fixed", "--points", "8", "--no-baseline", "--json"]) == 0
    assert "--schedule fixed does not apply" in capsys.readouterr().err
    assert main(["arm", "--mode", "lazy", "--points", "8", "--no-baseline", "--json"]) == 0
    assert "does not apply" not in capsys.readouterr().err
