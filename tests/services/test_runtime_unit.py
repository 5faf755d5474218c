"""Runtime pieces in one process: rate loop, publisher/subscriber wrappers, Service lifecycle."""
from __future__ import annotations

import gc
import logging
import threading
import time

import numpy as np
import pytest
import zenoh

from protocol import HapticForce, ServiceStatus, SimControl, StepTick, keys, to_array
from services.runtime import (
    Publisher,
    RateLoop,
    Service,
    SessionError,
    Subscriber,
    free_endpoint,
    open_session,
    qos_kwargs,
    runtime_args,
    zenoh_config,
)


# --- rate loop ---------------------------------------------------------------------------------
def _run_ticks(hz: float, n: int, stall_at: int = -1, stall_s: float = 0.0) -> tuple[RateLoop, np.ndarray, np.ndarray]:
    stamps: list[float] = []
    index: list[int] = []

    def fn() -> bool:
        stamps.append(loop.tick_time)  # the loop's own wake-up stamp: a descheduled fn cannot skew it
        index.append(loop.index)
        if len(stamps) == stall_at:
            time.sleep(stall_s)
        return len(stamps) < n

    loop = RateLoop(hz, fn, threading.Event())
    loop.run()
    return loop, np.array(stamps), np.array(index)


def test_rate_loop_keeps_absolute_deadlines():
    hz, n = 200.0, 100
    # one 3 ms stall (< one 5 ms period) at tick 10: a relative-sleep loop would shift every later tick by 3 ms
    loop, t, k = _run_ticks(hz, n, stall_at=10, stall_s=3e-3)
    # each call vs its absolute deadline start + k/hz (the loop's own start: measured from the first
    # call instead, a first call the machine delayed made every later one look early)
    lateness = t - (loop.start_time + k / hz)
    assert np.all(lateness > -1e-4)  # never early
    assert np.median(lateness[10:]) < 1e-3  # no drift (median: the machine is shared, single ticks may be late)
    assert k[0] == 0 and np.all(np.diff(k) >= 1) and k[-1] == n - 1 + loop.overruns
    assert loop.ticks == n
    assert loop.rate_hz == pytest.approx((n - 1) / (t[-1] - t[0]), rel=0.01)
    assert loop.jitter_s == pytest.approx(np.std(np.diff(t)), rel=1e-9)


def test_rate_loop_skips_missed_ticks_instead_of_bursting():
    calls: list[float] = []

    def slow() -> bool:
        calls.append(time.perf_counter())
        time.sleep(0.025)  # the work itself: 2.5 periods of a 100 Hz loop
        return len(calls) < 6

    loop = RateLoop(100.0, slow, threading.Event())
    loop.run()
    assert loop.overruns >= 5
    assert np.min(np.diff(calls)) > 0.02  # never two calls back to back


def test_rate_loop_stops_promptly_and_rejects_bad_rates():
    stop = threading.Event()
    loop = RateLoop(2.0, lambda: None, stop)  # 0.5 s period
    thread = threading.Thread(target=loop.run)
    thread.start()
    time.sleep(0.05)  # let it enter its first sleep; the assertion below is on the stop latency
    t0 = time.monotonic()
    stop.set()
    thread.join(1.0)
    assert not thread.is_alive() and time.monotonic() - t0 < 0.1
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="hz must be positive"):
            RateLoop(bad, lambda: None, stop)


def test_a_wakeable_rate_loop_ticks_at_a_wake_up_after_half_a_period_and_restarts_its_deadlines():
    period = 0.2  # 5 Hz: the wake-ups below fall well inside a period, even on a loaded machine
    ticks: list[float] = []
    woken_at: list[float] = []
    loop: RateLoop

    def fn() -> bool:
        ticks.append(time.perf_counter())
        if len(ticks) == 2:  # a wake-up a quarter period after this tick is too soon: ignored
            threading.Timer(0.25 * period, lambda: (woken_at.append(time.perf_counter()), loop.wake())).start()
        if len(ticks) == 3:  # one at 0.6 of a period brings the next tick forward
            threading.Timer(0.6 * period, lambda: (woken_at.append(time.perf_counter()), loop.wake())).start()
        return len(ticks) < 5

    loop = RateLoop(1.0 / period, fn, threading.Event(), spin_s=0.0, wakeable=True)
    loop.run()
    gaps = np.diff(ticks)
    assert gaps[1] > 0.9 * period                  # tick 3 kept its deadline
    assert ticks[3] - woken_at[1] < 0.3 * period   # tick 4 came at the wake-up ...
    assert gaps[2] < 0.85 * period                 # ... before its deadline
    assert gaps[3] > 0.9 * period                  # and tick 5 one period after it
    assert loop.wakeups == 1
    # a loop that is not wakeable ignores wake()
    plain = RateLoop(100.0, lambda: None, threading.Event())
    plain.wake()
    assert not plain.wakeable


# --- sessions, QoS -------------------------------------------------------------------------------
def test_qos_presets_and_lockstep_never_drops():
    assert qos_kwargs("realtime")["priority"] == zenoh.Priority.REAL_TIME
    assert qos_kwargs("realtime")["express"] is True
    assert qos_kwargs("realtime")["congestion_control"] == zenoh.CongestionControl.DROP
    assert qos_kwargs("data")["priority"] == zenoh.Priority.DATA
    assert qos_kwargs("realtime", lockstep=True)["congestion_control"] == zenoh.CongestionControl.BLOCK
    with pytest.raises(ValueError, match="qos 'fast'"):
        qos_kwargs("fast")


def test_config_errors_are_session_errors():
    with pytest.raises(SessionError, match="mode 'server'"):
        zenoh_config(mode="server")
    with pytest.raises(SessionError, match="expected proto/host:port"):
        zenoh_config(connect=["127.0.0.1:7447"])
    conf = zenoh_config(connect=["tcp/127.0.0.1:9"])
    assert '"127.0.0.1:0"' in conf.get_json("listen/endpoints") or "127.0.0.1:0" in conf.get_json("listen/endpoints")
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert free_endpoint().startswith("tcp/127.0.0.1:")


@pytest.fixture
def session():
    s = open_session(listen=[free_endpoint()])
    yield s
    s.close()


def test_publisher_fills_seq_and_stamp(session, sim_id):
    key = keys.topic(sim_id, "t", "tick")
    sub = Subscriber(session, key, StepTick)
    pub = Publisher(session, key, StepTick, qos="realtime")
    before = time.monotonic_ns()
    sent = [pub.put(StepTick(step=1)), pub.put(StepTick(step=2, seq=99, stamp_ns=5))]
    got = [sub.wait(timeout=2.0), sub.wait(timeout=2.0)]
    assert [m.step for m in got] == [1, 2]
    assert got[0].seq == 1 and before <= got[0].stamp_ns <= time.monotonic_ns()
    assert (got[1].seq, got[1].stamp_ns) == (99, 5)  # given values are kept
    assert sent == got
    with pytest.raises(TypeError, match="expected StepTick, got SimControl"):
        pub.put(SimControl(command="pause"))  # type: ignore[arg-type]


def test_a_put_nobody_subscribes_to_is_not_sent_and_puts_get_through_once_a_subscriber_is_there(hub, endpoint, sim_id):
    """Across two sessions (the subscriber in the peer the publisher connects to), as in a stack."""
    key = keys.topic(sim_id, "t", "tick")
    peer = open_session(connect=[endpoint])
    try:
        pub = Publisher(peer, key, StepTick, qos="realtime")
        pub.put(StepTick(step=1))
        assert (pub.count, pub.unmatched) == (0, 1)
        with pytest.raises(TypeError):  # still encoded (a value msgspec cannot encode) when nobody listens
            pub.put(StepTick(step=object()))  # type: ignore[arg-type]
        sub = Subscriber(hub, key, StepTick)
        deadline, step, got = time.monotonic() + 5.0, 1, None
        while got is None and time.monotonic() < deadline:  # Zenoh tells the publisher of the new subscriber
            step += 1
            pub.put(StepTick(step=step))
            got = sub.wait(timeout=0.05)
        assert got is not None and got.step >= 2
        assert pub.count >= 1 and pub.count + pub.unmatched == step
        sub.close()
        pub.close()
    finally:
        peer.close()


def test_a_lazy_put_builds_its_message_only_when_a_subscriber_is_there(hub, endpoint, sim_id):
    key = keys.topic(sim_id, "t", "lazy")
    peer = open_session(connect=[endpoint])
    built: list[int] = []

    def build(step: int) -> StepTick:
        built.append(step)
        return StepTick(step=step)

    try:
        pub = Publisher(peer, key, StepTick, qos="realtime")
        assert pub.put_lazy(lambda: build(1)) is None
        assert (built, pub.count, pub.unmatched) == ([], 0, 1)
        sub = Subscriber(hub, key, StepTick)
        deadline, step, got = time.monotonic() + 5.0, 1, None
        while got is None and time.monotonic() < deadline:
            step += 1
            pub.put_lazy(lambda: build(step))
            got = sub.wait(timeout=0.05)
        assert got is not None and got.step in built  # what arrives was built; nothing else was
        assert len(built) == pub.count and pub.count + pub.unmatched == step
        sub.close()
        pub.close()
    finally:
        peer.close()
    control = Publisher(hub, keys.topic(sim_id, "t", "lazy_control"), SimControl, qos="control")
    assert control.put_lazy(lambda: SimControl(command="pause")) is not None  # commands: always built and put
    assert (control.count, control.unmatched) == (1, 0)
    control.close()


def test_behind_a_router_every_put_is_sent(sim_id):
    """A session linked to a router (a client, a peer joined to `cathlab router`) does not trust
    Zenoh's matching status, which travels through the router: an unmatched stream sample is put
    anyway (in a full test run the status once stayed "no subscriber" and a ping-pong lost every
    sample), while a plain peer session skips it."""
    endpoint = free_endpoint()
    router = open_session(listen=[endpoint], mode="router")
    try:
        for mode in ("client", "peer"):
            s = open_session(connect=[endpoint], mode=mode)
            try:
                pub = Publisher(s, keys.topic(sim_id, "t", f"behind_{mode}"), StepTick, qos="realtime")
                pub.put(StepTick(step=1))
                assert pub.put_lazy(lambda: StepTick(step=2)) is not None
                assert (pub.count, pub.unmatched) == (2, 0), mode
                pub.close()
            finally:
                s.close()
    finally:
        router.close()


def test_commands_and_lockstep_messages_are_put_even_with_no_subscriber_known(session, sim_id):
    key = keys.topic(sim_id, "t", "control")
    for pub in (Publisher(session, key, SimControl, qos="control"),
                Publisher(session, key, SimControl, qos="realtime", lockstep=True)):
        pub.put(SimControl(command="pause"))
        assert (pub.count, pub.unmatched) == (1, 0)
        pub.close()


def test_close_while_another_thread_publishes_never_raises(session, sim_id):
    # a service's render thread may still be inside put() when shutdown undeclares the publisher
    errors: list[BaseException] = []
    for trial in range(20):
        pub = Publisher(session, keys.topic(sim_id, "t", f"race{trial}"), StepTick, qos="realtime")
        started = threading.Event()

        def spam(pub=pub, started=started) -> None:
            try:
                for k in range(100000):
                    pub.put(StepTick(step=k))
                    started.set()
            except BaseException as exc:  # noqa: BLE001 - the test reports whatever escaped
                errors.append(exc)

        thread = threading.Thread(target=spam)
        thread.start()
        started.wait(5.0)
        pub.close()
        thread.join(10.0)
        assert not thread.is_alive()
    assert errors == []
    sent = pub.count
    pub.put(StepTick(step=1))  # after close: dropped, not an error
    assert pub.count == sent


def test_bad_payloads_are_counted_and_logged_once_per_second(session, sim_id, caplog):
    key = keys.topic(sim_id, "t", "tick")
    logger = logging.getLogger("cathlab.test")
    sub = Subscriber(session, key, StepTick, logger=logger)
    with caplog.at_level(logging.WARNING, logger="cathlab.test"):
        for _ in range(5):
            session.put(key, b"\xc1")  # 0xc1 is never valid msgpack
        Publisher(session, key, StepTick).put(StepTick(step=3))  # sentinel: same key, in order
        assert sub.wait(timeout=2.0).step == 3
    assert sub.bad_messages == 5 and sub.received == 1
    records = [r for r in caplog.records if "dropped bad payload" in r.getMessage()]
    assert len(records) == 1 and "StepTick:" in records[0].getMessage()


def test_callback_exceptions_are_counted(session, sim_id):
    key = keys.topic(sim_id, "t", "tick")
    done = threading.Event()

    def callback(msg: StepTick) -> None:
        if msg.step == 0:
            raise RuntimeError("boom")
        done.set()

    sub = Subscriber(session, key, StepTick, callback)
    pub = Publisher(session, key, StepTick)
    pub.put(StepTick(step=0))
    pub.put(StepTick(step=1))
    assert done.wait(2.0)
    assert sub.callback_errors == 1 and sub.received == 2


def _poll_until(sub: Subscriber, seen: list, last_step: int, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not (seen and seen[-1][0] == last_step):
        sub.poll()
        assert time.monotonic() < deadline, f"step {last_step} never arrived (got {seen[-3:]})"


def test_polled_subscriber_runs_callbacks_in_the_polling_thread_in_order(session, sim_id):
    key = keys.topic(sim_id, "t", "polled")
    seen: list[tuple[int, int]] = []
    sub = Subscriber(session, key, StepTick, lambda m: seen.append((m.step, threading.get_ident())), polled=64)
    pub = Publisher(session, key, StepTick, qos="realtime")
    for k in range(10):
        pub.put(StepTick(step=k))
    session.put(key, b"\xc1")  # a bad payload among them: counted and dropped, as with callbacks
    pub.put(StepTick(step=10))
    _poll_until(sub, seen, 10)
    assert [k for k, _ in seen] == list(range(11))
    assert {t for _, t in seen} == {threading.get_ident()}  # no Zenoh thread ran the callback
    assert sub.received == 11 and sub.bad_messages == 1
    sub.close()
    assert sub.poll() == 0


def test_polled_subscriber_keeps_the_newest_samples_when_its_ring_is_full(session, sim_id):
    key = keys.topic(sim_id, "t", "ring")
    seen: list[tuple[int, int]] = []
    sub = Subscriber(session, key, StepTick, lambda m: seen.append((m.step, 0)), polled=8)
    pub = Publisher(session, key, StepTick, qos="realtime")
    for k in range(50):
        pub.put(StepTick(step=k))
    _poll_until(sub, seen, 49)
    steps = [k for k, _ in seen]
    assert steps == sorted(steps) and len(steps) <= 8 + 1 and steps[-1] == 49
    with pytest.raises(ValueError, match="needs a callback"):
        Subscriber(session, key, StepTick, polled=8)


def test_blocking_poll_waits_for_a_sample_and_returns_when_closed_from_another_thread(session, sim_id):
    key = keys.topic(sim_id, "t", "blocking")
    seen: list[int] = []
    sub = Subscriber(session, key, StepTick, lambda m: seen.append(m.step), polled=16)
    pub = Publisher(session, key, StepTick, qos="realtime")
    taken: list[int] = []
    waiter = threading.Thread(target=lambda: taken.append(sub.poll(block=True)))
    waiter.start()
    waiter.join(0.2)
    assert waiter.is_alive() and seen == []  # nothing sent yet: it waits
    pub.put(StepTick(step=7))
    waiter.join(5.0)
    assert not waiter.is_alive() and taken == [1] and seen == [7]
    # blocked again, then the subscriber is closed by another thread: the wait ends with 0
    waiter = threading.Thread(target=lambda: taken.append(sub.poll(block=True)))
    waiter.start()
    waiter.join(0.2)
    assert waiter.is_alive()
    sub.close()
    waiter.join(5.0)
    assert not waiter.is_alive() and taken == [1, 0]


def _run_in_thread(svc: Service) -> tuple[threading.Thread, list[int]]:
    """Start ``svc.run()`` in a thread; its exit code lands in the returned list. Service.run
    freezes the garbage collector's objects of this (test) process: callers unfreeze them."""
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(svc.run()))
    thread.start()
    return thread, result


class _Echo(Service):
    """Woken by t/echo/in (StepTick): answers each wake-up on echo/out with the newest step seen."""

    name = "echo"

    def setup(self) -> None:
        self.newest = -1
        self.wakeups = 0
        self.trigger = self.subscribe("t", "in", StepTick, self._on_in, qos="realtime", polled=True)
        self.out = self.publisher("out", StepTick, qos="control")

    def _on_in(self, msg: StepTick) -> None:
        self.newest = msg.step

    def _wake(self) -> None:
        self.wakeups += 1
        self.out.put(StepTick(step=self.newest))

    def loop(self) -> None:
        self.event_loop(self.trigger, self._wake)


def test_event_loop_runs_once_per_wake_up_and_stops_promptly(session, sim_id):
    ep = free_endpoint()
    hub = open_session(listen=[ep])
    try:
        status = Subscriber(hub, keys.status(sim_id, "echo"), ServiceStatus)
        out = Subscriber(hub, keys.topic(sim_id, "echo", "out"), StepTick)
        svc = _Echo(runtime_args(["--connect", ep, "--sim-id", sim_id]))
        thread, result = _run_in_thread(svc)
        assert status.wait(lambda m: m.state == "running", timeout=10.0) is not None
        pub = Publisher(hub, keys.topic(sim_id, "t", "in"), StepTick, qos="control")
        for k in range(1, 6):  # one at a time: each is answered before the next is sent
            pub.put(StepTick(step=k))
            assert out.wait(lambda m, k=k: m.step == k, timeout=5.0) is not None, f"step {k} not answered"
        time.sleep(0.3)  # idle: an event loop does not wake without input (a rate loop would)
        assert svc.wakeups == 5
        t0 = time.monotonic()
        svc.stop()
        thread.join(5.0)
        assert not thread.is_alive() and result == [0] and time.monotonic() - t0 < 2.0
    finally:
        gc.unfreeze()
        hub.close()
    with pytest.raises(ValueError, match="polled subscriber"):
        svc.event_loop(Subscriber(session, keys.topic(sim_id, "t", "other"), StepTick, lambda m: None), lambda: None)
    with pytest.raises(ValueError, match=r"ring=0\): a polled ring holds at least one sample"):
        svc.subscribe("t", "other", StepTick, lambda m: None, polled=True, ring=0)


class _Paced(Service):
    """A 1 Hz loop woken by t/paced/in (StepTick): counts its ticks."""

    name = "paced"

    def setup(self) -> None:
        self.ticks = 0
        self.trigger = self.subscribe("t", "in", StepTick, lambda m: None, qos="realtime", polled=True)

    def _tick(self) -> None:
        self.poll_inputs()
        self.ticks += 1

    def loop(self) -> None:
        self.rate_loop(1.0, self._tick, wake_on=[self.trigger])


def test_rate_loop_wake_on_ticks_at_each_input_and_stops_at_once(session, sim_id):
    ep = free_endpoint()
    hub = open_session(listen=[ep])
    try:
        status = Subscriber(hub, keys.status(sim_id, "paced"), ServiceStatus)
        svc = _Paced(runtime_args(["--connect", ep, "--sim-id", sim_id]))
        thread, result = _run_in_thread(svc)
        assert status.wait(lambda m: m.state == "running", timeout=10.0) is not None
        pub = Publisher(hub, keys.topic(sim_id, "t", "in"), StepTick, qos="control")
        deadline = time.monotonic() + 5.0
        # inputs bring the ticks forward (at most one per half period): 3 ticks in ~1 s, not 3 s
        while svc.ticks < 3 and time.monotonic() < deadline:
            pub.put(StepTick(step=1))
            time.sleep(0.05)
        t_ticks = time.monotonic()
        assert svc.ticks >= 3 and t_ticks - (deadline - 5.0) < 2.5
        t0 = time.monotonic()
        svc.stop()
        thread.join(5.0)
        # the 1 Hz loop sleeps on its wake event: stop ends that sleep (not the next deadline)
        assert not thread.is_alive() and result == [0] and time.monotonic() - t0 < 0.5
    finally:
        gc.unfreeze()
        hub.close()


# --- Service lifecycle in a thread ---------------------------------------------------------------
class _Forces(Service):
    """Publishes forces/haptic_force (HapticForce) at 100 Hz; subscribes viewer/control (SimControl)."""

    name = "forces"

    def setup(self) -> None:
        self.pub = self.publisher("haptic_force", HapticForce, qos="realtime")
        self.subscribe("viewer", "control", SimControl, self.on_control, qos="control")
        self.commands: list[str] = []

    def on_control(self, msg: SimControl) -> None:
        self.commands.append(msg.command)
        if msg.command == "reset":
            self.stop()

    def loop(self) -> None:
        zero = to_array(np.zeros(3))
        self.rate_loop(100.0, lambda: self.pub.put(HapticForce(force_W=zero, node=float("nan"), p_W=zero,
                                                               mode=1, grouping=0)) and None)

    def status_info(self) -> dict[str, float]:
        return {"commands": float(len(self.commands))}


def test_service_publishes_status_and_stops_on_command(session, sim_id):
    ep = free_endpoint()
    hub = open_session(listen=[ep])
    try:
        status = Subscriber(hub, keys.status(sim_id, "forces"), ServiceStatus)
        forces = Subscriber(hub, keys.topic(sim_id, "forces", "haptic_force"), HapticForce)
        svc = _Forces(runtime_args(["--connect", ep, "--sim-id", sim_id, "--clock", "lockstep"]))
        gc.unfreeze()  # nothing frozen before this service runs: the freeze below is its own
        thread, result = _run_in_thread(svc)
        running = status.wait(lambda m: m.state == "running" and m.rate_hz > 0, timeout=5.0)
        assert running is not None and running.rate_hz == pytest.approx(100.0, rel=0.2)
        assert forces.wait(timeout=2.0) is not None
        assert svc.clock == "lockstep" and svc.scene.simulation.clock == "lockstep"
        control = Publisher(hub, keys.topic(sim_id, "viewer", "control"), SimControl, qos="control")
        control.put(SimControl(command="pause"))
        control.put(SimControl(command="reset"))
        thread.join(3.0)
        assert not thread.is_alive() and result == [0]
        final = status.wait(lambda m: m.state == "stopping", timeout=2.0)
        assert final is not None and final.info["commands"] == 2.0 and final.info["published"] > 10
        # the objects of the set-up were frozen out of the collector's reach (a full collection of
        # them is a stall of tens of milliseconds)
        assert gc.get_freeze_count() > 1000
    finally:
        gc.unfreeze()
        hub.close()


def test_declaring_outside_setup_is_an_error():
    with pytest.raises(RuntimeError, match="declare publishers/subscribers in setup"):
        _Forces().publisher("x", StepTick)


def test_bad_scene_is_exit_code_2_with_one_line(tmp_path, caplog):
    bad = tmp_path / "bad.toml"
    bad.write_text("[forces]\nmode = 9\n")
    with caplog.at_level(logging.ERROR):
        assert _Forces(runtime_args(["--scene", str(bad), "--listen", free_endpoint()])).run() == 2
    assert any(r.getMessage() == f"{bad}: [forces] mode = 9: expected a value in 0..4" for r in caplog.records)


def test_setup_failure_is_exit_code_1_and_releases_the_session(caplog):
    class Broken(Service):
        name = "broken"

        def setup(self) -> None:
            raise OSError("device not found")

    svc = Broken(runtime_args(["--listen", free_endpoint()]))
    assert svc.run() == 1
    assert svc.state == "error" and svc.error == "OSError: device not found"
    assert svc.session is not None and svc.session.is_closed()


def test_latency_window_ages_and_percentiles() -> None:
    from services.runtime import LatencyWindow

    w = LatencyWindow(n=100)
    assert w.summary() == {}
    w.add_age(0)  # an unknown trace stamp is not an age
    assert w.count == 0
    stamp = time.monotonic_ns() - 3_000_000  # a sample that entered 3 ms ago
    w.add_age(stamp)
    assert 3.0 <= w.summary("input_age", "ms")["input_age_median_ms"] < 1000.0
    for k in range(200):  # the ring keeps the last 100: 100 .. 199 ms
        w.add(k * 1e-3)
    s = w.summary("age", "ms")
    assert s["age_median_ms"] == pytest.approx(149.5) and s["age_p99_ms"] == pytest.approx(198.01)
    assert w.summary()["latency_median_us"] == pytest.approx(149500.0)
