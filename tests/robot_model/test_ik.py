"""IK: round trips, limits, velocity box, unreachable targets, drive-joint preference, singularities."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot_model import CatheterRobot, RobotModelError

TOL_P, TOL_R = 1e-6, 1e-5  # acceptance: m, rad


@pytest.fixture(scope="module")
def full() -> CatheterRobot:
    return CatheterRobot("full")


@pytest.fixture(scope="module")
def drive() -> CatheterRobot:
    return CatheterRobot("drive")


def pose_errors(robot: CatheterRobot, q: np.ndarray, target: pin.SE3) -> tuple[float, float]:
    """Independent of IKResult: FK again and compare."""
    X = robot.fk(q)
    return (float(np.linalg.norm(X.translation - target.translation)),
            float(np.linalg.norm(pin.log3(X.rotation.T @ target.rotation))))


def test_round_trip_1000_random_reachable_poses(full: CatheterRobot) -> None:
    rng = np.random.default_rng(2026)
    worst_p = worst_r = 0.0
    for _ in range(1000):
        target = full.fk(rng.uniform(full.lower, full.upper))
        res = full.ik(target, full.home_q(), restarts=30)
        assert full.within_limits(res.q)
        assert res.converged, (res, target)
        ep, er = pose_errors(full, res.q, target)
        worst_p, worst_r = max(worst_p, ep), max(worst_r, er)
    assert worst_p <= TOL_P and worst_r <= TOL_R


def test_round_trip_drive_robot(drive: CatheterRobot) -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = rng.uniform(drive.lower, drive.upper)
        res = drive.ik(drive.fk(q), drive.home_q())
        assert res.converged and drive.within_limits(res.q)
        assert abs(res.q[0] - q[0]) < 1e-9  # insertion is unique
        ep, er = pose_errors(drive, res.q, drive.fk(q))
        assert ep <= TOL_P and er <= TOL_R


def test_limits_never_violated_for_arbitrary_targets(full: CatheterRobot) -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        R = pin.exp3(rng.normal(size=3))
        target = pin.SE3(R, rng.uniform(-2.0, 2.0, size=3))
        res = full.ik(target, rng.uniform(full.lower, full.upper))
        assert full.within_limits(res.q), res.q
        assert np.all(np.isfinite(res.q))


def test_velocity_limit_respected_over_fast_sweep(full: CatheterRobot) -> None:
    dt = 1e-3
    q = full.home_q()
    X0 = full.fk(q)
    reasons = set()
    # target swept on a 0.15 m circle at 3 m/s with a spinning roll: far faster than the joints
    for k in range(300):
        a = 20.0 * k * dt
        p = X0.translation + 0.15 * np.array([np.sin(a), 1 - np.cos(a), 0.5 * np.sin(a)])
        target = pin.SE3(X0.rotation @ pin.exp3(np.array([8.0 * k * dt, 0, 0])), p)
        res = full.ik(target, q, dt=dt)
        assert np.all(np.abs(res.q - q) <= full.velocity_limit * dt + 1e-12)
        assert full.within_limits(res.q)
        reasons.add(res.clip_reason)
        q = res.q
    assert "velocity_limit" in reasons
    # then the target stops: the robot catches up within the velocity limits and converges
    for _ in range(3000):
        res = full.ik(target, q, dt=dt)
        assert np.all(np.abs(res.q - q) <= full.velocity_limit * dt + 1e-12)
        q = res.q
        if res.converged:
            break
    assert res.converged


@pytest.mark.parametrize("dp", [(0.05, 0.01, 0.0), (0.10, -0.02, 0.03), (0.45, 0.0, 0.02), (-0.03, 0.0, 0.0)])
def test_drive_unreachable_is_analytic_nearest(drive: CatheterRobot, dp) -> None:
    """Only x-translation and x-rotation exist: nearest pose = insertion clamped to the travel."""
    X0 = drive.fk(drive.home_q())
    target = pin.SE3(X0.rotation, X0.translation + np.array(dp))
    res = drive.ik(target, drive.home_q())
    ins = np.clip(dp[0], drive.lower[0], drive.upper[0])
    assert not res.converged
    assert res.clip_reason in ("unreachable", "joint_limit")
    assert res.q[0] == pytest.approx(ins, abs=1e-9)
    assert res.q[1] == pytest.approx(0.0, abs=1e-9)
    expected = np.hypot(dp[0] - ins, np.hypot(dp[1], dp[2]))
    assert res.position_error == pytest.approx(expected, abs=1e-9)
    if dp[0] > drive.upper[0] or dp[0] < drive.lower[0]:
        assert res.clip_reason == "joint_limit"


def test_full_unreachable_is_nearest_and_does_not_drift(full: CatheterRobot) -> None:
    X0 = full.fk(full.home_q())
    target = pin.SE3(X0.rotation, X0.translation + np.array([2.0, 0.5, 0.3]))  # far out of reach
    res = full.ik(target, full.home_q(), restarts=10)
    assert not res.converged and full.within_limits(res.q)
    scale = np.array([1, 1, 1, 0.1, 0.1, 0.1])

    def cost(q: np.ndarray) -> float:
        e = pin.log6(full.fk(q).actInv(target)).vector * scale
        return float(e @ e)

    # brute force: no random configuration within the limits is nearer (in the solver's metric)
    rng = np.random.default_rng(5)
    best_random = min(cost(rng.uniform(full.lower, full.upper)) for _ in range(20000))
    assert cost(res.q) <= best_random + 1e-12
    # calling again from the answer stays there: no drift of the pose, no worse cost
    # (with 7 joints the nearest pose may be reached along a valley of q, so compare poses)
    again = full.ik(target, res.q)
    assert not again.converged and cost(again.q) <= cost(res.q) + 1e-12
    drift = full.fk(again.q).actInv(full.fk(res.q))
    assert np.linalg.norm(drift.translation) < 1e-5 and np.linalg.norm(pin.log3(drift.rotation)) < 1e-4


def test_drive_joints_take_axial_motion(full: CatheterRobot) -> None:
    q0 = full.home_q()
    X0 = full.fk(q0)
    i_ins, i_roll = full.joint_index("insertion"), full.joint_index("roll")
    arm = [i for i in range(full.nq) if i not in (i_ins, i_roll)]
    push = full.ik(pin.SE3(X0.rotation, X0.translation + X0.rotation @ [0.02, 0, 0]), q0)
    assert push.converged
    assert push.q[i_ins] - q0[i_ins] == pytest.approx(0.02, rel=1e-2)
    assert np.max(np.abs(push.q[arm] - q0[arm])) < 2e-4
    twist = full.ik(pin.SE3(X0.rotation @ pin.exp3(np.array([np.radians(10), 0, 0])), X0.translation), q0)
    assert twist.converged
    assert twist.q[i_roll] - q0[i_roll] == pytest.approx(np.radians(10), rel=1e-3)
    assert np.max(np.abs(twist.q[arm] - q0[arm])) < 1e-6


@pytest.mark.parametrize("d", [1e-6, 1e-3, 0.02])
def test_an_increment_along_one_drive_axis_moves_that_joint_alone(full: CatheterRobot, d: float) -> None:
    """The operator's common increments (along the insertion axis, about the roll axis) are
    solved exactly by that joint alone in one step; the DLS, whose weights make the drive 1000x
    cheaper than the arm, gives the same pose and nearly the same joints."""
    q0 = full.home_q()
    q0[full.joint_index("insertion")] = 0.05  # mid-travel: a pull-back fits too
    X0 = full.fk(q0)
    i_ins, i_roll = full.joint_index("insertion"), full.joint_index("roll")
    arm = [i for i in range(full.nq) if i not in (i_ins, i_roll)]
    dls = CatheterRobot("full")
    dls._drive = ()  # the DLS alone, for comparison
    for sign in (1.0, -1.0):
        target = pin.SE3(X0.rotation, X0.translation + X0.rotation @ [sign * d, 0, 0])
        res = full.ik(target, q0)
        assert res.converged and res.iterations == 1
        assert np.array_equal(np.delete(res.q, i_ins), np.delete(q0, i_ins))  # nothing else moved
        assert res.q[i_ins] - q0[i_ins] == pytest.approx(sign * d, rel=1e-9)
        assert max(pose_errors(full, res.q, target)) < 1e-12
        ref = dls.ik(target, q0)
        assert ref.converged and max(pose_errors(dls, ref.q, target)) < TOL_P
        assert np.max(np.abs(ref.q[arm] - q0[arm])) < 1e-2 * d and ref.q[i_ins] == pytest.approx(res.q[i_ins], rel=1e-3)
        angle = sign * min(d * 10.0, 0.3)  # (rad)
        twist = pin.SE3(X0.rotation @ pin.exp3(np.array([angle, 0, 0])), X0.translation)
        res = full.ik(twist, q0)
        assert res.converged and res.iterations == 1
        assert np.array_equal(np.delete(res.q, i_roll), np.delete(q0, i_roll))
        assert res.q[i_roll] - q0[i_roll] == pytest.approx(angle, rel=1e-9)


def test_other_increments_and_the_velocity_limit_with_the_drive_path(full: CatheterRobot) -> None:
    q0 = full.home_q()
    q0[full.joint_index("insertion")] = 0.05
    X0 = full.fk(q0)
    i_ins = full.joint_index("insertion")
    # sideways: no drive joint can do it alone, the DLS moves the arm
    side = pin.SE3(X0.rotation, X0.translation + X0.rotation @ [0, 1e-3, 0])
    res = full.ik(side, q0)
    assert res.converged and max(pose_errors(full, res.q, side)) < TOL_P
    assert np.max(np.abs(np.delete(res.q - q0, i_ins))) > 1e-5
    # a 20 mm push in one 1 ms tick: the drive's step is cut to its velocity limit
    push = pin.SE3(X0.rotation, X0.translation + X0.rotation @ [0.02, 0, 0])
    res = full.ik(push, q0, dt=1e-3)
    assert res.clip_reason == "velocity_limit" and not res.converged
    assert res.q[i_ins] - q0[i_ins] == pytest.approx(full.velocity_limit[i_ins] * 1e-3, rel=1e-9)


def test_arm_takes_over_when_insertion_is_at_its_limit(full: CatheterRobot) -> None:
    q0 = full.home_q()  # insertion = 0 = lower limit
    X0 = full.fk(q0)
    pull = full.ik(pin.SE3(X0.rotation, X0.translation - X0.rotation @ [0.01, 0, 0]), q0)
    assert pull.converged
    ins = pull.q[full.joint_index("insertion")]
    assert 0.0 <= ins < 1e-3  # the 10 mm pull-back came from the arm


def test_robust_at_the_stretched_elbow_singularity(full: CatheterRobot) -> None:
    q_sing = np.zeros(full.nq)  # elbow_pitch = 0: arm stretched, Jacobian rank-deficient in the arm
    assert full.lower[full.joint_index("elbow_pitch")] == 0.0
    q_near = q_sing.copy()
    q_near[full.joint_index("elbow_pitch")] = 0.05
    q_near[full.joint_index("shoulder_pitch")] = -0.02
    target = full.fk(q_near)
    res = full.ik(target, q_sing)
    assert res.converged and full.within_limits(res.q)
    # a target pushed outward from the stretched arm, with the drive at its end of travel
    q_far = q_sing.copy()
    q_far[full.joint_index("insertion")] = full.upper[full.joint_index("insertion")]
    X = full.fk(q_far)
    beyond = pin.SE3(X.rotation, X.translation + X.rotation @ [0.05, 0, 0])
    res = full.ik(beyond, q_far)
    assert np.all(np.isfinite(res.q)) and full.within_limits(res.q)
    assert not res.converged
    assert res.position_error <= 0.05 + 1e-9


def test_warm_start_small_increment_needs_few_iterations(full: CatheterRobot) -> None:
    q = full.home_q()
    X = full.fk(q)
    target = pin.SE3(X.rotation @ pin.exp3(np.radians([1.0, 0, 0])), X.translation + [1e-3, 0, 0])
    res = full.ik(target, q)
    assert res.converged and res.iterations <= 4


@pytest.mark.parametrize("call", [
    lambda r: r.ik(pin.SE3.Identity(), np.zeros(3)),
    lambda r: r.ik(pin.SE3.Identity(), np.full(7, np.nan)),
    lambda r: r.ik(pin.SE3.Identity(), r.home_q(), dt=0.0),
    lambda r: r.ik(np.eye(4), r.home_q()),
    lambda r: r.fk([0.0, 1.0]),
])
def test_bad_arguments_raise(full: CatheterRobot, call) -> None:
    with pytest.raises(RobotModelError):
        call(full)
