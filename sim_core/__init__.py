"""cathlab physics core: catheter beam model, integrator, vessel geometry, contact, force handling.

Pure library (numpy, scipy, trimesh, python-fcl, numba): no messaging. Public names are
re-exported lazily so that importing one part never pays for (or breaks on) another.
"""
from __future__ import annotations

import hashlib
import importlib
import os
from pathlib import Path
from typing import Any

_EXPORTS: dict[str, str] = {
    "CatheterParams": "sim_core.params",
    "Simulation": "sim_core.simulation",
    "SimulationDiverged": "sim_core.simulation",
    "Contacts": "sim_core.simulation",
    "Vessel": "sim_core.vessel",
    "VesselError": "sim_core.vessel",
    "handle_forces": "sim_core.forces",
    "AppliedForce": "sim_core.forces",
    "load_scene": "sim_core.scene",
    "Scene": "sim_core.scene",
    "ConfigError": "sim_core.scene",
    "load_kernels": "sim_core._warm",
}

__all__ = sorted(_EXPORTS)


def _kernel_sources(here: Path) -> list[Path]:
    """The package's modules that define numba kernels (they may inline or call one another)."""
    return sorted(p for p in here.glob("*.py") if "\n@njit" in p.read_text(encoding="utf-8"))


def _drop_stale_kernel_cache(here: Path | None = None) -> bool:
    """Delete numba's on-disk kernels of this package when any kernel module's source changed.

    numba keys a cached function on its own file only; a kernel that inlines or calls one from
    another module keeps the old callee's machine code after that module changes (an updated
    checkout would silently run old physics). The stamp is a digest of all kernel sources; a
    mismatch clears the cache once, and the kernels compile again on first use. A custom
    NUMBA_CACHE_DIR is left alone. ``here``: the package directory (a test's copy). Returns True
    if the cache was cleared.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    here = Path(__file__).resolve().parent if here is None else here
    digest = hashlib.sha256()
    try:
        for path in _kernel_sources(here):
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
    except OSError:
        return False
    cache = here / "__pycache__"
    stamp = cache / "kernels.stamp"
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for f in cache.iterdir():
            if f.suffix in (".nbi", ".nbc"):
                f.unlink(missing_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:  # a read-only install: numba falls back to its own cache location
        return False
    return True


_drop_stale_kernel_cache()


def __getattr__(name: str) -> Any:
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'sim_core' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
