"""README.md as a new user meets it: its sections are the docs/*.md they are copied from, and the tools it names exist."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _doc(name):
    return (ROOT / "docs" / name).read_text(encoding="utf-8")


def _section(start, end=None):
    i = README.index(start)
    return README[i:README.index(end, i) if end else len(README)]


def _from_root(text):
    """docs/*.md link their images beside them; the README links them under docs/."""
    return re.sub(r"\]\(([^/)]+\.png)\)", r"](docs/\1)", text)


@pytest.mark.parametrize("start, end, source", [
    ("## psom: the library", "## The hydraulic robot finger", lambda: _doc("psom.md")),
    ("## The hydraulic robot finger", "## One network, five ways",
     lambda: _from_root(_doc("finger.md").split("\n", 1)[1])),
    ("## One network, five ways", "## GREFIT: the synthetic", lambda: _from_root(_doc("arm.md"))),
    ("## Fingertip detection (stage 1)", None, lambda: _from_root(_doc("detection.md") + "\n" + _doc("pipeline.md"))),
])
def test_readme_section_is_its_doc(start, end, source):
    assert _section(start, end).rstrip() == source().rstrip()


def test_every_tool_named_exists():
    texts = [README, (ROOT / "Makefile").read_text()] + [p.read_text(encoding="utf-8") for p in (ROOT / "docs").glob("*.md")]
    named = {m for t in texts for m in re.findall(r"tools/(\w+\.py)", t)}
    assert named and not sorted(n for n in named if not (ROOT / "tools" / n).exists())


def test_every_linked_image_exists():
    links = re.findall(r"\]\((docs/[^)]+\.png)\)", README)
    assert links and not [p for p in links if not (ROOT / p).exists()]


def test_make_figures_replaces_the_committed_figures():
    """The figure scripts keep existing files without --force: make figures must pass it to each."""
    make = (ROOT / "Makefile").read_text()
    recipe = make.split("\nfigures:", 1)[1].split("\n\n", 1)[0]
    calls = re.findall(r"tools/(\w+)\.py(.*)", recipe)
    assert len(calls) >= 6 and all("--force" in rest for _, rest in calls), calls


def test_ci_runs_make_test():
    lines = [l.strip() for l in (ROOT / ".ci" / "run").read_text().splitlines() if l.strip() and not l.startswith("#")]
    assert "make test" in lines


@pytest.mark.parametrize("tool", sorted(p.stem for p in (ROOT / "tools").glob("*.py") if not p.stem.startswith("_")))
def test_tool_help(tool, capsys, load_tool):
    with pytest.raises(SystemExit) as e:
        load_tool(tool).main(["--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and out.startswith("usage:")
    assert not out.split("\n\n")[1].startswith("options:"), "no description under the usage"


PYTHON_BLOCKS = re.findall(r"```python\n(.*?)```", README, re.S)


@pytest.mark.parametrize("i", range(len(PYTHON_BLOCKS)))
def test_readme_python_block_runs_as_written(i, tmp_path):
    """A new user pastes each python block as it stands: every name it uses is defined in it."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.setdefault("__EGL_VENDOR_LIBRARY_FILENAMES", "/usr/share/glvnd/egl_vendor.d/50_mesa.json")
    run = subprocess.run([sys.executable, "-c", PYTHON_BLOCKS[i]], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]


def test_readme_has_python_blocks():
    assert len(PYTHON_BLOCKS) >= 3


TRAIN_COMMANDS = [" ".join(c.split()) for c in re.findall(r"`(?:python )?tools/train_detector\.py ([^`]*)`", README)]


class _Reached(Exception):
    pass


@pytest.mark.parametrize("argv", TRAIN_COMMANDS)
def test_readme_train_detector_commands_pass_the_overwrite_check(argv, load_tool, monkeypatch):
    """A retraining command the README shows must get past its argument checks and the refusal to replace data/."""
    import grefit.detect.data as data

    def reached(*a, **k):
        raise _Reached

    monkeypatch.setattr(data, "render_dataset", reached)  # stop where the work would start
    argv = argv.replace("RIG.yaml", str(ROOT / "data" / "rig.yaml")).split()
    with pytest.raises(_Reached):
        load_tool("train_detector").main(argv)


def test_readme_shows_train_detector_commands():
    assert any("--resume" in c for c in TRAIN_COMMANDS)
