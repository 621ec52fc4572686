"""data/sample_postures.json: the committed gestures, reproducible by tools/make_sample_postures.py."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from grefit.commands._inputs import load_postures_json
from grefit.hand import HandModel
from grefit.synth import GESTURES

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample_postures.json"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("make_sample_postures", ROOT / "tools" / "make_sample_postures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_file_is_what_the_tool_writes(tool):
    assert json.loads(SAMPLE.read_text()) == tool.sample_postures()


def test_committed_file_loads_as_the_gestures():
    angles = load_postures_json(SAMPLE)
    names = [p["name"] for p in json.loads(SAMPLE.read_text())]
    assert names == list(GESTURES)
    np.testing.assert_allclose(angles, np.stack(list(GESTURES.values())), atol=5e-4)
    assert HandModel().is_coupled(angles, tol_deg=1e-3).all()


def test_tool_refuses_to_replace_a_different_file(tool, tmp_path, capsys):
    out = tmp_path / "p.json"
    out.write_text("[]\n")
    assert tool.main(["--out", str(out)]) == 2
    assert out.read_text() == "[]\n"
    assert "--force" in capsys.readouterr().err
    assert tool.main(["--out", str(out), "--force"]) == 0
    assert json.loads(out.read_text()) == tool.sample_postures()
    assert tool.main(["--out", str(out)]) == 0  # up to date: nothing to do
