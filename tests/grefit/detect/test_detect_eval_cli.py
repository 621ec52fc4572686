"""``grefit detect-eval``: the report's contract and its bad-input paths."""

import json

import numpy as np
import pytest

from grefit.cli import main
from grefit.detect.evaluate import heldout_set


def test_detect_eval_json_report(capsys):
    assert main(["detect-eval", "--n", "3", "--seed", "5", "--json", "--quiet"]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert captured.err == ""  # --quiet: no progress bar
    assert report["n_frames"] == 3 and report["seed"] == 5 and report["image_size"] == [640, 480]
    names = [d["name"] for d in report["detectors"]]
    assert any("cnn" in n for n in names) and any("llm" in n for n in names)
    for d in report["detectors"]:
        for key in ("mean_px", "median_px", "p95_px", "max_px", "miss_rate", "ms_per_frame"):
            assert key in d
        assert 0.0 <= d["miss_rate"] <= 1.0 and d["ms_per_frame"] > 0
    # the held-out set is the one heldout_set renders for that seed: the tip count is its visible tips
    _, _, visible, hand = heldout_set(3, 5)
    assert all(d["n_visible_tips"] == int((visible & hand[:, None]).sum()) for d in report["detectors"])


def test_detect_eval_shows_progress_unless_quiet(capsys):
    assert main(["detect-eval", "--n", "1", "--seed", "5"]) == 0
    captured = capsys.readouterr()
    assert "render held-out" in captured.err and "cnn" in captured.out


@pytest.mark.parametrize("argv, message", [
    (["--n", "0"], "--n"),
    (["--seed", "-1"], "--seed"),
    (["--cnn", "/nonexistent/weights.pt"], "--cnn"),
])
def test_detect_eval_bad_input_is_exit_2(capsys, argv, message):
    assert main(["detect-eval", *argv]) == 2
    assert message in capsys.readouterr().err


class _Fixed:
    """A detector that reports the same five tips in every frame (a hand, confidence 1)."""

    def detect(self, images):
        from grefit.detect.common import Detections

        b = len(images)
        return Detections(np.tile([[10.0, 20.0]], (b, 5, 1)), np.ones((b, 5)), np.ones(b, bool))


def test_rates_without_the_tips_they_count_are_undefined():
    from grefit.detect.evaluate import evaluate_detector

    images = np.zeros((3, 8, 8, 3), np.uint8)
    tips = np.tile([[11.0, 20.0]], (3, 5, 1))
    hand = np.ones(3, bool)
    all_visible = evaluate_detector("fixed", _Fixed(), images, tips, np.ones((3, 5), bool), hand)
    assert all_visible["false_tip_rate"] is None  # no hidden tip to report falsely
    assert (all_visible["miss_rate"], all_visible["mean_px"]) == (0.0, 1.0)
    none_visible = evaluate_detector("fixed", _Fixed(), images, tips, np.zeros((3, 5), bool), hand)
    assert none_visible["miss_rate"] is None and none_visible["mean_px"] is None
    assert none_visible["false_tip_rate"] == 1.0  # all 15 hidden tips reported
