"""``cathlab router``: a Zenoh router for multi-machine stacks (or a fixed rendezvous on one machine).

Services on other machines reach each other through it with ``--connect tcp/<host>:7447``.
By default it listens on loopback only; give ``--listen tcp/0.0.0.0:7447`` to accept other
machines. Stops cleanly on SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import logging
import sys
import threading
from collections.abc import Sequence

from services._runtime_log import configure_logging
from services._runtime_session import DEFAULT_RENDEZVOUS, SessionError, open_session
from services._runtime_signals import on_signals

LOG = logging.getLogger("cathlab.router")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cathlab router", description="Run a Zenoh router for multi-machine "
                                     "stacks (or a fixed rendezvous on one machine).")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help=f"endpoint to listen on (repeatable; default: {DEFAULT_RENDEZVOUS})")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="another router to connect to (repeatable)")
    parser.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    return parser


def main(argv: Sequence[str]) -> int:
    """Run the router until SIGINT/SIGTERM; exit code 0, or 2 if it cannot listen."""
    args = _parser().parse_args(list(argv))
    configure_logging(args.log_level)
    listen = args.listen or [DEFAULT_RENDEZVOUS]
    try:
        session = open_session(connect=args.connect, listen=listen, mode="router")
    except SessionError as exc:
        LOG.error(str(exc))
        return 2
    stop = threading.Event()
    on_signals(lambda _signum: stop.set())
    LOG.info(f"router {session.info.zid()} listening on {', '.join(listen)}")
    while not stop.wait(0.2):
        pass
    session.close()
    LOG.info("router stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
