"""Load every numba kernel of a module that numba's cache holds, before it is first called.

numba compiles (or loads from its on-disk cache) a kernel at its first call with a given type
signature. Loading a cached kernel takes ~10 ms; a step that first meets a contact, a sub-step or
a pinned plane calls kernels no step called before, and took 10-50 ms instead of ~1 ms (in the
running stack: a stall of the physics, and of every haptic sample behind it). `load_cached`
reads each kernel's cache index and loads every signature it lists for this machine, so a long-
running process pays for them once, at start-up. It uses numba's cache internals: a kernel whose
cache it cannot read is left to load at its first call, as without it.
"""
from __future__ import annotations

import importlib
import types
from pathlib import Path

from numba.core.dispatcher import Dispatcher


def _dispatchers(module: types.ModuleType) -> list[Dispatcher]:
    return [obj for obj in vars(module).values() if isinstance(obj, Dispatcher)]


def load_cached(*modules: types.ModuleType) -> int:
    """Load the cached overloads of every numba kernel defined in ``modules``; returns how many
    signatures were loaded (0 for a cold cache: the kernels then compile at first use)."""
    loaded = 0
    for module in modules:
        for disp in _dispatchers(module):
            if getattr(disp, "__module__", module.__name__) != module.__name__:
                continue  # imported from another module: loaded with that one
            cache = getattr(disp, "_cache", None)
            try:
                index = cache._cache_file._load_index()  # {(sig, magic_tuple, code hashes): file}
                magic = disp.targetctx.codegen().magic_tuple()
            except Exception:  # noqa: BLE001 -- numba internals: leave it to its first call
                continue
            for key in index:
                sig = key[0]
                if key[1] != magic or tuple(sig) in disp.overloads:
                    continue
                try:
                    disp.compile(tuple(sig))  # found in the cache: loaded, not compiled
                    loaded += 1
                except Exception:  # noqa: BLE001
                    continue
    return loaded


def load_kernels() -> int:
    """Load every kernel of `sim_core` that numba's cache holds (~1.5 s for ~80 signatures here;
    nothing for a cold cache, whose kernels compile at first use). Call it once in a process that
    will step a simulation for long (a service, a benchmark) before the steps it times or runs
    against the wall clock; returns the number of signatures loaded."""
    from sim_core import _kernel_sources  # noqa: PLC0415 -- the package's own list of kernel modules

    here = Path(__file__).resolve().parent
    names = [f"sim_core.{p.stem}" for p in _kernel_sources(here) if p.stem != "_warm"]
    return load_cached(*(importlib.import_module(n) for n in names))
