"""``cathlab fmu MODEL.fmu --map MAP.toml``: run an FMI 2.0 / 3.0 co-simulation FMU as a stack participant.

The map file (docs/fmu.md) binds message fields on key expressions to the FMU's inputs, its
outputs to one published message, sets parameters and the realtime communication step.

Subscribes:
    every input key of the map (``service/topic``, message type from the map), e.g.
    ``kinematics/joint_command`` (JointState, commanded) for the shipped catheter-drive FMU.
Publishes:
    the map's output key under the participant name, e.g. ``fmu/joint_state`` (JointState,
    actual: insertion and roll from the FMU, every other joint passed through).
    ``<name>/status`` (ServiceStatus) with ``info``: steps (doSteps done), fmu_time_s,
    step_us_median (message in -> output published), stale_steps, bad_inputs (messages
    lacking a bound joint / index); ``state="error"`` and ``error`` when the FMU fails.

Clocks:
    ``lockstep``: one doStep of the physics dt per trigger message step j; output with ``step=j``.
    ``realtime``: a doStep of ``communication_step`` every ``communication_step`` of wall time on
    the latest inputs (nothing is published until the first trigger message arrived).

Exit status: 0 on a clean stop; 2 for a bad FMU / map / parameter (one line on stderr, before
any session opens); 1 when the FMU fails while running (doStep error), after publishing the
error status so the launcher sees it.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from collections import deque
from pathlib import Path

from protocol import Message
from services._fmu_exchange import InputMismatchError
from services._fmu_map import load_map
from services._fmu_runner import FmuRunner, StaleStepError
from services._fmu_slave import FmuError, read_fmu_info
from services.fmu_build import shipped_fmu_path
from services.runtime import Service, add_runtime_args


class FmuParticipant(Service):
    """The FMU process (see the module docstring for keys, types and clocks)."""

    name = "fmu"

    def __init__(self, args: argparse.Namespace, runner: FmuRunner) -> None:
        self.name = runner.map.name  # type: ignore[misc]  # per instance: status / liveliness / output keys
        super().__init__(args)
        self.runner = runner
        self.map = runner.map
        self.step_override: float | None = args.communication_step
        self.failure = ""
        self._failed = threading.Event()
        self._bad_inputs = 0
        self._stale = 0
        self._warned: set[str] = set()
        self._total_us: deque[float] = deque(maxlen=1000)

    # -- declaration ---------------------------------------------------------------
    def setup(self) -> None:
        self.runner.dt = float(self.scene.simulation.dt)
        self.pub = self.publisher(self.map.topic, self.map.output.type, qos="realtime")
        types = {b.key: b.type for b in self.map.inputs}
        if self.map.output.template:
            types.setdefault(self.map.output.template, self.map.output.type)
        for key in self.map.input_keys:
            service, topic = key.split("/")
            self.subscribe(service, topic, types[key], self._callback(key), qos="realtime",
                           polled=self.clock == "realtime")  # realtime: taken in the tick's thread
        self.log.info("FMU %s (FMI %s) as %r, %s clock, inputs from %s, output %s/%s",
                      self.runner.info.path, self.runner.info.fmi_version, self.map.name, self.clock,
                      ", ".join(self.map.input_keys), self.map.name, self.map.topic)

    def _callback(self, key: str):
        lockstep = self.clock == "lockstep"

        def on_message(msg: Message) -> None:
            if self._failed.is_set():
                return
            t0 = time.perf_counter()
            try:
                out = self.runner.on_message(key, msg, lockstep)
            except (InputMismatchError, StaleStepError) as exc:
                self._drop(exc)
                return
            except FmuError as exc:
                self._fail(str(exc))
                return
            if out is not None:
                self.pub.put(out)
                self._total_us.append((time.perf_counter() - t0) * 1e6)

        return on_message

    def _drop(self, exc: Exception) -> None:
        if isinstance(exc, StaleStepError):
            self._stale += 1
        else:
            self._bad_inputs += 1
        text = str(exc)
        if text not in self._warned and len(self._warned) < 20:
            self._warned.add(text)
            self.log.warning("%s", text)

    def _fail(self, message: str) -> None:
        """The FMU failed: report it (error status, log) and stop with exit status 1."""
        if self._failed.is_set():
            return
        self.failure = message
        self._failed.set()
        self.fail(message)  # state "error" + error in the final ServiceStatus, exit status 1

    # -- work ------------------------------------------------------------------------
    def _tick(self, h: float) -> None:
        self.poll_inputs()
        if self._failed.is_set():
            return
        t0 = time.perf_counter()
        try:
            out = self.runner.tick(h)
        except FmuError as exc:
            self._fail(str(exc))
            return
        if out is not None:
            self.pub.put(out)
            self._total_us.append((time.perf_counter() - t0) * 1e6)

    def loop(self) -> None:
        if self.clock == "lockstep":
            self.stop_event.wait()
            return
        h = self.step_override or self.map.communication_step or self.runner.dt
        self.rate_loop(1.0 / h, lambda: self._tick(h))

    def status_info(self) -> dict[str, float]:
        us = sorted(self._total_us)
        return {
            "steps": float(self.runner.steps),
            "fmu_time_s": float(self.runner.slave.time),
            "step_us_median": us[len(us) // 2] if us else 0.0,
            "stale_steps": float(self._stale),
            "bad_inputs": float(self._bad_inputs),
        }

    def run(self) -> int:
        try:
            code = super().run()
        finally:
            self.runner.close()
        return 1 if self.failure else code


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cathlab fmu", description=__doc__.splitlines()[0].split(": ", 1)[1],
        epilog="Map file format, errors and figures: docs/fmu.md. The shipped catheter-drive FMU is "
               "build/fmus/catheter_drive.fmu (built by `make build`) with services/fmus/catheter_drive.map.toml.")
    parser.add_argument("fmu", type=Path, metavar="MODEL.fmu", help="FMI 2.0 or 3.0 co-simulation FMU")
    parser.add_argument("--map", type=Path, required=True, metavar="MAP.toml",
                        help="map file binding FMU variables to message fields")
    parser.add_argument("--name", metavar="NAME",
                        help="participant name (overrides [participant] name; output key prefix)")
    parser.add_argument("--communication-step", type=float, metavar="S",
                        help="realtime step in s (overrides the map; default: the scene's physics dt)")
    add_runtime_args(parser)
    return parser


def main(argv: list[str]) -> int:
    """Entry point of ``cathlab fmu``; returns the exit status (see the module docstring)."""
    args = build_parser().parse_args(argv)
    if args.communication_step is not None and not args.communication_step > 0:
        print(f"cathlab fmu: error: --communication-step must be > 0 s, got {args.communication_step}",
              file=sys.stderr)
        return 2
    if not args.fmu.exists() and args.fmu.resolve() == shipped_fmu_path().resolve():
        print(f"cathlab fmu: error: {args.fmu}: not built yet; build it with `make build` "
              "(or `.venv/bin/python -m services.fmu_build`)", file=sys.stderr)
        return 2
    try:
        info = read_fmu_info(args.fmu)
        fmu_map = load_map(args.map, info, name=args.name)
        runner = FmuRunner(info, fmu_map, dt=1e-3)  # dt replaced by the scene's in setup()
    except FmuError as exc:
        print(f"cathlab fmu: error: {exc}", file=sys.stderr)
        return 2
    return FmuParticipant(args, runner).run()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
