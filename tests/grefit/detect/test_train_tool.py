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

    from grefit.detect.cnn import DEFAULT_WEIGHTS

    tool = load_tool("train_detector")
    mine = open(DEFAULT_WEIGHTS, "rb").read()  # weights --resume can start from
    (tmp_path / "detector_cnn.pt").write_bytes(mine)
    argv = ["--n", "4", "--only", "cnn", "--resume", "--out", str(tmp_path), "--cache", str(tmp_path / "cache")]
    with pytest.raises(SystemExit) as e:
        tool.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--resume trains" in err and "add --force" in err, err
    assert (tmp_path / "detector_cnn.pt").read_bytes() == mine
    monkeypatch.setattr(data, "render_dataset", reached)  # past the check, the work would start here
    with pytest.raises(Reached):
        tool.main(argv + ["--force"])


def test_the_same_seed_trains_the_same_bytes(tmp_path, load_tool):
    # the .pt archive was named after atomic_write's random temporary, so equal weights made other files; the
    # LLM's Gabor jets took other bits by the alignment of cv2.magnitude's buffers (other level-1 PCA axes)
    import torch

    tool = load_tool("train_detector")
    tiny = ["--n", "8", "--coarse-epochs", "1", "--mid-epochs", "1", "--fine-epochs", "1", "--threads", "1",
            "--cache", str(tmp_path / "cache")]
    threads = torch.get_num_threads()
    try:
        for run in ("a", "b"):
            assert tool.main(tiny + ["--out", str(tmp_path / run)]) == 0
    finally:
        torch.set_num_threads(threads)
    for name in ("detector_cnn.pt", "detector_llm.npz"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_resume_from_a_file_that_holds_no_weights_is_refused_before_rendering(tmp_path, capsys, load_tool):
    (tmp_path / "detector_cnn.pt").write_bytes(b"mine")
    with pytest.raises(SystemExit) as e:
        load_tool("train_detector").main(["--n", "4", "--only", "cnn", "--resume", "--force", "--out", str(tmp_path),
                                          "--cache", str(tmp_path / "cache")])
    assert e.value.code == 2 and "holds no CNN weights" in capsys.readouterr().err
    assert not (tmp_path / "cache").exists()
