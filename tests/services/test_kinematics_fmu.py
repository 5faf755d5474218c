"""Three processes on loopback: this test (gateway), kinematics --joint-feedback fmu, and the
shipped catheter-drive FMU participant. The GripperPose of step j must be FK of the FMU's
fmu/joint_state of step j, and the drive must lag the command (second-order dynamics)."""
from __future__ import annotations

import os
import subprocess
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import msgspec
import numpy as np
import pytest
from test_kinematics_service import (
    MSG_TIMEOUT_S,
    REPO,
    START_TIMEOUT_S,
    Bus,
    command,
    pose_of,
    start_service,
    stop_service,
    wait_running,
)

from protocol import GripperPose, JointState, OperatorCommand
from robot_model import CatheterRobot
from services._kinematics_core import scene_home_pose
from sim_core.scene import load_scene

FMU = REPO / "build" / "fmus" / "catheter_drive.fmu"
MAP = REPO / "services" / "fmus" / "catheter_drive.map.toml"


def start_fmu(bus: Bus, clock: str) -> subprocess.Popen:
    assert FMU.is_file(), f"{FMU} missing: run `make build` (or `python -m services.build`)"
    cmd = [sys.executable, "-m", "services.fmu", str(FMU), "--map", str(MAP), "--connect", bus.endpoint,
           "--sim-id", bus.sim_id, "--clock", clock, "--log-level", "warning"]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


@contextmanager
def kinematics_with_fmu(bus: Bus, clock: str) -> Iterator[subprocess.Popen]:
    """kinematics ``--robot drive --joint-feedback fmu`` and the drive FMU, both on ``clock``; yields
    the kinematics process. Both are stopped and the bus closed at the end; after a clean body both
    must have exited 0."""
    kin = start_service(bus, "--clock", clock, "--robot", "drive", "--joint-feedback", "fmu")
    fmu = start_fmu(bus, clock)
    try:
        yield kin
    finally:
        code_k, err_k = stop_service(kin)
        code_f, err_f = stop_service(fmu)
        bus.close()
    assert code_k == 0, err_k[-2000:]
    assert code_f == 0, err_f[-2000:]


def test_gripper_pose_follows_the_drive_fmu() -> None:
    bus = Bus(f"kfmu{uuid.uuid4().hex[:8]}")
    drive = CatheterRobot.placed_for(scene_home_pose(load_scene(None))[0], "drive")
    poses, actual = bus.sub("kinematics", "gripper_pose", GripperPose), bus.sub("fmu", "joint_state", JointState)
    cmds, status = bus.sub("kinematics", "joint_command", JointState), bus.status()
    cmd_pub = bus.pub("gateway", "operator_command", OperatorCommand)
    with kinematics_with_fmu(bus, "lockstep") as kin:
        wait_running(bus, status, kin)
        # the FMU is up once it answers kinematics' home command (republished when it comes alive)
        assert actual.wait(lambda m: m.step == 0, timeout=START_TIMEOUT_S) is not None, "FMU never answered"
        poses.drain(), actual.drain(), cmds.drain()
        x_cmd = x_act = 0.0
        for step in range(1, 61):
            cmd_pub.put(command(step, [1e-4, 0.0, 0.0]))   # 0.1 m/s commanded insertion speed
            js = actual.wait(lambda m, s=step: m.step == s, timeout=MSG_TIMEOUT_S)
            gp = poses.wait(lambda m, s=step: m.step == s, timeout=MSG_TIMEOUT_S)
            jc = cmds.wait(lambda m, s=step: m.step == s, timeout=MSG_TIMEOUT_S)
            assert js is not None and gp is not None and jc is not None, f"chain broke at step {step}"
            assert not js.commanded and js.names == ["insertion", "roll"]
            p, quat = pose_of(drive, js.q.numpy())
            np.testing.assert_allclose(gp.p_W.numpy(), p, atol=1e-12)
            np.testing.assert_allclose(gp.quat_W.numpy(), quat, atol=1e-12)
            x_cmd, x_act = jc.q.numpy()[0], js.q.numpy()[0]
            assert x_act <= x_cmd + 1e-12
        assert x_cmd == pytest.approx(60 * 1e-4, abs=1e-9)
        assert 0.0 < x_act < x_cmd   # the drive follows, with a lag
        assert poses.drain() == []   # exactly one pose per step


def test_realtime_pose_carries_the_trace_of_the_drive_state_it_comes_from() -> None:
    """Realtime, commands at ~1 kHz: each GripperPose is FK of a new fmu/joint_state and carries that
    JointState's trace stamp, not the newest command's (the drive has not answered that one yet)."""
    bus = Bus(f"kfmur{uuid.uuid4().hex[:8]}")
    poses, actual = bus.sub("kinematics", "gripper_pose", GripperPose), bus.sub("fmu", "joint_state", JointState)
    status = bus.status()
    cmd_pub = bus.pub("gateway", "operator_command", OperatorCommand)
    with kinematics_with_fmu(bus, "realtime") as kin:
        wait_running(bus, status, kin)
        assert actual.wait(timeout=START_TIMEOUT_S) is not None, "FMU never published"
        got: list[GripperPose] = []
        step = 0
        while len(got) < 200:
            assert step < 40000, f"only {len(got)} traced poses after {step} commands"
            for _ in range(4):  # bursts: commands come faster than the drive answers them
                step += 1
                cmd_pub.put(msgspec.structs.replace(command(step, [1e-5, 0.0, 0.0]), trace_ns=1_000_000 + step))
            msg = poses.wait(timeout=0.001)
            if msg is not None and msg.trace_ns:
                got.append(msg)
        published: dict[int, int] = {}  # trace -> when the drive first published a state carrying it
        for m in actual.drain():
            published[m.trace_ns] = min(published.get(m.trace_ns, m.stamp_ns), m.stamp_ns)
        got += [m for m in poses.drain() if m.trace_ns]
    # every traced pose answers a drive state published before it (same host: CLOCK_MONOTONIC
    # stamps); a delivery this test missed may leave a few out
    answered = sum(published.get(m.trace_ns, m.stamp_ns) < m.stamp_ns for m in got)
    assert answered >= 0.95 * len(got), (answered, len(got))
