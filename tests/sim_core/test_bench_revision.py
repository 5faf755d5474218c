"""`bench/_revision.py`: another revision's sim_core exported under its own name (for paired A/B
runs of two kernel versions in one process, `bench/physics_ab.py --base REV`)."""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _revision_module():
    spec = importlib.util.spec_from_file_location("bench_revision", ROOT / "bench" / "_revision.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_revision_is_exported_renamed_with_its_meshes(tmp_path: Path) -> None:
    rev = _revision_module()
    home, name = rev.export("HEAD", cache=tmp_path, say=lambda msg: None)
    assert re.fullmatch(r"sim_core_[0-9a-f]{12}", name)
    pkg = home / name
    assert (pkg / "__init__.py").exists() and (pkg / "simulation.py").exists()
    assert (home / "meshes" / "curved.json").exists()
    for path in pkg.rglob("*.py"):
        assert not re.search(r"\bsim_core\b", path.read_text(encoding="utf-8")), path
    assert f"from {name} import" in (pkg / "simulation.py").read_text(encoding="utf-8")
    assert rev.export("HEAD", cache=tmp_path, say=lambda msg: None) == (home, name)  # kept: not again


def test_an_unknown_revision_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="git rev-parse"):
        _revision_module().export("no-such-revision-xyz", cache=tmp_path, say=lambda msg: None)
