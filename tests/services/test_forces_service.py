"""`cathlab forces` as a real process on loopback: ContactForces in, HapticForce out, mode
switches by ForceHandlingCommand, the blend, pairing with BaseWrench in either order.

The test holds one Zenoh session listening on a free loopback port; the service connects to it.
Every wait is on an event with a timeout: a HapticForce of a given step, a status reporting the
new mode, the service's liveliness token.
"""
from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import uuid
from collections.abc import Iterator

import numpy as np
import pytest

from protocol import (
    BaseWrench,
    CatheterState,
    ContactForces,
    ForceHandlingCommand,
    HapticForce,
    ServiceStatus,
    keys,
    to_array,
)
from services.runtime import (
    Publisher,
    Subscriber,
    free_endpoint,
    open_session,
    wait_alive,
)
from sim_core import handle_forces

pytestmark = pytest.mark.timeout(60)

N_NODES = 10
DT = 0.01  # s between the published steps
# a straight catheter along +X, 10 mm between nodes: node c sits at x = 0.01 c
P_W_NODES = np.array([[0.01 * i, 0.0, 0.0] for i in range(N_NODES)])
# contacts: a cluster on nodes 2-3 and the tip (9); with factor 1 they are two clusters
NODE = np.array([2, 3, 3, 9], dtype=np.int32)
FORCE = np.array([[0.0, 0.4, 0.0], [0.0, 0.3, 0.0], [0.0, 0.3, 0.1], [-1.0, 0.0, 0.2]])
SETTINGS = {"n_nodes": N_NODES, "force_threshold": 0.0, "clusterization_factor": 1, "sigma_nodes": 2.0}


class Bus:
    """The test's side of the bus: publishers of the service's inputs, queues of its outputs."""

    def __init__(self, session, sim_id: str) -> None:
        def pub(service: str, topic: str, type_):
            return Publisher(session, keys.topic(sim_id, service, topic), type_, "control")

        self.contacts = pub("physics", "contacts", ContactForces)
        self.wrench = pub("physics", "base_wrench", BaseWrench)
        self.state = pub("physics", "catheter_state", CatheterState)
        self.gateway_cmd = pub("gateway", "force_command", ForceHandlingCommand)
        self.viewer_cmd = pub("viewer", "force_command", ForceHandlingCommand)
        self.haptic = Subscriber(session, keys.topic(sim_id, "forces", "haptic_force"), HapticForce)
        self.status = Subscriber(session, keys.status(sim_id, "forces"), ServiceStatus)

    def step(self, k: int, base_W=(0.5, 0.0, 0.0), wrench_first: bool = True, node=NODE) -> HapticForce:
        """Publish step k (BaseWrench and ContactForces) and return the HapticForce of step k."""
        t = k * DT
        wrench = BaseWrench(step=k, sim_time=t, force_W=to_array(np.asarray(base_W, float)),
                            torque_W=to_array(np.zeros(3)))
        contacts = ContactForces(step=k, sim_time=t, n_nodes=N_NODES, node=to_array(node),
                                 point_W=to_array(np.zeros((len(NODE), 3))),
                                 normal_W=to_array(np.zeros((len(NODE), 3))), force_W=to_array(FORCE))
        first, second = (self.wrench, self.contacts) if wrench_first else (self.contacts, self.wrench)
        first.put(wrench if first is self.wrench else contacts)
        second.put(wrench if second is self.wrench else contacts)
        msg = self.haptic.wait(lambda m: m.step == k, timeout=5.0)
        assert msg is not None, f"no HapticForce for step {k}"
        return msg

    def wait_mode(self, mode: int) -> None:
        """Wait until the service's status reports ``mode`` (the command has been applied)."""
        got = self.status.wait(lambda s: s.info.get("mode") == mode and s.state == "running", timeout=5.0)
        assert got is not None, f"the service never reported mode {mode}"

    def publish_state(self) -> None:
        self.state.put(CatheterState(p_W=to_array(P_W_NODES), quat_W=to_array(np.tile([0, 0, 0, 1.0], (N_NODES, 1))),
                                     radius=1e-3))


@pytest.fixture(scope="module")
def bus() -> Iterator[Bus]:
    endpoint = free_endpoint()
    sim_id = f"forces-{uuid.uuid4().hex[:8]}"
    session = open_session(listen=[endpoint])
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.forces", "--connect", endpoint, "--sim-id", sim_id,
         "--mode", "1", "--grouping", "0", "--threshold", "0", "--clusterization-factor", "1",
         "--log-level", "warning"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    b = Bus(session, sim_id)
    try:
        assert wait_alive(session, sim_id, "forces", timeout=20.0), "forces service never came up"
        b.wait_mode(1)  # a "running" status: setup() is done, subscriptions declared
        # the subscriptions may need a moment to reach us: send step 0 until it comes back,
        # with the catheter state applied (p_W at the tip)
        for _ in range(100):
            b.publish_state()
            b.wrench.put(BaseWrench(step=0, force_W=to_array(np.zeros(3)), torque_W=to_array(np.zeros(3))))
            b.contacts.put(ContactForces(n_nodes=N_NODES, node=to_array(NODE), point_W=to_array(np.zeros((4, 3))),
                                         normal_W=to_array(np.zeros((4, 3))), force_W=to_array(FORCE)))
            msg = b.haptic.wait(lambda m: m.step == 0, timeout=0.2)
            if msg is not None and np.allclose(msg.p_W.numpy(), P_W_NODES[-1]):
                break
        else:
            pytest.fail("the service never answered step 0 with the catheter state applied")
        b.haptic.drain()
        yield b
    finally:
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        session.close()
    assert proc.returncode == 0, err[-2000:]


def expected(mode: int, grouping: int = 0, base_W=None) -> tuple[np.ndarray, float]:
    """The rendered force and node computed here with the library (one force, or the resultant)."""
    out = handle_forces(NODE, FORCE, grouping_model=grouping, mode=mode, base_force=base_W, **SETTINGS)
    if len(out) == 1 and out[0].node is not None:
        return out[0].force, out[0].node
    return sum((a.force for a in out), np.zeros(3)), math.nan


def test_haptic_force_per_step_mode_switch_and_blend(bus: Bus) -> None:
    # --- mode 1: the tip cluster {9}, applied at node 9, each step echoing step and sim time
    f1, c1 = expected(1)
    np.testing.assert_array_equal(f1, [-1.0, 0.0, 0.2])  # by hand: the tip is its own cluster
    for k in range(1, 6):
        msg = bus.step(k)
        assert (msg.step, msg.sim_time, msg.mode, msg.grouping, msg.blending) == (k, k * DT, 1, 0, False)
        np.testing.assert_array_equal(msg.force_W.numpy(), f1)
        assert msg.node == c1 == 9.0
        np.testing.assert_allclose(msg.p_W.numpy(), [0.09, 0, 0])

    # --- grouping toggled from the gateway: mode 1 grouping 1 gives the same tip force here,
    # so instead switch mode to 3 (sum) and watch the blend from f1 to f3 over 50 ms = 5 steps
    bus.gateway_cmd.put(ForceHandlingCommand(mode=3))
    bus.wait_mode(3)
    f3, _ = expected(3)
    # by hand: cluster {2,3} has f_2 = (0,0.4,0), f_3 = (0,0.6,0.1); plus the tip (-1,0,0.2)
    assert f3[0] == pytest.approx(-1.0) and 0.4 < f3[1] < 0.6 and 0.2 < f3[2] < 0.3
    blend = [bus.step(k) for k in range(6, 13)]
    # the last publication before the switch was step 5 (t = 0.05 s): alpha = (t - 0.05) / 0.05
    for msg in blend:
        assert msg.mode == 3 and math.isnan(msg.node)
        alpha = min((msg.sim_time - 0.05) / 0.05, 1.0)
        np.testing.assert_allclose(msg.force_W.numpy(), f1 + alpha * (f3 - f1), atol=1e-9)
    ys = [m.force_W.numpy()[1] for m in blend]
    assert all(0.0 < y < f3[1] for y in ys[:4]), ys        # strictly between old (0) and new
    assert all(a < b for a, b in itertools.pairwise(ys[:5])), ys  # monotone up to completion
    assert [m.blending for m in blend[:4]] == [True] * 4
    assert not blend[-1].blending and not blend[-2].blending
    np.testing.assert_allclose(blend[-1].force_W.numpy(), f3, atol=1e-12)   # complete after 50 ms

    # --- cycle from the viewer: 3 -> 4, the base force; its reaction -base at node 0
    bus.viewer_cmd.put(ForceHandlingCommand(cycle_mode=True))
    bus.wait_mode(4)
    for k in range(13, 20):
        last = bus.step(k, base_W=(0.5, 0.0, -0.1))
    assert last.mode == 4 and not last.blending and last.node == 0.0
    np.testing.assert_allclose(last.force_W.numpy(), [-0.5, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(last.p_W.numpy(), [0, 0, 0])

    # --- contacts before the wrench of their step: the pairing still uses that step's wrench
    msg = bus.step(20, base_W=(0.7, 0.0, 0.0), wrench_first=False)
    np.testing.assert_allclose(msg.force_W.numpy(), [-0.7, 0.0, 0.0], atol=1e-12)
    msg = bus.step(21, base_W=(0.9, 0.0, 0.0), wrench_first=True)
    np.testing.assert_allclose(msg.force_W.numpy(), [-0.9, 0.0, 0.0], atol=1e-12)

    # --- contacts the library rejects (a node index >= n_nodes) still give one, zero, force
    msg = bus.step(22, node=np.array([2, 3, 3, 12], dtype=np.int32))
    assert msg is not None and math.isnan(msg.node)
    np.testing.assert_array_equal(msg.force_W.numpy(), np.zeros(3))
    assert np.isfinite(msg.p_W.numpy()).all()
    st = bus.status.wait(lambda s: s.info.get("bad_contacts") == 1.0, timeout=5.0)
    assert st is not None
    # the status carries |latest rendered force| (the launcher's status line) and the largest one
    assert st.info["haptic_force_N"] == 0.0
    assert st.info["max_haptic_force_N"] >= max(np.linalg.norm(f1), np.linalg.norm(f3), math.hypot(0.9, 0.0)) - 1e-12

    # --- exactly one HapticForce per ContactForces: nothing else arrived
    assert bus.haptic.wait(timeout=0.3) is None


def test_bad_command_is_ignored_and_counted(bus: Bus) -> None:
    bus.gateway_cmd.put(ForceHandlingCommand(mode=9))
    got = bus.status.wait(lambda s: s.info.get("ignored_commands", 0) >= 1, timeout=5.0)
    assert got is not None and got.info["mode"] == 4  # unchanged


def test_base_wrench_inside_the_contacts_needs_no_base_wrench_message(bus: Bus) -> None:
    bus.gateway_cmd.put(ForceHandlingCommand(mode=4))
    bus.wait_mode(4)
    assert bus.status.wait(lambda s: s.info.get("wrench_subscribed") == 1.0, timeout=5.0) is not None

    def carrying(k: int, base_W) -> HapticForce:
        bus.contacts.put(ContactForces(
            step=k, sim_time=k * DT, n_nodes=N_NODES, node=to_array(NODE), point_W=to_array(np.zeros((4, 3))),
            normal_W=to_array(np.zeros((4, 3))), force_W=to_array(FORCE),
            base_force_W=to_array(np.asarray(base_W, float)), base_torque_W=to_array(np.zeros(3))))
        msg = bus.haptic.wait(lambda m: m.step == k, timeout=5.0)
        assert msg is not None, f"no HapticForce for step {k}"
        return msg

    # mode 4 from the contacts alone: rendered at once (not held), -base at node 0
    msg = carrying(100, (0.25, 0.0, -0.05))
    assert msg.mode == 4 and msg.node == 0.0
    np.testing.assert_allclose(msg.force_W.numpy(), [-0.25, 0.0, 0.05], atol=1e-12)
    # ... and the service lets go of the BaseWrench stream
    assert bus.status.wait(lambda s: s.info.get("wrench_subscribed") == 0.0, timeout=5.0) is not None
    msg = carrying(101, (0.35, 0.0, 0.0))
    np.testing.assert_allclose(msg.force_W.numpy(), [-0.35, 0.0, 0.0], atol=1e-12)

    # contacts without it again (another producer): the subscription comes back and pairs as before
    # (a step whose BaseWrench went nowhere is held until the next step's contacts: no waiting on it)
    k = 102
    while True:
        bus.wrench.put(BaseWrench(step=k, sim_time=k * DT, force_W=to_array([0.45, 0.0, 0.0]),
                                  torque_W=to_array(np.zeros(3))))
        bus.contacts.put(ContactForces(step=k, sim_time=k * DT, n_nodes=N_NODES, node=to_array(NODE),
                                       point_W=to_array(np.zeros((4, 3))), normal_W=to_array(np.zeros((4, 3))),
                                       force_W=to_array(FORCE)))
        k += 1
        if bus.status.wait(lambda s: s.info.get("wrench_subscribed") == 1.0, timeout=0.1) is not None:
            break
        assert k < 200, "the BaseWrench subscription never came back"
    msg = bus.step(k + 1, base_W=(0.55, 0.0, 0.0), wrench_first=False)
    np.testing.assert_allclose(msg.force_W.numpy(), [-0.55, 0.0, 0.0], atol=1e-12)
    bus.haptic.drain()


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "services.cli", "forces", *args], capture_output=True, check=False,
                          text=True, timeout=30)


def test_cli_help_lists_the_overrides() -> None:
    proc = run_cli("--help")
    assert proc.returncode == 0
    for option in ("--mode", "--grouping", "--threshold", "--clusterization-factor", "--verbose", "--scene"):
        assert option in proc.stdout


def test_cli_rejects_a_bad_threshold_in_one_line() -> None:
    proc = run_cli("--threshold", "-1", "--listen", free_endpoint())
    assert proc.returncode == 2
    assert proc.stderr.strip() == "cathlab forces: --threshold -1.0: expected a number >= 0 (N)"


def test_cli_rejects_a_negative_clusterization_factor() -> None:
    proc = run_cli("--clusterization-factor", "-2", "--listen", free_endpoint())
    assert proc.returncode == 2
    assert proc.stderr.strip() == "cathlab forces: --clusterization-factor -2: expected an integer >= 0"
