"""A tiny echo service for runtime tests and bench/transport.py (not a user command).

``python -m services._runtime_echo [runtime options] [--raw]`` subscribes
``cathlab/<sim_id>/probe/ping`` (StepTick) and answers each ping on
``cathlab/<sim_id>/echo/pong`` with a StepTick of the same ``step``. A ping with
``step < 0`` makes the callback raise (to test that callback errors are survivable).
``--raw`` does the same with bare zenoh-python and raw bytes, same QoS (the benchmark
baseline); ``--also-raw SIM_ID`` adds such a bare echo on SIM_ID's keys to the service.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence

from protocol import StepTick, keys
from services._runtime_signals import on_signals
from services.runtime import Service, add_runtime_args, open_session, qos_kwargs


class EchoService(Service):
    """Subscribes probe/ping (StepTick); publishes echo/pong (StepTick, same step)."""

    name = "echo"

    def setup(self) -> None:
        self.pong = self.publisher("pong", StepTick, qos="realtime")
        self.subscribe("probe", "ping", StepTick, self.on_ping, qos="realtime")
        raw_sim = getattr(self.args, "also_raw", None)
        if raw_sim:  # a bare-zenoh echo in the same process: the benchmark's baseline
            assert self.session is not None
            raw_pub = self.session.declare_publisher(keys.topic(raw_sim, "echo", "pong"), **qos_kwargs("realtime"))
            self._raw = (raw_pub, self.session.declare_subscriber(keys.topic(raw_sim, "probe", "ping"),
                                                                  lambda s: raw_pub.put(s.payload)))

    def loop(self) -> None:
        if getattr(self.args, "stuck", False):  # a badly written service: never looks at stop_event
            time.sleep(60.0)
        elif getattr(self.args, "hold_stop_lock", False):
            # A rate loop's worst moment, made the usual one: the main thread holds the stop
            # event's lock (as inside stop_event.wait()) while it runs bytecodes, 50 ms at a time.
            while not self.stop_event.is_set():
                with self.stop_event._cond:  # type: ignore[attr-defined]  # CPython's Event lock
                    t0 = time.monotonic()
                    while time.monotonic() - t0 < 0.05:
                        pass
                time.sleep(0.001)
        else:
            super().loop()

    def on_ping(self, msg: StepTick) -> None:
        if msg.step < 0:
            raise ValueError(f"negative step {msg.step}")
        self.pong.put(StepTick(step=msg.step, sim_time=msg.sim_time))


def run_raw(args: argparse.Namespace) -> int:
    """Echo raw payloads with bare zenoh-python until stdin closes or a signal arrives."""
    stop = threading.Event()
    on_signals(lambda _signum: stop.set())
    session = open_session(args.connect, args.listen)
    pub = session.declare_publisher(keys.topic(args.sim_id, "echo", "pong"), **qos_kwargs("realtime"))
    sub = session.declare_subscriber(keys.topic(args.sim_id, "probe", "ping"), lambda s: pub.put(s.payload))
    token = session.liveliness().declare_token(keys.alive(args.sim_id, "echo"))
    while not stop.wait(0.1):
        pass
    sub.undeclare()
    token.undeclare()
    session.close()
    return 0


def main(argv: Sequence[str]) -> int:
    parser = add_runtime_args(argparse.ArgumentParser(prog="python -m services._runtime_echo"))
    parser.add_argument("--raw", action="store_true", help="bare zenoh-python echo (baseline)")
    parser.add_argument("--stuck", action="store_true", help="loop() ignores stop_event (tests the watchdog)")
    parser.add_argument("--hold-stop-lock", action="store_true",
                        help="loop() holds the stop event's lock most of the time (tests the signal path)")
    parser.add_argument("--also-raw", metavar="SIM_ID", help="also echo bare zenoh on SIM_ID's keys, same process")
    args = parser.parse_args(list(argv))
    return run_raw(args) if args.raw else EchoService(args).run()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
