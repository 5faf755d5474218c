"""Benchmark: warm-started IK for a 1 mm / 1 deg gripper increment, the stack's insertion ticks, FK, and cold IK.

Prints one JSON object to stdout. Usage: ``python bench/kinematics.py [--robot full|drive|PATH]
[--n N]``. Times are wall-clock per call (time.perf_counter_ns) in microseconds.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np
import pinocchio as pin

from robot_model import CatheterRobot


def increment_targets(robot: CatheterRobot, n: int, rng: np.random.Generator) -> list[tuple[pin.SE3, np.ndarray]]:
    """n (target, warm start) pairs: from a converged random configuration, a 1 mm translation
    in a random direction composed with a 1 deg rotation about a random axis."""
    pairs = []
    home = robot.home_q()
    span = 0.3 * (robot.upper - robot.lower)
    misses = 0
    while len(pairs) < n:
        q = np.clip(home + rng.uniform(-span, span) * 0.5, robot.lower, robot.upper)
        X = robot.fk(q)
        d, w = rng.normal(size=3), rng.normal(size=3)
        if misses > 50:  # a robot without a full 6-DOF workspace (the drive): along / about its axis
            d, w = X.rotation[:, 0] * rng.choice([-1.0, 1.0]), X.rotation[:, 0] * rng.choice([-1.0, 1.0])
        d, w = d / np.linalg.norm(d), w / np.linalg.norm(w)
        target = pin.SE3(pin.exp3(np.radians(1.0) * w) @ X.rotation, X.translation + 1e-3 * d)
        if robot.ik(target, q).converged:  # keep reachable increments only
            pairs.append((target, q))
        else:
            misses += 1
    return pairs


def insertion_ticks(robot: CatheterRobot, n: int) -> np.ndarray:
    """The stack's common tick: the gripper pushed 1 um along its insertion axis per 1 ms tick
    (1 mm/s), each IK warm-started from the last (us per call). For the full robot this takes
    the drive's one-joint path (`CatheterRobot._drive_move`)."""
    q = robot.home_q()
    q[robot.joint_index("insertion")] = 0.5 * (robot.lower + robot.upper)[robot.joint_index("insertion")]
    X = robot.fk(q)
    out = np.empty(n)
    for i in range(n):
        X = pin.SE3(X.rotation, X.translation + X.rotation[:, 0] * 1e-6)
        t0 = time.perf_counter_ns()
        q = robot.ik(X, q, dt=1e-3).q
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def time_calls(fn, args: list) -> np.ndarray:
    out = np.empty(len(args))
    for i, a in enumerate(args):
        t0 = time.perf_counter_ns()
        fn(*a)
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def summary(us: np.ndarray) -> dict[str, float]:
    return {"median_us": round(float(np.median(us)), 2), "p95_us": round(float(np.percentile(us, 95)), 2),
            "mean_us": round(float(np.mean(us)), 2)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="full")
    parser.add_argument("--n", type=int, default=2000)
    args = parser.parse_args(argv)
    robot = CatheterRobot(args.robot)
    rng = np.random.default_rng(0)
    pairs = increment_targets(robot, args.n, rng)
    for target, q in pairs[:100]:  # warm caches
        robot.ik(target, q)
    warm = time_calls(robot.ik, pairs)
    results = [robot.ik(t, q) for t, q in pairs]
    warm_dt = time_calls(lambda t, q: robot.ik(t, q, dt=1e-3), pairs)
    insertion = insertion_ticks(robot, args.n)
    qs = [(rng.uniform(robot.lower, robot.upper),) for _ in range(args.n)]
    fk = time_calls(robot.fk, qs)
    cold_targets = [(robot.fk(q), robot.home_q()) for (q,) in qs[:300]]
    cold = time_calls(lambda t, q: robot.ik(t, q, restarts=30), cold_targets)
    cold_ok = {k: float(np.mean([robot.ik(t, q, restarts=k).converged for t, q in cold_targets])) for k in (0, 30)}
    report = {
        "benchmark": "kinematics", "robot": robot.name, "nq": robot.nq, "n": len(pairs),
        "ik_warm_1mm_1deg": {**summary(warm), "target_median_us": 200.0,
                             "converged_fraction": float(np.mean([r.converged for r in results])),
                             "iterations_median": float(np.median([r.iterations for r in results]))},
        "ik_warm_1mm_1deg_velocity_box_1kHz": summary(warm_dt),
        "ik_insertion_1um_ticks_1kHz": summary(insertion),
        "fk": summary(fk),
        "ik_cold_from_home_restarts30": summary(cold),
        "ik_cold_from_home_converged_fraction": {"restarts_0": cold_ok[0], "restarts_30": cold_ok[30]},
        "python": platform.python_version(), "pinocchio": pin.__version__, "machine": platform.machine(),
        "note": "wall-clock on a shared machine; medians are noisy under load",
    }
    json.dump(report, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
