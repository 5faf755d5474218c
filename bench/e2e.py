"""End-to-end latency and real-time factor of the running stack (issue 8), JSON on stdout.

Starts ``cathlab up`` (realtime, headless, default scene, the ``openhaptics-udp`` device) and the
real C client built against the mock HD library, which sends device state packets at 1 kHz
(clutch held, stylus pushing along −Z_D). The gateway measures, for every device packet whose
effect comes back, the time from the packet entering the gateway to the first force packet that
reflects it leaving the gateway, through gateway → kinematics → [fmu] → physics → forces → gateway
(the ``trace_ns`` header field carries the packet's arrival stamp along the chain). The UDP bridge
sends a force only in its reply to a state packet, and the gateway renders right before each
reply (`HapticDevice.on_reply`), so the figure is taken at the reply that carries the force: it
includes the wait for the next packet (≤ 1 ms at 1 kHz; ``gateway_force_wait_ms`` is that wait,
from the HapticForce's arrival to the reply). (Before 2026-12-20's third stop it was
taken at the render thread's write, which that reply then carried ≤ 1 ms later.)

``e2e_latency_ms_median`` / ``_p99`` (and ``e2e_run``: p99.9, max, the share above 5 ms) cover
every sample of the measured ``--duration`` — the gateway writes each one to its ``--e2e-log``
CSV, copied to ``DIR/e2e.csv`` when ``--keep-log DIR`` is given. (Until 2026-12-24 they covered only the gateway's last
``--e2e-window`` samples at the end of the run, default 500, i.e. its last half second; that
window's figures are still given as ``e2e_last_window``.) The other figures are read from the
services' ``ServiceStatus`` at the end of the run.

    .venv/bin/python bench/e2e.py [--duration 30] [--no-fmu] [--scenario free|contact] [--e2e-window 500]
                                  [--hops] [--keep-log DIR] [--physics-priority auto|fifo|nice|none]
                                  [--physics-option ARG] [--device-option K=V]

``--scenario contact`` measures the chain with the catheter in `curved`'s second bend (~100
contacts, a haptic force of newtons) instead of moving freely from the inlet (`SCENARIOS`).

``physics_sched`` says how the physics' stepping thread was scheduled (by default SCHED_FIFO where
the process may, see ``services.physics.stepping_priority``).

Before the stack starts, ``machine_floor_before_start`` measures what the machine alone does to a
1 kHz loop (wake-up lateness of a 1 ms sleep loop, the CPU a wake-up costs, gaps in a busy loop):
on a shared virtual machine this floor can exceed the latency target by itself.

``cpu_share_of_one_core`` is the CPU each process of the stack (the launcher's children, the
launcher, the C client) used over the measured window, from ``/proc``, as a fraction of one core:
on a machine the stack saturates, it says which process takes the cores.

``service_status`` is each service's last ``ServiceStatus`` (loop rate and its own figures);
``input_age_ms`` gathers from them how old the device sample behind each hop's input was when
the hop took it up (kinematics at its tick, physics at the step on its pose, forces at the
render): where the latency builds up, without ``--hops``' extra subscriber.

``--hops`` also subscribes to every topic of the chain and reports, per topic, the age of the
device sample a message descends from when it was published (``stamp_ns - trace_ns``; all stamps
are CLOCK_MONOTONIC of this host): where along the chain the latency accumulates. The extra
subscriber is one more consumer of ~5 kHz of messages, so the figures are slightly perturbed.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from haptic_gateway.build_client import build  # noqa: E402
import numpy as np  # noqa: E402

from protocol import ServiceStatus, keys  # noqa: E402
from services.demo import RETURN_S, STROKE_MM, STROKE_S  # noqa: E402
from services.gateway import read_e2e_log  # noqa: E402
from services.runtime import Subscriber, open_session  # noqa: E402


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(path: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in (path.read_text(errors="replace") if path.exists() else ""):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"bench e2e: the stack did not come up:\n{path.read_text(errors='replace')[-2000:]}")
        time.sleep(0.1)


def ratchet_trajectory(fast_until_s: float = 2.6, slow_stroke_s: float = 6.0, end_s: float = 1000.0) -> str:
    """The `contact` stylus: the demo's ratchet (`services.demo`: clutch held over a 120 mm
    stroke along -Z_D, released for the return; the stylus stays in its workspace, |z| <= 60 mm)
    with 0.15 s strokes (the gripper at ~33 mm/s: ~85 mm in), then 6 s strokes (1 mm/s)."""
    half = STROKE_MM / 2
    rows, t = ["t,x_mm,y_mm,z_mm,j4,j5,j6,buttons", f"0.0,0,0,{half:.3f},0,0,0,0"], 0.05
    while t < end_s:
        stroke_s = STROKE_S if t < fast_until_s else slow_stroke_s
        rows += [f"{t:.4f},0,0,{half:.3f},0,0,0,1", f"{t + stroke_s:.4f},0,0,{-half:.3f},0,0,0,1",
                 f"{t + stroke_s + 1e-3:.4f},0,0,{-half:.3f},0,0,0,0",
                 f"{t + stroke_s + RETURN_S:.4f},0,0,{half:.3f},0,0,0,0"]
        t += stroke_s + RETURN_S + 2e-3
    return "\n".join(rows) + "\n"


#: the stylus trajectories (the mock HD library's CSV: t s, position mm, gimbal, buttons). At the
#: translation scale 1/20, -20 mm/s of stylus along -Z_D advance the gripper 1 mm/s. `free`:
#: clutch held, 1 mm/s from the inlet. `contact`: the ratchet above brings the tip into curved's
#: second bend within the 3 s of settling before the measured window, then goes on at 1 mm/s.
SCENARIOS = {
    "free": lambda: "t,x_mm,y_mm,z_mm,j4,j5,j6,buttons\n0,0,0,0,0,0,0,1\n1000,0,0,-20000,0,0,0,1\n",
    "contact": ratchet_trajectory,
}

#: the chain a device sample travels, in order (service/topic)
HOPS = ("gateway/operator_command", "kinematics/joint_command", "fmu/joint_state", "kinematics/gripper_pose",
        "physics/contacts", "forces/haptic_force")


def hop_ages(msgs: list) -> dict[str, float] | None:
    """Median / p99 / max of stamp_ns - trace_ns (ms) over messages carrying a trace."""
    age = np.array([(m.stamp_ns - m.trace_ns) * 1e-6 for m in msgs if m.trace_ns > 0])
    if age.size == 0:
        return None
    return {"n": int(age.size), "median_ms": float(np.median(age)), "p99_ms": float(np.percentile(age, 99)),
            "max_ms": float(age.max())}


def _proc_cpu_s(pid: int) -> tuple[str, float] | None:
    """(name, user + system CPU seconds) of a live process, from /proc; None if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu = (int(fields[11]) + int(fields[12])) / ticks  # utime, stime (fields 14, 15 of stat)
    words = [a.decode(errors="replace") for a in argv if a]
    if "services.cli" in words:  # `python -m services.cli <service> ...`
        name = words[words.index("services.cli") + 1]
    else:
        name = Path(words[0]).name if words else str(pid)
    return name, cpu


def session_pids(sid: int) -> list[int]:
    """Pids of the processes in session ``sid`` or whose parent is ``sid`` (the launcher, whose pid is
    its session's id, starts each service in a session of its own)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid or int(fields[1]) == sid:  # session id, parent pid
                out.append(int(d.name))
    return out


def cpu_by_process(pids: list[int]) -> dict[int, tuple[str, float]]:
    """{pid: (name, CPU seconds so far)} of the live ``pids``."""
    return {pid: got for pid in pids if (got := _proc_cpu_s(pid)) is not None}


def cpu_shares(before: dict[int, tuple[str, float]], after: dict[int, tuple[str, float]],
               seconds: float) -> dict[str, float]:
    """CPU used per process name over the window, as a fraction of one core."""
    shares: dict[str, float] = {}
    for pid, (name, cpu) in after.items():
        if pid in before:
            shares[name] = shares.get(name, 0.0) + (cpu - before[pid][1]) / seconds
    return dict(sorted(shares.items(), key=lambda kv: -kv[1]))


def machine_floor(seconds: float = 3.0) -> dict[str, float]:
    """What this machine's scheduler alone does to a 1 kHz loop, with nothing else running.

    A thread sleeping to absolute 1 ms deadlines: how late it wakes (median / p99 / max) and the CPU
    each wake-up costs; and a thread that never sleeps: the gaps in which it did not run (the host
    or kernel took the core). The stack's latency percentiles cannot be better than this floor."""
    n = int(seconds * 1000)
    late = np.empty(n)
    c0, nxt = time.process_time(), time.perf_counter()
    for k in range(n):
        nxt += 1e-3
        d = nxt - time.perf_counter()
        if d > 0:
            time.sleep(d)
        late[k] = time.perf_counter() - nxt
    cpu_per_wake = (time.process_time() - c0) / n
    gaps: list[float] = []
    t0 = last = time.perf_counter()
    while last - t0 < 1.0:
        now = time.perf_counter()
        if now - last > 2e-4:
            gaps.append(now - last)
        last = now
    return {"sleep_1ms_lateness_ms_median": float(np.median(late) * 1e3),
            "sleep_1ms_lateness_ms_p99": float(np.percentile(late, 99) * 1e3),
            "sleep_1ms_lateness_ms_max": float(late.max() * 1e3),
            "cpu_per_wakeup_us": cpu_per_wake * 1e6,
            "busy_loop_gaps_over_1ms_per_s": int(sum(g > 1e-3 for g in gaps)),
            "busy_loop_largest_gap_ms": float(max(gaps, default=0.0) * 1e3)}


def run_figures(log: Path, t0: float, t_end: float) -> dict:
    """The gateway's per-sample CSV -> figures over the samples written in [t0, t_end] (monotonic s)."""
    rows = read_e2e_log(log)
    rows = rows[(rows[:, 0] >= t0) & (rows[:, 0] <= t_end)]
    if not len(rows):
        raise SystemExit(f"bench/e2e.py: no end-to-end sample in the measured window ({log})")
    e2e, wait = rows[:, 1], rows[:, 2]
    second = np.floor(rows[:, 0] - t0)  # whole seconds into the window
    per_second = [e2e[second == k] for k in range(int(t_end - t0 + 1e-9))]
    return {"samples": int(len(rows)), "median_ms": float(np.median(e2e)), "p99_ms": float(np.percentile(e2e, 99)),
            "p999_ms": float(np.percentile(e2e, 99.9)), "max_ms": float(e2e.max()),
            "over_5ms_fraction": float(np.mean(e2e > 5.0)),
            # p99 of each whole second: how evenly the tail is spread over the run
            "p99_per_second_ms": [round(float(np.percentile(v, 99)), 3) for v in per_second if v.size],
            "force_wait_ms": {"median": float(np.median(wait)), "p99": float(np.percentile(wait, 99))}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="measured seconds (default 30)")
    ap.add_argument("--e2e-window", type=int, default=500, metavar="N",
                    help="latency figures over the gateway's last N samples, i.e. the end of the run "
                         "(default 500; 4096 keeps the whole run, start-up included)")
    ap.add_argument("--no-fmu", action="store_true", help="without the drive-dynamics FMU")
    ap.add_argument("--physics-priority", choices=("auto", "fifo", "nice", "none"), default=None,
                    help="the physics' --priority (default: the service's own default)")
    ap.add_argument("--physics-option", action="append", default=[], metavar="ARG",
                    help="an argument for the physics service, e.g. --physics-option=--early-steps=3 (repeatable)")
    ap.add_argument("--device-option", action="append", default=[], metavar="KEY=VALUE",
                    help="passed to the gateway's device (repeatable)")
    ap.add_argument("--hops", action="store_true",
                    help="also report the device sample's age at every topic of the chain (see above)")
    ap.add_argument("--scenario", choices=tuple(SCENARIOS), default="free",
                    help="free (default): the gripper advances 1 mm/s from the inlet, the catheter moves "
                         "freely; contact: the stylus ratchets it ~85 mm into curved first, into its "
                         "second bend, then 1 mm/s, so the run is measured in contact")
    ap.add_argument("--keep-log", metavar="DIR", type=Path,
                    help="copy the gateway's per-sample end-to-end CSV (t_s, e2e_ms, force_wait_ms) here")
    args = ap.parse_args()
    # stopped by a signal (SIGTERM, e.g. `pkill`), still stop the stack and the client (below)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    floor = machine_floor()
    tmp = Path(tempfile.mkdtemp(prefix="cathlab-e2e-"))
    binary = build(out_dir=tmp / "client")
    port = free_udp_port()
    stack = (f'[services.gateway]\nargs = ["--udp-port", "{port}", '
             f'"--e2e-window", "{args.e2e_window}", "--e2e-log", "{tmp / "e2e.csv"}"'
             + "".join(f', "--device-option", "{o}"' for o in args.device_option) + ']\n')
    physics_args = args.physics_option + (["--priority", args.physics_priority] if args.physics_priority else [])
    if physics_args:
        stack += "[services.physics]\nargs = [" + ", ".join(f'"{a}"' for a in physics_args) + "]\n"
    (tmp / "stack.toml").write_text(stack)
    sim_id = f"e2e{os.getpid()}"
    cmd = [sys.executable, "-m", "services.cli", "up", "--headless", "--clock", "realtime", "--device",
           "openhaptics-udp", "--stack", str(tmp / "stack.toml"), "--run-dir", str(tmp / "run"),
           "--sim-id", sim_id, "--duration", str(args.duration + 120)]
    if args.no_fmu:
        cmd.append("--no-fmu")
    err = tmp / "up.stderr"
    up = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=open(err, "wb"), start_new_session=True)
    traj = tmp / "hd.csv"
    traj.write_text(SCENARIOS[args.scenario]())
    client = None
    try:
        wait_for(err, "all services alive", up, 300)
        session = open_session(connect=[(tmp / "run" / "endpoint").read_text().strip()])
        subs = {name: Subscriber(session, keys.status(sim_id, name), ServiceStatus)
                for name in ("gateway", "physics", "kinematics", "forces")}
        hops = {}
        if args.hops:
            hops = {h: Subscriber(session, keys.topic(sim_id, *h.split("/")), keys.TOPIC_TYPES[h], keep=200_000)
                    for h in HOPS if not (args.no_fmu and h.startswith("fmu/"))}
        # --duration: a backstop, so that the client never outlives the run by long
        client = subprocess.Popen([str(binary), "--port", str(port), "--rate", "1000",
                                   "--duration", str(args.duration + 60)], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL,
                                  env={**os.environ, "CATHLAB_MOCK_HD_TRAJECTORY": str(traj),
                                       "CATHLAB_MOCK_HD_FORCE_LOG": str(tmp / "forces.csv")})
        time.sleep(3.0)  # let the stack settle on the packet stream before measuring
        subs["physics"].drain()
        for sub in hops.values():
            sub.drain()
        # the services run in sessions of their own, children of the launcher (its session)
        pids = [up.pid, client.pid, *session_pids(up.pid)]
        cpu0, t0 = cpu_by_process(pids), time.monotonic()
        t_end = t0 + args.duration
        while time.monotonic() < t_end:
            time.sleep(0.2)
            if sys.stderr.isatty():
                print(f"\re2e: measuring, {time.monotonic() - t0:4.0f} / {args.duration:g} s", end="",
                      file=sys.stderr, flush=True)
        if sys.stderr.isatty():
            print(file=sys.stderr)
        shares = cpu_shares(cpu0, cpu_by_process(pids), time.monotonic() - t0)
        physics = [m for m in subs["physics"].drain() if m.state == "running"]
        gateway = subs["gateway"].latest
        # each service's own figures at the end (loop rate, per-topic counts, IK time, ...)
        statuses = {name: {"rate_hz": round(m.rate_hz, 1), **{k: round(v, 3) for k, v in m.info.items()}}
                    for name, sub in subs.items() if (m := sub.latest) is not None}
        hop_figures = {h: hop_ages(sub.drain()) for h, sub in hops.items()}
        session.close()
    finally:
        if client is not None:
            client.send_signal(signal.SIGINT)
            client.wait(timeout=10)
        up.send_signal(signal.SIGINT)
        up.wait(timeout=60)
    info = gateway.info if gateway is not None else {}
    run = run_figures(tmp / "e2e.csv", t0, t_end)
    if args.keep_log is not None:
        args.keep_log.mkdir(parents=True, exist_ok=True)
        shutil.copy(tmp / "e2e.csv", args.keep_log / "e2e.csv")
    rtf = sorted(m.info.get("real_time_factor", 0.0) for m in physics)
    step_ms = sorted(m.info.get("step_ms_median", 0.0) for m in physics)
    contacts = [m.info.get("contacts", 0.0) for m in physics]  # at each status, once a second
    result = {
        "benchmark": "e2e", "duration_s": args.duration, "fmu": not args.no_fmu,
        "physics_priority": args.physics_priority or "default", "device_packets_hz": 1000,
        "e2e_latency_ms_median": run["median_ms"], "e2e_latency_ms_p99": run["p99_ms"],
        "e2e_run": run,
        "e2e_last_window": {"samples": args.e2e_window, "median_ms": info.get("e2e_latency_ms_median"),
                            "p99_ms": info.get("e2e_latency_ms_p99")},
        "e2e_samples": info.get("e2e_samples"),
        "udp_in_to_operator_command_us_median": info.get("latency_median_us"),
        "physics_real_time_factor_median": rtf[len(rtf) // 2] if rtf else None,
        "physics_step_ms_median": step_ms[len(step_ms) // 2] if step_ms else None,
        "physics_step_ms_p99_max": max((m.info.get("step_ms_p99", 0.0) for m in physics), default=None),
        "scenario": args.scenario,
        "physics_contacts": {"median": float(np.median(contacts)) if contacts else None,
                             "max": max(contacts, default=None)},
        "max_haptic_force_N": statuses.get("forces", {}).get("max_haptic_force_N"),
        # the stepping thread's scheduling as the physics reports it (services.physics.stepping_priority)
        "physics_sched": ("fifo:%d" % physics[-1].info["sched_fifo_priority"]
                          if physics and physics[-1].info.get("sched_fifo_priority") else
                          "nice:%d" % physics[-1].info["nice"] if physics and physics[-1].info.get("nice") else
                          "normal"),
        "targets": {"e2e_latency_ms_p99": 5.0, "physics_real_time_factor": 1.0},
        "cpu_share_of_one_core": shares,
        "machine_floor_before_start": floor,
        # each hop's own figure (no extra subscriber): how old the device sample behind its
        # input was when it took it up (kinematics: at its tick; physics: at the step on its
        # pose; forces: at the render), median / p99 over each service's last 4096 inputs
        "input_age_ms": {name: {k: st[f"input_age_{k}_ms"] for k in ("median", "p99")}
                         for name, st in statuses.items() if "input_age_median_ms" in st},
        "gateway_force_wait_ms": run["force_wait_ms"],
        # a pose's arrival at the physics -> the start of the step on it (the phase wait)
        "physics_pose_wait_ms": {k: statuses.get("physics", {}).get(f"pose_wait_{k}_ms") for k in ("median", "p99")},
        "device_options": args.device_option,
        "physics_options": args.physics_option,
        "service_status": statuses,
    }
    if args.hops:
        result["sample_age_at_publication"] = hop_figures
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
