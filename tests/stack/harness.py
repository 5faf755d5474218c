"""Run the real stack (`cathlab up`, one OS process per service) from a test and read what arrived.

`StackRun` writes a mock-stylus trajectory, starts ``cathlab up`` as a subprocess with a unique
sim id, records every message to MCAP and, when asked, opens a Zenoh session of its own on the
launcher's endpoint to watch messages live. Waiting is always on events with timeouts.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from protocol import Message, keys

REPO = Path(__file__).resolve().parents[2]


def trajectory_csv(rows: Sequence[tuple[float, float, float, float, int]]) -> str:
    """CSV for the mock stylus from rows ``(t s, x_mm, y_mm, z_mm, buttons)`` (angles zero)."""
    lines = ["t,x_mm,y_mm,z_mm,j4,j5,j6,buttons"]
    lines += [f"{t:.6f},{x:.6f},{y:.6f},{z:.6f},0,0,0,{int(b)}" for t, x, y, z, b in rows]
    return "\n".join(lines) + "\n"


def wait_until(predicate: Callable[[], bool], timeout: float, what: str, poll: float = 0.02) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


class StackRun:
    """One `cathlab up` process and its outputs (run dir, MCAP)."""

    def __init__(self, tmp: Path, *, trajectory: str | None = None, clock: str = "lockstep",
                 steps: int | None = None, duration: float | None = None, args: Sequence[str] = (),
                 stack_toml: str | None = None, scene: Path | None = None, record: bool = True,
                 env: dict[str, str] | None = None, prefix: Sequence[str] = ()) -> None:
        self.tmp = tmp
        self.run_dir = tmp / "run"
        self.mcap = tmp / "run.mcap" if record else None
        self.sim_id = "t" + uuid.uuid4().hex[:10]
        cmd = [*prefix, sys.executable, "-m", "services.cli", "up"]
        if scene is not None:
            cmd.append(str(scene))
        cmd += ["--headless", "--clock", clock, "--run-dir", str(self.run_dir), "--sim-id", self.sim_id]
        if trajectory is not None:
            (tmp / "stylus.csv").write_text(trajectory)
            cmd += ["--device", "mock", "--mock-trajectory", str(tmp / "stylus.csv")]
        if self.mcap is not None:
            cmd += ["--record", str(self.mcap)]
        if steps is not None:
            cmd += ["--steps", str(steps)]
        if duration is not None:
            cmd += ["--duration", str(duration)]
        if stack_toml is not None:
            (tmp / "stack.toml").write_text(stack_toml)
            cmd += ["--stack", str(tmp / "stack.toml")]
        cmd += list(args)
        self.cmd = cmd
        self.stderr_path = tmp / "up.stderr"
        self._stderr = open(self.stderr_path, "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=self._stderr,
                                     env={**os.environ, **(env or {})}, start_new_session=True)

    # -- lifecycle -----------------------------------------------------------------------
    def wait(self, timeout: float = 180.0) -> int:
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(f"cathlab up did not finish within {timeout} s:\n{self.stderr()}") from None
        self._stderr.close()
        return self.proc.returncode

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:  # the launcher stops its services one after another, each with a 5 s grace
                self.proc.wait(timeout=45)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._stderr.close()

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def wait_started(self, timeout: float = 120.0) -> None:
        """Until the launcher says every service is alive."""
        wait_until(lambda: "all services alive" in self.stderr() or self.proc.poll() is not None,
                   timeout, "the stack to come up")
        assert self.proc.poll() is None, f"cathlab up exited early:\n{self.stderr()}"

    def pids(self) -> dict[str, int]:
        return json.loads((self.run_dir / "pids.json").read_text())

    def endpoint(self) -> str:
        return (self.run_dir / "endpoint").read_text().strip()

    # -- what arrived ------------------------------------------------------------------------
    def messages(self, service: str, topic: str) -> list[Message]:
        """Every recorded message on ``<service>/<topic>``, in recording order."""
        from services._viewer_mcap import read_messages

        key = keys.topic(self.sim_id, service, topic)
        return [msg for rec, msg in read_messages(self.mcap) if rec.key == key]


def gripper_x(poses: list[Message]) -> np.ndarray:
    return np.array([p.p_W.numpy()[0] for p in poses])
