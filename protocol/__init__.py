"""cathlab protocol: typed messages, their msgpack codec, and key-expression builders.

>>> from protocol import CatheterState, to_array, encode, decode
>>> msg = CatheterState(p_W=to_array(p_W), quat_W=to_array(q_W), radius=1e-3)
>>> same = decode(encode(msg), CatheterState); same.p_W.numpy()  # read-only view

Depends on numpy and msgspec only.
"""
from __future__ import annotations

from protocol import keys
from protocol.arrays import Array, to_array
from protocol.codec import DecodeError, decode, decode_any, encode
from protocol.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    AnyMessage,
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
    optional_fields,
    validate,
)

__all__ = [
    "MESSAGE_TYPES", "SCHEMA_VERSION", "AnyMessage", "Array", "BaseWrench", "CatheterState",
    "ContactForces", "DecodeError", "DeviceState", "ForceHandlingCommand", "GripperPose",
    "HapticForce", "JointState", "Message", "OperatorCommand", "RenderedForce", "ServiceStatus", "SimControl",
    "StepTick", "decode", "decode_any", "encode", "keys", "optional_fields", "to_array",
    "validate",
]
