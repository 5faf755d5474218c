"""Peak forces of a recorded run's gripper motion replayed into perturbed simulations, JSON on stdout.

A lockstep run (`make demo`) is deterministic, and its largest tip and base forces come from single
steps where the jammed catheter snaps. When it snaps is chaotic: this takes the GripperPoses of a
recording (one per step), replays them into copies of the scene's simulation whose node 50 starts
displaced by i * ``--eps`` m (far below Newton's 0.5 um tolerance), each with the Newton guess
following the gripper or not (`Simulation.guess_follows_gripper`), and reports per copy the largest
tip force (contacts on the last three nodes, as the demo's summary), the largest base force and the
sub-stepped steps. Run:

    .venv/bin/python bench/replay_spread.py out/demo-*/run.mcap [--copies 4] [--eps 1e-10]
                                            [--set settings.chord_below=0 ...]

``--set NAME=VALUE`` (repeatable) applies to every copy, as `physics_ab.py`'s overrides: a
`Simulation` attribute or ``settings.<field>`` of its solver settings (numbers only).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from _overrides import apply_override  # bench/, the script's directory, is on sys.path
from protocol import GripperPose
from services._viewer_mcap import RecordingError, read_messages
from sim_core import Simulation, load_kernels


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path, help="an MCAP written by `cathlab up --record` / `make demo`")
    ap.add_argument("--copies", type=int, default=4, help="perturbed copies per guess (default 4)")
    ap.add_argument("--eps", type=float, default=1e-10, help="displacement step between copies, m (default 1e-10)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="overrides",
                    help="override for every copy: a Simulation attribute or settings.<field> (repeatable)")
    args = ap.parse_args(argv)
    if args.copies < 1:
        raise SystemExit("replay_spread: --copies must be >= 1")
    try:
        records = read_messages(args.recording)
    except (RecordingError, OSError) as exc:
        raise SystemExit(f"replay_spread: {args.recording}: {exc}") from None
    poses = {m.step: (m.p_W.numpy().copy(), m.quat_W.numpy().copy())
             for _, m in records if isinstance(m, GripperPose) and m.step > 0}
    if not poses:
        raise SystemExit(f"replay_spread: {args.recording}: no GripperPose with step > 0")
    load_kernels()
    runs = []
    for follow in (True, False):
        for i in range(args.copies):
            sim = Simulation.from_scene(None)
            sim.reset()
            sim.guess_follows_gripper = follow
            for spec in args.overrides:
                apply_override(sim, spec, "replay_spread")
            sim.state.p[min(50, sim.params.n_nodes - 1), 1] += i * args.eps
            runs.append({"guess_follows_gripper": follow, "displacement_m": i * args.eps, "sim": sim,
                         "max_tip_force_N": 0.0, "max_base_force_N": 0.0, "substepped_steps": 0})
    tip_from = runs[0]["sim"].params.n_nodes - 3
    for n, k in enumerate(sorted(poses)):
        p, q = poses[k]
        for run in runs:
            sim = run["sim"]
            sim.set_gripper_pose(p, q)
            sim.step(1)
            c = sim.contacts()
            tip = c.force[c.node >= tip_from].sum(axis=0) if len(c.node) else np.zeros(3)
            run["max_tip_force_N"] = max(run["max_tip_force_N"], float(np.linalg.norm(tip)))
            run["max_base_force_N"] = max(run["max_base_force_N"], float(np.linalg.norm(sim.base_wrench()[0])))
            run["substepped_steps"] += int(sim.stats.substeps > 1)
        if (n + 1) % 500 == 0:
            print(f"replay_spread: {n + 1}/{len(poses)} steps", file=sys.stderr)
    for run in runs:
        del run["sim"]
    print(json.dumps({"benchmark": "replay_spread", "recording": str(args.recording), "steps": len(poses),
                      "overrides": args.overrides, "runs": runs}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
