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



def test_resume_replaces_the_weights_only_with_force(tmp_path, capsys, load_tool, monkeypatch):
    # --resume trains the --out CNN further and writes it back: the committed weights were replaced unasked
    import grefit.detect.data as data

    class Reached(Exception):
        pass

    def reached(*a, **k):
        raise Reached

    tool = load_tool("train_detector")
    (tmp_path / "detector_cnn.pt").write_bytes(b"mine")
    argv = ["--n", "4", "--only", "cnn", "--resume", "--out", str(tmp_path), "--cache", str(tmp_path / "cache")]
    with pytest.raises(SystemExit) as e:
        tool.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--resume trains" in err and "add --force" in err, err
    assert (tmp_path / "detector_cnn.pt").read_bytes() == b"mine"
    monkeypatch.setattr(data, "render_dataset", reached)  # past the check, the work would start here
    with pytest.raises(Reached):
        tool.main(argv + ["--force"])
