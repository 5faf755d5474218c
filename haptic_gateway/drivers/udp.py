"""`OpenHapticsUdpDevice`: the UDP bridge to the C OpenHaptics client (seed study §3.5).

A receiver thread serves one client: the first address that sends a valid packet, or only
addresses in the context's ``allow`` list ("host" or "host:port"). Every valid, new state
packet updates the reading and is answered at once with the latest force (zero before any),
in the same form (plain or extended, echoing the sequence number). Bad, duplicate,
out-of-order and foreign packets are dropped and counted, and logged at most once a second.
"""
from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from haptic_gateway.device import DeviceReading, DeviceSpec, DriverContext, HapticDevice
from haptic_gateway.errors import DeviceError, PacketError
from haptic_gateway.udp_protocol import SeqTracker, format_force, parse_state

log = logging.getLogger("cathlab.gateway.udp")
RECEIVE_BUFFER_BYTES = 1 << 21

TOUCH_SPEC = DeviceSpec(name="openhaptics-udp", nominal_max_force_N=3.3, max_continuous_force_N=0.88,
                        event_driven=True)


class RateLimitedLog:
    """Logs a warning at most once per ``period_s``, saying how many were suppressed."""

    def __init__(self, logger: logging.Logger, period_s: float = 1.0) -> None:
        self.logger, self.period_s = logger, period_s
        self._last = -float("inf")
        self._suppressed = 0

    def warn(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last < self.period_s:
            self._suppressed += 1
            return
        extra = f" ({self._suppressed} more since the last report)" if self._suppressed else ""
        self.logger.warning("%s%s", text, extra)
        self._last, self._suppressed = now, 0


class OpenHapticsUdpDevice(HapticDevice):
    """A Geomagic Touch (or any device) behind the study's UDP protocol.

    Counters (see `stats`): ``packets`` valid packets, ``bad`` grammar/CRC failures,
    ``duplicate``, ``out_of_order``, ``lost`` (sequence gaps), ``foreign`` (other clients).
    """

    spec = TOUCH_SPEC

    def __init__(self, context: DriverContext) -> None:
        super().__init__(context)
        self.reading = DeviceReading(fresh=False)
        self._lock = threading.Lock()
        self._new = threading.Event()
        self._stop = threading.Event()
        self._p_D = np.zeros(3)
        self._gimbal = np.zeros(3)
        self._v_D = np.zeros(3)
        self._buttons = 0
        self._t_rx = -1.0
        self.t_rx_ns = 0  # monotonic arrival time of the packet behind the latest reading
        self._force = (0.0, 0.0, 0.0)
        self._fresh = False
        self.client: tuple[str, int] | None = None
        self.seq = SeqTracker()
        self.counts = {"packets": 0, "bad": 0, "foreign": 0}
        self._warn = RateLimitedLog(log)
        self.sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._callback: Callable[[], None] | None = None
        self._before_reply: Callable[[], None] | None = None

    def on_reading(self, callback: Callable[[], None] | None) -> bool:
        """Call ``callback()`` on the receiver thread after each valid packet (before the reply)."""
        self._callback = callback
        return True

    def on_reply(self, callback: Callable[[], None] | None) -> bool:
        """Call ``callback()`` on the receiver thread right before each reply (after `on_reading`'s)."""
        self._before_reply = callback
        return True

    def open(self) -> None:
        """Bind the UDP socket and start the receiver thread.

        Raises:
            DeviceError: the address cannot be bound (in use, or not a local address).
        """
        host, port = self.context.udp_host, int(self.context.udp_port)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # room for ~1 s of 1 kHz packets, so a stalled interpreter does not lose any (capped by rmem_max)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            raise DeviceError(f"openhaptics-udp: cannot listen on {host}:{port} ({exc.strerror}); "
                              "pick another --udp-port or stop the other gateway") from None
        sock.settimeout(0.05)
        self.sock = sock
        self._thread = threading.Thread(target=self._serve, name="udp-bridge", daemon=True)
        self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port) (useful with port 0)."""
        assert self.sock is not None
        return self.sock.getsockname()[:2]

    def _allowed(self, addr: tuple[str, int]) -> bool:
        allow = self.context.allow
        if allow:
            return addr[0] in allow or f"{addr[0]}:{addr[1]}" in allow
        return self.client is None or addr == self.client  # the first valid packet claims the bridge

    def _serve(self) -> None:
        sock = self.sock
        assert sock is not None
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                self.handle(data, addr, sock)
            except Exception as exc:  # noqa: BLE001  # last line of defence: the bridge keeps serving
                self._warn.warn(f"openhaptics-udp: packet handling failed: {type(exc).__name__}: {exc}")

    def handle(self, data: bytes, addr: tuple[str, int], sock: socket.socket) -> None:
        """Process one datagram: validate, update the reading, reply. Never raises."""
        t_ns = time.monotonic_ns()
        if not self._allowed(addr):
            self.counts["foreign"] += 1
            self._warn.warn(f"openhaptics-udp: dropped a packet from {addr[0]}:{addr[1]} (serving {self.client})")
            return
        try:
            pkt = parse_state(data)
        except PacketError as exc:
            self.counts["bad"] += 1
            self._warn.warn(f"openhaptics-udp: dropped a bad packet: {exc}")
            return
        if not self.seq.accept(pkt.seq, t_ns * 1e-9):
            self._warn.warn(f"openhaptics-udp: dropped a duplicate or out-of-order packet (seq {pkt.seq})")
            return
        self.counts["packets"] += 1
        if self.client != addr:
            if self.client is None:
                log.info("openhaptics-udp: serving client %s:%d", *addr)
            self.client = addr  # (with an allow list: the latest allowed sender)
        self._store(pkt.p_mm, pkt.gimbal, pkt.buttons, t_ns)
        for callback, what in ((self._callback, "reading"), (self._before_reply, "reply")):
            if callback is not None:
                try:
                    callback()
                except Exception as exc:  # noqa: BLE001  # the bridge never dies of a consumer error
                    self._warn.warn(f"openhaptics-udp: {what} callback raised {type(exc).__name__}: {exc}")
        with self._lock:
            force = self._force
        try:
            sock.sendto(format_force(force, pkt.seq), addr)
        except OSError as exc:
            self._warn.warn(f"openhaptics-udp: cannot reply to {addr[0]}:{addr[1]}: {exc.strerror}")

    def _store(self, p_mm: tuple[float, float, float], gimbal: tuple[float, float, float],
               buttons: int, t_ns: int) -> None:
        t = t_ns * 1e-9
        x, y, z = p_mm[0] * 1e-3, p_mm[1] * 1e-3, p_mm[2] * 1e-3  # mm -> m
        with self._lock:
            p, v = self._p_D, self._v_D
            if self._t_rx > 0 and t > self._t_rx:  # finite-difference velocity, m/s
                inv = 1.0 / (t - self._t_rx)
                v[0], v[1], v[2] = (x - p[0]) * inv, (y - p[1]) * inv, (z - p[2]) * inv
            p[0], p[1], p[2] = x, y, z
            self._gimbal[:] = gimbal
            self._buttons = buttons
            self._t_rx = t
            self.t_rx_ns = t_ns
            self._fresh = True
        self._new.set()

    def wait_reading(self, timeout_s: float) -> bool:
        """Block until a new packet arrived or ``timeout_s`` (s) passed; True if one arrived."""
        got = self._new.wait(timeout_s)
        self._new.clear()
        return got

    def read(self, now_s: float) -> DeviceReading:
        """The latest packet's state (``fresh`` tells whether it is new since the last read)."""
        r = self.reading
        with self._lock:
            r.p_D[:], r.gimbal[:], r.v_D[:] = self._p_D, self._gimbal, self._v_D
            r.buttons, r.t, r.fresh = self._buttons, now_s, self._fresh
            self._fresh = False
        return r

    def write_force(self, f_D: np.ndarray) -> None:
        """Set the force (N, device frame) sent in the next replies."""
        force = (float(f_D[0]), float(f_D[1]), float(f_D[2]))
        with self._lock:
            self._force = force

    def stats(self) -> dict[str, float]:
        """Packet counters (valid, bad, duplicate, out_of_order, lost, foreign)."""
        return {**{k: float(v) for k, v in self.counts.items()}, "duplicate": float(self.seq.duplicates),
                "out_of_order": float(self.seq.out_of_order), "lost": float(self.seq.lost)}

    def close(self, farewell: bool = True) -> None:
        """Stop the thread and close the socket, first sending the client one zero-force packet
        (unless ``farewell`` is False: then the client's own timeout ramp brings it to zero)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self.sock is not None:
            if farewell and self.client is not None:
                try:
                    self.sock.sendto(format_force((0.0, 0.0, 0.0)), self.client)
                except OSError:
                    pass
            self.sock.close()
            self.sock = None
