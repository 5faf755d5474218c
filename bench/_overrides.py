"""``name=value`` overrides of a `Simulation`'s numeric attributes and solver settings, for the
benchmarks that compare variants (`physics_ab.py`, `replay_spread.py`).

``attribute=value`` sets a numeric attribute of the `Simulation` (e.g. ``barrier_distance=5e-5``),
``settings.field=value`` a field of its solver settings (e.g. ``settings.chord_below=0``).
"""
from __future__ import annotations

import dataclasses

from sim_core import Simulation


def apply_override(sim: Simulation, spec: str, tool: str) -> None:
    """Apply one ``name=value`` override to ``sim``; SystemExit naming ``tool`` on a bad one."""
    name, sep, value = spec.partition("=")
    if not sep:
        raise SystemExit(f"{tool}: override {spec!r}: expected name=value")
    try:
        number = float(value)
    except ValueError:
        raise SystemExit(f"{tool}: override {spec!r}: the value must be a number") from None
    if name.startswith("settings."):
        field = name.removeprefix("settings.")
        if field not in {f.name for f in dataclasses.fields(sim.settings)}:
            raise SystemExit(f"{tool}: no solver setting {field!r}")
        kind = type(getattr(sim.settings, field))
        sim.settings = dataclasses.replace(sim.settings, **{field: kind(number)})
    elif hasattr(sim, name) and isinstance(getattr(sim, name), (int, float)):
        setattr(sim, name, type(getattr(sim, name))(number))
    else:
        raise SystemExit(f"{tool}: Simulation has no numeric attribute {name!r}")
