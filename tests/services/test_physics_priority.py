"""The physics' stepping-thread scheduling (`services.physics.stepping_priority`), in fresh threads
so that the test process's own threads keep theirs."""
from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

from services.physics import FIFO_PRIORITY, NICE_BOOST, stepping_priority


def _in_thread(fn: Callable[[], Any]) -> Any:
    out: list[Any] = []
    thread = threading.Thread(target=lambda: out.append(fn()))
    thread.start()
    thread.join(10.0)
    assert out, "the thread did not finish"
    return out[0]


def _may(policy: str) -> bool:
    """Whether this process may raise a thread's scheduling so (tried on a throwaway thread)."""
    def probe() -> bool:
        try:
            if policy == "fifo":
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            else:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE_BOOST)
            return True
        except (PermissionError, OSError):
            return False
    return bool(_in_thread(probe))


def _run(policy: str, cpus: set[int] | None = None) -> tuple[str, int, int]:
    def body() -> tuple[str, int, int]:
        if cpus is not None:
            os.sched_setaffinity(0, cpus)  # this thread only
        got = stepping_priority(policy)
        return got, os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    return _in_thread(body)


def test_none_leaves_the_thread_as_it_was():
    got, sched, nice = _run("none")
    assert got == "normal" and sched == os.SCHED_OTHER and nice == os.getpriority(os.PRIO_PROCESS, 0)


def test_fifo_changes_only_the_calling_thread():
    got, sched, _ = _run("fifo")
    if _may("fifo"):
        assert got == f"fifo:{FIFO_PRIORITY}" and sched == os.SCHED_FIFO
    else:
        assert got == "normal" and sched == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # this (main) thread is untouched


def test_auto_takes_fifo_only_with_two_cpus_and_falls_back_to_nice():
    several = len(os.sched_getaffinity(0)) >= 2
    got, sched, nice = _run("auto")
    if several and _may("fifo"):
        assert got == f"fifo:{FIFO_PRIORITY}" and sched == os.SCHED_FIFO
    elif _may("nice"):
        assert got == f"nice:{NICE_BOOST}" and nice == NICE_BOOST
    # on one CPU a FIFO thread that cannot keep up would starve the stack: auto does not take it
    got, sched, nice = _run("auto", cpus={min(os.sched_getaffinity(0))})
    assert sched == os.SCHED_OTHER
    assert got == (f"nice:{NICE_BOOST}" if _may("nice") else "normal")
