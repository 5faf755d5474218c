"""Zenoh session set-up for cathlab: config builder, endpoint discovery scheme, QoS presets.

Discovery without multicast (docs/runtime.md):

* ``--listen`` / ``--connect`` given: the session listens on the ``--listen`` endpoints
  (or, when none, on an ephemeral loopback port so that other peers can reach it) and
  connects to the ``--connect`` endpoints. Gossip over those links meshes all peers.
* ``--connect`` to a non-loopback endpoint (a router on another host) and no ``--listen``:
  the session is a *client* of that router, which routes everything (a peer's loopback
  listener would be unreachable from the other host).
* nothing given: *claim or join* the rendezvous `rendezvous()` (``tcp/127.0.0.1:7447``,
  or ``$CATHLAB_RENDEZVOUS``). The first process binds it; every later one (or every one,
  when a router holds it) finds it taken and connects to it instead.
"""
from __future__ import annotations

import json
import os
import socket
from collections.abc import Sequence
from typing import Any

import zenoh

DEFAULT_RENDEZVOUS = "tcp/127.0.0.1:7447"
EPHEMERAL_LOOPBACK = "tcp/127.0.0.1:0"
RENDEZVOUS_ENV = "CATHLAB_RENDEZVOUS"
#: Zenoh link lease, ms: a peer that stops answering (frozen, unplugged) is dropped and its
#: liveliness tokens vanish after this long (zenoh's default is 10 s). A killed process's
#: TCP links close at once, so that case is detected in milliseconds regardless.
LEASE_MS = 2000
#: Zenoh's thread pools for a cathlab process, unless ``$ZENOH_RUNTIME`` says otherwise: the
#: links' reactors ("acc" for accepted links, "net" for connected ones) handed over to a single
#: "rx" worker. By default a received message woke three Zenoh threads before it reached Python
#: (the reactor's, then one of two rx workers, whose work-stealing woke the other too); handed
#: over, it wakes one. A 1 kHz ping-pong between two processes (docs/runtime.md) then costs ~20 %
#: less CPU per message on each side. "tx" keeps its own thread: a router forwarding with a
#: blocking put on the thread that must also drain the queue stalls (the two-host test caught it).
ZENOH_RUNTIME_DEFAULT = "(acc: (handover: rx), net: (handover: rx), rx: (worker_threads: 1))"
ZENOH_RUNTIME_ENV = "ZENOH_RUNTIME"


def use_runtime_default() -> str:
    """Set ``$ZENOH_RUNTIME`` to `ZENOH_RUNTIME_DEFAULT` unless the user set it; return the value
    in effect. Zenoh reads it when it starts its thread pools, i.e. at this process's first
    session, so this must run before that (`open_session` calls it); processes started from
    here inherit it."""
    return os.environ.setdefault(ZENOH_RUNTIME_ENV, ZENOH_RUNTIME_DEFAULT)


def rendezvous() -> str:
    """The claim-or-join endpoint used when no endpoint is given: ``$CATHLAB_RENDEZVOUS`` or 7447."""
    return os.environ.get(RENDEZVOUS_ENV) or DEFAULT_RENDEZVOUS


class SessionError(RuntimeError):
    """A Zenoh session could not be opened (bad endpoint, port taken, ...)."""


#: name -> keyword arguments of ``Session.declare_publisher``. "realtime": device and force
#: topics; "data": state; "control": low-rate commands that must not be dropped.
QOS: dict[str, dict[str, Any]] = {
    "realtime": {"priority": zenoh.Priority.REAL_TIME, "express": True,
                 "congestion_control": zenoh.CongestionControl.DROP},
    "data": {"priority": zenoh.Priority.DATA, "express": False,
             "congestion_control": zenoh.CongestionControl.DROP},
    "control": {"priority": zenoh.Priority.INTERACTIVE_HIGH, "express": True,
                "congestion_control": zenoh.CongestionControl.BLOCK},
}


def qos_kwargs(qos: str, lockstep: bool = False) -> dict[str, Any]:
    """Publisher keyword arguments for a QoS preset; ``lockstep`` turns dropping into blocking.

    Raises:
        ValueError: unknown preset name.
    """
    try:
        kwargs = dict(QOS[qos])
    except KeyError:
        raise ValueError(f"qos {qos!r}: expected one of {sorted(QOS)}") from None
    if lockstep:  # a dropped message would stall the lockstep chain forever
        kwargs["congestion_control"] = zenoh.CongestionControl.BLOCK
    return kwargs


def zenoh_config(connect: Sequence[str] = (), listen: Sequence[str] = (), mode: str = "peer",
                 multicast: bool = False) -> zenoh.Config:
    """Build a Zenoh config: ``mode``, explicit endpoints, multicast scouting off by default.

    With ``connect`` but no ``listen``, a peer listens on an ephemeral loopback port so
    that the peers it learns of by gossip can connect to it. The link lease is `LEASE_MS`. Nothing binds a non-loopback
    address unless an endpoint says so.

    Raises:
        SessionError: ``mode`` is not peer/router/client or an endpoint is not "proto/addr".
    """
    if mode not in ("peer", "router", "client"):
        raise SessionError(f"mode {mode!r}: expected peer, router or client")
    for ep in (*connect, *listen):
        if "/" not in ep:
            raise SessionError(f"endpoint {ep!r}: expected proto/host:port, e.g. tcp/127.0.0.1:7447")
    if not listen and mode == "peer":
        listen = [EPHEMERAL_LOOPBACK]
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    return conf


def open_session(connect: Sequence[str] = (), listen: Sequence[str] = (), mode: str = "peer",
                 multicast: bool = False) -> zenoh.Session:
    """Open a Zenoh session with the cathlab discovery scheme (see the module docstring).

    Usable outside a `Service` (tests, tools). Close it with ``session.close()``.

    Raises:
        SessionError: the session could not be opened (e.g. a ``listen`` port is taken).
    """
    use_runtime_default()
    if mode == "peer" and not listen and any(not _is_loopback(ep) for ep in connect):
        # Joining a router on another host: a peer would advertise only its loopback listener,
        # which the other host's peers cannot reach, and peers do not route for each other —
        # tokens and samples from the far side would never arrive. A client goes through the router.
        mode = "client"
    if not connect and not listen and mode == "peer":
        meeting = rendezvous()
        try:  # claim the rendezvous ...
            return zenoh.open(zenoh_config(listen=[meeting], multicast=multicast))
        except zenoh.ZError:  # ... or join whoever holds it
            connect = [meeting]
    try:
        return zenoh.open(zenoh_config(connect, listen, mode, multicast))
    except zenoh.ZError as exc:
        first = str(exc).split(" at /")[0]
        raise SessionError(f"cannot open zenoh session (listen={list(listen)}, connect={list(connect)}): {first}") from None


def _is_loopback(endpoint: str) -> bool:
    """True for ``proto/127.x.x.x:port``, ``proto/localhost:port`` and ``proto/[::1]:port``."""
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    return host == "localhost" or host == "::1" or host.startswith("127.")


def free_endpoint(host: str = "127.0.0.1") -> str:
    """Return ``tcp/<host>:<port>`` with a port that was free a moment ago (for tests)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"
