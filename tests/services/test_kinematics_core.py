"""The kinematics service's transport-free core: integration, IK per tick, clipping, messages."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from protocol import GripperPose, JointState, decode, encode, to_array
from robot_model import CatheterRobot
from services._kinematics_core import JointNameError, KinematicsCore, scene_home_pose


@pytest.fixture()
def core() -> KinematicsCore:
    return KinematicsCore(CatheterRobot("full"), dt=1e-3)


def test_increments_integrate_in_world_frame_about_gripper(core: KinematicsCore) -> None:
    X0 = core.X_W_target
    core.apply_increment(np.array([1e-3, 2e-3, 0.0]), np.array([0.0, 0.0, 0.1]))
    core.apply_increment(np.array([1e-3, 0.0, 0.0]), np.array([0.0, 0.0, 0.1]))
    np.testing.assert_allclose(core.X_W_target.translation, X0.translation + [2e-3, 2e-3, 0.0], atol=1e-15)
    c, s = np.cos(0.2), np.sin(0.2)
    np.testing.assert_allclose(core.X_W_target.rotation, np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ X0.rotation,
                               atol=1e-14)
    assert not core.apply_increment(np.array([np.nan, 0, 0]), np.zeros(3))


def test_small_increment_tracked_in_one_tick(core: KinematicsCore) -> None:
    core.apply_increment(np.array([1e-4, 0.0, 0.0]), np.zeros(3))  # 0.1 mm < 0.15 m/s * 1 ms
    res = core.solve()
    assert res.converged and not core.last.clipped
    np.testing.assert_allclose(core.robot.fk(core.q).translation, core.X_W_target.translation, atol=1e-8)
    np.testing.assert_allclose(core.dq[core.robot.joint_index("insertion")], 0.1, rtol=1e-2)  # m/s


def test_settled_target_skips_the_ik_and_holds_the_joints(core: KinematicsCore) -> None:
    core.apply_increment(np.array([1e-4, 0.0, 0.0]), np.zeros(3))
    assert core.solve().converged and core.settled
    q = core.q.copy()
    calls = []
    real_ik = core.robot.ik
    core.robot.ik = lambda *a, **k: calls.append(1) or real_ik(*a, **k)  # type: ignore[method-assign]
    core.apply_increment(np.zeros(3), np.zeros(3))  # a held stylus: zero increments
    for _ in range(5):
        core.solve()
    assert calls == [] and np.array_equal(core.q, q) and not np.any(core.dq)
    # the skipped solves answer what a solve would: the joints already reach the target
    np.testing.assert_allclose(real_ik(core.X_W_target, q, core.dt, params=core.ik_params).q, q, atol=1e-12)
    core.apply_increment(np.array([1e-4, 0.0, 0.0]), np.zeros(3))  # a motion solves again
    core.solve()
    assert calls == [1]
    assert core.robot.fk(core.q).translation[0] == pytest.approx(core.X_W_target.translation[0], abs=1e-8)


def test_velocity_limited_target_is_kept_and_reached_later(core: KinematicsCore) -> None:
    core.apply_increment(np.array([5e-3, 0.0, 0.0]), np.zeros(3))  # 5 mm at 0.15 m/s: >= 34 ticks
    target = core.X_W_target
    ticks = 0
    while True:
        res = core.solve()
        ticks += 1
        assert np.all(np.abs(core.dq) <= core.robot.velocity_limit + 1e-9)
        if res.converged:
            break
        assert core.last == type(core.last)(True, "velocity_limit")
        assert core.X_W_target is target  # not pulled back
    assert ticks >= 34


def test_unreachable_target_is_pulled_back(core: KinematicsCore) -> None:
    robot = CatheterRobot("drive")
    core = KinematicsCore(robot, dt=1e-3)
    core.apply_increment(np.array([0.0, 0.01, 0.0]), np.zeros(3))  # sideways: a drive cannot
    core.solve()
    assert core.last.clipped and core.last.reason == "unreachable"
    np.testing.assert_allclose(core.X_W_target.homogeneous, robot.fk(core.q).homogeneous, atol=1e-12)
    core.apply_increment(np.array([1e-4, 0.0, 0.0]), np.zeros(3))  # moving along the axis works at once
    assert core.solve().converged


def test_messages_round_trip_and_fk(core: KinematicsCore) -> None:
    core.apply_increment(np.array([1e-4, 0, 0]), np.radians([0.05, 0, 0]))
    core.solve()
    js = decode(encode(core.joint_command(step=7, sim_time=0.007)), JointState)
    assert js.commanded and js.step == 7 and js.names == list(core.robot.joint_names)
    np.testing.assert_array_equal(js.q.numpy(), core.q)
    pose = decode(encode(core.gripper_pose(core.q, step=7, sim_time=0.007)), GripperPose)
    X = core.robot.fk(core.q)
    np.testing.assert_allclose(pose.p_W.numpy(), X.translation, atol=0)
    quat = pose.quat_W.numpy()
    R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
    np.testing.assert_allclose(R, X.rotation, atol=1e-15)


def test_actual_joints_by_name(core: KinematicsCore) -> None:
    core.set_actual(JointState(names=["insertion", "roll"], q=to_array(np.array([0.05, 0.3])),
                               dq=to_array(np.zeros(2)), commanded=False))
    assert core.q_actual[core.robot.joint_index("insertion")] == 0.05
    assert core.q_actual[core.robot.joint_index("roll")] == 0.3
    arm = core.robot.joint_index("elbow_pitch")
    assert core.q_actual[arm] == core.q[arm]
    with pytest.raises(JointNameError, match="'wheel'"):
        core.set_actual(JointState(names=["wheel"], q=to_array(np.zeros(1)), dq=to_array(np.zeros(1)),
                                   commanded=False))


class _Cath:
    length_mm = 200.0


class _VesselCfg:
    def __init__(self, builtin, position_mm=(0.0, 0.0, 0.0), rotation_deg=(0.0, 0.0, 0.0)):
        self.builtin, self.file, self.unit = builtin, None, "mm"
        self.position_mm, self.rotation_deg = position_mm, rotation_deg


class _Scene:
    def __init__(self, vessel):
        self.catheter, self.vessel, self.path = _Cath(), vessel, None


def test_scene_home_pose_without_vessel_is_origin() -> None:
    X, how = scene_home_pose(_Scene(_VesselCfg(None)))
    np.testing.assert_allclose(X.homogeneous, np.eye(4), atol=0)
    assert "no vessel" in how


def test_scene_home_pose_puts_catheter_tip_at_posed_inlet() -> None:
    """Built-in 'curved': inlet at the origin along +X (mesh frame); the scene turns it 90 deg
    about Z and shifts it by (10, 20, 30) mm, so the catheter base sits 200 mm back along +Y."""
    X, _ = scene_home_pose(_Scene(_VesselCfg("curved", (10.0, 20.0, 30.0), (0.0, 0.0, 90.0))))
    L = 0.2 + 1e-6
    np.testing.assert_allclose(X.translation, [0.010, 0.020 - L, 0.030], atol=1e-9)
    np.testing.assert_allclose(X.rotation[:, 0], [0.0, 1.0, 0.0], atol=1e-12)


def test_home_pose_is_where_the_physics_puts_the_catheter_base(tmp_path) -> None:
    """A real scene with a posed vessel: sim_core.Simulation.from_scene's initial gripper pose == ours."""
    from pathlib import Path

    from sim_core.scene import load_scene
    from sim_core.simulation import Simulation

    text = (Path(__file__).resolve().parents[2] / "scenes" / "default.toml").read_text()
    text = text.replace("position_mm = [0.0, 0.0, 0.0]", "position_mm = [10.0, -20.0, 30.0]")
    text = text.replace("rotation_deg = [0.0, 0.0, 0.0]", "rotation_deg = [17.0, -29.0, 57.0]")
    assert "17.0, -29.0" in text and "-20.0, 30.0" in text
    (tmp_path / "posed.toml").write_text(text)
    scene = load_scene(tmp_path / "posed.toml")
    X, _ = scene_home_pose(scene)
    p_sim, quat_sim = Simulation.from_scene(scene).gripper_pose()
    assert np.linalg.norm(p_sim) > 0.05  # the pose really moved the inlet
    np.testing.assert_allclose(X.translation, p_sim, atol=1e-12)
    quat = pin.Quaternion(X.rotation).coeffs()
    assert min(np.abs(quat - quat_sim).max(), np.abs(quat + quat_sim).max()) < 1e-12
