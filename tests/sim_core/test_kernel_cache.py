"""The on-disk numba cache is dropped when any kernel module changes (numba tracks one file only)."""
from __future__ import annotations

import shutil
from pathlib import Path

import sim_core


def _package_copy(tmp_path: Path) -> Path:
    here = Path(sim_core.__file__).resolve().parent
    for path in sim_core._kernel_sources(here):
        shutil.copy(path, tmp_path / path.name)
    (tmp_path / "__pycache__").mkdir()
    return tmp_path


def test_a_changed_kernel_module_clears_the_cache_once(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg = _package_copy(tmp_path)
    cached = pkg / "__pycache__" / "integrator.solve_newton-161.py311.nbi"
    cached.write_bytes(b"old")
    assert sim_core._drop_stale_kernel_cache(pkg)  # no stamp yet: cleared
    assert not cached.exists()
    cached.write_bytes(b"new")
    assert not sim_core._drop_stale_kernel_cache(pkg)  # same sources: kept
    assert cached.exists()
    with open(pkg / "_kernels.py", "a") as f:  # an edit in a callee's module
        f.write("\n# edited\n")
    assert sim_core._drop_stale_kernel_cache(pkg)
    assert not cached.exists()
    assert (pkg / "__pycache__" / "kernels.stamp").exists()


def test_a_custom_numba_cache_dir_is_left_alone(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    pkg = _package_copy(tmp_path)
    cached = pkg / "__pycache__" / "x.nbc"
    cached.write_bytes(b"x")
    assert not sim_core._drop_stale_kernel_cache(pkg)
    assert cached.exists()
