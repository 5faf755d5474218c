"""Force safety between the simulation and the device: NaN/Inf guard, staleness ramp, clamp.

The rendered force is ``gain(age) * f_target`` clamped to ``max_force_N`` in magnitude, where
``age`` is the time since the last fresh force and

    gain = 1                                for age <= timeout_s - ramp_s   (hold)
    gain = (timeout_s - age) / ramp_s       while ramping
    gain = 0                                for age >= timeout_s

so the device force is exactly zero ``timeout_s`` after the last fresh force. `expire` starts
the ramp at once; `block` ramps to zero over the short ``loss_ramp_s`` and ignores fresh forces
until `unblock` (used while the liveliness token of ``physics`` or ``forces`` is gone: a force
computed without physics is not trusted).
Thread-safe: `set_target`/`expire` are called from Zenoh threads, `output` from the device loop.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from haptic_gateway.errors import MappingError


@dataclass(frozen=True)
class SafetyParams:
    """Attributes:
        max_force_N: clamp on the force magnitude, N (min of device nominal max and scene max_force).
        timeout_s: after this long without a fresh force the output is zero, s.
        ramp_s: length of the linear ramp to zero that ends at ``timeout_s``, s.
        loss_ramp_s: length of the ramp to zero when a force source dies (`ForceSafety.block`), s;
            short, so that detection + ramp stay well inside ``timeout_s``.
    """

    max_force_N: float = 3.3
    timeout_s: float = 0.1
    ramp_s: float = 0.05
    loss_ramp_s: float = 0.02

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_force_N) and self.max_force_N >= 0):
            raise MappingError(f"max_force = {self.max_force_N!r}: expected a finite force >= 0 N")
        if not (0 < self.ramp_s <= self.timeout_s and math.isfinite(self.timeout_s)):
            raise MappingError(f"force ramp {self.ramp_s!r} s / timeout {self.timeout_s!r} s: "
                               "expected 0 < ramp_s <= timeout_s")
        if not (0 < self.loss_ramp_s <= self.timeout_s):
            raise MappingError(f"loss ramp {self.loss_ramp_s!r} s: expected 0 < loss_ramp_s <= timeout_s")


class ForceSafety:
    """Holds the latest target force (device frame, N) and produces the safe output force."""

    def __init__(self, params: SafetyParams) -> None:
        self.params = params
        self._lock = threading.Lock()
        self._target_D = np.zeros(3)
        self._t_fresh = -math.inf
        self.rejected = 0      # non-finite targets replaced by zero
        self.saturations = 0   # outputs that hit the clamp
        self.blocked = False   # while True, fresh targets are ignored (a force source is dead)
        self._g_block = 0.0    # gain when blocked, and when
        self._t_block = 0.0
        self.ignored = 0       # targets ignored while blocked

    def set_target(self, f_D: np.ndarray, now_s: float) -> None:
        """Store a fresh target force (N, device frame, already scaled) received at ``now_s`` (s).

        A non-finite target is replaced by zero (and counted): the device never sees NaN/Inf.
        """
        with self._lock:
            if self.blocked:
                self.ignored += 1
                return
            if np.all(np.isfinite(f_D)):
                self._target_D[:] = f_D
            else:
                self._target_D.fill(0.0)
                self.rejected += 1
            self._t_fresh = now_s

    def expire(self, now_s: float) -> None:
        """Start the ramp to zero now (skip what is left of the hold)."""
        with self._lock:
            hold = self.params.timeout_s - self.params.ramp_s
            self._t_fresh = min(self._t_fresh, now_s - hold)

    def block(self, now_s: float) -> None:
        """A force source died: ramp from the current gain to zero over ``loss_ramp_s`` starting
        now, and ignore fresh targets until `unblock`."""
        with self._lock:
            if not self.blocked:
                self._g_block, self._t_block = self.gain(now_s), now_s
                self.blocked = True

    def unblock(self) -> None:
        """Accept fresh targets again (the dead source is back)."""
        with self._lock:
            self.blocked = False

    def gain(self, now_s: float) -> float:
        """The staleness gain in [0, 1] at ``now_s`` (see the module docstring)."""
        age = now_s - self._t_fresh
        p = self.params
        if age <= p.timeout_s - p.ramp_s:
            g = 1.0
        elif age >= p.timeout_s:
            g = 0.0
        else:
            g = (p.timeout_s - age) / p.ramp_s
        if self.blocked:
            g = min(g, self._g_block * max(0.0, 1.0 - (now_s - self._t_block) / p.loss_ramp_s))
        return g

    def output(self, now_s: float, out: np.ndarray) -> bool:
        """Write the force to render at ``now_s`` into ``out`` (3,), N; return True if clamped."""
        with self._lock:
            np.multiply(self._target_D, self.gain(now_s), out=out)
        return clamp_norm(out, self.params.max_force_N, self)


def clamp_norm(f: np.ndarray, max_norm: float, counter: ForceSafety | None = None) -> bool:
    """Scale ``f`` in place so that ``|f| <= max_norm`` (direction kept); zero it if not finite.

    Returns:
        True if ``f`` was clamped or zeroed.
    """
    fx, fy, fz = f.tolist()  # plain floats: numpy scalars cost ~10x their arithmetic
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not math.isfinite(norm):
        f.fill(0.0)
        return True
    if norm > max_norm:
        f *= max_norm / norm
        if counter is not None:
            counter.saturations += 1
        return True
    return False
