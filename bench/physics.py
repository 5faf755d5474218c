"""Physics benchmark: prints one JSON object (step times in s, wall and CPU, medians and p99).

Scenario (issue 4): the default scene's catheter inserted 150 mm into `curved` at 50 mm/s, dt = 1 ms;
plus the 400- vs 100-node cost ratio and the ~200- vs ~20-contact cost ratio. Run:
    .venv/bin/python bench/physics.py [--quick] [--cpu N]
Numbers are noisy on a shared machine: CPU-time figures (time.process_time) are given beside wall times.
``--cpu N`` pins the run to CPU N. On this 2-vCPU machine one vCPU ran the same code ~1.3x slower
than the other for hours (2026-12-20, docs/physics.md "Measuring"): the JSON's ``cpus`` says where
the run was allowed and where it ended.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from sim_core import CatheterParams, Simulation, SimulationDiverged, load_kernels
from sim_core.analytic_vessels import straight_tube
from sim_core.simulation import BARRIER_DISTANCE_M


def _timed_steps(sim: Simulation, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Step n times; wall and CPU time and active contacts per step, and the run's extremes
    (a SimulationDiverged stops the run and is reported, not hidden)."""
    wall, cpu, contacts = np.empty(n), np.empty(n), np.empty(n, int)
    run = {"stopped_by": None, "max_penetration_m": 0.0, "substepped_steps": 0}
    for k in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            sim.step()
        except SimulationDiverged as exc:
            run["stopped_by"] = f"step {sim.step_index + 1}: {exc}"
            return wall[:k], cpu[:k], contacts[:k], run
        wall[k], cpu[k] = time.perf_counter() - t0, time.process_time() - c0
        contacts[k] = sim.stats.active_contacts
        run["max_penetration_m"] = max(run["max_penetration_m"], sim.max_penetration())
        run["substepped_steps"] += int(sim.stats.substeps > 1)
    return wall, cpu, contacts, run


def _summary(wall: np.ndarray, cpu: np.ndarray) -> dict[str, float]:
    if wall.size == 0:
        return {"steps": 0}
    return {"steps": int(wall.size), "median_wall_s": float(np.median(wall)),
            "p99_wall_s": float(np.percentile(wall, 99)), "median_cpu_s": float(np.median(cpu)),
            "p99_cpu_s": float(np.percentile(cpu, 99))}


def insertion(depth: float, subdivisions: int) -> dict:
    """The issue's scenario; figures overall, with >= 50 and with >= 230 active contacts."""
    sim = Simulation.from_scene(None)
    sim.subdivisions = subdivisions
    sim.reset()
    sim.set_auto_insertion(0.05)
    sim.step(1)  # compile / load the kernels outside the timing
    wall, cpu, k, run = _timed_steps(sim, int(round(depth / (0.05 * sim.dt))))
    if run["stopped_by"]:
        print(f"insertion stopped: {run['stopped_by']}", file=sys.stderr)
    out = {"subdivisions": subdivisions, "depth_m": depth, "steps_completed": int(len(wall)),
           "stopped_by": run["stopped_by"], "max_active_contacts": int(k.max()) if len(k) else 0,
           "median_active_contacts": float(np.median(k)) if len(k) else 0.0, "all": _summary(wall, cpu),
           "max_penetration_m": run["max_penetration_m"], "substepped_steps": run["substepped_steps"]}
    for thr in (50, 230):
        out[f"with_{thr}plus_contacts"] = _summary(wall[k >= thr], cpu[k >= thr])
    return out


def node_ratio(steps: int, block: int = 50) -> dict:
    """Free-hanging catheter stepping cost, 400 vs 100 nodes. The two simulations are stepped in
    alternating blocks of ``block`` steps, so that a change in the machine's speed during the run
    (a shared machine) hits both alike instead of one of them."""
    sims = {n: Simulation(CatheterParams(n_nodes=n)) for n in (100, 400)}
    parts: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {100: [], 400: []}
    for sim in sims.values():
        sim.step(2)
    done = 0
    while done < steps:
        k = min(block, steps - done)
        for n, sim in sims.items():
            wall, cpu, _, _ = _timed_steps(sim, k)
            parts[n].append((wall, cpu))
        done += k
    res = {n: _summary(np.concatenate([w for w, _ in parts[n]]), np.concatenate([c for _, c in parts[n]]))
           for n in sims}
    return {"n100": res[100], "n400": res[400],
            "ratio_wall": res[400]["median_wall_s"] / res[100]["median_wall_s"],
            "ratio_cpu": res[400]["median_cpu_s"] / res[100]["median_cpu_s"]}


def contact_ratio(steps: int) -> dict:
    """Catheter resting in a horizontal tube whose floor is one barrier distance below it (the held
    base at the edge of the contact skin): under gravity along its whole length (~200 sub-capsule contacts) vs without gravity, pressed down on its last 10 nodes
    only (~20 contacts); same catheter, vessel and settings."""
    p = CatheterParams()
    res = {}
    for label in ("many", "few"):
        tube = straight_tube(1.5e-3, 0.4, start=(-0.05, 0.0, 0.5e-3 - BARRIER_DISTANCE_M))
        g = (0.0, 0.0, -9.81) if label == "many" else (0.0, 0.0, 0.0)
        sim = Simulation(p, vessel=tube, gravity=g, contact_subdivisions=2)
        s = np.arange(p.n_nodes) * p.element_length
        sim.set_configuration(np.stack([s, 0 * s, 0 * s], 1), np.tile([0.0, 0.0, 0.0, 1.0], (p.n_nodes, 1)))
        if label == "few":
            for node in range(p.n_nodes - 10, p.n_nodes):
                sim.set_external_force(node, (0.0, 0.0, -1e-3))
        sim.solve_static()
        sim.step(3)
        wall, cpu, k, _ = _timed_steps(sim, steps)
        res[label] = dict(_summary(wall, cpu), active_contacts=float(np.median(k)))
    return {"many": res["many"], "few": res["few"],
            "ratio_wall": res["many"]["median_wall_s"] / res["few"]["median_wall_s"],
            "ratio_cpu": res["many"]["median_cpu_s"] / res["few"]["median_cpu_s"]}


def _current_cpu() -> int | None:
    """The CPU this process last ran on (field 39 of /proc/self/stat), None where unreadable."""
    try:
        with open("/proc/self/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[36])
    except (OSError, IndexError, ValueError):
        return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (smoke test of the bench)")
    ap.add_argument("--cpu", type=int, default=None, metavar="N",
                    help="pin the run to CPU N (default: wherever the OS schedules it)")
    args = ap.parse_args(argv)
    if args.cpu is not None:
        try:
            os.sched_setaffinity(0, {args.cpu})
        except (OSError, ValueError) as exc:
            ap.error(f"--cpu {args.cpu}: cannot pin to it ({exc}); this machine has CPUs "
                     f"{sorted(os.sched_getaffinity(0))}")
    # every kernel numba has cached, loaded before any timing: a step that first meets a contact
    # or a sub-step would otherwise also time the ~10 ms load of its kernels
    load_kernels()
    depth = 0.03 if args.quick else 0.15
    steps = 30 if args.quick else 200
    result = {
        "scenario": "default catheter, curved, 50 mm/s, dt 1 ms",
        "insertion": insertion(depth, 4),
        "insertion_16_subcapsules": insertion(depth, 16),
        "nodes_400_vs_100": node_ratio(steps),
        "contacts_many_vs_few": contact_ratio(steps),
        "study_reference": {"fps_at_230_contacts": 5.5, "step_s": 1.0 / 5.5},
        "cpus": {"allowed": sorted(os.sched_getaffinity(0)), "last_ran_on": _current_cpu()},
    }
    json.dump(result, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
