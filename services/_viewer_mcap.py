"""MCAP layout of a cathlab recording: the writer (`McapSink`) and the readers.

Shared by ``cathlab record`` (writes), ``cathlab replay`` and ``cathlab plot`` (read).

Layout — every Zenoh key ``cathlab/<sim_id>/<service>/<topic>`` gets **two channels**:

* topic ``<key>``, message encoding ``json``, schema ``cathlab.<Type>`` (``jsonschema``): a JSON
  view of the message for Foxglove and other tools. Every `protocol.Array` becomes a (nested)
  list of numbers of its shape (so Foxglove plots ``/…/haptic_force.force_W[0]`` directly);
  NaN and ±Inf become ``null`` (JSON has no such numbers).
* topic ``<key>/msgpack``, message encoding ``msgpack``, schema ``cathlab.<Type>.msgpack``
  (``jsonschema``: the protocol's JSON Schema of the wire struct): the payload exactly as it was
  received on the bus. `replay` publishes these bytes; `protocol.decode` reads them.

Message records: ``log_time`` = wall-clock receive time (ns since the Unix epoch),
``publish_time`` = the same, ``sequence`` = the message's ``seq``. Chunks are zstd-compressed and
closed (and the file flushed) at least every ``flush_interval_s`` (1 s), so a recorder killed
with SIGKILL leaves a file readable by `iter_recording` up to its last flush.
"""
from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import msgspec
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

import protocol
from protocol import Array, DecodeError, Message, optional_fields

log = logging.getLogger(__name__)

#: suffix of the channel that holds the original msgpack bytes of a key
RAW_SUFFIX = "/msgpack"
#: MCAP profile string of cathlab recordings
PROFILE = "cathlab"
_JSON = msgspec.json.Encoder()


class RecordingError(Exception):
    """A recording cannot be written or read (not an MCAP file, unwritable path, ...)."""


class RecordedMessage(NamedTuple):
    """One message of a recording, as it travelled on the bus.

    Attributes:
        key: the Zenoh key it was published on.
        type_name: its message type name (``"HapticForce"``, ...).
        payload: the original msgpack bytes (decode with `protocol.decode`).
        log_time_ns: wall-clock receive time, ns since the Unix epoch.
    """

    key: str
    type_name: str
    payload: bytes
    log_time_ns: int


# --------------------------------------------------------------------------- JSON view


def json_view(msg: Message) -> bytes:
    """Encode ``msg`` as the recording's JSON view (arrays as nested lists, non-finite -> null)."""
    view: dict[str, Any] = {"type": type(msg).__name__}
    for name in msg.__struct_fields__:
        value = getattr(msg, name)
        if isinstance(value, Array):
            value = value.numpy().tolist()
        elif isinstance(value, float) and not math.isfinite(value):
            value = None
        view[name] = value
    return _JSON.encode(view)


def _array_schema(dtype: str, shape: tuple[int | str, ...]) -> dict[str, Any]:
    item: dict[str, Any] = {"type": "integer" if dtype == "i4" else "number"}
    for dim in reversed(shape):
        item = {"type": "array", "items": item}
        if isinstance(dim, int):
            item["minItems"] = item["maxItems"] = dim
    return item


def json_view_schema(type_: type[Message]) -> dict[str, Any]:
    """Self-contained JSON Schema (no ``$ref``) of `json_view`'s output for ``type_``.

    Numbers stay plain ``"type": "number"`` (single types are what every JSON Schema consumer,
    Foxglove included, reads); a non-finite value is written as ``null`` all the same.
    """
    wire = msgspec.json.schema(type_)
    body = dict(wire["$defs"][type_.__name__])
    props = dict(body["properties"])
    for name, (dtype, shape) in type_.ARRAYS.items():
        if dtype == "list":
            continue
        props[name] = _array_schema(dtype, shape)
        if name in optional_fields(type_):  # absent: null
            props[name]["type"] = ["array", "null"]
    body["properties"] = props
    body["title"] = f"cathlab.{type_.__name__}"
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **body}


def wire_schema(type_: type[Message]) -> dict[str, Any]:
    """The protocol's JSON Schema of ``type_``'s wire struct (what `protocol.encode` writes)."""
    return msgspec.json.schema(type_)


# --------------------------------------------------------------------------- writer


@dataclass
class SinkStats:
    """Counters of a `McapSink`."""

    messages: int = 0
    bad_messages: int = 0
    flushes: int = 0
    per_key: dict[str, int] = field(default_factory=dict)


class McapSink:
    """Writes bus messages into an MCAP file with the layout of this module.

    Not thread-safe: call it from one thread. ``write`` flushes by itself once
    ``flush_interval_s`` has passed since the last flush; call `close` at the end.

    Raises:
        RecordingError: the output cannot be opened for writing.
    """

    def __init__(self, out: Path | IO[bytes], *, sim_id: str = "default",
                 flush_interval_s: float = 1.0) -> None:
        self._own_stream = isinstance(out, (str, Path))
        self._stream: IO[bytes]
        if isinstance(out, (str, Path)):
            try:
                self._stream = open(out, "wb")
            except OSError as exc:
                raise RecordingError(f"cannot write recording {out}: {exc.strerror}") from None
        else:
            self._stream = out
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="cathlab (mcap-python)")
        self._writer.add_metadata("cathlab", {
            "sim_id": sim_id, "schema_version": str(protocol.SCHEMA_VERSION),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        self._schemas: dict[str, tuple[int, int]] = {}
        self._channels: dict[str, tuple[int, int]] = {}
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.stats = SinkStats()
        self._writer.flush()

    def _schema_ids(self, type_: type[Message]) -> tuple[int, int]:
        ids = self._schemas.get(type_.__name__)
        if ids is None:
            view = json.dumps(json_view_schema(type_)).encode()
            wire = json.dumps(wire_schema(type_)).encode()
            ids = (self._writer.register_schema(f"cathlab.{type_.__name__}", "jsonschema", view),
                   self._writer.register_schema(f"cathlab.{type_.__name__}.msgpack", "jsonschema", wire))
            self._schemas[type_.__name__] = ids
        return ids

    def _channel_ids(self, key: str, type_: type[Message]) -> tuple[int, int]:
        ids = self._channels.get(key)
        if ids is None:
            view_schema, wire_schema_id = self._schema_ids(type_)
            ids = (self._writer.register_channel(key, "json", view_schema),
                   self._writer.register_channel(key + RAW_SUFFIX, "msgpack", wire_schema_id))
            self._channels[key] = ids
        return ids

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> bool:
        """Record one payload received on ``key``; return False (and count it) if it does not decode.

        Args:
            key: the Zenoh key the payload arrived on.
            payload: msgpack bytes as published.
            log_time_ns: receive time, ns since the Unix epoch (default: now).
        """
        try:
            msg = protocol.decode_any(payload)
        except DecodeError as exc:
            self.stats.bad_messages += 1
            log.warning("recorder: dropped a bad payload on %s: %s", key, exc)
            return False
        t_ns = time.time_ns() if log_time_ns is None else log_time_ns
        view_id, raw_id = self._channel_ids(key, type(msg))
        self._writer.add_message(view_id, t_ns, json_view(msg), t_ns, sequence=msg.seq)
        self._writer.add_message(raw_id, t_ns, bytes(payload), t_ns, sequence=msg.seq)
        self.stats.messages += 1
        self.stats.per_key[key] = self.stats.per_key.get(key, 0) + 1
        self.maybe_flush()
        return True

    def maybe_flush(self) -> None:
        """Close the open chunk and flush the file if ``flush_interval_s`` has passed."""
        if time.monotonic() - self._last_flush >= self._flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and flush the file to the operating system now."""
        self._writer.flush()
        self._last_flush = time.monotonic()
        self.stats.flushes += 1

    def close(self) -> None:
        """Write the summary and footer (indexed file) and close the file."""
        self._writer.finish()
        self._stream.flush()
        if self._own_stream:
            self._stream.close()


# --------------------------------------------------------------------------- reader


def iter_recording(path: Path | str) -> Iterator[RecordedMessage]:
    """Yield the original messages of a recording in file (= receive) order.

    A file whose writer was killed (no summary/footer, a torn last chunk) is read up to
    its last complete record; the torn tail is logged and ignored.

    Raises:
        RecordingError: the file does not exist or is not an MCAP file.
    """
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"cannot read recording {path}: {exc.strerror}") from None
    with stream:
        try:
            reader = NonSeekingReader(stream, record_size_limit=1 << 30)
            records = reader.iter_messages(log_time_order=False)
            for schema, channel, message in _tolerant(records, path):
                if not channel.topic.endswith(RAW_SUFFIX) or schema is None:
                    continue
                type_name = schema.name.removeprefix("cathlab.").removesuffix(".msgpack")
                yield RecordedMessage(channel.topic[: -len(RAW_SUFFIX)], type_name,
                                      message.data, message.log_time)
        except McapError as exc:
            raise RecordingError(f"{path} is not a readable MCAP file: {exc}") from None


def _tolerant(records: Iterator[Any], path: Path | str) -> Iterator[Any]:
    """Pass records through; stop quietly at a truncated tail (EOF inside a record)."""
    count = 0
    while True:
        try:
            item = next(records)
        except StopIteration:
            return
        except Exception as exc:  # noqa: BLE001 - a torn tail fails in many ways (EOF, struct, zstd)
            if count == 0 and not _has_magic(path):
                raise RecordingError(f"{path} is not an MCAP file") from None
            log.info("recording %s ends in a torn record after %d messages (%s): ignored",
                     path, count, type(exc).__name__)
            return
        count += 1
        yield item


def _has_magic(path: Path | str) -> bool:
    with open(path, "rb") as f:
        return f.read(8) == b"\x89MCAP0\r\n"


def read_messages(path: Path | str) -> list[tuple[RecordedMessage, Message]]:
    """All messages of a recording, decoded with `protocol.decode`, in receive order.

    Raises:
        RecordingError: unreadable file, or a recorded payload that does not decode.
    """
    out: list[tuple[RecordedMessage, Message]] = []
    for rec in iter_recording(path):
        try:
            out.append((rec, protocol.decode_any(rec.payload)))
        except DecodeError as exc:
            raise RecordingError(f"{path}: message on {rec.key} does not decode: {exc}") from None
    return out
