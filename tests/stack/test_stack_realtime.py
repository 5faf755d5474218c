"""The running stack in realtime (real processes on loopback): a physics crash, the real C client.

Issue 8, tests 5 and 7.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import GripperPose, RenderedForce, ServiceStatus, keys
from services.runtime import Subscriber, open_session
from tests.stack.harness import StackRun, trajectory_csv, wait_until

pytestmark = pytest.mark.timeout(300)

#: forces in mode 4 (base force: never zero while the catheter hangs from the gripper);
#: physics restarted when it dies.
STACK = '[services.forces]\nargs = ["--mode", "4"]\n[services.physics]\nrestart = true\n'


def test_physics_killed_device_force_zero_within_100ms(tmp_path: Path) -> None:
    traj = trajectory_csv([(0.0, 0, 0, 0, 1), (60.0, 0, 0, -600, 1)])   # slow push, clutch held
    run = StackRun(tmp_path, trajectory=traj, clock="realtime", duration=60, args=["--no-fmu"],
                   stack_toml=STACK, record=False)
    try:
        run.wait_started()
        session = open_session(connect=[run.endpoint()])
        try:
            rendered = Subscriber(session, keys.topic(run.sim_id, "gateway", "rendered_force"), RenderedForce,
                                  keep=100000)
            assert rendered.wait(lambda m: np.linalg.norm(m.force_D.numpy()) > 1e-4, timeout=30), \
                "no force was rendered before the crash"
            t_kill = time.monotonic_ns()
            os.kill(run.pids()["physics"], signal.SIGKILL)
            zero = rendered.wait(lambda m: m.stamp_ns > t_kill and not np.any(m.force_D.numpy()), timeout=5)
            assert zero is not None, "the device force never reached zero"
            assert (zero.stamp_ns - t_kill) * 1e-9 <= 0.100
            wait_until(lambda: "service 'physics' exited" in run.stderr(), 10, "the launcher to report the crash")
            assert "restarting" in run.stderr()
        finally:
            session.close()
    finally:
        run.stop()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_real_c_client_drives_the_stack(tmp_path: Path) -> None:
    from haptic_gateway.build_client import build

    binary = build(out_dir=tmp_path / "client")
    port = free_udp_port()
    run = StackRun(tmp_path, clock="realtime", duration=60, record=False, args=["--no-fmu", "--device", "openhaptics-udp"],
                   stack_toml=STACK + f'[services.gateway]\nargs = ["--udp-port", "{port}"]\n')
    traj = tmp_path / "hd_traj.csv"
    # clutch pressed at rest and held 1 s before the stylus moves (a gateway descheduled across the
    # press would otherwise drop the motion between its last released and first clutched sample),
    # then pushed 20 mm along -Z_D over 1 s, then held
    traj.write_text(trajectory_csv([(0.0, 0, 0, 0, 0), (1.0, 0, 0, 0, 1), (2.0, 0, 0, 0, 1), (3.0, 0, 0, -20, 1),
                                    (30.0, 0, 0, -20, 1)]))
    log = tmp_path / "hd_forces.csv"
    client = None
    try:
        run.wait_started()
        session = open_session(connect=[run.endpoint()])
        poses = Subscriber(session, keys.topic(run.sim_id, "kinematics", "gripper_pose"), GripperPose, keep=100000)
        physics = Subscriber(session, keys.status(run.sim_id, "physics"), ServiceStatus)
        first = poses.wait(timeout=10)
        assert first is not None
        x0 = first.p_W.numpy()[0]
        client = subprocess.Popen([str(binary), "--port", str(port), "--rate", "1000"],
                                  env={**os.environ, "CATHLAB_MOCK_HD_TRAJECTORY": str(traj),
                                       "CATHLAB_MOCK_HD_FORCE_LOG": str(log)},
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        moved = poses.wait(lambda p: p.p_W.numpy()[0] - x0 > 0.999e-3, timeout=40)
        assert moved is not None, "the C client's stylus push never moved the gripper by 1 mm"

        def rendered() -> np.ndarray:
            text = log.read_text() if log.exists() else ""
            # whole lines only: the client may be writing the last one
            rows = [list(map(float, ln.split(","))) for ln in text.split("\n")[:-1] if ln.count(",") == 3]
            return np.array(rows).reshape(-1, 4)
        wait_until(lambda: len(r := rendered()) > 100 and np.abs(r[-1, 1:]).max() > 1e-4, 10,
                   "the mock HD device to render the simulation's force")
        # where the physics' input latency goes: the device sample behind a step's pose is older
        # than that pose's arrival at the physics, step by step, so in the medians too
        status = physics.wait(lambda m: "pose_wait_median_ms" in m.info, timeout=10)
        assert status is not None, "no pose_wait figures in the physics' status"
        assert 0.0 <= status.info["pose_wait_median_ms"] <= status.info["input_age_median_ms"]
        session.close()
    finally:
        if client is not None:
            client.send_signal(signal.SIGINT)
            client.communicate(timeout=5)
        run.stop()
    final = poses.latest
    assert final is not None and final.p_W.numpy()[0] - x0 == pytest.approx(1e-3, rel=0.02)
