"""``grefit hand``: JSON description and mesh export."""

import json

from grefit.cli import main
from grefit.hand import JOINT_NAMES


def test_hand_json(capsys):
    assert main(["hand", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [j["name"] for j in d["joints"]] == list(JOINT_NAMES)
    assert all({"name", "min_deg", "max_deg"} <= set(j) for j in d["joints"])
    assert d["hand_length_mm"] == 185.0 and "index" in d["segments"]


def test_hand_mesh_export(tmp_path):
    import trimesh

    assert main(["hand", "--export", str(tmp_path / "h.glb"), "--gesture", "fist"]) == 0
    scene = trimesh.load(tmp_path / "h.glb")
    assert len(scene.geometry) == 16
    assert main(["hand", "--export", str(tmp_path / "h.obj")]) == 0
    assert (tmp_path / "h.obj").stat().st_size > 1000
    assert main(["hand", "--export", str(tmp_path / "h.glb")]) == 2  # exists, no --force
