"""The haptic device interface and driver discovery.

A driver is a `HapticDevice` subclass registered in the entry-point group
``cathlab.haptic_devices`` (``name = "package.module:Class"``). The gateway builds it with
one `DriverContext`, calls `open()`, then `read(now_s)` (sampling side) and `write_force(f_D)`
(render thread) at up to 1 kHz each, and `close()` at the end.

Frames and units: device frame D, positions m, angles rad, velocities m/s, forces N.
"""
from __future__ import annotations

import abc
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Self

import numpy as np

from haptic_gateway.errors import DriverLoadError, DriverNotFoundError

ENTRY_POINT_GROUP = "cathlab.haptic_devices"


@dataclass(frozen=True)
class DeviceSpec:
    """What a device can do.

    Attributes:
        name: driver name.
        nominal_max_force_N: peak force the device can render, N (the gateway clamps to it).
        max_continuous_force_N: force it can hold indefinitely, N.
        workspace_D: ((xmin, xmax), (ymin, ymax), (zmin, zmax)) usable stylus workspace, m.
        sensed_dof: sensed degrees of freedom (6 for a Touch: 3 positions + 3 gimbal angles).
        actuated_dof: actuated degrees of freedom (3 for a Touch: force only).
        world_aligned: readings are already world-frame increments at unit scale (virtual devices:
            keyboard, auto); the gateway then bypasses the scene's axis map and scales.
        event_driven: the device produces readings asynchronously and `wait_reading` blocks until
            one arrives (UDP, Zenoh); otherwise the gateway polls it at its loop rate.
    """

    name: str
    nominal_max_force_N: float
    max_continuous_force_N: float
    workspace_D: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
        (-0.08, 0.08), (-0.06, 0.06), (-0.035, 0.035))
    sensed_dof: int = 6
    actuated_dof: int = 3
    world_aligned: bool = False
    event_driven: bool = False


@dataclass
class DeviceReading:
    """One device sample (a preallocated buffer a driver refills; copy it to keep it).

    Attributes:
        p_D: stylus position (3,), m.
        gimbal: gimbal angles j4, j5, j6 (3,), rad.
        joints: base joint angles j1, j2, j3 (3,), rad.
        v_D: stylus velocity (3,), m/s.
        buttons: bitmask, bit 0 = button 1 (clutch), bit 1 = button 2.
        t: device time of the sample, s.
        fresh: False when nothing new arrived since the previous read (event-driven devices).
    """

    p_D: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gimbal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    joints: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_D: np.ndarray = field(default_factory=lambda: np.zeros(3))
    buttons: int = 0
    t: float = 0.0
    fresh: bool = True


@dataclass(frozen=True)
class DriverContext:
    """Everything a driver may need, given to its constructor.

    Attributes:
        haptics: the scene's ``[haptics]`` section (or None).
        controller: the scene's ``[controller]`` section (or None).
        dt: physics time step, s.
        options: free ``--device-option KEY=VALUE`` pairs for third-party drivers.
        mock_trajectory: trajectory file for the mock stylus (CSV, see drivers/mock.py).
        udp_host, udp_port: where the UDP bridge listens.
        allow: client addresses ("host" or "host:port") the UDP bridge serves; empty = the first.
        session: the gateway's open Zenoh session (for the zenoh driver), or None.
        sim_id: the simulation id (key prefix).
    """

    haptics: Any = None
    controller: Any = None
    dt: float = 0.001
    options: Mapping[str, str] = field(default_factory=dict)
    mock_trajectory: Path | None = None
    udp_host: str = "127.0.0.1"
    udp_port: int = 5005
    allow: tuple[str, ...] = ()
    session: Any = None
    sim_id: str = "default"


class HapticDevice(abc.ABC):
    """A haptic device. Subclasses set `spec` and implement `read` and `write_force`.

    Construct with a `DriverContext`; `open()` may raise `DeviceError`. ``read`` is called from
    the sampling side only and ``write_force`` from the render side only: the gateway's render
    thread, or, for a device that sends its force in replies (`on_reply`), the device's own
    thread right before each reply.
    """

    spec: DeviceSpec
    #: True if `open` needs ``context.session`` (the gateway then opens it after its session is up).
    needs_session: bool = False

    def __init__(self, context: DriverContext) -> None:
        self.context = context

    def open(self) -> None:
        """Acquire the device (sockets, files, threads).

        Raises:
            DeviceError: the device cannot be opened.
        """

    def close(self) -> None:
        """Release the device; must leave it rendering zero force. Idempotent."""

    @abc.abstractmethod
    def read(self, now_s: float) -> DeviceReading:
        """Return the current sample (a buffer the driver reuses).

        Args:
            now_s: the gateway's device clock, s (sim time (k+1)*dt in lockstep, elapsed
                monotonic time in realtime); scripted devices use it, physical ones ignore it.
        """

    @abc.abstractmethod
    def write_force(self, f_D: np.ndarray) -> None:
        """Render ``f_D`` (3,), N, device frame (already scaled, clamped and finite)."""

    def wait_reading(self, timeout_s: float) -> bool:
        """Block until a new reading may be available or ``timeout_s`` (s) passed.

        Returns True if a new reading arrived. The default (polled devices) returns False at once.
        """
        return False

    def on_reading(self, callback: Callable[[], None] | None) -> bool:
        """Ask an event-driven device to call ``callback()`` from its own thread right after each
        new reading (lowest latency; the gateway then calls `read` inside it).

        Returns True if supported (the default returns False: the gateway uses `wait_reading`).
        """
        return False

    def on_reply(self, callback: Callable[[], None] | None) -> bool:
        """Ask a device whose force leaves only in its replies to its own readings (the UDP bridge
        answers each state packet with a force packet) to call ``callback()`` from its own thread
        right before each reply. The gateway then renders there, when the force leaves, instead of
        in a render thread of its own: the force sent is evaluated at the moment it is sent (the
        safety ramp included), and no thread wakes for a write the next reply would only carry.

        Returns True if supported (the default returns False: the gateway runs a render thread).
        """
        return False

    def stats(self) -> dict[str, float]:
        """Counters for `ServiceStatus.info` (packets, drops, ...)."""
        return {}

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def available_drivers() -> dict[str, str]:
    """Installed drivers: entry-point name -> "module:Class"."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def load_driver(name: str) -> type[HapticDevice]:
    """Find and import the driver class registered as ``name`` in ``cathlab.haptic_devices``.

    Raises:
        DriverNotFoundError: no such entry point (the message lists the installed ones).
        DriverLoadError: it cannot be imported, or it is not a `HapticDevice` subclass.
    """
    matches = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not matches:
        names = ", ".join(sorted(available_drivers())) or "none"
        raise DriverNotFoundError(f"haptic device {name!r}: no such driver in entry-point group "
                                  f"{ENTRY_POINT_GROUP!r} (installed: {names})")
    try:
        cls = matches[0].load()
    except Exception as exc:  # any import-time failure of a plug-in
        raise DriverLoadError(f"haptic device {name!r} ({matches[0].value}): cannot be imported: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, HapticDevice)):
        raise DriverLoadError(f"haptic device {name!r} ({matches[0].value}): is not a "
                              "haptic_gateway.device.HapticDevice subclass")
    return cls
