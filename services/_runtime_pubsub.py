"""Typed publisher / subscriber wrappers and liveliness helpers, usable with or without a `Service`."""
from __future__ import annotations

import collections
import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

import msgspec
import zenoh

from protocol import DecodeError, Message, encode, keys
from protocol.codec import make_decoder
from services._runtime_session import qos_kwargs

M = TypeVar("M", bound=Message)
_replace = msgspec.structs.replace
_now_ns = time.monotonic_ns
_LOG = logging.getLogger("cathlab.runtime")


class Publisher(Generic[M]):
    """Publishes messages of one type on one key; `put` fills ``seq`` and ``stamp_ns`` when 0.

    Thread-safe: a lock serialises ``put`` and ``close``, so a thread still publishing while the
    service shuts down never races the undeclare (zenoh raises "Already borrowed" then); a ``put``
    after ``close`` is dropped.
    """

    def __init__(self, session: zenoh.Session, key: str, type_: type[M], qos: str = "data",
                 lockstep: bool = False) -> None:
        """Declare the publisher on ``key``.

        Raises:
            ValueError: unknown ``qos`` preset.
        """
        self.key = key
        self.type = type_
        self.qos = qos
        self._pub = session.declare_publisher(key, **qos_kwargs(qos, lockstep))
        self._send = self._pub.put
        # A stream sample nobody subscribes to is not put (Zenoh would route it nowhere, at a
        # cost). Whether any subscriber matches is kept by Zenoh's matching listener (querying
        # `matching_status` on every put cost ~4 % of the gateway's samples in the stack). Its
        # callback may trail a new subscriber by a moment, so commands ("control") and lockstep
        # messages, which must not be lost, are always put.
        #
        # Behind a router (a client session, a peer joined to `cathlab router`) the matching
        # status is not trusted: it travels through the router and was seen to stay "no
        # subscriber" for a subscriber that had long been there, so every sample would be lost.
        # There every put is sent; whether a router is among the session's links is looked at
        # again at most once a second while samples go unmatched.
        self._session = session
        self._router_checked = -1.0
        self._behind_router = False
        self._matching = True
        self._match_listener = None
        if qos != "control" and not lockstep:
            self._match_listener = self._pub.declare_matching_listener(self._on_matching)
            self._matching = bool(self._pub.matching_status.matching)
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self._closed = False
        self.count = 0  # messages sent
        self.unmatched = 0  # messages not sent: no subscriber matched the key at the time

    def put(self, msg: M) -> M:
        """Encode and publish ``msg``; returns the message as sent (with seq/stamp_ns filled).

        Raises:
            TypeError: ``msg`` is not of the publisher's type.
        """
        if type(msg) is not self.type:
            raise TypeError(f"publisher {self.key}: expected {self.type.__name__}, got {type(msg).__name__}")
        seq = next(self._seq)
        if msg.seq == 0 or msg.stamp_ns == 0:
            msg = _replace(msg, seq=msg.seq or seq, stamp_ns=msg.stamp_ns or _now_ns())
        data = encode(msg)  # validates: a bad message is an error whether or not anyone listens
        with self._lock:
            if self._closed:
                return msg
            # nobody subscribed: skip the put, which on a session with peers still costs tens of
            # microseconds (the physics' BaseWrench and StepTick in a plain realtime stack: ~5 %
            # of its loop)
            if not self._matching and self._may_skip():
                self.unmatched += 1
                return msg
            self._send(data)
            self.count += 1
        return msg

    def put_lazy(self, build: Callable[[], M]) -> M | None:
        """`put` the message ``build()`` makes, but only build it when it would be sent: with no
        subscriber known for a stream key (see `put`) the message is counted in ``unmatched`` and
        not built (a 1 kHz service's message nobody reads cost 20-30 us a tick in the stack).
        Returns the message as sent, or None when it was not built."""
        if not self._matching and self._may_skip():
            self.unmatched += 1
            return None
        return self.put(build())

    def _may_skip(self) -> bool:
        """An unmatched sample may be skipped: the session has no router among its links."""
        now = time.monotonic()
        if now - self._router_checked >= 1.0:
            self._router_checked = now
            try:
                self._behind_router = bool(list(self._session.info.routers_zid()))
            except Exception:  # noqa: BLE001  # a closing session: keep the last answer
                pass
        return not self._behind_router

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self._matching = bool(status.matching)

    def close(self) -> None:
        """Undeclare the publisher (idempotent; waits for a ``put`` in progress)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                if self._match_listener is not None:
                    self._match_listener.undeclare()
                self._pub.undeclare()
            except zenoh.ZError:
                pass


class _RateLimitedLog:
    """Logs at most once per ``period_s``, reporting how many messages were suppressed."""

    def __init__(self, logger: logging.Logger, period_s: float = 1.0) -> None:
        self.logger, self.period_s = logger, period_s
        self._last = -1e9
        self._suppressed = 0

    def __call__(self, level: int, text: str) -> None:
        now = time.monotonic()
        if now - self._last < self.period_s:
            self._suppressed += 1
            return
        extra = f" (+{self._suppressed} more since last report)" if self._suppressed else ""
        self._last, self._suppressed = now, 0
        self.logger.log(level, text + extra)


class Subscriber(Generic[M]):
    """Decodes every sample on ``key`` as ``type_``; bad payloads are logged (≤ 1/s), counted, dropped.

    With a ``callback`` it is called (on a Zenoh thread) with each decoded message; its
    exceptions are logged and counted, never propagated. Without one, messages are kept
    in a bounded queue and `wait` returns them (handy in tests and tools).

    ``polled=N``: samples wait in a Zenoh ring channel of N (the oldest dropped when it is full)
    and `poll` runs the callback on them in the caller's thread. A 1 kHz
    service that polls in its own loop then has no second Python thread contending with it
    for the GIL: with callbacks on a loaded 2-core machine, each sample waited for a GIL
    hand-over and the samples queued up by tens to hundreds of milliseconds.
    """

    def __init__(self, session: zenoh.Session, key: str, type_: type[M],
                 callback: Callable[[M], None] | None = None, *, logger: logging.Logger | None = None,
                 keep: int = 1000, polled: int = 0) -> None:
        self.key, self.type, self.callback = key, type_, callback
        self.received = 0
        self.bad_messages = 0
        self.callback_errors = 0
        self.latest: M | None = None
        self._queue: collections.deque[M] = collections.deque(maxlen=keep)
        self._cond = threading.Condition()
        self._log_bad = _RateLimitedLog(logger or _LOG)
        self._log_err = _RateLimitedLog(logger or _LOG)
        self._closed = False
        self._decode = make_decoder(type_)
        self.polled = int(polled)
        if self.polled:
            if callback is None:
                raise ValueError(f"subscriber {key}: polled=N needs a callback (poll runs it)")
            self._sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(self.polled))
            # the channel is read through its handler, not the subscriber: a thread blocked in
            # `recv` then does not hold the subscriber, which `close` (another thread) undeclares,
            # and that closes the channel, so the blocked `poll(block=True)` returns
            self._handler = self._sub.handler
        else:
            self._sub = session.declare_subscriber(key, self._on_sample)

    def poll(self, block: bool = False) -> int:
        """Polled subscribers: decode every waiting sample and run the callback on it, in order,
        in this thread. Returns the number of samples taken (0 after `close`).

        ``block``: first wait (the GIL released) until a sample arrives or the subscriber is
        closed, so that a service driven by this input wakes once per sample and never for
        nothing (see `Service.event_loop`); returns 0 only once closed.
        """
        n = 0
        if block and not self._closed:
            try:
                self._on_sample(self._handler.recv())
                n = 1
            except zenoh.ZError:  # closed (shutdown): the channel is empty and closed
                return 0
        while not self._closed:
            try:
                sample = self._handler.try_recv()
            except zenoh.ZError:  # undeclared under us (shutdown)
                break
            if sample is None:
                break
            self._on_sample(sample)
            n += 1
        return n

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if self._closed:
            return
        try:
            msg = self._decode(sample.payload.to_bytes())
        except DecodeError as exc:
            self.bad_messages += 1
            self._log_bad(logging.WARNING, f"dropped bad payload on {sample.key_expr}: {exc}")
            return
        self.received += 1
        if self.callback is None:
            with self._cond:
                self.latest = msg
                self._queue.append(msg)
                self._cond.notify_all()
            return
        self.latest = msg
        try:
            self.callback(msg)
        except Exception as exc:  # noqa: BLE001 -- a service never dies of a callback error
            self.callback_errors += 1
            self._log_err(logging.ERROR, f"callback on {self.key} raised {type(exc).__name__}: {exc}")

    def wait(self, predicate: Callable[[M], bool] | None = None, timeout: float = 2.0) -> M | None:
        """Pop queued messages until one satisfies ``predicate`` (any, if None); None on timeout.

        Only for subscribers created without a callback.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                while self._queue:
                    msg = self._queue.popleft()
                    if predicate is None or predicate(msg):
                        return msg
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self._cond.wait(remaining):
                    return None

    def drain(self) -> list[M]:
        """Remove and return every queued message."""
        with self._cond:
            out = list(self._queue)
            self._queue.clear()
        return out

    def close(self) -> None:
        """Undeclare the subscriber (idempotent)."""
        self._closed = True
        try:
            self._sub.undeclare()
        except zenoh.ZError:
            pass


class LivelinessWatcher:
    """Tracks which services of a simulation hold a liveliness token (history included).

    ``on_change(service, alive)`` is called on a Zenoh thread when a token appears or goes.
    """

    def __init__(self, session: zenoh.Session, sim_id: str,
                 on_change: Callable[[str, bool], None] | None = None) -> None:
        self.sim_id = sim_id
        self.alive: set[str] = set()
        self._on_change = on_change
        self._cond = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(keys.alive_all(sim_id), self._on_sample,
                                                             history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        service = str(sample.key_expr).rsplit("/", 1)[-1]
        up = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            (self.alive.add if up else self.alive.discard)(service)
            self._cond.notify_all()
        if self._on_change is not None:
            try:
                self._on_change(service, up)
            except Exception as exc:  # noqa: BLE001 -- never kill the Zenoh thread
                _LOG.error(f"liveliness callback raised {type(exc).__name__}: {exc}")

    def wait(self, service: str, alive: bool = True, timeout: float = 5.0) -> bool:
        """Block until ``service`` is (``alive=True``) or is not alive; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while (service in self.alive) != alive:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(remaining)
            return True

    def close(self) -> None:
        """Undeclare the liveliness subscriber (idempotent)."""
        try:
            self._sub.undeclare()
        except zenoh.ZError:
            pass


def wait_alive(session: zenoh.Session, sim_id: str, service: str, timeout: float = 5.0) -> bool:
    """True once ``service``'s liveliness token in ``sim_id`` is seen, False after ``timeout`` s."""
    watcher = LivelinessWatcher(session, sim_id)
    try:
        return watcher.wait(service, True, timeout)
    finally:
        watcher.close()
