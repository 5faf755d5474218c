"""Integration: real service processes talking through the runtime on loopback."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import zenoh

from protocol import ServiceStatus, StepTick, keys
from services.runtime import (
    PARENT_ENV,
    STATUS_PERIOD_S,
    LivelinessWatcher,
    Publisher,
    Subscriber,
    free_endpoint,
    open_session,
    wait_alive,
)

ECHO = "services._runtime_echo"
START_TIMEOUT_S = 20.0  # a cold interpreter importing numpy+zenoh on a loaded 2-core box


def _ping_pong(session: zenoh.Session, sim_id: str, steps: range, tries: int = 50) -> list[int]:
    pongs = Subscriber(session, keys.topic(sim_id, "echo", "pong"), StepTick)
    ping = Publisher(session, keys.topic(sim_id, "probe", "ping"), StepTick)
    got = []
    try:
        for step in steps:
            # the first pings may race the subscriber's propagation: resend until answered
            for _ in range(tries):
                ping.put(StepTick(step=step))
                msg = pongs.wait(lambda m, s=step: m.step == s, timeout=0.2)
                if msg is not None:
                    got.append(msg.step)
                    break
    finally:
        pongs.close()
        ping.close()
    return got


def test_two_processes_exchange_messages(hub, endpoint, sim_id, spawn):
    proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id)
    assert wait_alive(hub, sim_id, "echo", START_TIMEOUT_S), proc.stderr
    assert _ping_pong(hub, sim_id, range(1, 21)) == list(range(1, 21))


def test_two_service_processes_with_same_connect_flag_mesh(hub, endpoint, sim_id, spawn):
    """Two service processes both given ``--connect HUB`` reach each other directly (gossip)."""
    echo = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id)
    assert wait_alive(hub, sim_id, "echo", START_TIMEOUT_S), echo.stderr
    probe_ep = free_endpoint()
    probe = open_session(connect=[endpoint], listen=[probe_ep])
    try:
        assert wait_alive(probe, sim_id, "echo", 5.0)
        hub.close()  # the rendezvous goes away: the peers must still talk to each other
        assert _ping_pong(probe, sim_id, range(1, 4)) == [1, 2, 3]
    finally:
        probe.close()


def test_default_claim_or_join_rendezvous(sim_id, spawn, monkeypatch):
    """With no endpoints at all, the first process claims the rendezvous and the next joins it."""
    meeting = free_endpoint()
    monkeypatch.setenv("CATHLAB_RENDEZVOUS", meeting)
    proc = spawn(ECHO, "--sim-id", sim_id, env={"CATHLAB_RENDEZVOUS": meeting})
    session = open_session()
    try:
        assert wait_alive(session, sim_id, "echo", START_TIMEOUT_S), proc.stderr
        assert _ping_pong(session, sim_id, range(1, 4)) == [1, 2, 3]
    finally:
        session.close()


def test_bad_payloads_and_callback_errors_are_counted_not_fatal(hub, endpoint, sim_id, spawn):
    proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id)
    assert wait_alive(hub, sim_id, "echo", START_TIMEOUT_S), proc.stderr
    assert _ping_pong(hub, sim_id, range(1, 2)) == [1]
    status = Subscriber(hub, keys.status(sim_id, "echo"), ServiceStatus)
    ping_key = keys.topic(sim_id, "probe", "ping")
    for payload in (b"garbage", b"\x81\xa4type\xa8StepTock", b""):
        hub.put(ping_key, payload)
    Publisher(hub, ping_key, StepTick).put(StepTick(step=-1))  # makes the callback raise
    seen = status.wait(lambda m: m.bad_messages >= 3 and m.info["callback_errors"] >= 1, timeout=5.0)
    assert seen is not None and seen.state == "running"
    assert seen.bad_messages == 3 and seen.info["callback_errors"] == 1
    assert _ping_pong(hub, sim_id, range(2, 4)) == [2, 3]  # still serving
    assert proc.poll() is None


def test_sigkilled_process_liveliness_disappears_within_2s(hub, endpoint, sim_id, spawn):
    watcher = LivelinessWatcher(hub, sim_id)
    proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id)
    assert watcher.wait("echo", alive=True, timeout=START_TIMEOUT_S), proc.stderr
    t0 = time.monotonic()
    proc.send_signal(signal.SIGKILL)
    assert watcher.wait("echo", alive=False, timeout=2.0)
    assert time.monotonic() - t0 < 2.0
    watcher.close()


def test_frozen_process_liveliness_disappears_after_the_lease(hub, endpoint, sim_id, spawn):
    """SIGSTOP keeps the TCP link open: only the 2 s lease can tell the process is gone."""
    watcher = LivelinessWatcher(hub, sim_id)
    proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id)
    assert watcher.wait("echo", alive=True, timeout=START_TIMEOUT_S), proc.stderr
    t0 = time.monotonic()
    proc.send_signal(signal.SIGSTOP)
    try:
        assert watcher.wait("echo", alive=False, timeout=4.0)
        assert 1.0 < time.monotonic() - t0 < 3.0  # lease 2 s (+ keep-alive period and scheduling)
    finally:
        proc.send_signal(signal.SIGCONT)
    watcher.close()


def test_sigterm_and_sigint_stop_cleanly_within_2s(hub, endpoint, sim_id, spawn):
    watcher = LivelinessWatcher(hub, sim_id)
    for sig in (signal.SIGTERM, signal.SIGINT):
        proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id)
        assert watcher.wait("echo", alive=True, timeout=START_TIMEOUT_S), proc.stderr
        t0 = time.monotonic()
        proc.send_signal(sig)
        assert proc.wait(timeout=2.0) == 0
        assert time.monotonic() - t0 < 2.0
        assert watcher.wait("echo", alive=False, timeout=1.0)
        err = proc.stderr.read().decode()
        assert "stopped in" in err and "Traceback" not in err
    watcher.close()


def test_a_service_that_ignores_stop_is_killed_by_its_watchdog_within_2s(hub, endpoint, sim_id, spawn):
    proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id, "--stuck")
    assert wait_alive(hub, sim_id, "echo", START_TIMEOUT_S), proc.stderr
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=2.5) == 1
    assert time.monotonic() - t0 < 2.0
    assert "did not stop within 1.8 s" in proc.stderr.read().decode()


def test_a_signal_while_the_main_thread_holds_the_stop_lock_still_stops_it(hub, endpoint, sim_id, spawn):
    """A CI run hung here: SIGINT landed while the FMU's 500 Hz loop was inside stop_event.wait(),
    and a handler calling stop_event.set() in that thread waited on the lock it held, for good."""
    proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id, "--hold-stop-lock")
    assert wait_alive(hub, sim_id, "echo", START_TIMEOUT_S), proc.stderr
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the service deadlocked in its own signal handler") from None
    assert code == 0, proc.stderr.read().decode()[-2000:]
    assert time.monotonic() - t0 < 2.0


def test_sim_ids_are_isolated(hub, endpoint, sim_id, spawn):
    proc = spawn(ECHO, "--connect", endpoint, "--sim-id", sim_id)
    assert wait_alive(hub, sim_id, "echo", START_TIMEOUT_S), proc.stderr
    assert not wait_alive(hub, sim_id + "x", "echo", 0.3)
    assert _ping_pong(hub, sim_id + "x", range(1, 2), tries=3) == []


def test_a_launched_service_stops_when_its_launcher_is_killed(hub, endpoint, sim_id, spawn):
    """`cathlab up` marks its children with its pid: killed with SIGKILL, it leaves no orphans running."""
    # a stand-in launcher: starts the service as `cathlab up` does (own session, PARENT_ENV), then waits
    launcher_src = (
        "import os, subprocess, sys, time\n"
        f"env = dict(os.environ, {PARENT_ENV}=str(os.getpid()))\n"
        f"child = subprocess.Popen([sys.executable, '-m', '{ECHO}', '--connect', '{endpoint}',"
        f" '--sim-id', '{sim_id}'], env=env, start_new_session=True, stderr=subprocess.PIPE)\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(600)\n")
    launcher = spawn([sys.executable, "-c", launcher_src])
    assert launcher.stdout is not None
    child_pid = int(launcher.stdout.readline())
    watcher = LivelinessWatcher(hub, sim_id)
    try:
        assert watcher.wait("echo", alive=True, timeout=START_TIMEOUT_S)
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(timeout=5.0)
        t0 = time.monotonic()
        assert watcher.wait("echo", alive=False, timeout=5.0), "the orphaned service kept running"
        assert time.monotonic() - t0 < 1.0 + 2 * STATUS_PERIOD_S  # noticed at its next status tick
    finally:
        watcher.close()
        try:
            os.kill(child_pid, signal.SIGKILL)  # only if the test failed: never leave it behind
        except ProcessLookupError:
            pass


def _thread_names(pid: int) -> list[str]:
    names = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                names.append(f.read().strip())
        except OSError:  # the thread ended meanwhile
            pass
    return names


def _zenoh_threads(hub, endpoint, sim_id, runtime: str | None) -> list[str]:
    """The Zenoh I/O threads ("rx-N", "net-N", "acc-N") of an echo service started with
    ``$ZENOH_RUNTIME`` unset (None) or set to ``runtime``, once it is alive."""
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if runtime is not None:
        env["ZENOH_RUNTIME"] = runtime
    proc = subprocess.Popen([sys.executable, "-m", ECHO, "--connect", endpoint, "--sim-id", sim_id],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        assert wait_alive(hub, sim_id, "echo", START_TIMEOUT_S)
        assert _ping_pong(hub, sim_id, range(1, 3)) == [1, 2]  # its links are up and carry samples
        return sorted(n for n in _thread_names(proc.pid) if n.split("-")[0] in ("rx", "net", "acc"))
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=10)


def test_a_service_receives_on_zenoh_s_rx_thread_unless_told_otherwise(hub, endpoint, sim_id):
    """By default a service hands Zenoh's link reactors ("net" for connected links, "acc" for
    accepted ones) over to its rx worker (`ZENOH_RUNTIME_DEFAULT`): a received message wakes one
    Zenoh thread, not a reactor's and then a worker's. A ``$ZENOH_RUNTIME`` the user set is left
    alone (here Zenoh's own layout, with its reactor threads). (Blocking helpers of the rx pool,
    e.g. for resolving an address, are named "rx-N" too, so the worker count is not asserted.)"""
    ours = _zenoh_threads(hub, endpoint, sim_id, None)
    assert "rx-0" in ours and not any(n.startswith(("net-", "acc-")) for n in ours), ours
    theirs = _zenoh_threads(hub, endpoint, sim_id + "-b", "(rx: (worker_threads: 2))")
    assert any(n.startswith(("net-", "acc-")) for n in theirs), theirs
