"""Shared fixtures of the tests (tests/grefit, tests/psom, tests/tools)."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def load_tool():
    """``load_tool("name")``: the module of ``tools/name.py`` (tools are scripts, not a package)."""
    def load(name):
        spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load
