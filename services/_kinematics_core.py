"""Transport-free logic of the kinematics service: target integration, IK, clipping, messages.

`KinematicsCore` owns the robot's commanded joint state and the target gripper pose. The
service wires it to the bus; tests drive it directly.

Target integration (world frame W, about the gripper position, as `OperatorCommand` says):

    p_W_target  <- p_W_target + dp_W
    R_W_target  <- exp(drot_W) R_W_target

Anti-windup: when the IK cannot reach the target because of reachability or a position
limit (not merely the per-tick velocity limit), the target is pulled back onto the pose
the robot reached, so pushing further out has no effect and moving back responds at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from protocol import GripperPose, JointState, OperatorCommand, to_array
from robot_model import CatheterRobot, IKParams, IKResult, home_gripper_pose

#: Tracking solver settings: a tick continues where the previous one stopped.
TRACKING_IK = IKParams(max_iters=30)


class JointNameError(ValueError):
    """A JointState names no joint of the robot (wrong FMU mapping)."""


@dataclass(frozen=True)
class Clip:
    """Whether the target of a step was clipped, and why ("" when not)."""

    clipped: bool = False
    reason: str = ""


class KinematicsCore:
    """Commanded joints + target pose of one robot; every method writes only this state.

    Args:
        robot: the (placed) robot.
        dt: time per solve, s: the velocity limit allows |dq| <= velocity_limit * dt per solve.
        ik_params: solver settings.

    Attributes:
        q: commanded joints (n,), m / rad.
        dq: commanded joint velocities (n,), (q_k - q_{k-1}) / dt.
        q_actual: last joint state given by the drive (FMU) or, without feedback, q.
        X_W_target: target gripper pose.
        last: clipping of the last solve.
        settled: the last solve reached the target and the target has not moved since: the next
            solve would return the same joints, so `solve` skips the IK (a held stylus costs nothing).
    """

    def __init__(self, robot: CatheterRobot, dt: float, ik_params: IKParams = TRACKING_IK) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt={dt!r} s must be a positive time step")
        self.robot, self.dt, self.ik_params = robot, dt, ik_params
        self.names = list(robot.joint_names)
        self.q = robot.home_q()
        self.dq = np.zeros(robot.nq)
        self.q_actual = self.q.copy()
        self.X_W_target = robot.fk(self.q)
        self.last = Clip()
        self.last_result: IKResult | None = None
        self.settled = False

    def reset(self) -> None:
        """Back to the home configuration, zero velocity, target = home gripper pose."""
        self.q = self.robot.home_q()
        self.dq[:] = 0.0
        self.q_actual[:] = self.q
        self.X_W_target = self.robot.fk(self.q)
        self.last = Clip()
        self.last_result = None
        self.settled = False

    def apply_increment(self, dp_W: np.ndarray, drot_W: np.ndarray) -> bool:
        """Add an operator increment (m, rad rotation vector) to the target; False if not finite."""
        values = [*dp_W.tolist(), *drot_W.tolist()]  # plain floats: ~10x cheaper than numpy reductions on 3 values
        if not all(map(math.isfinite, values)):
            return False
        if not any(values):
            return True  # a zero increment (clutch held, stylus still) leaves the target as it is
        self.settled = False
        R = self.X_W_target.rotation
        if any(values[3:]):  # (a pure translation, the common increment, keeps R: exp3(0) = I)
            R = pin.exp3(np.asarray(drot_W, float)) @ R
        self.X_W_target = pin.SE3(R, self.X_W_target.translation + dp_W)
        return True

    def apply_command(self, msg: OperatorCommand) -> bool:
        """`apply_increment` from an OperatorCommand."""
        return self.apply_increment(msg.dp_W.numpy(), msg.drot_W.numpy())

    def solve(self) -> IKResult:
        """One tick: IK from the last commanded joints towards the target, velocity-limited.
        When `settled`, the joints stay and the velocity is zero (the last result is returned)."""
        if self.settled and self.last_result is not None:
            self.dq[:] = 0.0
            return self.last_result
        res = self.robot.ik(self.X_W_target, self.q, self.dt, params=self.ik_params)
        np.subtract(res.q, self.q, out=self.dq)
        self.dq /= self.dt
        self.q = res.q
        if not res.converged and res.clip_reason != "velocity_limit":
            self.X_W_target = self.robot.fk(self.q)  # anti-windup
        self.last = Clip(not res.converged, res.clip_reason)
        self.last_result = res
        self.settled = bool(res.converged)
        return res

    def set_actual(self, msg: JointState) -> None:
        """Take the drive's actual joints by name; joints it does not carry keep the command.

        Raises:
            JointNameError: a name is not a joint of the robot, or lengths disagree.
        """
        q = msg.q.numpy()
        if len(msg.names) != q.shape[0]:
            raise JointNameError(f"fmu/joint_state: {len(msg.names)} names for {q.shape[0]} values")
        self.q_actual[:] = self.q
        for name, value in zip(msg.names, q):
            try:
                self.q_actual[self.names.index(name)] = value
            except ValueError:
                raise JointNameError(
                    f"fmu/joint_state: joint {name!r} is not a joint of {self.robot.name} "
                    f"({', '.join(self.names)})") from None

    def joint_command(self, step: int, sim_time: float) -> JointState:
        """The commanded joints as a JointState (commanded=True)."""
        return JointState(step=step, sim_time=sim_time, names=self.names, q=to_array(self.q.copy()),
                          dq=to_array(self.dq.copy()), commanded=True)

    def gripper_pose(self, q: np.ndarray, step: int, sim_time: float, clip: Clip | None = None) -> GripperPose:
        """GripperPose from FK of q (m / rad), with the clipping `clip` (default: the last solve)."""
        clip = self.last if clip is None else clip
        X = self.robot.fk(q)
        return GripperPose(step=step, sim_time=sim_time, p_W=to_array(X.translation.copy()),
                           quat_W=to_array(pin.Quaternion(X.rotation).coeffs().copy()),
                           target_clipped=clip.clipped, clip_reason=clip.reason)


#: m: like sim_core.Simulation, the catheter tip starts this far before the vessel inlet plane.
INLET_CLEARANCE = 1e-6


def scene_home_pose(scene: object) -> tuple[pin.SE3, str]:
    """Where the physics puts the catheter base at start: the catheter tip at the vessel's
    insertion point (less `INLET_CLEARANCE`), the catheter along its insertion direction.

    Returns (X_W_gripper_home, how): `how` says where the numbers came from. Without a
    vessel in the scene: the origin, +X along world +X (the physics' no-vessel convention).

    Raises:
        sim_core.vessel.VesselError: the scene names a vessel that cannot be loaded.
    """
    length = float(scene.catheter.length_mm) * 1e-3  # type: ignore[attr-defined]
    vessel = scene_vessel(scene)
    if vessel is None:
        return pin.SE3.Identity(), "no vessel in the scene: gripper at the origin"
    p, d = np.asarray(vessel.insertion_point, np.float64), np.asarray(vessel.insertion_direction, np.float64)
    return home_gripper_pose(p, d, length + INLET_CLEARANCE), f"vessel {vessel.name} insertion point"


def scene_vessel(scene: object) -> Any:
    """The scene's posed vessel (`sim_core.vessel.vessel_from_scene`, shared with the physics)."""
    from sim_core.vessel import vessel_from_scene

    return vessel_from_scene(scene)
