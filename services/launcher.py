"""``cathlab up``: start the stack, one OS process per service, watch it, stop it cleanly.

    cathlab up [SCENE] [--stack STACK.toml] [--device mock|auto|keyboard|openhaptics-udp|...]
               [--clock realtime|lockstep] [--headless] [--duration S] [--record FILE.mcap]
               [--connect ENDPOINT] [--no-fmu]

The launcher opens its own Zenoh session listening on a loopback endpoint (or joins the router
given by ``--connect``); every child connects to it. It waits for every service's liveliness
token (``cathlab/<sim_id>/alive/<service>``), prints a live status line, stops everything on
Ctrl-C or after ``--duration`` and exits non-zero when a service failed. A crashed service is
reported with the tail of its log; with ``restart = true`` in the stack file it is restarted
(the gateway meanwhile ramps the device force to zero: it watches the same liveliness tokens).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from services.runtime import PARENT_ENV, free_endpoint
from services.stack import SERVICE_ORDER, ServiceSpec, StackError, StackSpec

#: how long a child gets between SIGTERM and SIGKILL, s.
STOP_GRACE_S = 5.0
#: stop order: along the data flow, observers last (see `Launcher.stop_all`).
STOP_ORDER = ("gateway", "kinematics", "fmu", "physics", "forces", "other", "viewer", "record")


class LaunchError(RuntimeError):
    """A service did not come up, or failed, in a way that ends the launch."""


@dataclass
class Child:
    """A running (or finished) service process."""

    spec: ServiceSpec
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    restarts: int = 0
    failed: bool = False
    alive: bool = False
    exit_codes: list[int] = field(default_factory=list)
    #: the current process's exit was already reported.
    reported: bool = False
    #: why stopping it went wrong ("" if it stopped cleanly).
    stop_note: str = ""

    def start(self, env: dict[str, str]) -> None:
        log = open(self.log_path, "ab", buffering=0)  # noqa: SIM115 — owned by the child
        self.proc = subprocess.Popen(self.argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True)
        self.reported = False
        log.close()

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return "(no log)"
        return "\n".join("    " + ln for ln in text[-lines:]) or "    (empty log)"


class Launcher:
    """Starts, watches and stops the processes of a `StackSpec`."""

    def __init__(self, stack: StackSpec, *, scene: Path | None, clock: str, connect: list[str],
                 run_dir: Path, quiet: bool = False) -> None:
        self.stack = stack
        self.scene = scene
        self.clock = clock
        self.run_dir = run_dir
        self.quiet = quiet
        self.children: dict[str, Child] = {}
        self.stop_event = threading.Event()
        if connect:
            self.connect, self.listen = list(connect), []
        else:
            self.listen = [free_endpoint()]
            self.connect = list(self.listen)
        self.bus = None

    # -- process management ----------------------------------------------------------
    def _argv(self, spec: ServiceSpec) -> list[str]:
        common = ["--sim-id", self.stack.sim_id, "--clock", self.clock]
        for ep in self.connect:
            common += ["--connect", ep]
        if self.scene is not None:
            common += ["--scene", str(self.scene)]
        if spec.name == "physics" and self.clock == "lockstep":
            for other in self.stack.enabled():
                if other.name not in ("physics", "viewer"):
                    common += ["--wait-for", other.name]
        return [sys.executable, "-m", "services.cli", spec.name, *spec.args, *common]

    def start_all(self) -> None:
        from services.launcher_bus import Bus  # noqa: PLC0415

        self.run_dir.joinpath("logs").mkdir(parents=True, exist_ok=True)
        self.bus = Bus(self.stack.sim_id, listen=self.listen, connect=[] if self.listen else self.connect,
                       services=list(SERVICE_ORDER))   # also services started elsewhere
        # PARENT_ENV: a child stops when the launcher is gone (killed), never runs on as an orphan
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{PARENT_ENV: str(os.getpid())})
        for spec in self.stack.enabled():
            child = Child(spec, self._argv(spec), self.run_dir / "logs" / f"{spec.name}.log")
            self.children[spec.name] = child
            child.start(env)
        self._env = env

    def wait_alive(self, timeout: float) -> None:
        """Block until every service's liveliness token is up; raises LaunchError naming the laggard."""
        deadline = time.monotonic() + timeout
        pending = set(self.children)
        while pending:
            for name in sorted(pending):
                child = self.children[name]
                if self.bus.is_alive(name):
                    pending.discard(name)
                    child.alive = True
                elif child.proc.poll() is not None:
                    raise LaunchError(f"service {name!r} exited with code {child.proc.returncode} before "
                                      f"coming up; last lines of {child.log_path}:\n{child.tail()}")
            if not pending:
                break
            if time.monotonic() > deadline:
                name = sorted(pending)[0]
                raise LaunchError(f"service {name!r} did not come up within {timeout:.0f} s "
                                  f"(no liveliness token); last lines of {self.children[name].log_path}:\n"
                                  f"{self.children[name].tail()}")
            self.bus.wait_change(0.1)

    def check_children(self) -> list[str]:
        """Report (and maybe restart) crashed children; returns messages for the user."""
        messages = []
        for name, child in self.children.items():
            code = child.proc.poll()
            if code is None or child.reported:
                continue
            child.reported = True
            child.exit_codes.append(code)
            if child.spec.restart and not self.stop_event.is_set():
                child.restarts += 1
                messages.append(f"service {name!r} exited with code {code}; restarting (#{child.restarts})")
                child.start(self._env)
            else:
                child.failed = child.failed or code != 0 or child.spec.required
                messages.append(f"service {name!r} exited with code {code}; last lines of {child.log_path}:\n"
                                f"{child.tail()}")
        return messages

    def stop_all(self) -> None:
        """Stop the stack from its source down: the gateway (no more commands), then each service
        after the one that feeds it, the observers (recorder, viewer) last. Lockstep publishers block
        rather than drop, so nothing may still be sending towards a reader that is going away."""
        self.stop_event.set()
        rank = {name: i for i, name in enumerate(STOP_ORDER)}
        children = sorted(self.children.values(), key=lambda c: rank.get(c.spec.name, len(rank) - 1))
        for child in children:
            self._stop([child])
        if self.bus is not None:
            self.bus.close()

    def _stop(self, children: list[Child]) -> None:
        """SIGTERM ``children``, SIGKILL what is left after the grace time."""
        live = [c for c in children if c.proc and c.proc.poll() is None]
        for child in live:
            try:
                child.proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        for child in live:
            try:
                child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait()
                child.failed = True
                child.stop_note = f"did not stop within {STOP_GRACE_S:.0f} s of SIGTERM, killed"
                continue
            if child.proc.returncode not in (0, -signal.SIGTERM):
                child.failed = True
                child.stop_note = f"exit code {child.proc.returncode} on stop"

    def any_failed(self) -> bool:
        return any(c.failed for c in self.children.values())


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cathlab up", description=__doc__.splitlines()[0])
    p.add_argument("scene", nargs="?", type=Path, help="scene TOML (default: the packaged default scene)")
    p.add_argument("--stack", type=Path, help="stack TOML: services, restart policy, extra args")
    p.add_argument("--device", default=None, help="haptic device driver (default: the scene's [haptics].device)")
    p.add_argument("--mock-trajectory", type=Path, help="trajectory file for the mock device")
    p.add_argument("--clock", choices=("realtime", "lockstep"), default=None,
                   help="clock mode (default: the scene's [simulation].clock)")
    p.add_argument("--headless", action="store_true", help="do not start the viewer")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds of wall time")
    p.add_argument("--record", type=Path, metavar="FILE.mcap", help="record every message to an MCAP file")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="join a Zenoh router, e.g. tcp/10.0.0.2:7447 (repeatable)")
    p.add_argument("--no-fmu", action="store_true", help="no drive-dynamics FMU: joint commands pass straight through")
    p.add_argument("--run-dir", type=Path, default=None, help="where logs go (default: out/run-<time>)")
    p.add_argument("--sim-id", default=None, help="simulation id in the key expressions (default: 'default')")
    p.add_argument("--steps", type=int, default=None, metavar="N", help="stop once the physics reached step N")
    return p


def main(argv: list[str]) -> int:
    from services.launcher_run import run  # noqa: PLC0415

    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (StackError, LaunchError) as exc:  # user mistakes: one line, no traceback
        print(f"cathlab up: {exc}", file=sys.stderr)
        return 1
