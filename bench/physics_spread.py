"""Spread of the physics benchmark's insertion under perturbations far below its tolerances, JSON.

The insertion of `bench/physics.py` (the default catheter pushed 150 mm into `curved` at 50 mm/s)
is deterministic, but not stable: the jammed catheter snaps at the bends (stick-slip), and when it
snaps depends chaotically on the state. Displacing one node by a fraction of a nanometre at the
start (far below Newton's 0.5 um tolerance) changes how many steps need sub-steps, and with them
the p99 and mean step time, by several times. This runs ``--runs`` copies of the insertion, copy
i with node 50 displaced by i * ``--eps`` m sideways (copy 0 is the benchmark's own), stepping
them alternately in one process, and reports per copy the sub-stepped steps, median, mean and
p99 step (CPU time), and the spread of those over the copies. Run:

    .venv/bin/python bench/physics_spread.py [--runs 5] [--eps 1e-10] [--steps 3000]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from sim_core import Simulation, load_kernels


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="copies of the insertion (default 5)")
    ap.add_argument("--eps", type=float, default=1e-10, help="displacement step between copies, m (default 1e-10)")
    ap.add_argument("--steps", type=int, default=3000, help="steps of each insertion (default 3000 = 150 mm)")
    args = ap.parse_args(argv)
    load_kernels()  # every cached kernel loaded before any timing
    if args.runs < 1 or args.steps < 1:
        raise SystemExit("physics_spread: --runs and --steps must be >= 1")
    sims = []
    for i in range(args.runs):
        sim = Simulation.from_scene(None)
        sim.reset()
        sim.state.p[min(50, sim.params.n_nodes - 1), 1] += i * args.eps
        sim.set_auto_insertion(0.05)
        sims.append(sim)
    cpu = np.zeros((args.runs, args.steps))
    substepped = np.zeros(args.runs, int)
    for k in range(args.steps):
        for i, sim in enumerate(sims):
            c = time.thread_time()
            sim.step(1)
            cpu[i, k] = time.thread_time() - c
            substepped[i] += sim.stats.substeps > 1
        if (k + 1) % 500 == 0:
            print(f"physics_spread: {k + 1}/{args.steps} steps", file=sys.stderr)
    runs = [{"displacement_m": i * args.eps, "substepped_steps": int(substepped[i]),
             "median_cpu_s": float(np.median(cpu[i])), "mean_cpu_s": float(cpu[i].mean()),
             "p99_cpu_s": float(np.percentile(cpu[i], 99))} for i in range(args.runs)]

    def spread(key: str) -> dict[str, float]:
        v = [r[key] for r in runs]
        return {"min": float(min(v)), "median": float(np.median(v)), "max": float(max(v))}

    print(json.dumps({"benchmark": "physics_spread", "steps": args.steps, "runs": runs,
                      "spread": {k: spread(k) for k in ("substepped_steps", "median_cpu_s", "mean_cpu_s", "p99_cpu_s")}},
                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
