"""Where the insertion's contact steps spend their time, per compiled kernel, JSON on stdout.

py-spy and line_profiler stop at numba's compiled code. This samples the process with `perf`
(software clock) and names numba's machine code through a perf map (``/tmp/perf-PID.map``): the
kernels are loaded from numba's on-disk cache as object code, which this keeps as it is loaded
(`JITCodeLibrary._unserialize`); ``nm -S`` gives each function's symbols and sizes in it, and the
library gives their addresses. It steps the benchmark's insertion (the default scene, 50 mm/s)
to ``--warm`` steps, records ``--steps`` more, and prints each kernel's share of the samples
that fall in named kernels (and how many fell in unnamed code: functions of libraries compiled in
this process rather than loaded, and code between symbols). Needs Linux ``perf`` and binutils'
``nm``. Run:

    .venv/bin/python bench/profile_kernels.py [--warm 1300] [--steps 1700] [--freq 4000]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict

from numba.core import codegen as _codegen

_OBJECTS: list[tuple[object, bytes]] = []
_unserialize = _codegen.JITCodeLibrary._unserialize.__func__


def _keep_object(cls, codegen, state):  # noqa: ANN001 — numba's classmethod signature
    lib = _unserialize(cls, codegen, state)
    if state[1] == "object":
        _OBJECTS.append((lib, state[2][0]))
    return lib


_codegen.JITCodeLibrary._unserialize = classmethod(_keep_object)  # before any kernel loads


def _demangle(name: str) -> str:
    """``_ZN8sim_core8_kernels13assemble_beam...`` -> ``sim_core._kernels.assemble_beam``."""
    m = re.match(r"_ZN(.*)", name)
    if not m:
        return name
    rest, parts = m.group(1), []
    while rest and rest[0].isdigit():
        k = re.match(r"\d+", rest).group(0)
        parts.append(rest[len(k):len(k) + int(k)])
        rest = rest[len(k) + int(k):]
    return ".".join(parts) or name


def kernel_symbols() -> dict[int, tuple[str, int]]:
    """Address -> (name, size) of every function in the kernels loaded from numba's cache.

    The library resolves its exported functions only; an internal one (a kernel's body behind its
    wrappers, an inlined callee kept out of line) is placed by its offset in the object's text
    from an exported one, which the loader keeps as one block."""
    out: dict[int, tuple[str, int]] = {}
    for lib, obj in _OBJECTS:
        with tempfile.NamedTemporaryFile(suffix=".o", delete=False) as f:
            f.write(obj)
        try:
            listing = subprocess.run(["nm", "--defined-only", "-S", f.name], capture_output=True, text=True,
                                     check=True).stdout
            end = _code_size(f.name)
        finally:
            os.unlink(f.name)
        funcs = []
        for line in listing.splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[2] in "tT":
                funcs.append((int(parts[0], 16), int(parts[1], 16), parts[3]))
        anchor = None
        for value, _size, name in funcs:
            try:
                addr = lib.get_pointer_to_function(name)
            except Exception:  # noqa: BLE001 — a symbol the library does not export
                addr = 0
            if addr:
                anchor = addr - value
                break
        if anchor is None:
            continue
        for value, size, name in funcs:
            out[anchor + value] = (_demangle(name), size)
        # the callees linked into the library keep no symbol: name the rest of its code after it
        covered = 0
        for value, size, _name in sorted(funcs):
            if value > covered + 64:
                out[anchor + covered] = (f"sim_core callees linked into {lib.name}", value - covered)
            covered = max(covered, value + size)
        if end > covered + 64:
            out[anchor + covered] = (f"sim_core callees linked into {lib.name}", end - covered)
    return out


def _code_size(path: str) -> int:
    """Size of an object file's code section (``.text`` or the large model's ``.ltext``), by readelf."""
    listing = subprocess.run(["readelf", "-S", "-W", path], capture_output=True, text=True).stdout
    size = 0
    for line in listing.splitlines():
        m = re.search(r"\]\s+\.l?text\s+PROGBITS\s+[0-9a-f]+\s+[0-9a-f]+\s+([0-9a-f]+)", line)
        if m:
            size = max(size, int(m.group(1), 16))
    return size


def write_perf_map(symbols: dict[int, tuple[str, int]], pid: int) -> str:
    path = f"/tmp/perf-{pid}.map"
    with open(path, "w", encoding="utf-8") as f:
        for addr in sorted(symbols):
            name, size = symbols[addr]
            f.write(f"{addr:x} {size:x} {name}\n")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", type=int, default=1300, help="steps before recording (default 1300: contacts)")
    ap.add_argument("--steps", type=int, default=1700, help="steps recorded (default 1700: to 150 mm)")
    ap.add_argument("--freq", type=int, default=4000, help="perf's sampling frequency, Hz (default 4000)")
    ap.add_argument("--keep-map", action="store_true", help="leave /tmp/perf-PID.map (for `perf report` on your own data)")
    args = ap.parse_args(argv)
    for tool in ("perf", "nm", "readelf"):
        if shutil.which(tool) is None:
            raise SystemExit(f"profile_kernels: `{tool}` is not on PATH (Debian: apt-get install "
                             f"{'linux-perf' if tool == 'perf' else 'binutils'})")
    from sim_core import Simulation, load_kernels  # noqa: PLC0415 — after the hook

    load_kernels()
    sim = Simulation.from_scene(None)
    sim.set_auto_insertion(0.05)
    print(f"profile_kernels: {args.warm} steps before recording", file=sys.stderr)
    sim.step(args.warm)
    symbols = kernel_symbols()
    if not symbols:
        raise SystemExit("profile_kernels: no kernel came from numba's cache (run `make build` first)")
    perf_map = write_perf_map(symbols, os.getpid())
    data = tempfile.NamedTemporaryFile(suffix=".perf.data", delete=False).name
    rec = subprocess.Popen(["perf", "record", "-q", "-e", "cpu-clock", "-F", str(args.freq), "-p", str(os.getpid()),
                            "-o", data], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(0.5)  # perf attaches
    if rec.poll() is not None:
        raise SystemExit(f"profile_kernels: perf record failed: {rec.stderr.read().decode(errors='replace').strip()}")
    print(f"profile_kernels: recording {args.steps} steps", file=sys.stderr)
    t0 = time.perf_counter()
    sim.step(args.steps)
    wall = time.perf_counter() - t0
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=60)
    report = subprocess.run(["perf", "report", "-i", data, "--no-children", "--sort", "symbol", "--stdio"],
                            capture_output=True, text=True).stdout
    os.unlink(data)
    if not args.keep_map:
        os.unlink(perf_map)
    shares: dict[str, float] = defaultdict(float)
    unnamed = other = 0.0
    rest_top: list[tuple[str, float]] = []
    for line in report.splitlines():
        m = re.match(r"\s*([\d.]+)%\s+\[[.k]\]\s+(.*?)\s*$", line)
        if not m:
            continue
        pct, name = float(m.group(1)), re.split(r"\s{2,}", m.group(2))[0]  # perf's IPC columns follow
        if name.startswith("0x"):
            unnamed += pct
        elif name.startswith(("sim_core", "cfunc.", "cpython.sim_core")):
            shares[re.sub(r"^(cfunc|cpython)\.", "", name)] += pct
        else:
            other += pct
            rest_top.append((name, pct))
    named = sum(shares.values())
    out = {"benchmark": "profile_kernels", "warm_steps": args.warm, "recorded_steps": args.steps,
           "wall_s_per_step_while_recording": wall / args.steps, "symbols": len(symbols),
           "samples_percent": {"named_kernels": named, "unnamed_code": unnamed, "rest": other},
           "share_of_named_kernels": {k: v / named for k, v in sorted(shares.items(), key=lambda kv: -kv[1])}
           if named else {},
           # the largest of the rest (the interpreter, numba's dispatch, libm, the kernel), % of samples
           "rest_top": dict(sorted(rest_top, key=lambda kv: -kv[1])[:20])}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
