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


_SCENARIO = """
import json, sys
import sim_core
from numba.core.dispatcher import Dispatcher
from sim_core import Simulation, load_kernels
import importlib, pathlib
here = pathlib.Path(sim_core.__file__).resolve().parent
mods = [importlib.import_module("sim_core." + p.stem) for p in sim_core._kernel_sources(here)]
def overloads():
    return {(m.__name__, k): len(v.overloads) for m in mods for k, v in vars(m).items() if isinstance(v, Dispatcher)}
loaded = load_kernels() if sys.argv[1] == "load" else 0
before = overloads()
sim = Simulation.from_scene(None)
sim.set_auto_insertion(0.05)
sim.step(700)  # 35 mm: through the inlet, first contacts with the wall of `curved`
after = overloads()
print(json.dumps({"loaded": loaded, "new": sorted(f"{m}.{k}" for (m, k), n in after.items() if n > before[(m, k)])}))
"""


def test_load_kernels_loads_what_a_contact_run_needs_before_its_first_step(tmp_path: Path) -> None:
    """A fresh process that calls `sim_core.load_kernels` first loads no kernel during the steps (a
    first contact otherwise stalled a step 10-50 ms on loading its kernels); without it, it does."""
    import json
    import subprocess
    import sys

    def run(mode: str) -> dict:
        out = subprocess.run([sys.executable, "-c", _SCENARIO, mode], capture_output=True, text=True,
                             timeout=600, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    cold = run("no")  # also fills numba's cache for this checkout if it was empty
    assert cold["new"], "the run first called no kernel during its steps?"
    warm = run("load")
    assert warm["loaded"] > 0
    assert warm["new"] == [], f"kernels loaded during the steps: {warm['new']}"
