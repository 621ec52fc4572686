"""tools/pipeline_error_figure.py draws the errors that grefit evaluate summarises."""

import cv2


def test_figure_is_written(tmp_path, capsys, load_tool):
    out = tmp_path / "errors.png"
    assert load_tool("pipeline_error_figure").main(["--n", "3", "--seed", "2", "--out", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > img.shape[0] > 300
    lines = [l for l in capsys.readouterr().out.splitlines() if "fingertip mean" in l]
    assert len(lines) == 4 and "oracle" in lines[-1]
