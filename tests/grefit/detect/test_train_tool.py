"""tools/train_detector.py keeps existing weights (by default the committed ones) unless --force."""

import pytest


@pytest.mark.parametrize("only, name", [("cnn", "detector_cnn.pt"), ("llm", "detector_llm.npz"), ("all", "detector_llm.npz")])
def test_existing_weights_need_force(tmp_path, capsys, only, name, load_tool):
    tool = load_tool("train_detector")
    (tmp_path / name).write_bytes(b"mine")
    with pytest.raises(SystemExit) as e:  # refused before anything is rendered
        tool.main(["--n", "4", "--only", only, "--out", str(tmp_path), "--cache", str(tmp_path / "cache")])
    assert e.value.code == 2
    assert f"{name} exists: use --force" in capsys.readouterr().err
    assert (tmp_path / name).read_bytes() == b"mine" and not (tmp_path / "cache").exists()

