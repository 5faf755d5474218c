"""The gateway's transport-free logic: device sample -> operator increments and button events;
world force -> safe device force. The service (`services/gateway.py`) only wires it to Zenoh.

Force path (N): ``f_W`` -> inverse axis map -> x force_scale -> staleness ramp -> clamp to
min(device nominal max, scene max_force) -> NaN/Inf guard -> ``device.write_force(f_D)``.
World-aligned virtual devices (keyboard, auto) use the identity mapping instead of the scene's.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from haptic_gateway.device import DeviceReading, HapticDevice
from haptic_gateway.mapping import (
    ButtonEdges,
    ButtonEvent,
    ButtonParams,
    MappingParams,
    OperatorMapper,
)
from haptic_gateway.safety import ForceSafety, SafetyParams

#: default length of the ramp that ends at the scene's force_timeout_s (0.08 s): held 40 ms, then ramped
FORCE_RAMP_S = 0.04


@dataclass(frozen=True)
class GatewayParams:
    """Attributes:
        mapping: operator mapping (scene ``[haptics]``).
        safety: force clamp (scene ``max_force``), timeout (``force_timeout_s``) and ramp length.
        buttons: debounce and chord window.
        rate_hz: device loop rate, Hz (realtime clock).
        state_rate_hz: `DeviceState` publication rate, Hz (realtime clock; every tick in lockstep).
    """

    mapping: MappingParams = field(default_factory=MappingParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    buttons: ButtonParams = field(default_factory=ButtonParams)
    rate_hz: float = 1000.0
    state_rate_hz: float = 100.0

    @classmethod
    def from_haptics(cls, haptics: Any, ramp_s: float = FORCE_RAMP_S, loss_ramp_s: float = 0.02,
                     **kw: Any) -> GatewayParams:
        """From a scene ``[haptics]`` section; the ramps are capped at ``force_timeout_s``.

        Raises:
            MappingError: a malformed mapping or safety value.
        """
        timeout = float(haptics.force_timeout_s)
        safety = SafetyParams(max_force_N=float(haptics.max_force), timeout_s=timeout, ramp_s=min(ramp_s, timeout),
                              loss_ramp_s=min(loss_ramp_s, timeout))
        return cls(mapping=MappingParams.from_haptics(haptics), safety=safety, **kw)


class GatewayCore:
    """Owns the mapper, the button edge detector and the force safety of one device.

    `sample` and `render` are called from the device thread; `on_force` and `expire` from
    Zenoh threads. Outputs live in preallocated arrays: ``mapper.dp_W``, ``mapper.drot_W``, ``f_D``.
    """

    def __init__(self, device: HapticDevice, params: GatewayParams) -> None:
        self.device = device
        self.params = params
        spec = device.spec
        mapping = MappingParams.identity() if spec.world_aligned else params.mapping
        self.mapper = OperatorMapper(mapping)
        self.max_force_N = min(float(spec.nominal_max_force_N), params.safety.max_force_N)
        self.safety = ForceSafety(SafetyParams(self.max_force_N, params.safety.timeout_s, params.safety.ramp_s,
                                               params.safety.loss_ramp_s))
        self.edges = ButtonEdges(params.buttons)
        self.f_D = np.zeros(3)
        self._f_in_D = np.zeros(3)
        self._force_lock = threading.Lock()
        self._lost: set[str] = set()
        self.samples = 0
        self.forces_in = 0

    def sample(self, device_time_s: float, require_fresh: bool = True
               ) -> tuple[DeviceReading, ButtonEvent | None] | None:
        """Read the device once; map it. None when the device had nothing new (and ``require_fresh``).

        Args:
            device_time_s: device clock, s ((k+1)*dt in lockstep, elapsed wall time in realtime).
            require_fresh: False in lockstep, where every tick must produce a command.
        """
        reading = self.device.read(device_time_s)
        if require_fresh and not reading.fresh:
            return None
        self.mapper.step(reading.p_D, reading.gimbal, reading.buttons)
        self.samples += 1
        return reading, self.edges.update(reading.buttons, device_time_s)

    def on_force(self, f_W: np.ndarray, now_s: float) -> None:
        """A fresh world-frame force (N) arrived at monotonic time ``now_s`` (s)."""
        with self._force_lock:
            self.mapper.force_to_device(f_W, self._f_in_D)
            self.safety.set_target(self._f_in_D, now_s)
            self.forces_in += 1

    def expire(self, now_s: float) -> None:
        """Ramp to zero starting now (fresh forces still count)."""
        self.safety.expire(now_s)

    def source_lost(self, service: str, now_s: float) -> None:
        """A force source (``physics``/``forces``) lost its liveliness: ramp to zero now and ignore
        forces until every lost source is back."""
        with self._force_lock:
            self._lost.add(service)
        self.safety.block(now_s)

    def source_back(self, service: str) -> None:
        """A lost force source is alive again."""
        with self._force_lock:
            self._lost.discard(service)
            if not self._lost:
                self.safety.unblock()

    def render(self, now_s: float) -> bool:
        """Compute the safe force at monotonic ``now_s`` (s) into ``f_D``, write it; True if clamped."""
        saturated = self.safety.output(now_s, self.f_D)
        self.device.write_force(self.f_D)
        return saturated
