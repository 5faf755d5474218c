"""One deterministic sample of every message type (used by the tests and make_fixtures.py).

Never change a sample once its fixture is checked in: the fixture test compares the
decoded old bytes with these values. A field appended later (``Type.SINCE``) gets its value
here when it is appended; older fixtures must decode it to its default.
"""
from __future__ import annotations

import numpy as np

from protocol import (
    BaseWrench,
    CatheterState,
    ContactForces,
    DeviceState,
    ForceHandlingCommand,
    GripperPose,
    HapticForce,
    JointState,
    Message,
    OperatorCommand,
    RenderedForce,
    ServiceStatus,
    SimControl,
    StepTick,
    to_array,
)

HEADER = {"seq": 7, "sim_time": 0.125, "step": 125, "stamp_ns": 123_456_789_000}
_n = np.arange(5, dtype=float)
_k = np.array([2, 3, 4], dtype=np.int32)


def samples() -> dict[str, Message]:
    """type name -> sample message."""
    p_W = np.stack([_n * 2e-3, 0.1 * _n**2 * 1e-3, -_n * 1e-4], axis=1)
    quat_W = np.tile([0.0, 0.0, np.sin(0.1), np.cos(0.1)], (5, 1))
    out: list[Message] = [
        DeviceState(**HEADER, device="mock", p_D=to_array([0.01, -0.02, 0.03]), gimbal=to_array([0.1, 0.2, 0.3]),
                    joints=to_array([-0.1, 0.5, 1.0]), v_D=to_array([0.0, 0.1, -0.2]), buttons=0b10),
        OperatorCommand(**HEADER, dp_W=to_array([1e-4, 0.0, 0.0]), drot_W=to_array([0.01, 0.0, -0.02]), clutch=True),
        JointState(**HEADER, names=["insertion", "rotation"], q=to_array([0.05, 0.7]), dq=to_array([0.01, -0.3]),
                   commanded=True),
        GripperPose(**HEADER, p_W=to_array([0.1, 0.0, 0.02]), quat_W=to_array([0.0, 0.0, 0.0, 1.0]),
                    target_clipped=True, clip_reason="joint insertion upper limit"),
        CatheterState(**HEADER, p_W=to_array(p_W), quat_W=to_array(quat_W), radius=1e-3),
        ContactForces(**HEADER, n_nodes=5, node=to_array(_k), point_W=to_array(p_W[2:] + 1e-3),
                      normal_W=to_array(np.tile([0.0, 0.0, 1.0], (3, 1))),
                      force_W=to_array(np.array([[0.0, 0.0, 0.5], [0.01, 0.0, 0.25], [0.0, -0.02, 0.125]])),
                      base_force_W=to_array([-0.3, 0.0, 0.1]), base_torque_W=to_array([0.0, 1e-3, 0.0])),
        BaseWrench(**HEADER, force_W=to_array([-0.3, 0.0, 0.1]), torque_W=to_array([0.0, 1e-3, 0.0])),
        HapticForce(**HEADER, force_W=to_array([0.2, -0.1, 0.4]), node=3.5, p_W=to_array([0.1, 0.0, 0.0]),
                    mode=1, grouping=0, blending=True),
        ForceHandlingCommand(**HEADER, mode=3, grouping=1, cycle_mode=True, toggle_grouping=False),
        SimControl(**HEADER, command="pause"),
        StepTick(**HEADER),
        ServiceStatus(**HEADER, service="forces", state="running", rate_hz=999.5, jitter_s=2.5e-5, bad_messages=4,
                      info={"received": 1000.0, "callback_errors": 0.0}, error=""),
        RenderedForce(**HEADER, device="mock", force_D=to_array([0.5, -3.3, 0.0]), saturated=True),
    ]
    return {type(m).__name__: m for m in out}
