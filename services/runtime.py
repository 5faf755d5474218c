"""Service runtime: the `Service` base every cathlab process is built on, and its helpers.

A service declares its publications and subscriptions once in `Service.setup`, does its
work in callbacks and/or `Service.loop`, and `Service.run` does the rest: logging, the
Zenoh session (docs/runtime.md for the discovery scheme), the liveliness token
``cathlab/<sim_id>/alive/<name>``, `ServiceStatus` at 1 Hz on ``<name>/status``, and a
clean shutdown within 2 s on SIGINT/SIGTERM.

Helpers for tests and tools that are not services: `open_session`, `Publisher`,
`Subscriber`, `LivelinessWatcher`, `wait_alive`, `free_endpoint`, `RateLoop`, `LatencyWindow`.
"""
from __future__ import annotations

import argparse
import dataclasses
import gc
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, TypeVar

import zenoh

from protocol import Message, ServiceStatus, keys
from services._runtime_log import configure_logging
from services._runtime_loop import LatencyWindow, RateLoop
from services._runtime_pubsub import (
    LivelinessWatcher,
    Publisher,
    Subscriber,
    wait_alive,
)
from services._runtime_session import (
    DEFAULT_RENDEZVOUS,
    QOS,
    SessionError,
    free_endpoint,
    open_session,
    qos_kwargs,
    rendezvous,
    zenoh_config,
)
from services._runtime_signals import on_signals
from sim_core.scene import ConfigError, Scene, load_scene

__all__ = [
    "DEFAULT_RENDEZVOUS", "QOS", "LatencyWindow", "LivelinessWatcher", "Publisher", "RateLoop", "Service",
    "SessionError", "Subscriber", "add_runtime_args", "configure_logging", "free_endpoint",
    "open_session", "qos_kwargs", "rendezvous", "run_main", "runtime_args", "wait_alive", "zenoh_config",
]

M = TypeVar("M", bound=Message)
STATUS_PERIOD_S = 1.0
#: samples a polled subscriber keeps between two polls (4 s of a 1 kHz stream)
POLL_RING = 4096
JOIN_TIMEOUT_S = 0.5
#: set by `cathlab up` for its children: the launcher's pid (a child whose parent changes stops)
PARENT_ENV = "CATHLAB_LAUNCHER_PID"
#: after SIGINT/SIGTERM, a service that has not finished stopping by then exits hard (code 1)
STOP_DEADLINE_S = 1.8


def add_runtime_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options every service shares (``--sim-id``, ``--connect``, ``--listen``, ...)."""
    g = parser.add_argument_group("runtime")
    g.add_argument("--sim-id", default="default", help="simulation id, the 2nd key segment (default: default)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (repeatable; default: an ephemeral loopback port, "
                        f"or claim {DEFAULT_RENDEZVOUS} when neither --connect nor --listen is given)")
    g.add_argument("--scene", default=None, metavar="PATH", help="scene TOML (default: the packaged scenes/default.toml)")
    g.add_argument("--clock", choices=("realtime", "lockstep"), default=None,
                   help="clock mode (default: the scene's [simulation].clock)")
    g.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    g.add_argument("--log-json", action="store_true", help="log JSON lines instead of text")
    return parser


def runtime_args(argv: Sequence[str] = ()) -> argparse.Namespace:
    """Parse only the runtime options (defaults for the rest): for building services in code."""
    return add_runtime_args(argparse.ArgumentParser()).parse_args(list(argv))


class Service:
    """Base class of a cathlab process. Subclasses set ``name`` and override `setup` / `loop`.

    Attributes:
        name: service name, the 3rd key segment of its topics.
        args: parsed arguments (see `add_runtime_args`).
        stop_event: set when the service must stop (signal, `stop`, or an error).
        log: the service's logger (``cathlab.<name>``).
        session: the Zenoh session, open during `setup` / `loop`.
    """

    name: ClassVar[str] = "service"
    #: hard-exit deadline after SIGINT/SIGTERM, s; raise it for a teardown that must finish (files)
    stop_deadline_s: ClassVar[float] = STOP_DEADLINE_S

    def __init__(self, args: argparse.Namespace | None = None) -> None:
        self.args = args if args is not None else runtime_args()
        self.sim_id: str = self.args.sim_id
        self.stop_event = threading.Event()
        self.log = logging.getLogger(f"cathlab.{self.name}")
        self.session: zenoh.Session | None = None
        self.state = "starting"
        self.error = ""
        self._scene: Scene | None = None
        self._publishers: list[Publisher[Any]] = []
        self._subscribers: list[Subscriber[Any]] = []
        self._loops: list[RateLoop] = []
        self._wakers: list[zenoh.Subscriber[Any]] = []  # payload-free subscriptions of on_arrival
        self._threads: list[threading.Thread] = []
        self._watchdog: threading.Timer | None = None
        self._token: zenoh.LivelinessToken | None = None

    # --- configuration -------------------------------------------------------------------
    @property
    def scene(self) -> Scene:
        """The loaded `sim_core.scene.Scene` (``--scene`` or the default; ``--clock`` applied).

        Raises:
            sim_core.scene.ConfigError: the scene file is missing or invalid.
        """
        if self._scene is None:
            scene = load_scene(self.args.scene)
            if self.args.clock:
                sim = dataclasses.replace(scene.simulation, clock=self.args.clock)
                scene = dataclasses.replace(scene, simulation=sim)
            self._scene = scene
        return self._scene

    @property
    def clock(self) -> str:
        """"realtime" or "lockstep"."""
        return str(self.scene.simulation.clock)

    @property
    def lockstep(self) -> bool:
        return self.clock == "lockstep"

    # --- declarations (call from setup) ----------------------------------------------------
    def publisher(self, topic: str, type_: type[M], qos: str = "data") -> Publisher[M]:
        """Declare a publisher on ``cathlab/<sim_id>/<name>/<topic>``; in lockstep it never drops.

        Raises:
            RuntimeError: called before the session is open (i.e. outside setup/loop).
            ValueError: unknown ``qos`` preset ("realtime", "data", "control").
        """
        pub = Publisher(self._require_session(), keys.topic(self.sim_id, self.name, topic), type_, qos,
                        lockstep=self.lockstep)
        self._publishers.append(pub)
        return pub

    def subscribe(self, service: str, topic: str, type_: type[M], callback: Callable[[M], None],
                  qos: str = "data", polled: bool = False, ring: int = POLL_RING) -> Subscriber[M]:
        """Subscribe to ``cathlab/<sim_id>/<service>/<topic>``; ``callback`` runs on a Zenoh thread,
        or, ``polled``, in the thread calling `poll_inputs` or `Subscriber.poll` (a ring of ``ring``
        samples waits, the oldest dropped when it is full).

        Bad payloads are logged (≤ 1/s), counted in the status and dropped; callback
        exceptions are logged and counted. ``qos`` documents the expected preset (Zenoh
        applies QoS on the publishing side).

        Raises:
            RuntimeError: called before the session is open.
            ValueError: unknown ``qos`` preset, or ``ring`` < 1.
        """
        qos_kwargs(qos)  # validate the name
        if ring < 1:
            raise ValueError(f"{self.name}: subscribe(ring={ring}): a polled ring holds at least one sample")
        sub = Subscriber(self._require_session(), keys.topic(self.sim_id, service, topic), type_, callback,
                         logger=self.log, polled=ring if polled else 0)
        self._subscribers.append(sub)
        return sub

    def poll_inputs(self) -> int:
        """Run the callbacks of every polled subscriber on its waiting samples (in this thread);
        returns how many were taken. Call it from the service's loop, before the work of a tick."""
        return sum(sub.poll() for sub in self._subscribers if sub.polled)

    def _require_session(self) -> zenoh.Session:
        if self.session is None:
            raise RuntimeError(f"{self.name}: declare publishers/subscribers in setup(), not before run()")
        return self.session

    # --- hooks ---------------------------------------------------------------------------
    def setup(self) -> None:
        """Declare publishers and subscribers (the session is open). Default: nothing."""

    def loop(self) -> None:
        """Main loop; must return soon after `stop_event` is set. Default: wait for it."""
        while not self.stop_event.wait(0.1):
            pass

    def teardown(self) -> None:
        """Release the service's own resources (devices, files); runs before the session closes."""

    def status_info(self) -> dict[str, float]:
        """Extra numeric figures for `ServiceStatus.info`. Default: none."""
        return {}

    # --- helpers ---------------------------------------------------------------------------
    def rate_loop(self, hz: float, fn: Callable[[], bool | None], background: bool = False,
                  spin_s: float = 0.0, wake_on: Sequence[Subscriber[Any]] = ()) -> RateLoop:
        """Run ``fn`` at ``hz`` until stop (or ``fn`` returns False); its rate/jitter go in the status.

        ``spin_s``: busy-wait this long before each deadline for sub-0.1 ms precision. Off by
        default: at 1 kHz a 0.2 ms spin burns a fifth of a core per service, which on a small
        machine the physics needs more than a kinematics or FMU participant needs precision.

        ``wake_on``: subscribers whose samples bring the next tick forward (`RateLoop.wake`, at
        most one tick per half period): the loop then works on an input as it arrives instead of
        half a period later on average (`on_arrival`: the samples themselves are still taken,
        polled, by ``fn``).

        Blocks the caller unless ``background`` (then a thread runs it and `run` joins it).

        Raises:
            ValueError: ``hz`` is not positive and finite.
        """
        rl = RateLoop(hz, fn, self.stop_event, spin_s=spin_s, wakeable=bool(wake_on))
        self._loops.append(rl)
        if wake_on:
            for sub in wake_on:
                self.on_arrival(sub, rl.wake)

            def wake_at_stop() -> None:  # a wakeable loop sleeps on its wake event: end that sleep at stop
                self.stop_event.wait()
                rl.wake()

            self._start_thread(wake_at_stop, f"{self.name}-wake-at-stop")
        if background:
            self._start_thread(self._guarded(rl.run), f"{self.name}-rate")
        else:
            rl.run()
        return rl

    def on_arrival(self, sub: Subscriber[Any], fn: Callable[[], None]) -> None:
        """Call ``fn()`` on a Zenoh thread whenever a sample arrives on ``sub``'s key, through a
        second, payload-free subscription (nothing decoded; the samples themselves are still taken
        by ``sub``): a loop sleeping until its next tick can be woken by its input. Undeclared at
        shutdown.

        Raises:
            RuntimeError: called before the session is open.
        """
        self._wakers.append(self._require_session().declare_subscriber(sub.key, lambda _sample: fn()))

    def event_loop(self, trigger: Subscriber[Any], fn: Callable[[], bool | None]) -> None:
        """Run ``fn`` once for every wake-up by the polled subscriber ``trigger`` until stop (or
        ``fn`` returns False): the thread sleeps until a sample arrives, runs the callback on it
        (and on any others already waiting), then calls ``fn``, which typically polls the other
        inputs and publishes. Against a `rate_loop` polling for the same input, a service
        wakes once per sample instead of once per period: no wake-up finds nothing to do (each
        costs ~20-50 us of CPU on a virtual machine), and the sample is handled at once instead
        of at the next period (half a period later on average).

        At stop, ``trigger`` is closed, which wakes the waiting thread.

        Raises:
            ValueError: ``trigger`` is not a polled subscriber of this service.
        """
        if not trigger.polled or trigger not in self._subscribers:
            raise ValueError(f"{self.name}: event_loop needs a polled subscriber of this service")

        def close_at_stop() -> None:
            self.stop_event.wait()
            trigger.close()

        self._start_thread(close_at_stop, f"{self.name}-event-stop")
        while not self.stop_event.is_set():
            if not trigger.poll(block=True):
                return  # closed: stopping
            if fn() is False:
                return

    def stop(self) -> None:
        """Ask the service to stop (thread-safe)."""
        self.stop_event.set()

    def fail(self, error: str) -> None:
        """Record a fatal error, put the service in state "error" and stop it."""
        self.log.error(error)
        self.state, self.error = "error", error
        self.stop_event.set()

    def _start_thread(self, target: Callable[[], None], name: str) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(thread)
        thread.start()

    def _guarded(self, fn: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                fn()
            except Exception as exc:
                self.log.exception("background loop failed")
                self.fail(f"{type(exc).__name__}: {exc}")
        return run

    # --- status ------------------------------------------------------------------------------
    def make_status(self) -> ServiceStatus:
        """The current `ServiceStatus` of this service."""
        rl = self._loops[-1] if self._loops else None
        info: dict[str, float] = {
            "received": float(sum(s.received for s in self._subscribers)),
            "callback_errors": float(sum(s.callback_errors for s in self._subscribers)),
            "published": float(sum(p.count for p in self._publishers)),
            "overruns": float(rl.overruns if rl else 0),
        }
        try:
            info.update(self.status_info())
        except Exception as exc:  # noqa: BLE001 -- a broken hook must not stop the status
            info["status_info_errors"] = 1.0
            self.log.warning(f"status_info raised {type(exc).__name__}: {exc}")
        return ServiceStatus(service=self.name, state=self.state, rate_hz=rl.rate_hz if rl else 0.0,
                             jitter_s=rl.jitter_s if rl else 0.0,
                             bad_messages=sum(s.bad_messages for s in self._subscribers),
                             info=info, error=self.error)

    def _status_loop(self, pub: Publisher[ServiceStatus]) -> None:
        parent = os.environ.pop(PARENT_ENV, "")  # popped: a process this one starts is not the launcher's
        while not self.stop_event.wait(STATUS_PERIOD_S):
            pub.put(self.make_status())
            if parent and str(os.getppid()) != parent:  # the launcher died: nobody will stop us
                self._request_stop(f"the launcher (pid {parent}) is gone")

    # --- lifecycle ---------------------------------------------------------------------------
    def _install_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return

        def on_signal(signum: int) -> None:  # in the signal thread, not a handler (see on_signals)
            if self.stop_event.is_set():  # second signal: the user insists
                os._exit(128 + signum)
            self._request_stop(f"received {signal.Signals(signum).name}")

        on_signals(on_signal)

    def _request_stop(self, why: str) -> None:
        """Set ``stop_event``, with a watchdog that exits hard if stopping overruns its deadline."""
        if self.stop_event.is_set():
            return
        self.log.info(f"{why}, stopping")
        self.stop_event.set()
        self._watchdog = threading.Timer(self.stop_deadline_s, self._overdue)
        self._watchdog.daemon = True
        self._watchdog.start()

    def _overdue(self) -> None:
        self.log.error(f"did not stop within {self.stop_deadline_s} s of the signal (loop() or teardown() "
                       "ignores stop_event); exiting now")
        os._exit(1)

    def run(self) -> int:
        """Run the service until stopped; returns the exit code (0 ok, 1 error, 2 bad config/endpoint)."""
        if not logging.getLogger("cathlab").handlers:
            configure_logging(self.args.log_level, getattr(self.args, "log_json", False))
        try:
            _ = self.scene
            self.session = open_session(self.args.connect, self.args.listen)
        except (ConfigError, SessionError) as exc:
            self.log.error(str(exc))
            return 2
        self._install_signals()
        status_pub = Publisher(self.session, keys.status(self.sim_id, self.name), ServiceStatus, "control")
        code = self._run_body(status_pub)
        self._shutdown(status_pub)
        return code

    def _run_body(self, status_pub: Publisher[ServiceStatus]) -> int:
        try:
            status_pub.put(self.make_status())
            self.setup()
            # Everything set up so far (modules, the scene, the model, the session's objects) is
            # moved out of the collector's reach: a full collection of a service's ~160 000
            # start-up objects takes 70-85 ms here, a stall of the whole chain behind it; after
            # the freeze a collection looks at the objects made since (~0.01 ms).
            gc.collect()
            gc.freeze()
            # The token means "ready": declared only once every subscription and publisher exists,
            # so a peer that sees it (the launcher, a lockstep physics) can rely on being heard.
            assert self.session is not None
            self._token = self.session.liveliness().declare_token(keys.alive(self.sim_id, self.name))
            self.state = "running"
            self.log.info(f"running (sim_id={self.sim_id}, clock={self.clock})")
            self._start_thread(lambda: self._status_loop(status_pub), f"{self.name}-status")
            self.loop()
        except Exception as exc:
            self.log.exception(f"{self.name} failed")
            self.state, self.error = "error", f"{type(exc).__name__}: {exc}"
        return 1 if self.state == "error" else 0

    def _shutdown(self, status_pub: Publisher[ServiceStatus]) -> None:
        t0 = time.monotonic()
        self.stop_event.set()
        if self.state != "error":
            self.state = "stopping"
        for thread in self._threads:
            thread.join(JOIN_TIMEOUT_S)
        try:
            self.teardown()
        except Exception:
            self.log.exception("teardown failed")
        try:
            status_pub.put(self.make_status())
        except zenoh.ZError:
            pass
        for sub in self._subscribers:
            sub.close()
        for waker in self._wakers:
            try:
                waker.undeclare()
            except zenoh.ZError:
                pass
        for pub in (*self._publishers, status_pub):
            pub.close()
        if self._token is not None:
            self._token.undeclare()
        assert self.session is not None
        self.session.close()
        if self._watchdog is not None:
            self._watchdog.cancel()
        self.log.info(f"stopped in {time.monotonic() - t0:.3f} s")


def run_main(cls: type[Service], argv: Sequence[str], description: str | None = None) -> int:
    """A service's ``main(argv)``: parse the runtime options, build ``cls``, run it."""
    parser = argparse.ArgumentParser(prog=f"cathlab {cls.name}", description=description or cls.__doc__)
    args = add_runtime_args(parser).parse_args(list(argv))
    return cls(args).run()
