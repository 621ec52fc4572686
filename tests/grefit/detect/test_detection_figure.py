"""tools/detection_figure.py draws the held-out errors that detect-eval reports."""

import cv2
import numpy as np


def test_errors_follow_detect_evals_rule(load_tool):
    """Errors only on visible tips the detector reports (hand found, confidence >= 0.5)."""
    from grefit.detect.common import Detections

    class Fixed:
        def detect(self, images):
            n = len(images)
            xy = np.tile([[10.0, 0.0]], (n, 5, 1))
            conf = np.tile([0.9, 0.9, 0.1, 0.9, 0.9], (n, 1))
            return Detections(xy, conf, np.array([True, False])[:n])

    tips = np.zeros((2, 5, 2))
    visible = np.array([[True, True, True, False, True]] * 2)
    err, xy = load_tool("detection_figure")._errors(Fixed(), np.zeros((2, 8, 8, 3), np.uint8), tips, visible, np.ones(2, bool))
    assert xy.shape == (2, 5, 2)
    assert np.array_equal(np.isfinite(err), [[True, True, False, False, True], [False] * 5])
    assert np.all(err[np.isfinite(err)] == 10.0)


def test_figure_is_written(tmp_path, capsys, load_tool):
    out = tmp_path / "det.png"
    assert load_tool("detection_figure").main(["--n", "10", "--seed", "3", "--out", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > img.shape[0] > 300
    assert "CNN mean" in capsys.readouterr().out
