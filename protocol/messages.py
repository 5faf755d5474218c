"""Message types: one frozen, tagged msgspec struct per message.

Every message carries the header fields of `Message`. Units are SI; a field's frame
is in its name (``_W`` world/simulation frame, ``_D`` device frame).

Each type declares in ``ARRAYS`` the dtype and shape of its `Array` fields. A shape
entry is an int (fixed), or a letter naming a size that must agree between all fields
of the message that use it (``"n"`` nodes, ``"k"`` contacts). `protocol.decode`
checks these; so does `validate`.

Schema evolution: a field may only be appended, and it must have a default.
"""
from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ClassVar, Union

import msgspec

from protocol.arrays import DTYPE_NAMES, DTYPES, Array, array_problem

#: Bumped when fields are appended; old bytes must still decode (see tests/protocol/fixtures).
SCHEMA_VERSION = 3

ArraySpec = tuple[str, tuple[int | str, ...]]


class Message(msgspec.Struct, frozen=True, tag=True, kw_only=True):
    """Header shared by every message.

    Attributes:
        schema_version: `SCHEMA_VERSION` of the producer.
        seq: per-publisher sequence number (filled by the runtime publisher when 0).
        sim_time: simulation time the message belongs to, s.
        step: physics step index the message belongs to / was produced from.
        stamp_ns: ``time.monotonic_ns()`` at publication (filled by the runtime when 0).
        trace_ns: ``time.monotonic_ns()`` at which the device sample this message descends from
            entered the gateway (0 when unknown); every service copies it from the input it used,
            so the gateway can measure the end-to-end latency (schema 2).
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {}
    #: schema version that appended each field after version 1 (older bytes decode to its default)
    SINCE: ClassVar[dict[str, int]] = {"trace_ns": 2}

    schema_version: int = SCHEMA_VERSION
    seq: int = 0
    sim_time: float = 0.0
    step: int = 0
    stamp_ns: int = 0
    trace_ns: int = 0


class DeviceState(Message, frozen=True, kw_only=True):
    """Raw haptic device reading, device frame D.

    Attributes:
        device: driver name ("mock", "openhaptics-udp", ...).
        p_D: stylus tip position (3,), m.
        gimbal: gimbal angles j4, j5, j6 (3,), rad.
        joints: base joint angles j1, j2, j3 (3,), rad.
        v_D: stylus tip velocity (3,), m/s.
        buttons: bitmask, bit 0 = button 1.
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {
        "p_D": ("f8", (3,)), "gimbal": ("f8", (3,)), "joints": ("f8", (3,)), "v_D": ("f8", (3,))}

    device: str
    p_D: Array
    gimbal: Array
    joints: Array
    v_D: Array
    buttons: int


class OperatorCommand(Message, frozen=True, kw_only=True):
    """Gripper motion increment requested by the operator, world frame.

    Attributes:
        dp_W: translation increment (3,), m.
        drot_W: rotation-vector increment (3,), rad, about the gripper position.
        clutch: True while the clutch is engaged (increments are zero then).
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {"dp_W": ("f8", (3,)), "drot_W": ("f8", (3,))}

    dp_W: Array
    drot_W: Array
    clutch: bool


class JointState(Message, frozen=True, kw_only=True):
    """Robot joint positions and velocities (m or rad per joint, rate per second).

    Attributes:
        names: joint names, length n.
        q: joint positions (n,).
        dq: joint velocities (n,).
        commanded: True for a command (kinematics), False for the actual state (fmu).
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {"names": ("list", ("n",)), "q": ("f8", ("n",)),
                                               "dq": ("f8", ("n",))}

    names: list[str]
    q: Array
    dq: Array
    commanded: bool


class GripperPose(Message, frozen=True, kw_only=True):
    """Pose of the catheter gripper (catheter base) in the world frame.

    Attributes:
        p_W: position (3,), m.
        quat_W: orientation quaternion (4,), x y z w.
        target_clipped: True when the requested target was outside the robot's reach/limits.
        clip_reason: which limit clipped it ("" when not clipped).
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {"p_W": ("f8", (3,)), "quat_W": ("f8", (4,))}

    p_W: Array
    quat_W: Array
    target_clipped: bool = False
    clip_reason: str = ""


class CatheterState(Message, frozen=True, kw_only=True):
    """Catheter node frames.

    Attributes:
        p_W: node positions (n, 3), m.
        quat_W: node orientations (n, 4), x y z w.
        radius: catheter outer radius, m.
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {"p_W": ("f8", ("n", 3)), "quat_W": ("f8", ("n", 4))}

    p_W: Array
    quat_W: Array
    radius: float


class ContactForces(Message, frozen=True, kw_only=True):
    """Every active contact of one physics step.

    Attributes:
        n_nodes: number of catheter nodes (node indices are in [0, n_nodes)).
        node: catheter node index of each contact (k,), int32.
        point_W: contact point on the vessel wall (k, 3), m.
        normal_W: unit contact normal pointing into the vessel lumen (k, 3).
        force_W: force on the catheter (k, 3), N.
        base_force_W: the step's base wrench force (3,), N, as in its `BaseWrench`; None when the
            producer does not send it (schema 3). A consumer that finds it needs no `BaseWrench`.
        base_torque_W: the step's base wrench torque (3,), N·m; None with ``base_force_W``.
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {
        "node": ("i4", ("k",)), "point_W": ("f8", ("k", 3)), "normal_W": ("f8", ("k", 3)),
        "force_W": ("f8", ("k", 3)), "base_force_W": ("f8", (3,)), "base_torque_W": ("f8", (3,))}
    SINCE: ClassVar[dict[str, int]] = {**Message.SINCE, "base_force_W": 3, "base_torque_W": 3}

    n_nodes: int
    node: Array
    point_W: Array
    normal_W: Array
    force_W: Array
    base_force_W: Array | None = None
    base_torque_W: Array | None = None


class BaseWrench(Message, frozen=True, kw_only=True):
    """Wrench of the gripper on the catheter, world frame, about the gripper position.

    Attributes:
        force_W: force (3,), N.
        torque_W: torque (3,), N·m.
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {"force_W": ("f8", (3,)), "torque_W": ("f8", (3,))}

    force_W: Array
    torque_W: Array


class HapticForce(Message, frozen=True, kw_only=True):
    """The one force to render on the stylus, world frame.

    Attributes:
        force_W: force (3,), N.
        node: application node in node units (fractional for a Gaussian centre); NaN for a resultant.
        p_W: application point (3,), m.
        mode: force handling mode 0..4 that produced it.
        grouping: grouping model 0/1 that produced it.
        blending: True while blending between two modes.
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {"force_W": ("f8", (3,)), "p_W": ("f8", (3,))}

    force_W: Array
    node: float
    p_W: Array
    mode: int
    grouping: int
    blending: bool = False


class RenderedForce(Message, frozen=True, kw_only=True):
    """The force the gateway wrote to its device (published at every device write).

    Attributes:
        device: driver name ("mock", "openhaptics-udp", ...).
        force_D: force rendered on the stylus (3,), N, device frame (scaled, ramped, clamped).
        saturated: True when the clamp to the device's / scene's maximum force was active.
    """

    ARRAYS: ClassVar[dict[str, ArraySpec]] = {"force_D": ("f8", (3,))}

    device: str
    force_D: Array
    saturated: bool


class ForceHandlingCommand(Message, frozen=True, kw_only=True):
    """Switch the force handling mode / grouping model (-1 = keep the current one)."""

    mode: int = -1
    grouping: int = -1
    cycle_mode: bool = False
    toggle_grouping: bool = False


class SimControl(Message, frozen=True, kw_only=True):
    """Simulation control: ``command`` is "pause", "resume" or "reset"."""

    command: str


class StepTick(Message, frozen=True, kw_only=True):
    """Physics finished step ``step`` at ``sim_time`` (header only)."""


class ServiceStatus(Message, frozen=True, kw_only=True):
    """Health of one service, published at 1 Hz.

    Attributes:
        service: service name.
        state: "starting" | "running" | "stopping" | "error".
        rate_hz: achieved main-loop rate, Hz (0 if the service has no rate loop).
        jitter_s: standard deviation of the loop period, s.
        bad_messages: payloads dropped because they failed to decode, since start.
        info: free-form numeric figures (callback_errors, per-topic counts, ...).
        error: last error message ("" if none).
    """

    service: str
    state: str
    rate_hz: float
    jitter_s: float
    bad_messages: int
    info: dict[str, float]
    error: str = ""


MESSAGE_TYPES: tuple[type[Message], ...] = (
    DeviceState, OperatorCommand, JointState, GripperPose, CatheterState, ContactForces,
    BaseWrench, HapticForce, ForceHandlingCommand, SimControl, StepTick, ServiceStatus,
    RenderedForce)  # appended after the original set

AnyMessage = Union[DeviceState, OperatorCommand, JointState, GripperPose, CatheterState,  # noqa: UP007
                   ContactForces, BaseWrench, HapticForce, ForceHandlingCommand, SimControl,
                   StepTick, ServiceStatus, RenderedForce]


def fmt_shape(shape: tuple[int | str, ...]) -> str:
    """Format a shape like Python does, without spaces: ``(3,)``, ``(n,3)``."""
    return "(" + ",".join(map(str, shape)) + ("," if len(shape) == 1 else "") + ")"


@functools.cache
def optional_fields(type_: type[Message]) -> frozenset[str]:
    """Names of the fields of ``type_`` whose default is None."""
    return frozenset(f.name for f in msgspec.structs.fields(type_) if f.default is None)


def field_problem(msg: Message) -> str:
    """Return "" if every `Array` field of ``msg`` has its declared dtype and shape, else why not.

    Sizes named by a letter (``"n"``, ``"k"``) must agree across the fields of the message.
    """
    if not msg.ARRAYS:
        return ""
    sizes: dict[str, int] = {}
    for name, (dtype, spec) in msg.ARRAYS.items():
        value = getattr(msg, name)
        if value is None:
            if name in optional_fields(type(msg)):
                continue  # an optional array the producer did not send
            return f"field {name}: expected an array, got None"
        if dtype == "list":
            shape: tuple[int, ...] = (len(value),)
        else:
            problem = array_problem(value)
            if problem:
                return f"field {name}: {problem}"
            if value.dtype != dtype:
                return f"field {name}: expected dtype {DTYPE_NAMES[dtype]}, got {DTYPE_NAMES[value.dtype]}"
            shape = value.shape
        if len(shape) != len(spec):
            return f"field {name}: expected shape {fmt_shape(spec)}, got {fmt_shape(shape)}"
        for dim, want in zip(shape, spec):
            if isinstance(want, str):
                want = sizes.setdefault(want, dim)
            if dim != want:
                bound = "".join(f", {k}={v}" for k, v in sizes.items() if k in spec)
                return f"field {name}: expected shape {fmt_shape(spec)}{bound}, got {fmt_shape(shape)}"
    return ""


def _check_source(type_: type[Message]) -> str:
    """Python source of ``arrays_ok`` for ``type_``: its ``ARRAYS`` spec unrolled into straight-line
    tests (see `arrays_ok`)."""
    lines = ["def arrays_ok(msg):"]
    bound: set[str] = set()
    optional = optional_fields(type_)
    for name, (dtype, spec) in type_.ARRAYS.items():
        lines.append(f"    v = msg.{name}")
        if name in optional:
            lines.append("    if v is not None:")
            ind = "        "
        else:
            lines.append("    if v is None: return False")
            ind = "    "
        if dtype == "list":
            lines.append(f"{ind}if type(v) is not list: return False")
            dims = ["len(v)"]
        else:
            lines.append(f"{ind}if type(v) is not Array or v.dtype != {dtype!r}: return False")
            lines.append(f"{ind}s = v.shape")
            lines.append(f"{ind}if type(s) is not tuple or len(s) != {len(spec)}: return False")
            dims = [f"s[{i}]" for i in range(len(spec))]
        count = []
        for dim, want in zip(dims, spec):
            if isinstance(want, str):
                if want in bound:
                    lines.append(f"{ind}if {dim} != {want}: return False")
                else:
                    lines.append(f"{ind}{want} = {dim}")
                    lines.append(f"{ind}if {want} < 0: return False")
                    bound.add(want)
                count.append(want)
            else:
                lines.append(f"{ind}if {dim} != {int(want)}: return False")
                count.append(str(int(want)))
        if dtype != "list":
            size = " * ".join([*count, str(DTYPES[dtype].itemsize)])
            lines.append(f"{ind}d = v.data")
            lines.append(f"{ind}if type(d) is not memoryview or d.nbytes != {size}: return False")
    lines.append("    return True")
    return "\n".join(lines) + "\n"


@functools.cache
def arrays_ok(type_: type[Message]) -> Callable[[Message], bool]:
    """A fast test of a ``type_`` message's `Array` fields: True only if `field_problem` finds
    nothing (the decoders' hot path; `field_problem` then names any problem).

    Generated from ``type_.ARRAYS`` as straight-line code (each field's dtype code, shape and byte
    length against constants or the sizes bound by earlier fields): 0.5-1 us against 4-11 us for
    the general loop of `field_problem`. It may answer False for a message `field_problem` accepts
    (a shape given as a list, bytes instead of a memoryview: constructed, not decoded), never True
    for one it rejects (tested on random arrays).
    """
    scope: dict[str, object] = {"Array": Array}
    exec(compile(_check_source(type_), f"<arrays_ok {type_.__name__}>", "exec"), scope)  # noqa: S102
    return scope["arrays_ok"]  # type: ignore[return-value]


def validate(msg: Message) -> None:
    """Check the array fields of ``msg`` against its declared dtypes and shapes.

    Raises:
        ValueError: naming the type, the field and the problem.
    """
    problem = field_problem(msg)
    if problem:
        raise ValueError(f"{type(msg).__name__}: {problem}")

