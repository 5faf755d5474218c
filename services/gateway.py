"""``cathlab gateway``: the haptic gateway service.

Reads a haptic device (any driver of the ``cathlab.haptic_devices`` entry-point group) in a
1 kHz device loop of its own, maps the stylus to gripper increments (clutch on button 1,
axis map, scaling) and renders the simulation's force back on the device (inverse axis map,
force scale, staleness ramp, clamp, NaN guard). Logic lives in `haptic_gateway.core`.

Subscribes ``forces/haptic_force`` (HapticForce), ``physics/tick`` (StepTick, lockstep only),
and the liveliness tokens ``alive/physics`` and ``alive/forces`` (losing one starts the ramp
to zero at once). Publishes ``gateway/operator_command`` (OperatorCommand, every device sample),
``gateway/device_state`` (DeviceState, ``--state-rate``; every tick in lockstep),
``gateway/force_command`` (ForceHandlingCommand, on button edges) and
``gateway/rendered_force`` (RenderedForce, every device write).
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from haptic_gateway.core import FORCE_RAMP_S, GatewayCore, GatewayParams
from haptic_gateway.device import (
    DriverContext,
    HapticDevice,
    available_drivers,
    load_driver,
)
from haptic_gateway.errors import GatewayError
from haptic_gateway.mapping import ButtonEvent, ButtonParams
from protocol import (
    Array,
    DeviceState,
    ForceHandlingCommand,
    HapticForce,
    OperatorCommand,
    RenderedForce,
    StepTick,
    keys,
    to_array,
)
from services.runtime import (
    LatencyWindow,
    LivelinessWatcher,
    Publisher,
    RateLoop,
    Service,
    Subscriber,
    add_runtime_args,
)

SWITCH_INTERVAL_S = 2e-4       # GIL hand-over: a packet thread never waits the default 5 ms
LATENCY_WINDOW = 4096          # packet-in -> OperatorCommand published, last N samples
E2E_LOG_SAMPLES = 600_000      # --e2e-log keeps the newest 10 minutes of samples at 1 kHz
WATCHED_SERVICES = ("physics", "forces")
FORCE_RING = 8                 # HapticForces waiting for the next reply (polled), the oldest dropped
FOREIGN_STAMP_NS = 1_000_000_000  # a HapticForce stamped > 1 s ago (or ahead) was stamped on another host's clock


def vec3(a: np.ndarray) -> Array:
    """A float64 (3,) array as a protocol `Array` (the fast path of `to_array` for the hot loop)."""
    return Array(dtype="f8", shape=(3,), data=memoryview(a.astype("<f8", copy=False).tobytes()))


class GatewayService(Service):
    """The gateway process (keys and types in the module docstring).

    `prepare` (before `run`) loads the scene, builds the parameters and the driver, and opens
    it unless it needs the Zenoh session; `setup` declares the keys; `loop` runs the render side
    (device write + RenderedForce: a render thread, `RateLoop` at ``--rate`` Hz, or right before
    each reply of a device that answers its readings, `on_reply`) and the sampling side: a second
    `RateLoop` for polled devices, the device's own thread for event-driven ones (`on_reading`),
    or `on_tick` in lockstep.
    """

    name = "gateway"

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__(args)
        self.device: HapticDevice | None = None
        self.core: GatewayCore  # built with the device (prepare or setup)
        self.latency = LatencyWindow()
        self.render_loop: RateLoop | None = None
        self._render_at_reply = False
        self._rate_mark = (time.monotonic(), 0)
        self._ready = False

    def prepare(self) -> None:
        """Everything that can fail on a user mistake, before any network.

        Raises:
            GatewayError: unknown driver, bad mapping value, device cannot be opened.
            sim_core.scene.ConfigError: bad scene file.
        """
        args, haptics = self.args, self.scene.haptics
        check_rates(args)
        self.device_name = args.device or haptics.device
        self.driver_cls = load_driver(self.device_name)
        self.params = GatewayParams.from_haptics(haptics, ramp_s=args.force_ramp_s,
                                                 loss_ramp_s=args.loss_ramp_s, rate_hz=args.rate,
                                                 state_rate_hz=args.state_rate,
                                                 buttons=ButtonParams(debounce_s=args.debounce_s))
        if not getattr(self.driver_cls, "needs_session", False):
            self._open_device(session=None)

    def _open_device(self, session: Any) -> None:
        self.device = build_device(self.args, self.scene, session, self.driver_cls)
        self.device.open()
        self.core = GatewayCore(self.device, self.params)

    def setup(self) -> None:
        if self.device is None:
            self._open_device(self.session)
        self.dt = float(self.scene.simulation.dt)
        self._lockstep = self.lockstep  # (a property through the scene: read once, not per packet)
        self._last_state_t = -1.0
        self._sample_lock = threading.Lock()
        self._cmd_seq = 0
        self._t0 = time.monotonic()
        self.pub_cmd = self.publisher("operator_command", OperatorCommand, qos="control")
        self.pub_state = self.publisher("device_state", DeviceState, qos="data")
        self.pub_button = self.publisher("force_command", ForceHandlingCommand, qos="control")
        # not self.publisher(): that one blocks in lockstep, and the force path must never block
        assert self.session is not None
        self.pub_force = Publisher(self.session, keys.topic(self.sim_id, self.name, "rendered_force"),
                                   RenderedForce, "realtime")
        self._force_seq = 0
        self._render_lock = threading.Lock()
        self._force_step, self._force_time = 0, 0.0   # step / sim time of the force being rendered
        self._trace_ns, self._trace_pending = 0, False  # newest device sample reflected in the force
        self.e2e = LatencyWindow(self.args.e2e_window)  # device sample in -> force reflecting it out
        self.force_wait = LatencyWindow(self.args.e2e_window)  # its HapticForce in -> that force out
        self._force_in_ns = 0
        self.e2e_log = E2ELog(Path(self.args.e2e_log)) if self.args.e2e_log else None
        if self.e2e_log is not None:  # writing 10 minutes of samples at the stop takes ~1 s
            self.stop_deadline_s = type(self).stop_deadline_s + 3.0  # type: ignore[misc]
        if self.lockstep:
            self.subscribe("physics", "tick", StepTick, self.on_tick, qos="realtime")
        self._watch_liveliness()
        # A device whose force leaves only in its replies (the UDP bridge) renders right before
        # each reply, in its own thread (`loop`), and takes the HapticForce there too: polled from
        # a small ring, the newest one, with no Python thread woken for each force's arrival
        # (that thread took ~0.07 of a core at 1 kHz, and the GIL from the bridge). Other devices
        # get each force in a callback that brings their render thread's next tick forward.
        self._forces: Subscriber[HapticForce] | None = None  # (a reply may come before it is declared)
        self._newest_force: HapticForce | None = None
        self._last_poll_s = time.monotonic()
        self._render_at_reply = self.device.on_reply(self._render_reply)
        if self._render_at_reply:
            self._forces = self.subscribe("forces", "haptic_force", HapticForce, self._take_force, qos="realtime",
                                          polled=True, ring=FORCE_RING)
        else:
            self._forces = self.subscribe("forces", "haptic_force", HapticForce, self.on_force, qos="realtime")
        self._ready = True
        self.log.info("gateway: device %r (max force %.3g N), %s clock", self.device_name,
                      self.core.max_force_N, self.clock)

    def _watch_liveliness(self) -> None:
        """Ramp to zero at once, and ignore forces, while the physics or forces token is gone."""

        def on_change(service: str, alive: bool) -> None:
            if service not in WATCHED_SERVICES:
                return
            if alive:
                self.core.source_back(service)
            else:
                self.core.source_lost(service, time.monotonic())
                self.log.warning("gateway: %s disappeared, ramping the force to zero", service)

        assert self.session is not None
        self._alive = LivelinessWatcher(self.session, self.sim_id, on_change)

    # -- inputs (Zenoh threads) -------------------------------------------------------------
    def on_force(self, msg: HapticForce, in_ns: int = 0, fresh_s: float | None = None) -> None:
        """A HapticForce to render from now on; ``in_ns``: when it came in (monotonic ns; 0: now),
        the start of its wait for the device (`force_wait`); ``fresh_s``: the monotonic time (s)
        its staleness counts from (None: now)."""
        with self._render_lock:  # the step label and the force it names change together
            self.core.on_force(msg.force_W.numpy(), time.monotonic() if fresh_s is None else fresh_s)
            self._force_step, self._force_time = msg.step, msg.sim_time
            if msg.trace_ns > self._trace_ns:
                self._trace_ns, self._trace_pending = msg.trace_ns, True
                self._force_in_ns = in_ns or time.monotonic_ns()
        if self.render_loop is not None:  # render it now, not half a period later on average
            self.render_loop.wake()

    def _take_force(self, msg: HapticForce) -> None:
        """(polled, the device's thread) Keep the newest of the forces waiting."""
        self._newest_force = msg

    def _render_reply(self) -> None:
        """(the device's thread, right before a reply) Take the newest waiting HapticForce, then
        render. No thread notes when it arrived, only that it was after the previous reply's poll:
        its staleness counts from that poll (the earliest it can have arrived, so a force that
        waited through a pause of the device's packets is never taken for a fresh one; at 1 kHz
        that is at most a millisecond early). Its wait (`force_wait`) starts at its publication
        (``stamp_ns``: the forces service's monotonic clock, this host's when both run on it; a
        stamp more than `FOREIGN_STAMP_NS` off is another host's, and the wait then counts from now)."""
        self._newest_force = None
        if self._forces is not None:
            self._forces.poll()
        now_ns = time.monotonic_ns()
        since, self._last_poll_s = self._last_poll_s, now_ns * 1e-9
        msg = self._newest_force
        if msg is not None:
            # a stamp off this host's clock (another host's): the wait counts from now, unknown, not invented
            in_ns = msg.stamp_ns if 0 <= now_ns - msg.stamp_ns <= FOREIGN_STAMP_NS else now_ns
            self.on_force(msg, in_ns=in_ns, fresh_s=since)
        self._render()

    def on_tick(self, msg: StepTick) -> None:
        """Lockstep: read the device once at (k+1)*dt and publish step k+1."""
        k1 = msg.step + 1
        self._sample_and_publish(k1 * self.dt, step=k1, require_fresh=False, always_state=True)

    # -- device side ----------------------------------------------------------------------
    def _sample_and_publish(self, device_t: float, step: int = 0, require_fresh: bool = True,
                            always_state: bool = False) -> None:
        out = self.core.sample(device_t, require_fresh=require_fresh)
        if out is None:
            return
        reading, event = out
        m = self.core.mapper
        sim_time = device_t if self._lockstep else 0.0
        self._cmd_seq += 1  # seq and stamp filled here: the publisher then sends the struct as is
        t_rx_ns = getattr(self.device, "t_rx_ns", 0)
        now_ns = time.monotonic_ns()
        self.pub_cmd.put(OperatorCommand(seq=self._cmd_seq, stamp_ns=now_ns, step=step, trace_ns=t_rx_ns or now_ns,
                                         sim_time=sim_time, dp_W=vec3(m.dp_W), drot_W=vec3(m.drot_W),
                                         clutch=m.clutch))
        if t_rx_ns and require_fresh:
            self.latency.add((time.monotonic_ns() - t_rx_ns) * 1e-9)
        if always_state or device_t - self._last_state_t >= 1.0 / self.params.state_rate_hz:
            self._last_state_t = device_t
            self.pub_state.put(DeviceState(
                step=step, sim_time=sim_time, device=self.device_name, p_D=to_array(reading.p_D),
                gimbal=to_array(reading.gimbal), joints=to_array(reading.joints), v_D=to_array(reading.v_D),
                buttons=int(reading.buttons)))
        if event is not None:
            self._publish_button(event, step)

    def _publish_button(self, event: ButtonEvent, step: int) -> None:
        self.pub_button.put(ForceHandlingCommand(step=step, cycle_mode=event.cycle_mode,
                                                 toggle_grouping=event.toggle_grouping))
        self.log.info("gateway: button -> %s", "cycle mode" if event.cycle_mode else "toggle grouping")

    def _render(self) -> None:
        """One safety tick: write the safe force to the device, then tell the bus (never blocks)."""
        with self._render_lock:
            saturated = self.core.render(time.monotonic())
            step, sim_time = self._force_step, self._force_time
            if self._trace_pending:  # first write of a force that reflects a newer device sample
                self._trace_pending = False
                now_ns = time.monotonic_ns()
                self.e2e.add((now_ns - self._trace_ns) * 1e-9)
                self.force_wait.add((now_ns - self._force_in_ns) * 1e-9)
                if self.e2e_log is not None:
                    self.e2e_log.add(now_ns, now_ns - self._trace_ns, now_ns - self._force_in_ns)
        self._force_seq += 1
        seq = self._force_seq
        self.pub_force.put_lazy(lambda: RenderedForce(seq=seq, stamp_ns=time.monotonic_ns(), step=step,
                                                      sim_time=sim_time, device=self.device_name,
                                                      force_D=vec3(self.core.f_D), saturated=saturated))

    def _poll(self) -> None:
        self._sample_and_publish(time.monotonic() - self._t0)

    def _read_events(self) -> None:
        """Event-driven devices without `on_reading` (realtime): one sample per reading."""
        assert self.device is not None
        while not self.stop_event.is_set():
            if self.device.wait_reading(0.05):
                self._on_device_reading()

    def _on_device_reading(self) -> None:
        with self._sample_lock:
            self._sample_and_publish(time.monotonic() - self._t0)

    def loop(self) -> None:
        """Run the render side and the sampling side until stopped; then render zero.

        The render side is a render thread, or, for a device whose force leaves only in its
        replies (`HapticDevice.on_reply`: the UDP bridge), the device's thread right before each
        reply: the force is rendered (safety ramp, clamp) when it is sent, and no thread wakes
        for a write that only the next reply would carry. A render thread keeps the force path
        (device write + RenderedForce) apart from the sampling side (OperatorCommand, which may
        block on congestion), so the safety ramp never waits on the network.
        """
        assert self.device is not None
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._t0 = time.monotonic()
        render = None
        if not self._render_at_reply:
            # the render ticks at the device rate, brought forward to each HapticForce's arrival
            # (at most one tick per half period): in phase with the force stream, each force
            # reaches the device as it arrives; the device is written from this thread only
            self.render_loop = RateLoop(self.params.rate_hz, self._render, self.stop_event, spin_s=0.0, wakeable=True)
            render = threading.Thread(target=self._guarded(self.render_loop.run), name="gateway-render", daemon=True)
            render.start()
        try:
            self._run_sampling()
        finally:
            self.stop_event.set()
            if render is not None:
                render.join(timeout=1.0)
            self.device.on_reading(None)
            self.device.on_reply(None)
            self.core.source_lost("gateway", time.monotonic())
            self.core.expire(-float("inf"))  # gain 0 from now on
            self._render()

    def _run_sampling(self) -> None:
        assert self.device is not None
        if self.lockstep:  # sampling happens in on_tick
            self.stop_event.wait()
        elif not self.device.spec.event_driven:
            self.rate_loop(self.params.rate_hz, self._poll, spin_s=0.0)
        elif self.device.on_reading(self._on_device_reading):
            self.stop_event.wait()
        else:
            self._read_events()

    def teardown(self) -> None:
        """Close the device (it renders zero) and the rendered-force publisher; then write the
        ``--e2e-log`` (after the device is safe: 10 minutes of samples take ~1 s to write)."""
        if getattr(self, "pub_force", None) is not None:
            self.pub_force.close()
            self.pub_force = None  # type: ignore[assignment]
        if self.device is not None:
            self.device.close()
            self.device = None
        if getattr(self, "e2e_log", None) is not None:
            try:
                self.e2e_log.write()
            except OSError as exc:
                self.log.error("gateway: could not write the end-to-end log %s: %s", self.e2e_log.path, exc)
            else:
                self.log.info("gateway: %d end-to-end samples written to %s", self.e2e_log.kept, self.e2e_log.path)

    def status_info(self) -> dict[str, float]:
        if not self._ready:  # the first status goes out before setup
            return {}
        c = self.core
        device = self.device.stats() if self.device is not None else {}
        return {"samples": float(c.samples), "forces_in": float(c.forces_in),
                "saturations": float(c.safety.saturations), "rejected_forces": float(c.safety.rejected),
                "ignored_forces": float(c.safety.ignored), "rendered": float(self._force_seq),
                "render_rate_hz": self.render_loop.rate_hz if self.render_loop else self._reply_rate(),
                "render_jitter_us": self.render_loop.jitter_s * 1e6 if self.render_loop else 0.0,
                "render_at_reply": float(self._render_at_reply),
                **self.latency.summary(), **device, **self._e2e_summary()}

    def _reply_rate(self) -> float:
        """Renders per second since the previous status (render-at-reply devices: the reply rate)."""
        now, count = time.monotonic(), self._force_seq
        last_t, last_count = self._rate_mark
        self._rate_mark = (now, count)
        return (count - last_count) / (now - last_t) if now > last_t else 0.0

    def _e2e_summary(self) -> dict[str, float]:
        """End-to-end latency, device sample in -> first device write of a force reflecting it, and
        the last part of it, the force's wait in the gateway (its HapticForce in -> that write), ms."""
        s = self.e2e.summary()
        if not s:
            return {}
        return {"e2e_latency_ms_median": s["latency_median_us"] * 1e-3, "e2e_latency_ms_p99": s["latency_p99_us"] * 1e-3,
                "e2e_samples": float(self.e2e.count), **self.force_wait.summary("force_wait", "ms")}


class E2ELog:
    """Every end-to-end sample of the run (``--e2e-log``), written as CSV at the end: ``t_s``
    (CLOCK_MONOTONIC at the device write), ``e2e_ms`` (device sample in -> that write) and
    ``force_wait_ms`` (its HapticForce in -> that write). The newest `E2E_LOG_SAMPLES` are kept,
    in preallocated arrays (no allocation on the force path)."""

    def __init__(self, path: Path, n: int = E2E_LOG_SAMPLES) -> None:
        self.path = path
        self._rows = np.zeros((n, 3), dtype=np.int64)
        self.count = 0

    @property
    def kept(self) -> int:
        return min(self.count, len(self._rows))

    def add(self, t_ns: int, e2e_ns: int, wait_ns: int) -> None:
        row = self._rows[self.count % len(self._rows)]
        row[0], row[1], row[2] = t_ns, e2e_ns, wait_ns
        self.count += 1

    def rows(self) -> np.ndarray:
        """(kept, 3) int64 ns, oldest first."""
        n = len(self._rows)
        if self.count <= n:
            return self._rows[: self.count]
        k = self.count % n
        return np.concatenate([self._rows[k:], self._rows[:k]])

    def write(self) -> None:
        r = self.rows()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(self.path, np.column_stack([r[:, 0] * 1e-9, r[:, 1] * 1e-6, r[:, 2] * 1e-6]),
                   fmt=("%.6f", "%.4f", "%.4f"), delimiter=",", header="t_s,e2e_ms,force_wait_ms", comments="")


def read_e2e_log(path: Path) -> np.ndarray:
    """An ``--e2e-log`` CSV -> (n, 3) float array: t_s, e2e_ms, force_wait_ms."""
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def build_device(args: argparse.Namespace, scene: Any, session: Any, cls: type[HapticDevice]) -> HapticDevice:
    """Construct the driver ``cls`` from the CLI and the scene (not opened yet).

    Raises:
        DeviceError: the driver refuses its options.
    """
    haptics = scene.haptics
    ctx = DriverContext(
        haptics=haptics, controller=scene.controller, dt=float(scene.simulation.dt),
        options=parse_options(args.device_option), mock_trajectory=mock_trajectory(args, scene),
        udp_host=args.udp_host or haptics.udp_host, udp_port=int(args.udp_port or haptics.udp_port),
        allow=tuple(args.allow), session=session, sim_id=args.sim_id)
    return cls(ctx)


def mock_trajectory(args: argparse.Namespace, scene: Any) -> Path | None:
    """``--mock-trajectory``, else the scene's ``haptics.mock_trajectory`` (relative to the scene file)."""
    if args.mock_trajectory:
        return Path(args.mock_trajectory)
    value = getattr(scene.haptics, "mock_trajectory", None)
    if not value:
        return None
    path = Path(value)
    base = getattr(scene, "path", None)
    return path if path.is_absolute() or base is None else Path(base).parent / path


class OptionError(GatewayError, ValueError):
    """A ``--device-option`` is not KEY=VALUE."""


def check_rates(args: argparse.Namespace) -> None:
    """Raises OptionError: a rate that is not positive and finite, a negative debounce, an empty e2e window."""
    for flag, value in (("--rate", args.rate), ("--state-rate", args.state_rate)):
        if not (0 < value < float("inf")):
            raise OptionError(f"{flag} {value!r}: expected a positive rate in Hz, e.g. 1000")
    if not args.debounce_s >= 0:
        raise OptionError(f"--debounce-s {args.debounce_s!r}: expected a time >= 0 s")
    if args.e2e_window < 1:
        raise OptionError(f"--e2e-window {args.e2e_window!r}: expected a positive number of samples")


def parse_options(pairs: list[str]) -> dict[str, str]:
    """``["k=v", ...]`` -> ``{"k": "v"}``.

    Raises:
        OptionError: an item without "=".
    """
    out = {}
    for item in pairs:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise OptionError(f"--device-option {item!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


def build_parser() -> argparse.ArgumentParser:
    """The ``cathlab gateway`` argument parser."""
    p = argparse.ArgumentParser(
        prog="cathlab gateway",
        description="Haptic gateway: device -> OperatorCommand (clutch, axis map, scaling); "
                    "HapticForce -> device force (inverse map, scale, ramp, clamp). "
                    "Defaults come from the scene's [haptics] section.")
    add_runtime_args(p)
    p.add_argument("--device", metavar="NAME",
                   help="driver from the cathlab.haptic_devices entry points (default: scene haptics.device)")
    p.add_argument("--device-option", action="append", default=[], metavar="KEY=VALUE",
                   help="option passed to the driver (repeatable)")
    p.add_argument("--list-devices", action="store_true", help="print the installed drivers and exit")
    p.add_argument("--mock-trajectory", metavar="PATH",
                   help="CSV trajectory t,x_mm,y_mm,z_mm,j4,j5,j6,buttons for the mock stylus")
    p.add_argument("--udp-host", metavar="HOST", help="openhaptics-udp: listen address (default: scene, 127.0.0.1)")
    p.add_argument("--udp-port", type=int, metavar="PORT", help="openhaptics-udp: UDP port (default: scene, 5005)")
    p.add_argument("--allow", action="append", default=[], metavar="HOST[:PORT]",
                   help="openhaptics-udp: serve only these clients (repeatable; default: the first client)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="device loop rate (default 1000)")
    p.add_argument("--state-rate", type=float, default=100.0, metavar="HZ",
                   help="DeviceState publication rate in realtime (default 100)")
    p.add_argument("--force-ramp-s", type=float, default=FORCE_RAMP_S, metavar="S",
                   help="length of the ramp to zero that ends force_timeout_s after the last fresh force "
                        f"(default {FORCE_RAMP_S:g})")
    p.add_argument("--loss-ramp-s", type=float, default=0.02, metavar="S",
                   help="ramp to zero when the physics or forces process disappears (default 0.02)")
    p.add_argument("--debounce-s", type=float, default=0.02, metavar="S", help="button debounce (default 0.02)")
    p.add_argument("--e2e-window", type=int, default=LATENCY_WINDOW, metavar="N",
                   help=f"end-to-end latency figures over the last N samples (default {LATENCY_WINDOW})")
    p.add_argument("--e2e-log", metavar="FILE.csv",
                   help="at the end, write every end-to-end sample (t_s, e2e_ms, force_wait_ms; the newest "
                        f"{E2E_LOG_SAMPLES} are kept) to this CSV")
    return p


def main(argv: list[str]) -> int:
    """``cathlab gateway``: run until SIGINT/SIGTERM; 2 on a configuration or device error."""
    args = build_parser().parse_args(argv)
    if args.list_devices:
        for name, target in sorted(available_drivers().items()):
            print(f"{name:18s} {target}")
        return 0
    from sim_core.scene import ConfigError

    service = GatewayService(args)
    try:
        parse_options(args.device_option)
        service.prepare()
    except (GatewayError, ConfigError) as exc:
        print(f"cathlab gateway: {exc}", file=sys.stderr)
        service.teardown()
        return 2
    try:
        return service.run()
    finally:
        service.teardown()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
