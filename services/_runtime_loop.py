"""Fixed-rate loop with absolute ``time.perf_counter`` deadlines (no drift), rate and jitter figures."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np


class RateLoop:
    """Call ``fn()`` at ``hz`` until ``stop_event`` is set or ``fn`` returns False.

    Deadline k is ``t0 + k / hz`` (absolute, so errors never accumulate). The loop
    sleeps until ``spin_s`` before the deadline, then spins. When ``fn`` overruns by
    more than a whole period the missed ticks are skipped (counted in ``overruns``).

    Attributes:
        rate_hz: achieved rate over the last ``window`` periods, Hz.
        jitter_s: standard deviation of the period over that window, s.
        ticks: calls made; overruns: periods skipped.
        index: deadline index k of the current/last call (``ticks - 1 + overruns``).
        tick_time: ``time.perf_counter()`` at the wake-up of the current/last call, s.
        start_time: ``time.perf_counter()`` when `run` started: deadline k is start_time + k / hz.
    """

    def __init__(self, hz: float, fn: Callable[[], bool | None], stop_event: threading.Event,
                 spin_s: float = 2e-4, window: int = 1000, wakeable: bool = False) -> None:
        """``wakeable``: `wake` may bring a tick forward (the loop then notices a stop request at
        its next deadline, at most a period later, instead of at once).

        Raises: ValueError: ``hz`` is not positive and finite."""
        if not (0 < hz < float("inf")):
            raise ValueError(f"rate loop: hz must be positive and finite, got {hz}")
        self.hz, self.period_s, self.fn, self.stop_event = hz, 1.0 / hz, fn, stop_event
        self.spin_s = spin_s
        self.wakeable = wakeable
        self._wake = threading.Event()
        self.wakeups = 0  # ticks brought forward by `wake`
        self._periods = np.zeros(window)  # preallocated ring buffer of measured periods, s
        self.ticks = 0
        self.overruns = 0
        self.index = 0
        self.tick_time = 0.0
        self.start_time = 0.0

    @property
    def rate_hz(self) -> float:
        n = min(self.ticks - 1, self._periods.size)
        return 0.0 if n < 1 else float(1.0 / self._periods[:n].mean())

    @property
    def jitter_s(self) -> float:
        n = min(self.ticks - 1, self._periods.size)
        return 0.0 if n < 2 else float(self._periods[:n].std())

    def wake(self) -> None:
        """Wakeable loops: bring the next tick forward to now (thread-safe; e.g. from a Zenoh callback when the input
        the loop works on arrives), unless the last tick was less than half a period ago (then
        the tick stays at its deadline). A tick brought forward restarts the deadlines from it,
        so a loop woken by a steady input stream ticks in phase with it, once per sample, instead
        of half a period after it on average; without input it keeps its rate."""
        self._wake.set()

    def _sleep_until(self, deadline: float) -> bool | None:
        """Sleep then spin until ``deadline``; False if stop was requested, None if woken
        (`wake`) at least half a period after the last tick."""
        remaining = deadline - time.perf_counter()
        if not self.wakeable:
            if remaining > self.spin_s and self.stop_event.wait(remaining - self.spin_s):
                return False
        else:
            while remaining > self.spin_s and self._wake.wait(remaining - self.spin_s):
                self._wake.clear()
                if self.stop_event.is_set():
                    return False
                if time.perf_counter() - self.tick_time >= 0.5 * self.period_s:
                    return None
                remaining = deadline - time.perf_counter()  # too soon after the last tick: keep to the deadline
            if self.stop_event.is_set():
                return False
        while time.perf_counter() < deadline:
            pass
        return not self.stop_event.is_set()

    def run(self) -> None:
        """Run until stopped; call from the thread that should execute ``fn``."""
        t0 = self.start_time = time.perf_counter()
        k, last = 0, t0
        while not self.stop_event.is_set():
            slept = self._sleep_until(t0 + k * self.period_s)
            if slept is False:
                return
            now = time.perf_counter()
            if slept is None:  # woken: deadline k is now
                self.wakeups += 1
                t0 = now - k * self.period_s
            if self.ticks:
                self._periods[(self.ticks - 1) % self._periods.size] = now - last
            last = self.tick_time = now
            self.ticks += 1
            self.index = k
            if self.fn() is False:
                return
            k += 1
            behind = int((time.perf_counter() - t0) / self.period_s) - k
            if behind > 0:  # overran by more than a whole period: skip, do not burst
                self.overruns += behind
                k += behind


class LatencyWindow:
    """Ring buffer of the last ``n`` latencies (s) with their median and p99 (figures for a status).

    `add_age` records how old a message's device sample is now, from its ``trace_ns`` header
    (``time.monotonic_ns()`` when the sample entered the gateway; 0 = unknown, not recorded):
    each hop of the chain reports where the end-to-end latency builds up, without a subscriber
    of its own on every topic.
    """

    def __init__(self, n: int = 4096) -> None:
        self.values = np.zeros(n)
        self.count = 0

    def add(self, seconds: float) -> None:
        self.values[self.count % len(self.values)] = seconds
        self.count += 1

    def add_age(self, trace_ns: int) -> None:
        """Record ``now - trace_ns`` (monotonic clock) unless ``trace_ns`` is 0."""
        if trace_ns:
            self.add((time.monotonic_ns() - trace_ns) * 1e-9)

    def summary(self, prefix: str = "latency", unit: str = "us") -> dict[str, float]:
        """``{prefix}_median_{unit}``, ``{prefix}_p99_{unit}`` (``unit`` "us" or "ms") over the window;
        an empty dict before any value."""
        if self.count == 0:
            return {}
        v = self.values[: min(self.count, len(self.values))]
        scale = 1e6 if unit == "us" else 1e3
        return {f"{prefix}_median_{unit}": float(np.median(v)) * scale,
                f"{prefix}_p99_{unit}": float(np.percentile(v, 99)) * scale}
