"""`cathlab gateway` as a real process on loopback: lockstep mapping with hand values, buttons,
force rendering and its safety (stale timeout, clamp, lost liveliness), and the real C client
(mock HD library) end to end."""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest

from haptic_gateway.build_client import build
from protocol import (
    DeviceState,
    ForceHandlingCommand,
    HapticForce,
    OperatorCommand,
    RenderedForce,
    StepTick,
    keys,
    to_array,
)
from services.gateway import E2ELog, read_e2e_log
from services.runtime import (
    LivelinessWatcher,
    Publisher,
    Subscriber,
    free_endpoint,
    open_session,
)

pytestmark = pytest.mark.timeout(90)
ROOT = Path(__file__).resolve().parents[2]
_ids = itertools.count()


def free_udp_port() -> int:
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class GatewayProc:
    """A gateway subprocess and a test session connected to it."""

    def __init__(self, *args: str, env: dict[str, str] | None = None) -> None:
        self.sim_id = f"gwtest{os.getpid()}x{next(_ids)}"
        self.endpoint = free_endpoint()
        cmd = [sys.executable, "-m", "services.cli", "gateway", "--listen", self.endpoint, "--sim-id", self.sim_id,
               "--log-level", "warning", *args]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.session = open_session(connect=[self.endpoint])
        self.alive = LivelinessWatcher(self.session, self.sim_id)
        if not self.alive.wait("gateway", timeout=30.0):
            self.stop()
            raise AssertionError(f"gateway did not come up: {self.proc.stderr.read() if self.proc.stderr else ''}")

    def sub(self, topic: str, type_):  # type: ignore[no-untyped-def]
        return Subscriber(self.session, keys.topic(self.sim_id, "gateway", topic), type_, keep=100_000)

    def pub(self, service: str, topic: str, type_):  # type: ignore[no-untyped-def]
        return Publisher(self.session, keys.topic(self.sim_id, service, topic), type_, "realtime")

    def stop(self, sig: int = signal.SIGINT) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            _, err = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        self.session.close()
        return self.proc.returncode, err


@pytest.fixture()
def gateways() -> Iterator[list[GatewayProc]]:
    started: list[GatewayProc] = []
    yield started
    for g in started:
        g.stop()


def force(f_W) -> HapticForce:  # type: ignore[no-untyped-def]
    return HapticForce(force_W=to_array(np.asarray(f_W, float)), node=float("nan"), p_W=to_array(np.zeros(3)),
                       mode=1, grouping=0)


def wait_until(predicate, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


class ForceFeeder:
    """Publishes a HapticForce at 200 Hz from a thread (the forces service stand-in)."""

    def __init__(self, gw: GatewayProc, f_W) -> None:  # type: ignore[no-untyped-def]
        self.pub = gw.pub("forces", "haptic_force", HapticForce)
        self.msg = force(f_W)
        self.stop_event = threading.Event()
        self.last_put_ns = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop_event.wait(0.005):
            self.pub.put(self.msg)
            self.last_put_ns = time.monotonic_ns()

    def stop(self) -> int:
        self.stop_event.set()
        self.thread.join()
        return self.last_put_ns


def latest_force(sub) -> np.ndarray | None:  # type: ignore[no-untyped-def]
    return None if sub.latest is None else sub.latest.force_D.numpy()


def test_help_and_list_devices() -> None:
    out = subprocess.run([sys.executable, "-m", "services.cli", "gateway", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0 and "--mock-trajectory" in out.stdout and "--udp-port" in out.stdout
    out = subprocess.run([sys.executable, "-m", "services.cli", "gateway", "--list-devices"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60, check=False)
    names = {line.split()[0] for line in out.stdout.splitlines()}
    assert {"mock", "auto", "keyboard", "openhaptics-udp", "zenoh"} <= names


@pytest.mark.parametrize("args, message", [
    (["--device", "no-such-device"], "no such driver"),
    (["--device", "mock", "--mock-trajectory", "/nonexistent.csv"], "cannot be read"),
    (["--device", "mock", "--device-option", "oops"], "KEY=VALUE"),
    (["--device", "mock", "--rate", "0"], "--rate 0.0: expected a positive rate"),
    (["--device", "mock", "--e2e-window", "0"], "--e2e-window 0: expected a positive number"),
    (["--device", "mock", "--force-ramp-s=-0.1"], "expected 0 < ramp_s <= timeout_s"),
])
def test_user_mistakes_are_one_line_errors(args: list[str], message: str) -> None:
    out = subprocess.run([sys.executable, "-m", "services.cli", "gateway", *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 2 and message in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_lockstep_reads_the_mock_once_per_tick_with_hand_values(tmp_path: Path, gateways) -> None:  # type: ignore[no-untyped-def]
    traj = tmp_path / "push.csv"  # clutch held, -Z_D at 20 mm/s
    traj.write_text("t,x_mm,y_mm,z_mm,j4,j5,j6,buttons\n0,0,0,0,0,0,0,1\n1,0,0,-20,0,0,0.6,1\n")
    gw = GatewayProc("--clock", "lockstep", "--device", "mock", "--mock-trajectory", str(traj))
    gateways.append(gw)
    cmds, states = gw.sub("operator_command", OperatorCommand), gw.sub("device_state", DeviceState)
    tick = gw.pub("physics", "tick", StepTick)
    for _ in range(200):  # until the gateway's subscription is matched; repeats of step 0 give dp = 0
        tick.put(StepTick(step=0, sim_time=0.0))
        if cmds.wait(timeout=0.05) is not None:
            break
    time.sleep(0.1)  # let in-flight repeats of step 0 land (then drained; not synchronisation)
    cmds.drain()
    states.drain()
    for k in range(1, 41):
        tick.put(StepTick(step=k, sim_time=k * 1e-3))
        cmd = cmds.wait(lambda m, k=k: m.step == k + 1, timeout=5.0)
        assert cmd is not None, f"no OperatorCommand for step {k + 1}"
        # 20 mm/s x 1 ms = 20 um along -Z_D -> /20 -> 1 um along +X_W; J6 0.6 rad/s x 1 ms / 6 -> 1e-4 rad about X_W
        assert cmd.dp_W.numpy() == pytest.approx([1e-6, 0, 0], abs=1e-15)
        assert cmd.drot_W.numpy() == pytest.approx([1e-4, 0, 0], abs=1e-12)
        assert cmd.clutch and cmd.sim_time == pytest.approx((k + 1) * 1e-3)
        st = states.wait(lambda m, k=k: m.step == k + 1, timeout=5.0)
        assert st is not None and st.p_D.numpy() == pytest.approx([0, 0, -(k + 1) * 2e-5], abs=1e-15)
    assert cmds.drain() == []  # exactly one command per tick


def test_button_2_cycles_mode_once_in_lockstep(tmp_path: Path, gateways) -> None:  # type: ignore[no-untyped-def]
    traj = tmp_path / "button.csv"  # button 2 from 10 ms to 40 ms, clutch released
    traj.write_text("t,x_mm,y_mm,z_mm,j4,j5,j6,buttons\n0,0,0,0,0,0,0,0\n0.010,0,0,0,0,0,0,2\n"
                    "0.040,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0\n")
    gw = GatewayProc("--clock", "lockstep", "--device", "mock", "--mock-trajectory", str(traj))
    gateways.append(gw)
    cmds, buttons = gw.sub("operator_command", OperatorCommand), gw.sub("force_command", ForceHandlingCommand)
    tick = gw.pub("physics", "tick", StepTick)
    for _ in range(200):
        tick.put(StepTick(step=0))
        if cmds.wait(timeout=0.05) is not None:
            break
    for k in range(1, 151):
        tick.put(StepTick(step=k))
        assert cmds.wait(lambda m, k=k: m.step == k + 1, timeout=5.0) is not None
    wait_until(lambda: buttons.received >= 1, 5.0, "the button command")
    events = buttons.drain()
    # pressed at device time 10 ms, debounced 20 ms, chord window 50 ms -> step 80
    assert [(e.step, e.cycle_mode, e.toggle_grouping) for e in events] == [(80, True, False)]


def test_force_is_mapped_scaled_clamped_and_zero_80ms_after_the_last_fresh_one(gateways) -> None:  # type: ignore[no-untyped-def]
    gw = GatewayProc("--device", "mock")
    gateways.append(gw)
    rendered = gw.sub("rendered_force", RenderedForce)
    feeder = ForceFeeder(gw, [0.1, 0.0, 0.02])  # N, world
    wait_until(lambda: (f := latest_force(rendered)) is not None and np.allclose(f, [0.2, 0.0, -1.0]), 10.0,
               "the rendered force (0.2, 0, -1) N = 10 x inverse axis map")
    t_last = feeder.stop()
    time.sleep(0.3)  # observation window
    after = [m for m in rendered.drain() if m.stamp_ns > t_last]
    t = np.array([m.stamp_ns - t_last for m in after]) * 1e-9          # s after the last put
    mag = np.array([np.linalg.norm(m.force_D.numpy()) for m in after])
    full = np.linalg.norm([0.2, 0.0, -1.0])
    # On a loaded machine the feeder thread can be descheduled for > 50 ms before its last put, so
    # the gateway may already be ramping when that put lands; the put then restores the full force.
    # The final ramp is the one after the last full-force frame, whichever put it follows.
    full_idx = np.flatnonzero(mag >= full - 1e-9)
    assert len(full_idx), "no full-force frame after the last put"
    ramping = full_idx[-1] + 1 + np.flatnonzero(mag[full_idx[-1] + 1:] < full - 1e-9)
    zero = full_idx[-1] + 1 + np.flatnonzero(mag[full_idx[-1] + 1:] == 0.0)
    assert len(ramping) and len(zero), "the force never ramped to zero"
    t_ramp, t_zero = t[ramping[0]], t[zero[0]]
    # held for force_timeout_s - ramp = 40 ms after the gateway got the last force (>= the last put,
    # up to transport delay), then a 40 ms linear ramp; zero from then on
    assert t_ramp >= 0.035
    assert t_zero - t_ramp <= 0.065  # 40 ms, plus room for a render thread descheduled on a busy machine
    assert t_zero <= 0.080 + 0.050  # 80 ms + an allowance for transport on a busy machine
    assert np.all(np.diff(mag[ramping[0]:]) <= 1e-12) and np.all(mag[zero[0]:] == 0.0)
    assert all(np.allclose(m.force_D.numpy(), [0.2, 0.0, -1.0]) for m in after[full_idx[-1]: ramping[0]])
    assert np.all(mag[: ramping[0]] <= full + 1e-9)  # never more than the mapped force, even mid-gap
    big = ForceFeeder(gw, [1.0, 0.0, 0.0])  # 10 N along -Z_D -> clamped to 3.3 N
    wait_until(lambda: rendered.latest is not None and rendered.latest.saturated, 10.0, "saturation")
    big.stop()
    sat = [m for m in rendered.drain() if m.saturated]
    assert sat and all(m.force_D.numpy() == pytest.approx([0.0, 0.0, -3.3]) for m in sat)


FAKE_PHYSICS = """
import sys, time
from services.runtime import open_session
from protocol import keys
s = open_session(connect=[sys.argv[1]])
token = s.liveliness().declare_token(keys.alive(sys.argv[2], "physics"))
print("ready", flush=True)
time.sleep(600)
"""


def test_physics_dying_zeroes_the_force_within_100ms(gateways) -> None:  # type: ignore[no-untyped-def]
    gw = GatewayProc("--device", "mock")
    gateways.append(gw)
    rendered = gw.sub("rendered_force", RenderedForce)
    physics = subprocess.Popen([sys.executable, "-c", FAKE_PHYSICS, gw.endpoint, gw.sim_id], cwd=ROOT,
                               stdout=subprocess.PIPE, text=True)
    try:
        assert physics.stdout is not None and physics.stdout.readline().strip() == "ready"
        assert gw.alive.wait("physics", timeout=10.0)
        feeder = ForceFeeder(gw, [0.0, 0.1, 0.0])  # keeps coming after physics dies
        wait_until(lambda: (f := latest_force(rendered)) is not None and np.allclose(f, [0.0, 1.0, 0.0]), 10.0,
                   "the rendered force")
        time.sleep(0.05)  # let the physics token reach the gateway too (it saw it before we did, usually)
        t_kill = time.monotonic_ns()
        physics.kill()
        physics.wait()
        t_dead = time.monotonic_ns()  # its sockets are closed once it is reaped
        time.sleep(0.3)  # observation window
        feeder.stop()
    finally:
        physics.kill()
        physics.wait()
    after = [m for m in rendered.drain() if m.stamp_ns > t_kill]
    nonzero = [m.stamp_ns for m in after if np.any(m.force_D.numpy() != 0.0)]
    t_zero_ms = ((nonzero[-1] if nonzero else t_dead) - t_dead) * 1e-6
    assert after and after[-1].stamp_ns > t_kill + 200_000_000  # observed long enough
    assert t_zero_ms <= 100.0, (f"force still rendered {t_zero_ms:.1f} ms after physics died "
                                f"(kill -> reaped took {(t_dead - t_kill) * 1e-6:.1f} ms)")
    print(f"zero {t_zero_ms:.1f} ms after death, kill -> reaped {(t_dead - t_kill) * 1e-6:.1f} ms")
    assert np.allclose(after[0].force_D.numpy(), [0.0, 1.0, 0.0])  # it was rendering when physics died


def test_the_udp_bridge_renders_each_reply_when_it_leaves(gateways) -> None:  # type: ignore[no-untyped-def]
    """With a device whose force leaves only in its replies the gateway renders right before each
    reply, in the bridge's thread (no render thread): every reply carries the force rendered for
    it (one RenderedForce per reply, the same numbers), and the staleness ramp is evaluated at the
    replies themselves."""
    import socket

    from haptic_gateway.udp_protocol import format_state, parse_force
    from protocol import ServiceStatus

    port = free_udp_port()
    gw = GatewayProc("--device", "openhaptics-udp", "--udp-port", str(port))
    gateways.append(gw)
    rendered = gw.sub("rendered_force", RenderedForce)
    status = Subscriber(gw.session, keys.topic(gw.sim_id, "gateway", "status"), ServiceStatus)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(2.0)
    feeder = ForceFeeder(gw, [0.05, 0.0, 0.02])  # -> (0.2, 0, -0.5) N on the stylus
    replies: list[tuple[int, tuple[float, float, float]]] = []  # (receive time ns, force)

    def exchange(seq: int) -> tuple[float, float, float]:
        client.sendto(format_state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, seq=seq), ("127.0.0.1", port))
        f = parse_force(client.recv(256)).force_N
        replies.append((time.monotonic_ns(), f))
        return f

    try:
        seq = itertools.count(1)
        wait_until(lambda: np.allclose(exchange(next(seq)), [0.2, 0.0, -0.5]), 10.0, "the mapped force in a reply")
        t_last = feeder.stop()
        t_end = time.monotonic_ns() + 300_000_000
        while time.monotonic_ns() < t_end:  # 1 kHz state packets, each answered
            exchange(next(seq))
            time.sleep(0.001)
        info = status.wait(lambda m: m.info.get("rendered", 0.0) >= len(replies), timeout=5.0)
    finally:
        client.close()
    assert info is not None and info.info["render_at_reply"] == 1.0
    after = [(t, f) for t, f in replies if t > t_last]
    mag = np.array([np.linalg.norm(f) for _, f in after])
    # every reply is a render: the forces of the ramp, as the RenderedForce stream carries them
    # (rounded as the wire's text has them), are those of the replies, one for one
    full = np.linalg.norm([0.2, 0.0, -0.5])
    # the ramp's renders are in once a zero render after the last force has arrived (the stream
    # keeps its order; ~200 zero renders follow the ramp, so a few dropped ones cannot stall this)
    wait_until(lambda: rendered.latest is not None and rendered.latest.stamp_ns > t_last
               and not np.any(rendered.latest.force_D.numpy()), 5.0, "a zero render after the ramp")
    ramp_rendered = [tuple(m.force_D.numpy()) for m in rendered.drain() if 1e-9 < np.linalg.norm(m.force_D.numpy())
                     < full - 1e-6]
    ramp_replies = [f for (_, f), m in zip(after, mag) if 1e-9 < m < full - 1e-6]
    # RenderedForce is a realtime stream (dropped under congestion): each one that arrives is the
    # force of a reply, in the replies' order, and few go missing. (A render thread of its own
    # would evaluate the ramp at other moments than the replies: its forces would match none.)
    assert len(ramp_replies) >= 3 and len(ramp_rendered) >= len(ramp_replies) - 2, (ramp_rendered, ramp_replies)
    j = 0
    for f in ramp_rendered:
        while j < len(ramp_replies) and not np.allclose(f, ramp_replies[j], rtol=0.0, atol=1e-6):
            j += 1
        assert j < len(ramp_replies), f"rendered {f} is no reply's force (in order): {ramp_replies}"
        j += 1
    t = (np.array([t for t, _ in after]) - t_last) * 1e-9
    zero = np.flatnonzero(mag == 0.0)
    assert len(zero) and t[zero[0]] <= 0.080 + 0.050  # zero 80 ms after the last force (+ transport)
    assert np.all(mag[zero[0]:] == 0.0) and np.all(np.diff(mag) <= 1e-12)  # a ramp, down, then zero
    assert any(0.0 < m < np.linalg.norm([0.2, 0.0, -0.5]) - 1e-9 for m in mag)  # replies inside the ramp


TRAJECTORY = "t,x_mm,y_mm,z_mm,j4,j5,j6,buttons\n0,0,0,0,0,0,0,1\n100,0,0,-2000,0,0,0,1\n"  # -20 mm/s


def test_a_force_that_waited_through_a_pause_of_the_packets_is_not_rendered_as_fresh(gateways) -> None:  # type: ignore[no-untyped-def]
    """The UDP bridge takes its HapticForce at the replies (polled): a force published while the
    client sends nothing waits in the gateway, and when the client comes back long after the
    staleness timeout (the scene's 80 ms) it must not be rendered as if it had just arrived: the
    first reply after the pause is zero (with the force's staleness counted from when it was
    taken, the reply would carry the full force). Forces that arrive while the client talks are
    rendered again at once."""
    import socket

    from haptic_gateway.udp_protocol import format_state, parse_force

    port = free_udp_port()
    gw = GatewayProc("--device", "openhaptics-udp", "--udp-port", str(port))
    gateways.append(gw)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(2.0)
    seq = itertools.count(1)

    def exchange() -> tuple[float, float, float]:
        client.sendto(format_state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, seq=next(seq)), ("127.0.0.1", port))
        return parse_force(client.recv(256)).force_N

    try:
        feeder = ForceFeeder(gw, [0.05, 0.0, 0.02])  # -> (0.2, 0, -0.5) N on the stylus
        wait_until(lambda: np.allclose(exchange(), [0.2, 0.0, -0.5]), 10.0, "the mapped force in a reply")
        feeder.stop()
        # the pause: no packet; one force is published at its start and waits in the gateway
        feeder.pub.put(force([0.05, 0.0, 0.02]))
        time.sleep(0.25)  # the stimulus: a pause three times the staleness timeout
        assert exchange() == (0.0, 0.0, 0.0)
        feeder = ForceFeeder(gw, [0.05, 0.0, 0.02])
        wait_until(lambda: np.allclose(exchange(), [0.2, 0.0, -0.5]), 10.0, "the force again after the pause")
        feeder.stop()
    finally:
        client.close()


def test_c_client_end_to_end_and_gateway_crash_zeroes_within_150ms(tmp_path: Path, gateways) -> None:  # type: ignore[no-untyped-def]
    binary = build(out_dir=tmp_path / "client")
    port = free_udp_port()
    gw = GatewayProc("--device", "openhaptics-udp", "--udp-port", str(port))
    gateways.append(gw)
    cmds = gw.sub("operator_command", OperatorCommand)
    (tmp_path / "traj.csv").write_text(TRAJECTORY)
    log = tmp_path / "forces.csv"
    env = {**os.environ, "CATHLAB_MOCK_HD_TRAJECTORY": str(tmp_path / "traj.csv"), "CATHLAB_MOCK_HD_FORCE_LOG": str(log)}
    client = subprocess.Popen([str(binary), "--port", str(port), "--rate", "1000"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    feeder = ForceFeeder(gw, [0.05, 0.0, 0.02])  # -> (0.2, 0, -0.5) N on the stylus
    try:
        def rows() -> np.ndarray:
            text = log.read_text() if log.exists() else ""
            # whole lines only: the client may be writing the last one (CI once read "t,fx,fy,")
            data = [list(map(float, ln.split(","))) for ln in text.split("\n")[:-1] if ln.count(",") == 3]
            return np.array(data).reshape(-1, 4)
        wait_until(lambda: len(r := rows()) > 0 and np.allclose(r[-1, 1:], [0.2, 0.0, -0.5]), 10.0,
                   "the mock HD device to render the force")
        moving = cmds.wait(lambda m: m.clutch and m.dp_W.numpy()[0] > 0, timeout=5.0)
        assert moving is not None  # stylus pushed along -Z_D with the clutch -> +X_W
        gw.proc.kill()  # a crash: no goodbye packet
        gw.proc.wait()
        t_kill = time.monotonic()  # reaped: it can send nothing more
        wait_until(lambda: rows()[-1, 0] > t_kill + 0.3, 5.0, "0.3 s of servo frames after the crash")
    finally:
        feeder.stop()
        client.send_signal(signal.SIGINT)
        client.communicate(timeout=5)
    r = rows()
    after = r[r[:, 0] >= t_kill]
    nonzero = after[np.any(after[:, 1:] != 0.0, axis=1)]
    assert len(nonzero) and nonzero[-1, 0] - t_kill <= 0.150
    assert np.all(r[-5:, 1:] == 0.0)


def test_auto_device_inserts_at_the_scene_speed_in_lockstep(gateways) -> None:  # type: ignore[no-untyped-def]
    gw = GatewayProc("--clock", "lockstep", "--device", "auto")
    gateways.append(gw)
    cmds = gw.sub("operator_command", OperatorCommand)
    tick = gw.pub("physics", "tick", StepTick)
    for _ in range(200):
        tick.put(StepTick(step=0))
        if cmds.wait(timeout=0.05) is not None:
            break
    tick.put(StepTick(step=1))
    cmd = cmds.wait(lambda m: m.step == 2, timeout=5.0)
    # scene controller.auto_insertion_speed_mm_s = 50 -> 50 um per 1 ms step along +X_W, unit mapping
    assert cmd is not None and cmd.dp_W.numpy() == pytest.approx([5e-5, 0, 0], abs=1e-15) and cmd.clutch


def test_zenoh_device_process_drives_the_gateway(gateways) -> None:  # type: ignore[no-untyped-def]
    gw = GatewayProc("--device", "zenoh")
    gateways.append(gw)
    cmds = gw.sub("operator_command", OperatorCommand)
    device = Publisher(gw.session, keys.topic(gw.sim_id, "device", "state"), DeviceState, "control")
    got = None
    for i in range(400):  # the stylus steps 1 mm along -Z_D per message, clutch held
        device.put(DeviceState(device="remote", p_D=to_array([0.0, 0.0, -1e-3 * i]), gimbal=to_array(np.zeros(3)),
                               joints=to_array(np.zeros(3)), v_D=to_array(np.zeros(3)), buttons=1))
        got = cmds.wait(lambda m: m.clutch and m.dp_W.numpy()[0] > 0, timeout=0.02)
        if got is not None:
            break
    assert got is not None, "no OperatorCommand from the remote device"
    assert got.dp_W.numpy() == pytest.approx([5e-5, 0, 0], abs=1e-15)  # 1 mm / 20 along +X_W


def traced_forces_round(gw: GatewayProc, port: int, delay_s: float, stamp_offset_ns: int = 0):  # type: ignore[no-untyped-def]
    """40 UDP state packets, each answered, then, ``delay_s`` later, a HapticForce that names the
    packet's device sample (``trace_ns``) and is stamped ``stamp_offset_ns`` off its publication;
    the next packet follows 2 ms after it. Returns the gateway's first status with >= 30
    end-to-end samples (None if none came within 10 s)."""
    import socket

    from haptic_gateway.udp_protocol import format_state, parse_force
    from protocol import ServiceStatus

    pub = gw.pub("forces", "haptic_force", HapticForce)
    status = Subscriber(gw.session, keys.topic(gw.sim_id, "gateway", "status"), ServiceStatus)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(2.0)
    try:
        for seq in range(1, 41):
            stamp = time.monotonic_ns()
            client.sendto(format_state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, seq=seq), ("127.0.0.1", port))
            parse_force(client.recv(256))
            time.sleep(delay_s)
            msg = msgspec.structs.replace(force([0.0, 0.01 * seq, 0.0]), trace_ns=stamp)
            if stamp_offset_ns:
                msg = msgspec.structs.replace(msg, stamp_ns=time.monotonic_ns() + stamp_offset_ns)
            pub.put(msg)
            time.sleep(0.002)
        return status.wait(lambda m: m.info.get("e2e_samples", 0.0) >= 30, timeout=10.0)
    finally:
        client.close()


def test_the_gateway_reports_how_long_a_force_waits_for_its_reply(gateways, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """`force_wait_*_ms` is the last part of the end-to-end figure: from the HapticForce's
    publication (the UDP bridge takes it, polled, right before a reply) to the reply that carries
    it. Each force here names a device sample stamped 3 ms before it is published, so every sample's end-to-end time exceeds its wait by at least 3 ms, and so do
    the medians. ``--e2e-log`` writes every sample at the end, the same ones the status counts."""
    port = free_udp_port()
    log = tmp_path / "run" / "e2e.csv"
    t_start = time.monotonic()
    gw = GatewayProc("--device", "openhaptics-udp", "--udp-port", str(port), "--e2e-log", str(log))
    gateways.append(gw)
    # the stimulus: the force leaves the "forces service" >= 3 ms after its sample
    info = traced_forces_round(gw, port, delay_s=0.003)
    assert info is not None, "no end-to-end samples in the gateway's status"
    e2e, wait = info.info["e2e_latency_ms_median"], info.info["force_wait_median_ms"]
    assert 0.0 <= wait and e2e >= wait + 3.0
    assert info.info["force_wait_p99_ms"] >= wait
    counted = info.info["e2e_samples"]
    code, err = gw.stop()
    assert code == 0, err
    rows = read_e2e_log(log)
    assert len(rows) >= counted >= 30  # every sample counted by the last status is in the log
    assert np.all(rows[:, 1] >= rows[:, 2] + 3.0) and np.all(rows[:, 2] >= 0.0)
    assert np.all(np.diff(rows[:, 0]) > 0) and t_start < rows[0, 0] and rows[-1, 0] < time.monotonic()


def test_a_force_stamped_on_another_host_s_clock_does_not_invent_a_wait(gateways) -> None:  # type: ignore[no-untyped-def]
    """The force's wait starts at its publication stamp, which is the forces service's monotonic
    clock: from another host (an hour off here) it says nothing, and the wait counts from the
    reply's poll instead of reporting an hour (the end-to-end figure, stamped by this gateway,
    is unaffected)."""
    port = free_udp_port()
    gw = GatewayProc("--device", "openhaptics-udp", "--udp-port", str(port))
    gateways.append(gw)
    info = traced_forces_round(gw, port, delay_s=0.0, stamp_offset_ns=-3_600_000_000_000)
    assert info is not None, "no end-to-end samples in the gateway's status"
    assert 0.0 <= info.info["force_wait_p99_ms"] < 1000.0
    assert info.info["e2e_latency_ms_median"] < 1000.0


def test_an_unwritable_e2e_log_is_reported_and_the_gateway_still_stops_cleanly(gateways) -> None:  # type: ignore[no-untyped-def]
    gw = GatewayProc("--device", "mock", "--e2e-log", "/proc/no-such-dir/e2e.csv", "--log-level", "info")
    gateways.append(gw)
    code, err = gw.stop()
    assert code == 0, err
    assert "could not write the end-to-end log /proc/no-such-dir/e2e.csv" in err


def test_the_e2e_log_keeps_the_newest_samples_in_order() -> None:
    log = E2ELog(Path("unused.csv"), n=4)
    for i in range(1, 7):
        log.add(i * 1_000_000_000, i * 1_000_000, i * 100_000)
    assert log.kept == 4 and log.count == 6
    assert log.rows()[:, 0].tolist() == [3e9, 4e9, 5e9, 6e9]
