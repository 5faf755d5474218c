"""``cathlab kinematics``: the robot in the loop — operator increments -> IK -> joints -> gripper pose.

Subscribes:
    ``gateway/operator_command`` (OperatorCommand) — gripper increments, world frame.
    ``fmu/joint_state`` (JointState, actual) — only with ``--joint-feedback fmu``.
    ``viewer/control`` (SimControl) — ``reset`` returns the robot and the target to home.
Publishes:
    ``kinematics/joint_command`` (JointState, commanded=True) — the IK solution.
    ``kinematics/gripper_pose`` (GripperPose) — FK of the joint state the service was given
    (the FMU's actual joints, or its own commands without feedback), with ``target_clipped`` /
    ``clip_reason`` when the velocity limit, a joint limit or the workspace clipped the target.
    ``kinematics/status`` (ServiceStatus) with ``info``: ik_us_median, ik_iterations_median,
    clipped_fraction, solves, bad_inputs.

Clocks:
    ``lockstep``: one JointState and one GripperPose per OperatorCommand, both echoing its
    ``step`` (with FMU feedback the GripperPose is published per ``fmu/joint_state``, echoing
    that step). A repeated OperatorCommand step is answered again, not integrated twice.
    Velocity limits use the scene's physics dt.
    ``realtime``: increments are composed into the target as they arrive; the service ticks at
    ``--rate`` Hz, each tick solving once and publishing one JointState and one GripperPose
    (``step`` = that of the latest OperatorCommand). An arriving OperatorCommand (with FMU
    feedback: an arriving JointState) brings the next tick forward to its arrival, at most once
    per half period (`Service.rate_loop` ``wake_on``): the ticks fall in phase with that stream. With FMU feedback the tick publishes the
    GripperPose only when a new ``fmu/joint_state`` arrived since the last one, carrying that
    JointState's ``trace_ns`` (the command the drive's state answers). Velocity
    limits use the time since the previous tick, at most 1/rate.
At start (both clocks) the home JointState and GripperPose are published with ``step=0``;
until the first OperatorCommand, both are published again (step 0) whenever a service's
liveliness token appears (late joiners — the physics, the FMU — get the home state).
"""
from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections import deque
from pathlib import Path

from typing import TypeVar

import msgspec
import numpy as np

from protocol import GripperPose, JointState, Message, OperatorCommand, SimControl
from robot_model import CatheterRobot, RobotModelError
from services._kinematics_core import (
    Clip,
    JointNameError,
    KinematicsCore,
    scene_home_pose,
)
from services.runtime import LatencyWindow, LivelinessWatcher, Service, add_runtime_args

_ZERO3 = np.zeros(3)

M = TypeVar("M", bound=Message)


class KinematicsService(Service):
    """The kinematics process.

    Subscribes ``gateway/operator_command`` (OperatorCommand), ``viewer/control`` (SimControl)
    and, with ``--joint-feedback fmu``, ``fmu/joint_state`` (JointState). Publishes ``kinematics/joint_command`` (JointState,
    commanded=True) and ``kinematics/gripper_pose`` (GripperPose). Clocks: module docstring.
    Callbacks run on Zenoh threads; one lock guards the core (target, joints) and publication.
    """

    name = "kinematics"

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__(args)
        self.robot_arg: str = args.robot
        self.rate_hz: float = args.rate
        self.feedback: str = args.joint_feedback
        self._lock = threading.Lock()
        self._step = 0                 # step of the latest OperatorCommand
        self._trace_ns = 0             # its trace stamp (end-to-end latency)
        self._actual_new = False       # realtime + fmu: a JointState arrived since the last pose
        self._actual_trace_ns = 0      # the trace stamp that JointState carried
        self._sim_time = 0.0
        self._clips: dict[int, Clip] = {}   # lockstep + fmu: clip of each commanded step
        self._ik_us: deque[float] = deque(maxlen=1000)
        self._ik_iters: deque[int] = deque(maxlen=1000)
        self._solves = self._clipped = 0
        self._commanded = False        # True once the first OperatorCommand was solved
        self._watcher: LivelinessWatcher | None = None
        self._warned: dict[str, float] = {}
        self._bad_inputs = 0
        self._command_age = LatencyWindow()  # realtime: the newest command's device sample, at its tick
        self._aged_trace = 0

    # -- declaration ---------------------------------------------------------------
    def setup(self) -> None:
        X_W_home, how = scene_home_pose(self.scene)
        self.robot = CatheterRobot.placed_for(X_W_home, self.robot_arg)
        dt = float(self.scene.simulation.dt) if self.clock == "lockstep" else 1.0 / self.rate_hz
        self.core = KinematicsCore(self.robot, dt)
        self.log.info("robot %s (%d joints) placed for home gripper at %s [%s]; dt %.4g s",
                      self.robot.name, self.robot.nq, np.round(X_W_home.translation, 6).tolist(), how, dt)
        self.pub_joints = self.publisher("joint_command", JointState, qos="realtime")
        self.pub_pose = self.publisher("gripper_pose", GripperPose, qos="realtime")
        # realtime: the inputs are taken in the tick's thread (see Service.poll_inputs)
        polled = self.clock == "realtime"
        self._inputs = [self.subscribe("gateway", "operator_command", OperatorCommand, self.on_command,
                                       qos="realtime", polled=polled)]
        if self.feedback == "fmu":
            self._inputs.append(self.subscribe("fmu", "joint_state", JointState, self.on_joint_state,
                                               qos="realtime", polled=polled))
        self.subscribe("viewer", "control", SimControl, self.on_control, qos="control")
        with self._lock:
            self.pub_joints.put(self.core.joint_command(step=0, sim_time=0.0))
            self.pub_pose.put(self.core.gripper_pose(self.core.q, step=0, sim_time=0.0))
        # late joiners: until the first command, every service that comes alive gets the home pose
        assert self.session is not None  # open during setup
        self._watcher = LivelinessWatcher(self.session, self.sim_id, on_change=self._on_peer)

    def teardown(self) -> None:
        if self._watcher is not None:
            self._watcher.close()

    def _on_peer(self, service: str, alive: bool) -> None:
        with self._lock:
            if alive and not self._commanded:
                self._republish(0, 0.0)

    # -- inputs (Zenoh threads) ------------------------------------------------------
    def on_command(self, msg: OperatorCommand) -> None:
        """Compose the increment into the target; lockstep: solve and publish now."""
        dp, drot = msg.dp_W.numpy(), msg.drot_W.numpy()
        if not all(map(math.isfinite, [*dp.tolist(), *drot.tolist()])):
            # the increment is dropped, the step still answered (a lockstep chain must not stall)
            self._warn("nan", f"gateway/operator_command step {msg.step}: non-finite increment dropped")
            dp, drot = _ZERO3, _ZERO3
        with self._lock:
            if self.clock == "lockstep" and self._commanded and msg.step == self._step:
                self._republish(msg.step, msg.sim_time)  # a repeated step is answered, not re-applied
                return
            self._step, self._sim_time, self._commanded = msg.step, msg.sim_time, True
            self._trace_ns = msg.trace_ns
            self.core.apply_increment(dp, drot)  # composed exactly, message by message
            if self.clock == "lockstep":
                self._solve_and_publish(msg.step, msg.sim_time)

    def on_control(self, msg: SimControl) -> None:
        """``reset``: back to the home configuration and target; home state published as step 0."""
        if msg.command != "reset":
            return
        with self._lock:
            self.core.reset()
            self._clips.clear()
            self._step, self._sim_time, self._commanded = 0, 0.0, False
            self._republish(0, 0.0)
        self.log.info("reset to the home configuration")

    def on_joint_state(self, msg: JointState) -> None:
        """The drive's actual joints: FK -> GripperPose (lockstep: echoing msg.step)."""
        with self._lock:
            try:
                self.core.set_actual(msg)
            except JointNameError as exc:
                self._warn("names", str(exc))
                return
            self._actual_new, self._actual_trace_ns = True, msg.trace_ns
            if self.clock == "lockstep":
                clip = self._clips.pop(msg.step, self.core.last)
                for old in [s for s in self._clips if s < msg.step]:
                    del self._clips[old]
                self.pub_pose.put(msgspec.structs.replace(
                    self.core.gripper_pose(self.core.q_actual, msg.step, msg.sim_time, clip), trace_ns=msg.trace_ns))

    # -- work ------------------------------------------------------------------------
    def _solve_and_publish(self, step: int, sim_time: float) -> None:
        """One IK tick from the current target; publish the command (and the pose without feedback)."""
        skipped = self.core.settled
        t0 = time.perf_counter()
        res = self.core.solve()
        if not skipped:  # the IK figures are those of solves that ran
            self._ik_us.append((time.perf_counter() - t0) * 1e6)
            self._ik_iters.append(res.iterations)
            self._solves += 1
            self._clipped += int(not res.converged)
        if self.feedback == "fmu" and self.clock == "lockstep":
            self._clips[step] = self.core.last
        # (built only when someone listens: a JointState nobody reads cost ~30 us a tick in the stack)
        self.pub_joints.put_lazy(lambda: self._traced(self.core.joint_command(step, sim_time)))
        if self.feedback == "none":
            self.pub_pose.put_lazy(lambda: self._traced(self.core.gripper_pose(self.core.q, step, sim_time)))

    def _traced(self, msg: M, trace_ns: int | None = None) -> M:
        """``msg`` carrying the trace stamp of the command it answers (end-to-end latency): that of
        the latest OperatorCommand unless ``trace_ns`` is given; unchanged when the stamp is 0."""
        trace = self._trace_ns if trace_ns is None else trace_ns
        return msgspec.structs.replace(msg, trace_ns=trace) if trace else msg

    def _warn(self, kind: str, text: str) -> None:
        """Log a warning at most once per second per kind (bad inputs can arrive at 1 kHz)."""
        now = time.monotonic()
        if now - self._warned.get(kind, -1e9) >= 1.0:
            self._warned[kind] = now
            self.log.warning(text)
        self._bad_inputs += 1

    def _republish(self, step: int, sim_time: float) -> None:
        """Publish the current command (and, without feedback, its pose) again, as `step`."""
        self.pub_joints.put(self.core.joint_command(step, sim_time))
        if self.feedback == "none":
            self.pub_pose.put(self.core.gripper_pose(self.core.q, step, sim_time))
        elif step == 0:  # home / reset: the pose now, before the FMU answers
            self.pub_pose.put(self.core.gripper_pose(self.core.q_actual, step, sim_time))

    def _tick(self) -> None:
        self.poll_inputs()
        if self._trace_ns != self._aged_trace:  # a command arrived: how old its device sample is now
            self._aged_trace = self._trace_ns
            self._command_age.add_age(self._trace_ns)
        # the velocity limit of this solve: the time since the last one, at most a period (a tick
        # brought forward by an input comes less than a period after the previous one)
        now = time.perf_counter()
        self.core.dt = min(max(now - self._last_tick, 1e-6), 1.0 / self.rate_hz)
        self._last_tick = now
        with self._lock:
            self._solve_and_publish(self._step, self._sim_time)
            if self.feedback == "fmu" and self._actual_new:
                # the pose of the drive's new state, once, with the trace of the command that state
                # answered (not the newest command's: the drive has not moved for that one yet)
                self._actual_new = False
                self.pub_pose.put(self._traced(self.core.gripper_pose(self.core.q_actual, self._step, self._sim_time),
                                               self._actual_trace_ns))

    def loop(self) -> None:
        if self.clock == "lockstep":
            self.stop_event.wait()
        else:
            self._last_tick = time.perf_counter()
            # ticks in phase with the input: a command is solved as it arrives, not half a period
            # later on average; with FMU feedback the drive's state paces the ticks instead (one
            # tick per JointState answers it and takes the commands waiting; waking for both
            # streams doubled the ticks on a machine the stack saturates)
            wake_on = self._inputs[1:] if self.feedback == "fmu" else self._inputs[:1]
            self.rate_loop(self.rate_hz, self._tick, wake_on=wake_on)

    def status_info(self) -> dict[str, float]:
        with self._lock:  # called from the status thread while ticks append
            us, its = sorted(self._ik_us), sorted(self._ik_iters)
        return {
            "ik_us_median": us[len(us) // 2] if us else 0.0,
            "ik_iterations_median": float(its[len(its) // 2]) if its else 0.0,
            "clipped_fraction": self._clipped / self._solves if self._solves else 0.0,
            "solves": float(self._solves),
            "bad_inputs": float(self._bad_inputs),
            **self._command_age.summary("input_age", "ms"),
        }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cathlab kinematics",
        description="Robot kinematics service: operator increments -> target pose -> IK -> joint command; "
                    "gripper pose from FK of the (commanded or FMU-actual) joints.")
    add_runtime_args(parser)
    parser.add_argument("--robot", default="full", metavar="full|drive|PATH.urdf",
                        help="robot: 'full' (5-DOF arm + insertion/roll drive, default), "
                             "'drive' (insertion + roll only) or a URDF file with a 'gripper' link")
    parser.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                        help="realtime tick rate (default 1000 Hz); ignored in lockstep")
    parser.add_argument("--joint-feedback", choices=("none", "fmu"), default="none",
                        help="'fmu': GripperPose from fmu/joint_state (drive-dynamics FMU); "
                             "'none' (default): from the service's own commands")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if not args.rate > 0:
        print(f"cathlab kinematics: --rate must be > 0 Hz, got {args.rate}", file=sys.stderr)
        return 2
    if args.robot not in ("full", "drive") and not Path(args.robot).is_file():
        print(f"cathlab kinematics: --robot {args.robot!r}: expected 'full', 'drive' or an existing .urdf file",
              file=sys.stderr)
        return 2
    try:
        CatheterRobot(args.robot)  # fail fast on a broken URDF, before any session opens
    except RobotModelError as exc:
        print(f"cathlab kinematics: {exc}", file=sys.stderr)
        return 2
    return KinematicsService(args).run()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
