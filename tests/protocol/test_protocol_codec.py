"""Codec: round trips of every message type, zero-copy arrays, and DecodeError on bad bytes."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from protocol_samples import samples

import protocol
from protocol import (
    MESSAGE_TYPES,
    Array,
    CatheterState,
    ContactForces,
    DecodeError,
    JointState,
    StepTick,
    decode,
    decode_any,
    encode,
    to_array,
)

SAMPLES = samples()


def _assert_same(a: protocol.Message, b: protocol.Message) -> None:
    assert type(a) is type(b)
    for name in a.__struct_fields__:
        va, vb = getattr(a, name), getattr(b, name)
        if isinstance(va, Array):
            assert va.dtype == vb.dtype and va.shape == vb.shape
            np.testing.assert_array_equal(va.numpy(), vb.numpy())
        else:
            assert va == vb, name


def test_every_message_type_has_a_sample():
    assert sorted(SAMPLES) == sorted(t.__name__ for t in MESSAGE_TYPES)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip(name):
    msg = SAMPLES[name]
    back = decode(encode(msg), type(msg))
    _assert_same(msg, back)
    assert back == msg
    _assert_same(msg, decode_any(encode(msg)))


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_every_truncation_raises_decode_error(name):
    data = encode(SAMPLES[name])
    for cut in range(len(data)):
        with pytest.raises(DecodeError, match=f"^{name}: "):
            decode(data[:cut], type(SAMPLES[name]))


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_wrong_type_raises_decode_error_naming_the_requested_type(name):
    data = encode(SAMPLES[name])
    other = StepTick if name != "StepTick" else CatheterState
    with pytest.raises(DecodeError, match=f"^{other.__name__}: .*type"):
        decode(data, other)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_garbage_raises_only_decode_error(data):
    for type_ in (CatheterState, ContactForces, JointState):
        try:
            decode(data, type_)
        except DecodeError:
            pass
    try:
        decode_any(data)
    except DecodeError:
        pass


def _contacts(**arrays: Array) -> bytes:
    k3 = to_array(np.zeros((1, 3)))
    fields = {"node": to_array([1]), "point_W": k3, "normal_W": k3, "force_W": k3, **arrays}
    return encode(ContactForces(n_nodes=3, **fields))


@pytest.mark.parametrize(("arrays", "message"), [
    ({"force_W": Array(dtype="f8", shape=(1, 3), data=memoryview(b"\0" * 8))},
     "ContactForces: field force_W: expected 24 bytes for shape (1,3) float64, got 8"),
    ({"force_W": Array(dtype="f4", shape=(1, 3), data=memoryview(b"\0" * 12))},
     "ContactForces: field force_W: unknown dtype code 'f4' (expected one of ['f8', 'i4'])"),
    ({"node": to_array([1.0])},
     "ContactForces: field node: expected dtype int32, got float64"),
    ({"normal_W": to_array(np.zeros((2, 3)))},
     "ContactForces: field normal_W: expected shape (k,3), k=1, got (2,3)"),
    ({"point_W": to_array(np.zeros((1, 4)))},
     "ContactForces: field point_W: expected shape (k,3), k=1, got (1,4)"),
    ({"force_W": to_array(np.zeros(3))},
     "ContactForces: field force_W: expected shape (k,3), got (3,)"),
    ({"base_force_W": to_array(np.zeros(2))},
     "ContactForces: field base_force_W: expected shape (3,), got (2,)"),
])
def test_array_problems_are_named(arrays, message):
    with pytest.raises(DecodeError) as info:
        decode(_contacts(**arrays), ContactForces)
    assert str(info.value) == message


def test_an_optional_array_may_be_absent_but_a_required_one_may_not():
    msg = decode(_contacts(), ContactForces)
    assert msg.base_force_W is None and msg.base_torque_W is None
    with_base = decode(_contacts(base_force_W=to_array([1.0, 2.0, 3.0]), base_torque_W=to_array(np.zeros(3))),
                       ContactForces)
    assert with_base.base_force_W.numpy().tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(DecodeError, match=r"^ContactForces: Expected `object`, got `None` - at `\$.force_W`$"):
        decode(_contacts(force_W=None), ContactForces)
    bad = ContactForces(n_nodes=3, node=to_array([1]), point_W=None, normal_W=to_array(np.zeros((1, 3))),
                        force_W=to_array(np.zeros((1, 3))))
    with pytest.raises(ValueError, match=r"^ContactForces: field point_W: expected an array, got None$"):
        protocol.validate(bad)


def test_joint_names_must_match_joint_count():
    bad = JointState(names=["a"], q=to_array([0.0, 1.0]), dq=to_array([0.0, 1.0]), commanded=False)
    with pytest.raises(DecodeError, match=r"^JointState: field q: expected shape \(n,\), n=1, got \(2,\)$"):
        decode(encode(bad), JointState)


def test_wrong_field_type_names_the_field():
    data = msgspec.msgpack.encode({"type": "SimControl", "command": 3})
    with pytest.raises(DecodeError, match=r"^SimControl: Expected `str`, got `int` - at `\$.command`$"):
        decode(data, protocol.SimControl)


def test_missing_required_field_is_named():
    data = msgspec.msgpack.encode({"type": "SimControl"})
    with pytest.raises(DecodeError, match="SimControl: Object missing required field `command`"):
        decode(data, protocol.SimControl)


def test_unknown_extra_fields_are_ignored_for_forward_compatibility():
    data = msgspec.msgpack.encode({"type": "SimControl", "command": "pause", "added_in_v9": 1.0})
    assert decode(data, protocol.SimControl).command == "pause"


def test_decoded_arrays_are_zero_copy_views_of_the_payload():
    p_W = np.arange(12.0).reshape(4, 3)
    buf = bytearray(encode(CatheterState(p_W=to_array(p_W), quat_W=to_array(np.zeros((4, 4))), radius=1.0)))
    view = decode(buf, CatheterState).p_W.numpy()
    np.testing.assert_array_equal(view, p_W)
    offset = bytes(buf).index(p_W.tobytes())
    buf[offset:offset + 8] = np.float64(-5.0).tobytes()  # write into the payload ...
    assert view[0, 0] == -5.0  # ... and the decoded array sees it: no copy was made


def test_arrays_decoded_from_bytes_are_read_only():
    msg = decode(encode(SAMPLES["CatheterState"]), CatheterState)
    with pytest.raises(ValueError):
        msg.p_W.numpy()[0, 0] = 1.0


def test_to_array_types_and_copies():
    ints = to_array(np.array([1, 2], dtype=np.int64))
    assert ints.dtype == "i4" and ints.numpy().dtype == np.dtype("<i4")
    src = np.ones((2, 3), dtype=np.float32)[:, ::2]  # non-contiguous float32
    arr = to_array(src)
    assert arr.dtype == "f8" and arr.shape == (2, 2) and arr.numpy().dtype == np.dtype("<f8")
    src[0, 0] = 9.0
    assert arr.numpy()[0, 0] == 1.0
    assert to_array(np.array([1.5]), dtype="f8").numpy()[0] == 1.5
    with pytest.raises(ValueError, match="int32"):
        to_array(np.array([2**40]))
    with pytest.raises(ValueError, match="dtype must be one of"):
        to_array([1.0], dtype="f4")


def test_big_endian_input_goes_little_endian_on_the_wire():
    arr = to_array(np.array([1.0, 2.0], dtype=">f8"))
    assert bytes(arr.data) == np.array([1.0, 2.0], dtype="<f8").tobytes()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 300), st.floats(-1e6, 1e6), st.integers(0, 2**62))
def test_catheter_state_round_trip_any_size(n, value, seq):
    rng = np.random.default_rng(n)
    p_W = rng.normal(size=(n, 3)) * value
    msg = CatheterState(seq=seq, p_W=to_array(p_W), quat_W=to_array(rng.normal(size=(n, 4))), radius=abs(value))
    back = decode(encode(msg), CatheterState)
    np.testing.assert_array_equal(back.p_W.numpy(), msg.p_W.numpy())
    assert back.seq == seq and back.radius == abs(value)


def test_non_bytes_payloads():
    class ZBytesLike:  # what zenoh hands a subscriber
        def __init__(self, data: bytes) -> None:
            self.data = data

        def to_bytes(self) -> bytes:
            return self.data

    assert decode(ZBytesLike(encode(SAMPLES["StepTick"])), StepTick) == SAMPLES["StepTick"]
    with pytest.raises(DecodeError, match="^StepTick: expected a bytes-like payload, got int$"):
        decode(3, StepTick)
    with pytest.raises(DecodeError, match="^message: expected a bytes-like payload, got str$"):
        decode_any("x")


def test_decode_rejects_non_message_types():
    with pytest.raises(TypeError, match="not a protocol message type"):
        decode(b"", dict)  # type: ignore[type-var]


def test_validate_checks_constructed_messages():
    bad = CatheterState(p_W=to_array(np.zeros((3, 3))), quat_W=to_array(np.zeros((2, 4))), radius=1.0)
    with pytest.raises(ValueError, match=r"^CatheterState: field quat_W: expected shape \(n,4\), n=3, got \(2,4\)$"):
        protocol.validate(bad)
    protocol.validate(SAMPLES["CatheterState"])


def test_make_decoder_matches_decode():
    from protocol.codec import make_decoder

    for name, msg in SAMPLES.items():
        fast = make_decoder(type(msg))
        assert fast(encode(msg)) == decode(encode(msg), type(msg)), name
    fast = make_decoder(ContactForces)
    with pytest.raises(DecodeError, match="^ContactForces: field force_W: expected 24 bytes"):
        fast(_contacts(force_W=Array(dtype="f8", shape=(1, 3), data=memoryview(b"\0" * 8))))
    with pytest.raises(DecodeError, match="^ContactForces: Input data was truncated"):
        fast(encode(SAMPLES["ContactForces"])[:-1])
    with pytest.raises(DecodeError, match="^ContactForces: expected a bytes-like payload, got int"):
        fast(3)  # type: ignore[arg-type]


@pytest.mark.parametrize("arr, problem", [
    (Array(dtype="f8", shape=(-1,), data=memoryview(bytes(24))), "negative dimension in shape (-1,)"),
    (Array(dtype="f8", shape=(2, 3), data=memoryview(bytes(24))), "expected 48 bytes for shape (2,3) float64, got 24"),
    (Array(dtype="f8", shape=(3,), data=memoryview(bytes(20))), "expected 24 bytes for shape (3,) float64, got 20"),
    (Array(dtype="f4", shape=(3,), data=memoryview(bytes(12))), "unknown dtype code 'f4'"),
])
def test_numpy_of_an_inconsistent_array_says_what_is_wrong(arr, problem):
    """numpy() takes the consistent case first (a view whose shape is the declared one); a shape
    with -1, which reshape would fill in, or a byte count that fits another shape, is still an error."""
    with pytest.raises(ValueError, match=problem.replace("(", r"\(").replace(")", r"\)")):
        arr.numpy()


def test_numpy_of_consistent_arrays_including_empty_ones():
    for values in (np.arange(6.0).reshape(2, 3), np.zeros((0, 3)), np.array([1, -2, 3], np.int32)):
        view = to_array(values).numpy()
        assert view.shape == values.shape and view.dtype == values.dtype and np.array_equal(view, values)


_ARRAY_TYPES = [t for t in MESSAGE_TYPES if t.ARRAYS]


@st.composite
def _messages_with_random_arrays(draw):
    """A sample message whose array fields are replaced: each one consistent with sizes drawn per
    letter (so whole messages are often valid), or None, or random dtype / shape / byte count."""
    type_ = draw(st.sampled_from(_ARRAY_TYPES))
    sizes = {letter: draw(st.integers(0, 3)) for letter in "nk"}
    fields = {}
    for name, (dtype, spec) in type_.ARRAYS.items():
        shape = tuple(sizes[d] if isinstance(d, str) else d for d in spec)
        kind = draw(st.sampled_from(["valid", "valid", "valid", "none", "random"]))
        if kind == "none":
            fields[name] = None
        elif dtype == "list":
            n = shape[0] if kind == "valid" else draw(st.integers(0, 4))
            fields[name] = [f"j{i}" for i in range(n)]
        else:
            if kind == "random":
                dtype = draw(st.sampled_from(["f8", "i4", "f4"]))
                shape = tuple(draw(st.lists(st.integers(-1, 4), max_size=3)))
            count = int(np.prod(shape)) if all(d >= 0 for d in shape) else 1
            nbytes = count * (4 if dtype == "i4" else 8)
            if kind == "random":
                nbytes = max(0, nbytes + draw(st.sampled_from([0, 0, -8, 8, -4])))
            fields[name] = Array(dtype=dtype, shape=shape, data=memoryview(bytes(nbytes)))
    return msgspec.structs.replace(SAMPLES[type_.__name__], **fields)


@settings(max_examples=1500, deadline=None)
@given(_messages_with_random_arrays())
def test_the_generated_array_check_agrees_with_field_problem(msg):
    """`arrays_ok` (the decoders' fast path) accepts exactly what `field_problem` accepts, for arrays
    as decoding makes them (tuple shapes, memoryview data); and decoding reports the same problem."""
    from protocol.messages import arrays_ok, field_problem, optional_fields

    problem = field_problem(msg)
    assert arrays_ok(type(msg))(msg) == (problem == "")
    required_none = any(getattr(msg, f) is None for f in type(msg).ARRAYS if f not in optional_fields(type(msg)))
    if problem and not required_none:  # (msgspec itself rejects a required field left None)
        with pytest.raises(DecodeError) as info:
            decode(encode(msg), type(msg))
        assert str(info.value) == f"{type(msg).__name__}: {problem}"


def test_every_decoded_sample_takes_the_fast_check():
    from protocol.messages import arrays_ok

    for name, msg in SAMPLES.items():
        assert arrays_ok(type(msg))(decode(encode(msg), type(msg))), name


def test_to_array_of_native_arrays_copies_in_c_order():
    src = np.arange(12.0).reshape(3, 4)
    view = src[:, ::2]  # float64, not contiguous
    arr = to_array(view)
    assert arr.dtype == "f8" and arr.shape == (3, 2) and type(arr.shape) is tuple
    np.testing.assert_array_equal(arr.numpy(), view)
    src[0, 0] = -1.0
    assert arr.numpy()[0, 0] == 0.0  # a copy
    ints = to_array(np.array([[1, -2]], np.int32))
    assert ints.dtype == "i4" and ints.shape == (1, 2) and ints.numpy().tolist() == [[1, -2]]
    assert to_array(np.zeros((0, 3))).shape == (0, 3)
