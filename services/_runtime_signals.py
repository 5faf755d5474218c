"""Stop signals handled in a thread of their own, never inside a Python signal handler.

A Python signal handler runs in the main thread between two bytecodes of whatever that thread
is doing. One that sets a `threading.Event` takes the event's (non-reentrant) lock; when the
signal lands while the main thread holds that same lock (inside ``event.wait()`` of a rate loop,
hundreds of times a second) the handler waits for itself and the process hangs for good, its
hard-exit watchdog never started. A handler also never runs while the main thread is inside a
long C call. So the handlers installed here do nothing; ``signal.set_wakeup_fd`` makes the
interpreter's C-level handler write each signal's number to a pipe at delivery, and a daemon
thread reads the pipe and calls the callback like any other code.
"""
from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _ignore(_signum: int, _frame: object) -> None:
    """The Python-level handler: the work is done by the watcher thread."""


def on_signals(callback: Callable[[int], None], signals: Iterable[int] = STOP_SIGNALS) -> None:
    """Call ``callback(signum)`` from a daemon thread for each of ``signals`` received.

    Call from the main thread (``signal`` requires it), once per process: it takes over the
    wakeup fd. The default SIGINT behaviour (KeyboardInterrupt) is replaced.

    Raises:
        ValueError: not called from the main thread.
    """
    wanted = {int(s) for s in signals}
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)  # the C handler must never block; a full pipe drops a byte
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    for sig in wanted:
        signal.signal(sig, _ignore)

    def watch() -> None:
        while True:
            for signum in os.read(read_fd, 64):
                if signum in wanted:
                    callback(signum)

    threading.Thread(target=watch, name="signals", daemon=True).start()
