"""Codec: msgpack via msgspec, one cached typed decoder per message type.

``encode(msg) -> bytes`` and ``decode(data, Type) -> msg``. Decoding checks the type
tag, every field's type, and every `Array`'s dtype, shape and byte length; any failure
raises `DecodeError` whose message names the type and the problem.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import msgspec

from protocol.messages import MESSAGE_TYPES, AnyMessage, Message, arrays_ok, field_problem

M = TypeVar("M", bound=Message)

_ENCODER = msgspec.msgpack.Encoder()
_DECODERS: dict[type, msgspec.msgpack.Decoder[Any]] = {t: msgspec.msgpack.Decoder(t) for t in MESSAGE_TYPES}
_ANY_DECODER: msgspec.msgpack.Decoder[Any] = msgspec.msgpack.Decoder(AnyMessage)
BY_NAME: dict[str, type[Message]] = {t.__name__: t for t in MESSAGE_TYPES}


class DecodeError(ValueError):
    """A payload could not be decoded into the requested message type."""


def encode(msg: Message) -> bytes:
    """Serialize a message to msgpack bytes (see protocol/README.md for the layout).

    Raises:
        TypeError: ``msg`` holds a value msgspec cannot encode.
    """
    return _ENCODER.encode(msg)


def _as_buffer(data: Any, name: str) -> Any:
    if isinstance(data, (bytes, bytearray, memoryview)):
        return data
    to_bytes = getattr(data, "to_bytes", None)  # zenoh.ZBytes (protocol does not import zenoh)
    if callable(to_bytes) and not isinstance(data, int):  # int.to_bytes is something else
        return to_bytes()
    raise DecodeError(f"{name}: expected a bytes-like payload, got {type(data).__name__}")


def decode(data: Any, type_: type[M]) -> M:
    """Decode ``data`` as a ``type_`` message; arrays are zero-copy read-only views into ``data``.

    ``data`` is bytes, bytearray, memoryview, or anything with ``to_bytes()`` (a zenoh
    payload: copied once).

    Raises:
        DecodeError: not msgpack, truncated, another message type, a wrong field type,
            or an array whose dtype/shape/length is wrong. The message names the type.
        TypeError: ``type_`` is not a protocol message type.
    """
    decoder = _DECODERS.get(type_)
    if decoder is None:
        raise TypeError(f"decode: {type_!r} is not a protocol message type")
    try:
        msg = decoder.decode(_as_buffer(data, type_.__name__))
    except msgspec.DecodeError as exc:
        raise DecodeError(f"{type_.__name__}: {exc}") from None
    if arrays_ok(type_)(msg):
        return msg  # type: ignore[no-any-return]
    problem = field_problem(msg)
    if problem:
        raise DecodeError(f"{type_.__name__}: {problem}")
    return msg  # type: ignore[no-any-return]


def make_decoder(type_: type[M]) -> Callable[[bytes | bytearray | memoryview], M]:
    """A decoding function for one type (the subscriber hot path: no lookups per call).

    The function behaves like ``decode(data, type_)`` for bytes-like ``data``.

    Raises:
        TypeError: ``type_`` is not a protocol message type.
    """
    decoder = _DECODERS.get(type_)
    if decoder is None:
        raise TypeError(f"make_decoder: {type_!r} is not a protocol message type")
    raw_decode, name, has_arrays = decoder.decode, type_.__name__, bool(type_.ARRAYS)
    fast_ok = arrays_ok(type_)

    def decode_one(data: bytes | bytearray | memoryview) -> M:
        try:
            msg = raw_decode(data)
        except msgspec.DecodeError as exc:
            raise DecodeError(f"{name}: {exc}") from None
        except TypeError:  # not a buffer
            raise DecodeError(f"{name}: expected a bytes-like payload, got {type(data).__name__}") from None
        if has_arrays and not fast_ok(msg):
            problem = field_problem(msg)
            if problem:
                raise DecodeError(f"{name}: {problem}")
        return msg  # type: ignore[no-any-return]

    return decode_one


def decode_any(data: Any) -> Message:
    """Decode a payload of any message type, chosen by its ``type`` tag.

    Raises:
        DecodeError: as `decode`; the message names the tagged type when it is known.
    """
    try:
        msg: Message = _ANY_DECODER.decode(_as_buffer(data, "message"))
    except msgspec.DecodeError as exc:
        raise DecodeError(f"message: {exc}") from None
    if arrays_ok(type(msg))(msg):
        return msg
    problem = field_problem(msg)
    if problem:
        raise DecodeError(f"{type(msg).__name__}: {problem}")
    return msg
