"""The launcher's own view of the bus: liveliness, status, catheter state.

It is an observer only: it publishes nothing, so the stack behaves the same with or
without it (a user may start services by hand). It subscribes to no per-step topic: the
haptic force of the status line comes from the forces service's 1 Hz status (one more
subscriber of ``forces/haptic_force`` cost a delivery per physics step, ~0.1 ms of CPU each
on a 2-core machine the 1 kHz chain already fills).
"""
from __future__ import annotations

import threading
import time

import numpy as np

from protocol import CatheterState, ServiceStatus, keys
from services.runtime import LivelinessWatcher, Subscriber, open_session


class Bus:
    """Zenoh session of the launcher with the few subscriptions the status line needs."""

    def __init__(self, sim_id: str, *, listen: list[str], connect: list[str], services: list[str]) -> None:
        self.sim_id = sim_id
        self.session = open_session(connect=connect, listen=listen)
        self._changed = threading.Condition()
        self.watcher = LivelinessWatcher(self.session, sim_id, on_change=self._on_change)
        self.status: dict[str, ServiceStatus] = {}
        self.catheter: CatheterState | None = None
        self._subs = [Subscriber(self.session, keys.status(sim_id, name), ServiceStatus, self._on_status)
                      for name in services]
        self._subs.append(Subscriber(self.session, keys.topic(sim_id, "physics", "catheter_state"),
                                     CatheterState, self._on_catheter))

    # -- callbacks (Zenoh threads) ----------------------------------------------------
    def _on_change(self, _service: str, _alive: bool) -> None:
        with self._changed:
            self._changed.notify_all()

    def _on_status(self, msg: ServiceStatus) -> None:
        self.status[msg.service] = msg

    def _on_catheter(self, msg: CatheterState) -> None:
        self.catheter = msg

    # -- queries -----------------------------------------------------------------------
    def is_alive(self, service: str) -> bool:
        return service in self.watcher.alive

    def wait_change(self, timeout: float) -> None:
        with self._changed:
            self._changed.wait(timeout)

    def info(self, service: str, key: str, default: float = float("nan")) -> float:
        st = self.status.get(service)
        return float(st.info.get(key, default)) if st is not None else default

    def status_line(self) -> str:
        """One line: sim time, step rate, real-time factor, contacts, haptic force, latency."""
        t = self.info("physics", "sim_time", 0.0)
        rate = self.info("physics", "step_rate_hz", 0.0)
        rtf = self.info("physics", "real_time_factor", 0.0)
        contacts = self.info("physics", "contacts", 0.0)
        f = self.info("forces", "haptic_force_N", 0.0)
        latency = self.info("gateway", "e2e_latency_ms_median")
        lat = f"{latency:5.2f} ms" if np.isfinite(latency) else "  n/a  "
        return (f"t={t:7.3f} s  steps/s={rate:7.0f}  RTF={rtf:4.2f}  contacts={contacts:4.0f}  "
                f"|F|={f:6.3f} N  e2e={lat}")

    def close(self) -> None:
        for sub in self._subs:
            sub.close()
        self.watcher.close()
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            try:
                self.session.close()
                break
            except Exception:  # noqa: BLE001 — closing must not mask the real outcome
                time.sleep(0.01)
