"""The real C OpenHaptics client, built against the mock HD library, talking to the UDP bridge
over loopback: packet rate, state contents, forces rendered by the mock, and the client's own
timeout ramp when the gateway goes away."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from haptic_gateway.build_client import build
from haptic_gateway.core import GatewayCore, GatewayParams
from haptic_gateway.device import DriverContext
from haptic_gateway.drivers.udp import OpenHapticsUdpDevice

pytestmark = pytest.mark.timeout(90)

TRAJECTORY = "t,x_mm,y_mm,z_mm,j4,j5,j6,buttons\n0,12.5,-3,7,0.1,0.2,0.3,1\n100,12.5,-3,7,0.1,0.2,0.3,1\n"


@pytest.fixture(scope="module")
def client_binary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(out_dir=tmp_path_factory.mktemp("client"))


class Bridge:
    """The UDP bridge plus a 1 kHz render thread, fed with a constant fresh world force."""

    def __init__(self, f_W: np.ndarray) -> None:
        self.dev = OpenHapticsUdpDevice(DriverContext(udp_port=0))
        self.core = GatewayCore(self.dev, GatewayParams())
        self.f_W = f_W
        self.stop = threading.Event()
        self.last_reply = 0.0  # time.monotonic() just before the bridge's latest reply
        self.dev.on_reading(self._replying)
        self.dev.open()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(0.001):
            now = time.monotonic()
            self.core.on_force(self.f_W, now)
            self.core.render(now)

    def _replying(self) -> None:
        self.last_reply = time.monotonic()

    def kill(self) -> float:
        """Stop answering without a goodbye packet (like a crashed gateway); return the time of the
        last reply the client got (the client's hold starts there: on a loaded machine the
        receiver thread can stall tens of milliseconds before the close takes effect)."""
        self.stop.set()
        self.thread.join()
        self.dev.close(farewell=False)
        return self.last_reply


def start_client(binary: Path, tmp: Path, port: int, *extra: str) -> tuple[subprocess.Popen[str], Path]:
    traj, log = tmp / "traj.csv", tmp / "forces.csv"
    traj.write_text(TRAJECTORY)
    env = {**os.environ, "CATHLAB_MOCK_HD_TRAJECTORY": str(traj), "CATHLAB_MOCK_HD_FORCE_LOG": str(log)}
    proc = subprocess.Popen([str(binary), "--port", str(port), *extra], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return proc, log


def force_log(path: Path) -> np.ndarray:
    rows = [list(map(float, line.split(","))) for line in path.read_text().splitlines() if line.count(",") == 3]
    return np.array(rows).reshape(-1, 4)


def wait_for(predicate, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


def stop_client(proc: subprocess.Popen[str]) -> dict[str, float]:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=5)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


@pytest.fixture()
def bridge() -> Iterator[Bridge]:
    b = Bridge(np.array([0.05, 0.0, 0.02]))  # world force, N -> device (0.2, 0, -0.5) N after x10
    yield b
    if not b.stop.is_set():
        b.kill()


def test_state_packets_arrive_at_the_asked_rate_and_carry_the_stylus(client_binary, tmp_path, bridge) -> None:  # type: ignore[no-untyped-def]
    proc, _ = start_client(client_binary, tmp_path, bridge.dev.address[1], "--rate", "250")
    try:
        wait_for(lambda: bridge.dev.stats()["packets"] > 10, 5.0, "the first packets")
        n0, t0 = bridge.dev.stats()["packets"], time.monotonic()
        time.sleep(1.0)  # a measurement window, not synchronisation
        rate = (bridge.dev.stats()["packets"] - n0) / (time.monotonic() - t0)
        r = bridge.dev.read(0.0)
    finally:
        stats = stop_client(proc)
    assert 0.85 * 250 <= rate <= 1.1 * 250
    assert r.p_D == pytest.approx([0.0125, -0.003, 0.007]) and r.gimbal == pytest.approx([0.1, 0.2, 0.3])
    assert r.buttons == 1
    s = bridge.dev.stats()
    assert s["bad"] == s["duplicate"] == s["out_of_order"] == 0 and s["lost"] == 0
    # one reply per packet: every packet the gateway took was answered; the client stops with a few
    # replies still in flight (more on a loaded machine), so its count may trail by a few percent
    assert s["packets"] >= stats["replies"] >= 0.95 * stats["sent"] and stats["bad_replies"] == 0


def test_forces_are_rendered_and_stopping_the_gateway_zeroes_them_within_150ms(client_binary, tmp_path, bridge) -> None:  # type: ignore[no-untyped-def]
    proc, log = start_client(client_binary, tmp_path, bridge.dev.address[1], "--rate", "1000")
    try:
        def rendering() -> bool:
            f = force_log(log) if log.exists() else np.zeros((0, 4))
            return len(f) > 0 and np.allclose(f[-1, 1:], [0.2, 0.0, -0.5])
        wait_for(rendering, 5.0, "the mock device to render (0.2, 0, -0.5) N")
        t_kill = bridge.kill()
        wait_for(lambda: force_log(log)[-1, 0] > t_kill + 0.3, 5.0, "0.3 s of servo frames after the stop")
    finally:
        stop_client(proc)
    f = force_log(log)
    before = f[f[:, 0] < t_kill]
    after = f[f[:, 0] >= t_kill]
    assert np.allclose(before[-1, 1:], [0.2, 0.0, -0.5])        # still rendering when the gateway died
    nonzero = after[np.any(after[:, 1:] != 0.0, axis=1)]
    t_zero = (nonzero[-1, 0] if len(nonzero) else t_kill) - t_kill
    assert t_zero <= 0.150, f"force still non-zero {t_zero * 1e3:.1f} ms after the gateway stopped"
    mags = np.linalg.norm(f[:, 1:], axis=1)
    last_full = np.flatnonzero(np.isclose(mags, np.linalg.norm([0.2, 0.0, -0.5])))[-1]
    tail = mags[last_full + 1:]                                  # from the last full-force frame on
    down = np.flatnonzero(tail > 0)
    assert len(down) >= 1                                        # it ramped (a hard cut has no such frames)
    assert np.all(np.diff(tail) <= 1e-9)                         # monotonic down to zero, and stays zero
    # Every ramp frame lies on the ~50 ms linear ramp that follows the 50 ms hold. Frames are checked
    # against the profile at their own time stamps, so a servo thread that a loaded machine
    # delays (frames missing from the log) does not matter; a hard cut or a wrong ramp does.
    full = np.linalg.norm([0.2, 0.0, -0.5])
    t_tail = f[last_full + 1:, 0]
    since = t_tail[down] - t_kill
    assert np.all((since >= 0.040) & (since <= 0.110)), since
    expected = full * np.clip((0.100 - since) / 0.050, 0.0, 1.0)
    assert np.all(np.abs(tail[down] - expected) <= 0.15 * full), (since, tail[down])
    assert np.all(f[-5:, 1:] == 0.0)                             # zero on exit


def test_the_client_clamps_to_the_max_continuous_force(client_binary, tmp_path) -> None:  # type: ignore[no-untyped-def]
    b = Bridge(np.array([0.0, 0.3, 0.0]))  # -> 3 N along +Y_D at the bridge (under its 3.3 N clamp)
    proc, log = start_client(client_binary, tmp_path, b.dev.address[1])
    try:
        wait_for(lambda: log.exists() and len(force_log(log)) > 0 and force_log(log)[-1, 2] > 0, 5.0, "a force")
    finally:
        b.kill()
        stop_client(proc)
    f = force_log(log)
    assert f[:, 2].max() == pytest.approx(0.88)  # HD_NOMINAL_MAX_CONTINUOUS_FORCE of the mock Touch


def test_plain_study_packets(client_binary, tmp_path, bridge) -> None:  # type: ignore[no-untyped-def]
    proc, _ = start_client(client_binary, tmp_path, bridge.dev.address[1], "--plain", "--rate", "200")
    try:
        wait_for(lambda: bridge.dev.stats()["packets"] >= 20, 5.0, "plain packets")
    finally:
        stats = stop_client(proc)
    assert bridge.dev.seq.last is None  # no sequence numbers in the study's form
    assert stats["replies"] > 0 and stats["bad_replies"] == 0


def test_device_init_failure_is_reported(client_binary) -> None:  # type: ignore[no-untyped-def]
    env = {**os.environ, "CATHLAB_MOCK_HD_FAIL_INIT": "1"}
    proc = subprocess.run([str(client_binary), "--duration", "0.1"], env=env, capture_output=True, text=True,
                          timeout=10, check=False)
    assert proc.returncode == 1 and "HD_DEVICE_FAULT" in proc.stderr


def test_bad_arguments(client_binary) -> None:  # type: ignore[no-untyped-def]
    proc = subprocess.run([str(client_binary), "--rate", "0"], capture_output=True, text=True, timeout=10, check=False)
    assert proc.returncode == 2 and "rate" in proc.stderr


def test_mock_scheduler_runs_the_servo_callback_at_1khz(client_binary, tmp_path, bridge) -> None:  # type: ignore[no-untyped-def]
    t0 = time.monotonic()
    proc, log = start_client(client_binary, tmp_path, bridge.dev.address[1], "--duration", "1.0")
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    stats = json.loads(out.strip().splitlines()[-1])
    f = force_log(log)
    span = f[-1, 0] - f[0, 0]
    # the servo ticks on a 1 ms grid; like the HD scheduler, a tick the loaded machine misses is
    # skipped (CI saw 990 frames in 1.046 s), so the median interval is the rate, not the count
    assert np.median(np.diff(f[:, 0])) == pytest.approx(1e-3, rel=0.05)
    assert 0.8 <= len(f) / span / 1000.0 <= 1.05
    assert abs(stats["servo_frames"] - len(f)) <= 2 and time.monotonic() - t0 < 5.0
    assert 0.9 * 1000 <= stats["sent"] <= 1000 + 1


def test_the_client_rejects_corrupt_replies(client_binary, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A server answering with bad CRCs, garbage and stale sequence numbers: counted, never rendered."""
    import socket as socketlib

    from haptic_gateway.udp_protocol import format_force, parse_state

    server = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.settimeout(0.05)
    stop = threading.Event()
    good = bad = stale = 0

    def serve() -> None:
        nonlocal good, bad, stale
        while not stop.is_set():
            try:
                data, addr = server.recvfrom(512)
            except TimeoutError:
                continue
            seq = parse_state(data).seq
            if seq is not None and seq % 2:  # a well-formed 0.7 N packet with a corrupt CRC
                reply = format_force((0.7, 0.0, 0.0), seq)
                server.sendto(reply[:-1] + (b"0" if reply[-1:] != b"0" else b"1"), addr)
                bad += 1
            elif seq is not None and seq % 4 == 2:  # grammar violation
                server.sendto(b"X0.7,Y0,Z0,junk", addr)
                bad += 1
            elif seq is not None and seq % 8 == 4 and seq >= 8:  # valid but older than the last reply
                server.sendto(format_force((0.7, 0.0, 0.0), seq - 8), addr)
                stale += 1
            else:
                server.sendto(format_force((0.3, 0.0, 0.0), seq), addr)
                good += 1

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    proc, log = start_client(client_binary, tmp_path, server.getsockname()[1], "--rate", "500")
    try:
        wait_for(lambda: bad >= 50 and good >= 20 and stale >= 10, 10.0, "a mix of good and corrupt replies")
    finally:
        stats = stop_client(proc)
        stop.set()
        thread.join()
        server.close()
    assert stats["bad_replies"] >= 50 and stats["replies"] >= 20
    assert abs(stats["bad_replies"] - bad) <= 3 and abs(stats["replies"] - good) <= 3
    assert abs(stats["stale_replies"] - stale) <= 3 and stats["stale_replies"] >= 10
    f = force_log(log)
    assert f[:, 1].max() == pytest.approx(0.3)  # the valid replies' 0.3 N, never the corrupt/stale 0.7 N
    assert np.all(f[:, 2:] == 0.0)
