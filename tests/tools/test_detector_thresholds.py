"""tools/detector_thresholds.py: the bootstrap bounds, the threshold it names, its table and its errors."""

import re

import numpy as np
import pytest


@pytest.fixture
def tool(load_tool):
    return load_tool("detector_thresholds")


def test_frames_are_resampled_with_their_tips(tool):
    # frame 0's five tips err 1 px, frame 1's 3 px: a resample of whole frames has a mean of 1, 2 or 3 px
    # (probabilities 1/4, 1/2, 1/4), so the 95th percentile of the means is 3; tips drawn one by one
    # would reach a mean of 3 only when all ten came from frame 1 (1 in 1024)
    err = np.repeat([[1.0], [3.0]], 5, axis=1)
    used = np.ones((2, 5), bool)
    mean_ub, p95_ub = tool._upper_bounds(err, used, 2000)
    assert mean_ub == 3.0 and p95_ub == 3.0
    assert tool._upper_bounds(err, used, 2000) == (mean_ub, p95_ub)  # seeded
    assert tool._upper_bounds(err, used, 2000, level=50.0)[0] == 2.0


def test_resamples_without_a_counted_tip_are_left_out(tool):
    err = np.repeat([[1.0], [3.0]], 5, axis=1)
    used = np.zeros((2, 5), bool)
    used[0] = True  # frame 1 counts no tip: every resample that holds a tip has the mean 1 px
    assert tool._upper_bounds(err, used, 200) == (1.0, 1.0)
    assert np.isnan(tool._upper_bounds(err, np.zeros((2, 5), bool), 200)).all()  # no statistic at all


@pytest.mark.parametrize("argv, message", [(["--boot", "0"], "--boot must be positive"),
                                           (["--boot", "-2"], "--boot must be positive"),
                                           (["--seed", "-1"], "--seed must be non-negative"),
                                           (["--weights", "/nonexistent/detector_cnn.pt"], "--weights: no CNN"),
                                           (["--gaps", "1,x"], "--gaps must be numbers")])
def test_bad_input_is_one_line_and_status_2(tool, capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        tool.main(["--n", "1"] + argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and not any("Traceback" in line for line in err)


def test_table_lines_up_and_names_the_smallest_threshold_that_meets(tool, capsys):
    # the thresholds out of order, and one that withholds every tip (no statistic: n/a)
    assert tool.main(["--n", "3", "--boot", "50", "--gaps", "3,0,1e9"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    header, rows, last = lines[1], lines[2:-1], lines[-1]
    assert [g.split("|")[0].strip() for g in rows] == ["none", "3", "0", "1e+09"]
    bars = [m.start() for m in re.finditer(r"\|", header)]
    assert len(bars) == 6 and all([m.start() for m in re.finditer(r"\|", row)] == bars for row in rows)
    assert [c.strip() for c in rows[-1].split("|")[3:5]] == ["n/a", "n/a"]
    bound = re.compile(r"\(([\d.]+)\)")
    meets = [float(r.split("|")[0]) for r in rows[1:-1]
             if float(bound.search(r.split("|")[3]).group(1)) <= 1.0
             and float(bound.search(r.split("|")[4]).group(1)) <= 2.5]
    assert last.endswith(f"{min(meets):g}" if meets else "none of the sweep")
