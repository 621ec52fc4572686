"""``psom finger``: JSON fields, the comparison table and user errors (exit 2)."""

import json

import pytest

from psom.cli import main

FIELDS = ("n", "nodes", "local", "test", "test_points", "mean_error_mm", "max_error_mm", "workspace_mm",
          "relative_error_percent", "nrms", "mean_angle_error_deg", "us_per_query")


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_n3_json_fields(capsys):
    out = _json(capsys, ["finger", "--n", "3", "--json"])
    for f in FIELDS:
        assert f in out, f
    assert (out["n"], out["nodes"], out["local"], out["test"], out["test_points"]) == (3, "equidistant", None, "grid", 1000)
    assert out["method"] == "psom"
    assert out["relative_error_percent"] == pytest.approx(100 * out["mean_error_mm"] / out["workspace_mm"])
    assert 0 < out["mean_error_mm"] < out["max_error_mm"]
    assert set(out["multiway"]) >= {"forward_theta_to_r", "inverse_r_to_theta", "inverse_r_to_c", "pistons_c_to_r"}
    assert out["paper"]["mean_error_mm_3x3x3"] == 1.6 and out["paper"]["nrms_table_8_1_psom"] == 0.062


def test_local_random_json_and_figure(capsys, tmp_path):
    png = tmp_path / "f.png"
    out = _json(capsys, ["finger", "--n", "4", "--nodes", "chebyshev", "--local", "2", "--test", "random",
                         "--points", "40", "--json", "--figure", str(png)])
    assert (out["local"], out["test"], out["test_points"], out["method"]) == (2, "random", 40, "local-psom")
    assert png.stat().st_size > 1000


def test_text_output(capsys):
    assert main(["finger", "--n", "3", "--test", "random", "--points", "30"]) == 0
    text = capsys.readouterr().out
    assert "mean Cartesian error" in text and "1.6 mm" in text


def test_a_test_set_of_singular_targets_only(capsys):
    # seed 4's single random target lies under 2 mm from the gyration axis: the joint-space and r -> c
    # metrics have no target left; it was a traceback (a review), now n/a / null
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "Mean of empty slice" came first
        out = _json(capsys, ["finger", "--test", "random", "--points", "1", "--seed", "4", "--json"])
        assert out["singular_points"] == 1 and out["mean_angle_error_deg"] is None and out["nrms"] is None
        assert out["multiway"]["inverse_r_to_c"] == {"mean_error_mm": None, "max_error_mm": None}
        assert main(["finger", "--test", "random", "--points", "1", "--seed", "4"]) == 0
    assert "mean angle error n/a deg" in capsys.readouterr().out


def test_compare_json_tiny(capsys):
    assert main(["finger", "--compare", "--max-n", "3", "--test", "random", "--points", "30", "--mlp-iter", "5",
                 "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "n=3: PSOMs done" in captured.err  # progress on stderr, the JSON alone on stdout
    rows = out["rows"]
    methods = {r["method"] for r in rows}
    assert methods == {"psom", "local-psom", "rbf", "mlp-3-50-3", "mlp-3-100-3", "mlp-3-30-30-3"}
    for r in rows:
        for f in FIELDS + ("method",):
            assert f in r, (r["method"], f)
        assert r["n"] == 3 and r["test"] == "random" and r["test_points"] == 30
    assert all("training_loss" in r for r in rows if r["method"].startswith("mlp"))
    assert "nrms_ratio" in out["summary"]["random"]
    # every baseline is trained on both node kinds' samples, each compared with its own PSOM
    for nodes in ("equidistant", "chebyshev"):
        assert {r["method"] for r in rows if r["nodes"] == nodes} == methods
    cheb = out["summary"]["random"]["chebyshev_3x3x3"]
    assert cheb["baselines"] == ["mlp-3-100-3", "mlp-3-30-30-3", "mlp-3-50-3", "rbf"]
    ps = next(r for r in rows if r["method"] == "psom" and r["nodes"] == "chebyshev" and r["local"] is None)
    best = min((r for r in rows if r["nodes"] == "chebyshev" and r["method"] not in ("psom", "local-psom")),
               key=lambda r: r["mean_error_mm"])
    assert cheb["error_ratio"] == pytest.approx(best["mean_error_mm"] / ps["mean_error_mm"])


@pytest.mark.parametrize("argv", [
    ["--n", "1"],
    ["--n", "40"],
    ["--local", "4"],
    ["--n", "5", "--local", "1"],
    ["--figure", "out.txt"],
    ["--figure", "/no/such/dir/f.png"],
    ["--points", "0"],
    ["--compare", "--n", "3"],
    ["--compare", "--local", "2"],
    ["--compare", "--max-n", "20"],
    ["--compare", "--mlp-iter", "0"],
    ["--compare", "--workers", "0"],
    ["--workers", "2"],
    ["--max-n", "5"],
    ["--mlp-iter", "10"],
    ["--quiet"],
])
def test_user_errors_exit_2_with_one_line(capsys, argv):
    assert main(["finger"] + argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("psom finger: error:") and err.count("\n") == 1


@pytest.mark.parametrize("argv", [["--nodes", "uniform"], ["--test", "banana"], ["--n", "three"]])
def test_argparse_errors_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as e:
        main(["finger"] + argv)
    assert e.value.code == 2


def test_json_is_strict_and_seeds_are_checked(capsys):
    # one random test point: its NRMS has no spread to divide by; the JSON says null, not NaN/Infinity
    assert main(["finger", "--test", "random", "--points", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"non-standard JSON {c}"))
    assert out["nrms"] is None and out["mean_error_mm"] > 0
    assert main(["finger", "--test", "random", "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err


def _row(method, nodes, err, nrms, local=None):
    return {"method": method, "n": 3, "nodes": nodes, "local": local, "test": "random", "mean_error_mm": err,
            "nrms": nrms, "relative_error_percent": err / 1.5, "us_per_query": 10.0}


def test_compare_table_keeps_each_baseline_per_node_kind():
    from psom.robots.finger_cli import format_table

    rows = [_row("psom", "equidistant", 3.0, 0.2), _row("psom", "chebyshev", 2.0, 0.1),
            _row("mlp-3-50-3", "equidistant", 8.5, 0.31), _row("mlp-3-50-3", "chebyshev", 7.1, 0.28)]
    lines = format_table(rows, "random").splitlines()[2:]
    mlp = [line for line in lines if line.startswith("mlp-3-50-3")]
    # one line per node kind, each with its own samples' figures (not one label the later row overwrote)
    assert len(mlp) == 2 and "equi" in mlp[0] and "8.500" in mlp[0] and "cheb" in mlp[1] and "7.100" in mlp[1]


def test_compare_summary_without_nrms_does_not_crash():
    from psom.robots.finger_cli import format_table, summarise, summary_lines

    # one test point: every NRMS is None (no spread to divide by)
    rows = [_row("psom", "equidistant", 3.0, None), _row("rbf", "equidistant", 6.0, None),
            _row("mlp-3-50-3", "equidistant", 9.0, None)]
    s = summarise(rows)["random"]
    assert s["nrms_ratio"] is None and s["best_baseline_nrms"] is None
    assert s["error_ratio"] == pytest.approx(2.0) and s["best_baseline_error"]["method"] == "rbf"
    assert "ratio n/ax" in summary_lines({"random": s})[0]
    assert "n/a" in format_table(rows, "random")
    # where some NRMS exist, the best is ranked among those
    rows[2]["nrms"] = 0.5
    assert summarise(rows)["random"]["best_baseline_nrms"] == {"method": "mlp-3-50-3", "nrms": 0.5}


@pytest.mark.parametrize("command", ["finger", "arm"])
def test_figure_in_an_unwritable_folder_is_refused_up_front(command, tmp_path, capsys):
    # os.access grants root everything: /proc (or a read-only folder for other users) was only found out
    # when the figure was saved, after the whole run, with a FileNotFoundError traceback
    import os

    if os.geteuid() == 0:
        if not os.path.isdir("/proc/self"):
            pytest.skip("needs /proc when run as root")
        target = "/proc/f.png"
    else:
        folder = tmp_path / "ro"
        folder.mkdir()
        folder.chmod(0o555)
        target = str(folder / "f.png")
    assert main([command, "--figure", target, "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"psom {command}: error: --figure") and "writable" in err and err.count("\n") == 1


def test_random_set_options_with_the_grid_set_are_noted(capsys):
    # --points / --seed shape the random test set only: with the grid set they change nothing, and say so
    base = _json(capsys, ["finger", "--n", "2", "--json"])
    assert main(["finger", "--n", "2", "--points", "7", "--seed", "3", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "--points and --seed" in captured.err and "ignored" in captured.err
    assert (out["test_points"], out["mean_error_mm"]) == (base["test_points"], base["mean_error_mm"])
    assert main(["finger", "--n", "2", "--test", "random", "--points", "7", "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and json.loads(captured.out)["test_points"] == 7
