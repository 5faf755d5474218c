"""``cathlab physics``: the catheter physics as a stack participant.

Subscribes:
    ``kinematics/gripper_pose`` (GripperPose) — the pose the catheter base follows.
    ``viewer/control`` (SimControl) — pause / resume / reset.
Publishes:
    ``physics/catheter_state`` (CatheterState) at ``--state-rate`` Hz of sim time (default 60),
    ``physics/base_wrench`` (BaseWrench), ``physics/contacts`` (ContactForces) and
    ``physics/tick`` (StepTick) every step, in that order;
    ``physics/status`` (ServiceStatus) with ``info``: step_rate_hz, real_time_factor,
    contacts, step_ms_median, sim_time, sched_fifo_priority / nice (the stepping thread's
    scheduling in realtime, see `stepping_priority`); in realtime input_age_*_ms (the device
    sample's age when a step starts on its pose) and pose_wait_*_ms (that pose's arrival -> the
    step's start).

Clocks: ``realtime`` free-runs against the wall clock on the latest gripper pose (a slow step
is not made up for: the real-time factor reports it); a pose's arrival may start the next step
up to `EARLY_STEP` steps early (`step_wait`, ``--early-steps``), so the steps fall in phase with the poses; ``lockstep`` advances step k only once the
GripperPose of step k has arrived (see docs/contracts.md), so a run is bit-for-bit repeatable.
"""
from __future__ import annotations

import argparse
import math
import os
import struct
import threading
import time
from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

from protocol import (BaseWrench, CatheterState, ContactForces, GripperPose, SimControl, StepTick,
                      to_array)
from services.runtime import LatencyWindow, LivelinessWatcher, Service, add_runtime_args

#: fastest gripper motion the physics follows per step: m/s and rad/s (the robot's drive
#: limits are 0.15 m/s and 2π rad/s; see `PhysicsService._apply_pose`).
GRIPPER_MAX_SPEED = 0.08
GRIPPER_MAX_RATE = 2.0 * np.pi
#: realtime: a step on a pose that arrived since the last step may start while sim time is up to
#: this many steps ahead of the wall clock (`step_wait`; sim time then leads by at most one step
#: more; the real-time factor over any window stays that of the wall clock).
EARLY_STEP = 3.0
#: lockstep: re-publish the last tick after this long without the next input, s.
STALL_REPUBLISH_S = 1.0
_unpack3, _unpack4 = struct.Struct("<3d").unpack, struct.Struct("<4d").unpack
#: no contacts: the (immutable) empty arrays of a ContactForces, packed once
_NO_NODES, _NO_VECTORS = to_array(np.zeros(0, np.int32)), to_array(np.zeros((0, 3)))


#: realtime: SCHED_FIFO priority of the stepping thread (``--priority fifo``; 1-99, low: above
#: every normal thread, below the kernel's own real-time threads).
FIFO_PRIORITY = 10
#: realtime: nice value of the stepping thread with ``--priority nice`` (needs CAP_SYS_NICE).
NICE_BOOST = -5


def stepping_priority(policy: str) -> str:
    """Raise the calling thread's scheduling for stepping against the wall clock; returns what it got
    ("fifo:10", "nice:-5" or "normal").

    On a machine the stack saturates (2 cores, five processes waking at 1 kHz), the stepping
    thread lost its core to the others' wake-ups in the middle of steps: a step of 0.3 ms of CPU
    took ~1 ms of wall time and the physics fell behind real time. Under SCHED_FIFO it runs
    whenever it is runnable; the other threads of the process (Zenoh's, the status thread) keep
    their normal priority. ``auto`` takes FIFO only with >= 2 CPUs: a FIFO thread that cannot
    keep up never sleeps and would leave a single CPU to the rest of the stack only the kernel's
    real-time throttling share (5 %). Without the privilege (CAP_SYS_NICE / RLIMIT_RTPRIO) it
    falls back as ``--priority`` says.
    """
    if policy == "none":
        return "normal"
    cpus = len(os.sched_getaffinity(0))
    if policy == "fifo" or (policy == "auto" and cpus >= 2):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))  # 0: this thread
            return f"fifo:{FIFO_PRIORITY}"
        except (PermissionError, OSError):
            if policy == "fifo":
                return "normal"
    try:  # Linux: PRIO_PROCESS with a thread id sets that thread's nice value
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE_BOOST)
        return f"nice:{NICE_BOOST}"
    except (PermissionError, OSError):
        return "normal"


class PhysicsService(Service):
    """The physics process: sim_core.Simulation wired to the bus (see module docstring)."""

    name = "physics"

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__(args)
        self.state_rate_hz: float = args.state_rate
        self.wait_for: list[str] = list(args.wait_for)
        self.priority: str = args.priority
        self.early_steps: float = args.early_steps
        self._priority = "normal"
        self._lock = threading.Condition()
        self._pose: GripperPose | None = None              # realtime: latest
        self._pose_new = False                              # realtime: not yet stepped on
        self._wake = threading.Event()                      # realtime: a pose arrived
        self._poses: dict[int, GripperPose] = {}            # lockstep: by step
        self._paused = False
        self._reset = False
        self._step_times: deque[float] = deque(maxlen=1000)
        self._applied: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # last gripper pose set
        self._rtf = 0.0
        self._rate_mark = (time.perf_counter(), 0)
        self._pose_age = LatencyWindow()  # realtime: device sample's age when a step starts on its pose
        self._pose_wait = LatencyWindow()  # realtime: a pose's arrival -> the start of the step on it
        self._pose_arrival_ns = 0

    # -- declaration ---------------------------------------------------------------
    def setup(self) -> None:
        from sim_core import Simulation  # noqa: PLC0415 — heavy import, after the session is up

        self.sim = Simulation.from_scene(self.scene)
        self._warm_up()
        self.dt = float(self.sim.dt)
        self.radius = float(self.sim.params.outer_radius)
        self.pub_state = self.publisher("catheter_state", CatheterState, qos="data")
        self.pub_contacts = self.publisher("contacts", ContactForces, qos="realtime")
        self.pub_wrench = self.publisher("base_wrench", BaseWrench, qos="realtime")
        self.pub_tick = self.publisher("tick", StepTick, qos="realtime")
        # realtime: the poses are taken in the stepping thread, before each step (Service.poll_inputs)
        poses = self.subscribe("kinematics", "gripper_pose", GripperPose, self._on_pose, qos="realtime",
                               polled=self.clock == "realtime")
        if self.clock == "realtime":  # a pose's arrival ends the wait for the next step (EARLY_STEP)
            self.on_arrival(poses, self._on_pose_arrival)
        self.subscribe("viewer", "control", SimControl, self._on_control)
        self._state_every = max(1, round(1.0 / (self.state_rate_hz * self.dt)))

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel before the token says "ready": all
        the cached ones (`sim_core.load_kernels`: a step that first met a contact or a sub-step
        otherwise stalled 10-50 ms on loading its kernels, mid-run), then one step, then back to
        the initial state, so that no step is seconds or tens of milliseconds late."""
        from sim_core import load_kernels  # noqa: PLC0415

        t0 = time.perf_counter()
        loaded = load_kernels()
        self.sim.step(1)
        self.sim.reset()
        self.log.info("physics kernels ready in %.2f s (%d loaded from numba's cache)", time.perf_counter() - t0, loaded)

    # -- inputs (Zenoh threads) --------------------------------------------------------
    def _on_pose_arrival(self) -> None:
        """(Zenoh thread) A pose arrived: note when, and end the stepping thread's wait."""
        self._pose_arrival_ns = time.monotonic_ns()
        self._wake.set()

    def _on_pose(self, msg: GripperPose) -> None:
        with self._lock:
            self._pose = msg
            self._pose_new = True
            if self.clock == "lockstep":
                self._poses[msg.step] = msg
            self._lock.notify_all()

    def _on_control(self, msg: SimControl) -> None:
        with self._lock:
            if msg.command == "pause":
                self._paused = True
            elif msg.command == "resume":
                self._paused = False
            elif msg.command == "reset":
                self._reset = True
            else:
                self.log.warning("viewer/control: unknown command %r (pause|resume|reset)", msg.command)
            self._lock.notify_all()

    # -- stepping --------------------------------------------------------------------
    def _apply_pose(self, pose: GripperPose | None) -> None:
        """Move the gripper towards ``pose``, at most `GRIPPER_MAX_SPEED` / `GRIPPER_MAX_RATE` per step.

        In lockstep the robot's own velocity limits keep every step's motion well inside these
        bounds, so the gripper lands on the pose exactly. In realtime a physics slower than the
        wall clock would otherwise see the gripper jump by many steps' worth of motion at once;
        bounded, the catheter lags the robot instead (the real-time factor reports it).
        """
        if pose is None:
            return
        # plain floats on the 3- and 4-vectors (numpy's arrays, norm, dot and arccos cost ~20 us a
        # step here): the message's bytes unpacked (decoding checked their dtype and length), the
        # pose set last (the gripper moves only here, and `_maybe_reset` forgets it)
        p_target, q_target = _unpack3(pose.p_W.data), _unpack4(pose.quat_W.data)
        if self._applied is None:
            p_now, q_now = (tuple(a.tolist()) for a in self.sim.gripper_pose())
        else:
            p_now, q_now = self._applied
        dx, dy, dz = p_target[0] - p_now[0], p_target[1] - p_now[1], p_target[2] - p_now[2]
        dist, max_dist = math.sqrt(dx * dx + dy * dy + dz * dz), GRIPPER_MAX_SPEED * self.dt
        p_new = p_target
        if dist > max_dist:
            f = max_dist / dist
            p_new = (p_now[0] + dx * f, p_now[1] + dy * f, p_now[2] + dz * f)
        # angle between the two orientations from the quaternion dot product (no scipy on the
        # common path, where the robot turns less than the bound in a step)
        cos_half = abs(q_now[0] * q_target[0] + q_now[1] * q_target[1] + q_now[2] * q_target[2]
                       + q_now[3] * q_target[3])
        angle = 2.0 * math.acos(min(1.0, cos_half))
        max_angle = GRIPPER_MAX_RATE * self.dt
        q_new = q_target
        if angle > max_angle:
            r_now = Rotation.from_quat(q_now)
            rotvec = (Rotation.from_quat(q_target) * r_now.inv()).as_rotvec()
            q_new = tuple((Rotation.from_rotvec(rotvec * (max_angle / angle)) * r_now).as_quat().tolist())
        self.sim.set_gripper_pose(p_new, q_new)
        self._applied = (p_new, q_new)

    def _step_once(self, pose: GripperPose | None) -> None:
        self._apply_pose(pose)
        t0 = time.perf_counter()
        self.sim.step(1)
        self._step_times.append(time.perf_counter() - t0)
        self._publish_step(trace_ns=pose.trace_ns if pose is not None else 0)

    def _publish_step(self, trace_ns: int = 0) -> None:
        sim, k, t = self.sim, int(self.sim.step_index), float(self.sim.time)
        force, torque = sim.base_wrench()
        base_force, base_torque = to_array(force), to_array(torque)
        self.pub_wrench.put_lazy(lambda: BaseWrench(step=k, sim_time=t, trace_ns=trace_ns, force_W=base_force,
                                                    torque_W=base_torque))
        # (a step without contacts, the common case outside a vessel's bends, copies none out)
        c = sim.contacts() if sim.stats.active_contacts else None
        n = 0 if c is None else len(c.node)
        # the base wrench rides along (schema 3): the forces service then needs no BaseWrench
        # subscription, which saves a delivery per step (~0.1 ms of CPU across the two processes)
        self.pub_contacts.put(ContactForces(
            step=k, sim_time=t, trace_ns=trace_ns, n_nodes=sim.params.n_nodes,
            node=to_array(np.asarray(c.node, np.int32)) if n else _NO_NODES,
            point_W=to_array(c.point) if n else _NO_VECTORS, normal_W=to_array(c.normal) if n else _NO_VECTORS,
            force_W=to_array(c.force) if n else _NO_VECTORS, base_force_W=base_force, base_torque_W=base_torque))
        if k % self._state_every == 0:
            self._publish_state()
        self.pub_tick.put_lazy(lambda: StepTick(step=k, sim_time=t, trace_ns=trace_ns))
        self._last_contacts = n

    def _publish_state(self) -> None:
        sim = self.sim
        self.pub_state.put(CatheterState(
            step=int(sim.step_index), sim_time=float(sim.time), radius=self.radius,
            p_W=to_array(sim.node_positions()), quat_W=to_array(sim.node_quaternions())))

    def _maybe_reset(self) -> None:
        if self._reset:
            self._reset = False
            self.sim.reset()
            self._applied = None
            self._poses.clear()
            self.log.info("simulation reset")

    # -- loops -----------------------------------------------------------------------
    def loop(self) -> None:
        self._last_contacts = 0
        self._publish_state()
        if self.clock == "lockstep":
            self._loop_lockstep()
        else:
            self._loop_realtime()

    def _wait_for_peers(self) -> bool:
        """Lockstep: block until every ``--wait-for`` service is alive (False if stopped first)."""
        watcher = LivelinessWatcher(self.session, self.sim_id)
        t0 = time.monotonic()
        try:
            for name in self.wait_for:
                while not watcher.wait(name, True, timeout=0.2):
                    if self.stop_event.is_set():
                        return False
                    if time.monotonic() - t0 > 5.0:
                        missing = [n for n in self.wait_for if n not in watcher.alive]
                        self.log.info("lockstep: waiting for %s before step 0", ", ".join(missing))
                        t0 = time.monotonic()
        finally:
            watcher.close()
        return True

    def _loop_lockstep(self) -> None:
        """Step k+1 once GripperPose step k+1 arrived; tick 0 announces the initial state.

        A tick that produced no input for `STALL_REPUBLISH_S` is published again (a peer that
        joined late gets the chain going); inputs are keyed by step, so a repeat is harmless.
        """
        if not self._wait_for_peers():
            return
        self.pub_tick.put(StepTick(step=0, sim_time=0.0))
        last_progress = time.monotonic()
        while not self.stop_event.is_set():
            want = int(self.sim.step_index) + 1
            with self._lock:
                ok = self._lock.wait_for(
                    lambda: self.stop_event.is_set() or (want in self._poses and not self._paused) or self._reset,
                    timeout=0.1)
                if self._reset:
                    self._maybe_reset()
                    self.pub_tick.put(StepTick(step=0, sim_time=0.0))
                    continue
                if not ok or self.stop_event.is_set():
                    if not self._paused and time.monotonic() - last_progress > STALL_REPUBLISH_S:
                        self.log.warning("lockstep: no GripperPose for step %d; publishing tick %d again",
                                         want, want - 1)
                        self.pub_tick.put(StepTick(step=want - 1, sim_time=float(self.sim.time)))
                        last_progress = time.monotonic()
                    continue
                last_progress = time.monotonic()
                pose = self._poses.pop(want)
                for old in [s for s in self._poses if s < want]:
                    del self._poses[old]
            self._step_once(pose)
            self._update_rtf_lockstep()

    def _loop_realtime(self) -> None:
        """Free-run against the wall clock: step while sim time lags wall time."""
        self._priority = stepping_priority(self.priority)
        self.log.info("stepping thread scheduling: %s (--priority %s)", self._priority, self.priority)
        t_wall0 = time.perf_counter()
        sim_t0 = float(self.sim.time)
        window: deque[tuple[float, float]] = deque(maxlen=2000)
        while not self.stop_event.is_set():
            self.poll_inputs()
            with self._lock:
                self._maybe_reset()
                paused, pose, new = self._paused, self._pose, self._pose_new
            now = time.perf_counter()
            if paused:
                t_wall0, sim_t0 = now, float(self.sim.time)
                self.stop_event.wait(0.01)
                continue
            behind = (now - t_wall0) - (float(self.sim.time) - sim_t0)
            wait = step_wait(behind, new, self.dt, self.early_steps)
            if wait > 0.0:
                self._sleep_until(now + wait)
                continue
            if behind > 0.1:   # more than 100 ms late: do not try to catch up, re-anchor
                t_wall0, sim_t0 = now - 0.0, float(self.sim.time)
            with self._lock:
                self._pose_new = False
            if new and pose is not None:  # how old the device sample behind this pose is now
                if pose.trace_ns:  # (both figures over the same steps)
                    self._pose_age.add_age(pose.trace_ns)
                    self._pose_wait.add_age(self._pose_arrival_ns)
            self._step_once(pose)
            window.append((time.perf_counter(), float(self.sim.time)))
            if len(window) > 10:
                (w0, s0), (w1, s1) = window[0], window[-1]
                self._rtf = (s1 - s0) / max(w1 - w0, 1e-9)

    def _sleep_until(self, t: float) -> None:
        """Sleep until perf_counter() reaches t, or a little later: no busy wait for the last
        fraction of a millisecond, which on a machine the stack saturates takes the CPU from the
        chain's other processes (py-spy: 8 % of this process's samples). A late wake-up is made
        up for by the loop, which steps at once while sim time lags the wall clock."""
        remaining = t - time.perf_counter()
        if remaining > 0.0 and self._wake.wait(remaining):  # a pose arrived: the loop looks again
            self._wake.clear()

    def _update_rtf_lockstep(self) -> None:
        k = int(self.sim.step_index)
        if k % 200 == 0:
            now = time.perf_counter()
            last = getattr(self, "_rtf_mark", None)
            if last is not None:
                self._rtf = 200 * self.dt / max(now - last, 1e-9)
            self._rtf_mark = now

    # -- status ----------------------------------------------------------------------
    def status_info(self) -> dict[str, float]:
        """Achieved step rate (steps per wall second since the last status), step compute time, RTF."""
        times = sorted(self._step_times)
        median = times[len(times) // 2] if times else math.nan
        now, k = time.perf_counter(), int(self.sim.step_index) if hasattr(self, "sim") else 0
        last_t, last_k = self._rate_mark
        self._rate_mark = (now, k)
        sched, _, sched_value = self._priority.partition(":")  # "fifo:10", "nice:-5" or "normal"
        return {
            "step_rate_hz": max(0, k - last_k) / max(now - last_t, 1e-9),
            "step_ms_median": median * 1e3 if times else 0.0,
            "step_ms_p99": times[int(0.99 * (len(times) - 1))] * 1e3 if times else 0.0,
            "real_time_factor": float(self._rtf),
            # the stepping thread's scheduling (stepping_priority): SCHED_FIFO priority, nice value
            "sched_fifo_priority": float(sched_value) if sched == "fifo" else 0.0,
            "nice": float(sched_value) if sched == "nice" else 0.0,
            "contacts": float(getattr(self, "_last_contacts", 0)),
            **self._pose_age.summary("input_age", "ms"),
            **self._pose_wait.summary("pose_wait", "ms"),
            "sim_time": float(self.sim.time) if hasattr(self, "sim") else 0.0,
            "step": float(self.sim.step_index) if hasattr(self, "sim") else 0.0,
        }


def step_wait(behind_s: float, new_pose: bool, dt: float, early_steps: float = EARLY_STEP) -> float:
    """Realtime: how long (s) the stepping thread waits before its next step, 0 to step now.

    ``behind_s`` is wall time minus sim time since the anchor. Without a new pose the step waits
    for the wall clock (a step when sim time has caught up, on the last pose). A pose not yet
    stepped on may be stepped on while sim time is up to ``early_steps`` steps ahead of the wall
    clock: the steps fall in phase with the poses, and a pose that arrives soon after another
    (the kinematics ticking twice in quick succession, or jitter) need not wait for the clock.
    The sim then runs at most ``early_steps + 1`` steps ahead of the wall clock; over time it
    keeps the wall clock's rate (the real-time factor). 0.9 until 2026-12-24 (a pose arriving
    just after an early step then waited up to a step); 3 since (docs/runtime.md)."""
    lead = early_steps * dt if new_pose else 0.0
    return max(0.0, -behind_s - lead)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cathlab physics", description=__doc__.splitlines()[0])
    add_runtime_args(parser)
    parser.add_argument("--state-rate", type=float, default=60.0, metavar="HZ",
                        help="CatheterState publication rate in sim time (default 60 Hz)")
    parser.add_argument("--priority", choices=("auto", "fifo", "nice", "none"), default="auto",
                        help="realtime: scheduling of the stepping thread. 'fifo': SCHED_FIFO priority "
                             f"{FIFO_PRIORITY}; 'nice': nice {NICE_BOOST}; 'auto' (default): fifo if the process may "
                             "and has >= 2 CPUs, else nice if it may, else none; 'none': as started. "
                             "See stepping_priority")
    parser.add_argument("--early-steps", type=float, default=EARLY_STEP, metavar="N",
                        help="realtime: a new gripper pose may start a step while sim time is up to N steps "
                             f"ahead of the wall clock (default {EARLY_STEP:g})")
    parser.add_argument("--wait-for", action="append", default=[], metavar="SERVICE",
                        help="lockstep: wait for this service's liveliness before step 0 (repeatable; "
                             "the launcher passes every other service of the stack)")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.state_rate <= 0:
        print(f"cathlab physics: --state-rate must be > 0, got {args.state_rate}")
        return 2
    if not 0.0 <= args.early_steps <= 100.0:
        print(f"cathlab physics: --early-steps must be within [0, 100], got {args.early_steps}")
        return 2
    return PhysicsService(args).run()


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
