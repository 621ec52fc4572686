"""The figure and calibration scripts of tools/ keep existing outputs unless --force, and write atomically."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

# (tool, its arguments with OUT for the folder, the output that already exists there)
REFUSING = [
    ("render_stereo_figure", ["--out", "OUT/pair.png"], "pair.png"),
    ("make_reconstruction_figure", ["--detector", "oracle", "--out", "OUT/rec.png"], "rec.png"),
    ("detection_figure", ["--n", "10", "--out", "OUT/det.png"], "det.png"),
    ("pipeline_error_figure", ["--n", "3", "--out", "OUT/err.png"], "err.png"),
    ("arm_figures", ["--out", "OUT", "--points", "8"], "arm_decay.png"),
    ("finger_figures", ["--out", "OUT", "--max-n", "3", "--mlp-iter", "1"], "finger_compare.json"),
    ("finger_figures", ["--out", "OUT", "--from-json", "OUT/finger_compare.json"], "finger_fig83.png"),
]


@pytest.mark.parametrize("tool, argv, existing", REFUSING)
def test_existing_output_is_kept_without_force(tmp_path, capsys, load_tool, tool, argv, existing):
    (tmp_path / existing).write_bytes(b"mine")
    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as e:  # refused before the work
        load_tool(tool).main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{existing} exists (use --force to overwrite)" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [existing]
    assert (tmp_path / existing).read_bytes() == b"mine"


def test_calibration_is_kept_without_force(capsys, load_tool):
    path = ROOT / "data" / "stereo_calibration.json"
    before = path.read_bytes()
    with pytest.raises(SystemExit) as e:
        load_tool("calibrate_tip_depth").main(["--n", "2", "--write"])
    assert e.value.code == 2
    assert "stereo_calibration.json exists (use --force to overwrite)" in capsys.readouterr().err
    assert path.read_bytes() == before


def test_force_replaces_the_figure_atomically(tmp_path, load_tool):
    out = tmp_path / "pair.png"
    out.write_bytes(b"mine")
    assert load_tool("render_stereo_figure").main(["--out", str(out), "--force"]) == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape == (480, 2 * 640 + 8, 3)
    assert [p.name for p in tmp_path.iterdir()] == ["pair.png"]  # no temporary left beside it


def test_failed_write_keeps_the_old_figure(tmp_path, load_tool):
    figures = load_tool("_figures")
    out = tmp_path / "pair.nosuchformat"
    out.write_bytes(b"mine")
    with pytest.raises(SystemExit, match="could not write"):
        figures.save_image(np.zeros((4, 4, 3), np.uint8), out)
    assert out.read_bytes() == b"mine" and [p.name for p in tmp_path.iterdir()] == [out.name]


def _fake_clip(folder, n_frames, seed):
    folder.mkdir()
    (folder / "labels.json").write_text(json.dumps({"n_frames": n_frames, "seed": seed}))
    for name in ("left.mp4", "right.mp4", "rig.yaml"):
        (folder / name).write_bytes(b"mine")


def test_bench_pipeline_never_writes_over_a_users_clip(tmp_path, capsys, load_tool):
    bench = load_tool("bench_pipeline")
    clip = tmp_path / "clip"
    _fake_clip(clip, 60, 1)
    with pytest.raises(SystemExit) as e:  # the default 300 frames of seed 3 would have been synthesised over it
        bench.make_clip(clip, 300, 3, fresh=False, own=False)
    assert e.value.code == 2
    assert "holds a clip of 60 frames, seed 1" in capsys.readouterr().err
    assert (clip / "left.mp4").read_bytes() == b"mine"
    assert bench.make_clip(clip, 60, 1, fresh=False, own=False) == clip  # the clip asked for: used as it is
    assert (clip / "left.mp4").read_bytes() == b"mine"


def test_bench_pipeline_cached_clip_of_another_seed_is_not_reused(tmp_path, load_tool):
    bench = load_tool("bench_pipeline")
    clip = tmp_path / "cache"
    _fake_clip(clip, 4, 1)
    assert bench.make_clip(clip, 4, 2, fresh=False, own=True) == clip  # the tool's cache: synthesised anew
    labels = json.loads((clip / "labels.json").read_text())
    assert labels["n_frames"] == 4 and labels["seed"] == 2
    assert (clip / "left.mp4").read_bytes() != b"mine"


@pytest.mark.parametrize("argv", [["--batch", "0"], ["--frames", "0"], ["--refine", "-1"]])
def test_bench_pipeline_bad_sizes_are_usage_errors(capsys, load_tool, argv):
    with pytest.raises(SystemExit) as e:
        load_tool("bench_pipeline").main(argv)
    assert e.value.code == 2 and "must be at least" in capsys.readouterr().err


@pytest.mark.parametrize("stereo", ["tips", "fused"])
def test_bench_pipeline_right_check_option_outside_template_is_refused(capsys, load_tool, stereo):
    # it was measured as given and the option ignored (the check belongs to template stereo alone)
    with pytest.raises(SystemExit) as e:
        load_tool("bench_pipeline").main(["--stereo", stereo, "--no-right-check", "--clip", "/nonexistent/never"])
    assert e.value.code == 2 and "does not apply" in capsys.readouterr().err


@pytest.mark.parametrize("tool, argv", [
    ("bench_posture", ["--n", "0"]), ("bench_posture", ["--batch", "0"]), ("bench_render", ["--views", "0"]),
    ("bench_psom", ["--queries", "0"]), ("bench_psom", ["--baseline-queries", "0"]),
    ("calibrate_tip_depth", ["--n", "0"]), ("calibrate_tip_depth", ["--half", "1"]),
    ("make_reconstruction_figure", ["--cell", "0"]), ("arm_figures", ["--points", "3"]),
    ("finger_figures", ["--max-n", "2"]),  # it used to write empty tables and figures
    ("finger_figures", ["--mlp-iter", "0"]), ("pipeline_error_figure", ["--n", "0"]),
])
def test_sizes_out_of_range_are_usage_errors(tmp_path, capsys, load_tool, tool, argv):
    with pytest.raises(SystemExit) as e:  # not a traceback, nor a run on nothing
        load_tool(tool).main(argv + ["--out", str(tmp_path / "x")] if "figure" in tool else argv)
    assert e.value.code == 2
    assert f"error: {argv[0]} must " in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_bench_pipeline_json_is_the_only_stdout(tmp_path, capsys, load_tool):
    """Synthesising the clip on the first run used to print synth's line before the JSON."""
    clip = tmp_path / "clip"
    assert load_tool("bench_pipeline").main(["--frames", "2", "--batch", "2", "--render-frames", "0", "--detector",
                                             "labels", "--clip", str(clip), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 2 and report["detector"] == "labels"


def test_finger_figures_refresh_the_readme_copy_of_the_tables(tmp_path, load_tool):
    """README.md must equal docs/finger.md (tests/test_docs.py): refreshing docs/ refreshes both copies."""
    mod = load_tool("finger_figures")
    docs = tmp_path / "docs"
    docs.mkdir()
    stale = f"before\n{mod.START}\nstale tables\n{mod.END}\nafter\n"
    (docs / "finger.md").write_text(stale)
    (tmp_path / "README.md").write_text("# title\n" + stale)
    mod.DOCS, mod.README = str(docs), str(tmp_path / "README.md")
    assert mod.main(["--out", str(docs), "--from-json", str(ROOT / "docs" / "finger_compare.json")]) == 0
    doc, readme = (docs / "finger.md").read_text(), (tmp_path / "README.md").read_text()
    assert "stale tables" not in doc and readme == "# title\n" + doc
    # another --out folder leaves the README alone
    other = tmp_path / "other"
    other.mkdir()
    (other / "finger.md").write_text(stale)
    (tmp_path / "README.md").write_text("# title\n" + stale)
    assert mod.main(["--out", str(other), "--from-json", str(ROOT / "docs" / "finger_compare.json")]) == 0
    assert "stale tables" not in (other / "finger.md").read_text()
    assert (tmp_path / "README.md").read_text() == "# title\n" + stale


SEEDED = ["bench_psom", "bench_render", "bench_posture", "bench_search_far", "calibrate_tip_depth", "detection_figure",
          "make_reconstruction_figure", "pipeline_error_figure", "bench_pipeline", "train_detector"]


@pytest.mark.parametrize("tool", SEEDED)
def test_a_negative_seed_is_a_usage_error(tmp_path, capsys, load_tool, tool):
    # numpy's "expected non-negative integer" came out as a traceback in eight of them
    argv = ["--seed", "-1"]
    if tool in ("detection_figure", "make_reconstruction_figure", "pipeline_error_figure", "train_detector"):
        argv += ["--out", str(tmp_path / ("x.png" if "figure" in tool else "w"))]
    if tool == "bench_pipeline":
        argv += ["--clip", str(tmp_path / "clip")]
    with pytest.raises(SystemExit) as e:
        load_tool(tool).main(argv)
    assert e.value.code == 2 and "error: --seed must be at least 0, got -1" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("tool", ["detection_figure", "pipeline_error_figure", "render_stereo_figure",
                                  "make_reconstruction_figure", "make_sample_postures"])
@pytest.mark.parametrize("case", ["folder", "suffix", "parent_is_a_file"])
def test_an_output_file_the_writer_cannot_make_is_refused_before_the_work(tmp_path, capsys, load_tool, tool, case):
    # each ended in a traceback after the whole run (matplotlib naming its temporary's random suffix)
    (tmp_path / "a_folder.png").mkdir()
    (tmp_path / "a_file").write_text("mine")
    ok = ".json" if tool == "make_sample_postures" else ".png"
    out = {"folder": tmp_path / "a_folder.png", "suffix": tmp_path / "figure.xyz",
           "parent_is_a_file": tmp_path / "a_file" / f"x{ok}"}[case]
    if case == "folder" and tool == "make_sample_postures":
        out = tmp_path / "a_folder.png"
    with pytest.raises(SystemExit) as e:
        load_tool(tool).main(["--out", str(out), "--force"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "Traceback" not in err and "error: --out" in err.strip().splitlines()[-1], err
    assert {"folder": "is a folder", "suffix": "must end in", "parent_is_a_file": "is a file, not a folder"}[case] in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "a_folder.png"]


@pytest.mark.parametrize("tool, argv", [
    ("arm_figures", ["--out"]), ("finger_figures", ["--out"]), ("train_detector", ["--out"]),
    ("bench_pipeline", ["--clip"]),
])
def test_an_output_folder_that_is_a_file_is_a_usage_error(tmp_path, capsys, load_tool, tool, argv):
    (tmp_path / "a_file").write_text("mine")
    with pytest.raises(SystemExit) as e:
        load_tool(tool).main(argv + [str(tmp_path / "a_file")])
    assert e.value.code == 2 and "exists and is not a folder" in capsys.readouterr().err
    assert (tmp_path / "a_file").read_text() == "mine"


@pytest.mark.parametrize("argv, message", [
    (["--n", "0"], "--n must be at least 3"), (["--threads", "0"], "--threads must be at least 1"),
    (["--stages", "bogus"], "unknown --stages ['bogus']"), (["--fresh", "coarse,x"], "unknown --fresh ['x']"),
    (["--right-fraction", "2"], "--right-fraction must lie in [0, 1]"),
])
def test_train_detector_checks_its_options_before_rendering(tmp_path, capsys, load_tool, argv, message):
    # they came out as tracebacks, the stages only after the data set was rendered, the fraction after --out was made
    with pytest.raises(SystemExit) as e:
        load_tool("train_detector").main(argv + ["--out", str(tmp_path / "w"), "--cache", str(tmp_path / "cache")])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_finger_figures_reads_its_table_before_drawing(tmp_path, capsys, load_tool):
    # a missing or broken --from-json left two figures behind, which then blocked the rerun
    (tmp_path / "broken.json").write_text("")
    for table in (tmp_path / "missing.json", tmp_path / "broken.json"):
        with pytest.raises(SystemExit) as e:
            load_tool("finger_figures").main(["--out", str(tmp_path / "out"), "--from-json", str(table)])
        assert e.value.code == 2 and "not a saved `psom finger --compare --json` table" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_bench_pipeline_refuses_a_clip_folder_with_labels_alone(tmp_path, capsys, load_tool):
    (tmp_path / "labels.json").write_text(json.dumps({"n_frames": 20, "seed": 3}))
    with pytest.raises(SystemExit) as e:
        load_tool("bench_pipeline").main(["--frames", "20", "--clip", str(tmp_path)])
    assert e.value.code == 2 and "lacks left.mp4, right.mp4, rig.yaml" in capsys.readouterr().err
