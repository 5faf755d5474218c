"""Paired A/B of solver settings on the physics benchmark's insertion, JSON on stdout.

Two simulations of the default scene (A: defaults, B: the overrides given) insert 150 mm into
`curved` at 50 mm/s in one process, stepping alternately (A, B, then B, A, ...), so the shared
machine's drift in speed, which between whole runs reaches 2x, hits both alike. Reports each one's
median and p99 step (CPU time), the medians over the steps where A has >= 50 active contacts,
Newton iterations, sub-stepped steps and max penetration. Run:

    .venv/bin/python bench/physics_ab.py barrier_distance=5e-5 settings.kappa_factor=1e-5

An override is ``attribute=value`` on `Simulation` or ``settings.field=value`` on its solver
settings (numbers only). With none, B = A: the ratio of an A/A run (~1) is the noise of the pairing
(``cathlab bench`` runs it that way).

``--base REV`` makes A the ``sim_core`` of git revision REV (exported and renamed by
``_revision.py``, its kernels compiled on first use) and B the working tree's, so that two
versions of the compiled kernels are paired in one process too:

    .venv/bin/python bench/physics_ab.py --base HEAD~1
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from _overrides import apply_override  # bench/, the script's directory, is on sys.path
from sim_core import Simulation, load_kernels


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("overrides", nargs="*", help="name=value for B (see the module docstring); none: an A/A run, "
                    "whose ratio (~1) is the pairing's own noise")
    ap.add_argument("--steps", type=int, default=3000, help="steps of each insertion (default 3000 = 150 mm)")
    ap.add_argument("--base", metavar="REV", help="A: sim_core as of this git revision (default: the working tree's)")
    args = ap.parse_args(argv)
    load_kernels()  # every cached kernel loaded before any timing
    base = Simulation
    if args.base:
        from _revision import package_at  # noqa: PLC0415

        base = package_at(args.base).Simulation
    a, b = base.from_scene(None), Simulation.from_scene(None)
    for spec in args.overrides:
        apply_override(b, spec, "physics_ab")
    for sim in (a, b):
        sim.reset()
        sim.set_auto_insertion(0.05)
        sim.step(1)  # kernels compiled / loaded outside the timing
    runs = {id(a): {"cpu": [], "contacts": [], "iterations": [], "substepped": 0, "pen": 0.0},
            id(b): {"cpu": [], "contacts": [], "iterations": [], "substepped": 0, "pen": 0.0}}
    for k in range(args.steps):
        for sim in ((a, b) if k % 2 == 0 else (b, a)):
            c0 = time.process_time()
            sim.step()
            r = runs[id(sim)]
            r["cpu"].append(time.process_time() - c0)
            r["contacts"].append(sim.stats.active_contacts)
            r["iterations"].append(sim.stats.solver_iterations)
            r["substepped"] += int(sim.stats.substeps > 1)
            r["pen"] = max(r["pen"], sim.max_penetration())
        if (k + 1) % 500 == 0:
            print(f"physics_ab: {k + 1}/{args.steps} steps", file=sys.stderr)
    mask = np.array(runs[id(a)]["contacts"]) >= 50
    out = {"benchmark": "physics_ab", "steps": args.steps, "overrides_b": args.overrides, "base_a": args.base,
           "same_final_positions": bool(np.array_equal(a.node_positions(), b.node_positions()))}
    for label, sim in (("a", a), ("b", b)):
        r = runs[id(sim)]
        cpu = np.array(r["cpu"])
        out[label] = {"median_cpu_s": float(np.median(cpu)), "p99_cpu_s": float(np.percentile(cpu, 99)),
                      "median_cpu_s_where_a_has_50plus_contacts": float(np.median(cpu[mask])) if mask.any() else None,
                      "mean_newton_iterations": float(np.mean(r["iterations"])),
                      "median_active_contacts": float(np.median(r["contacts"])),
                      "substepped_steps": r["substepped"], "max_penetration_m": r["pen"]}
    out["ratio_b_over_a_median"] = out["b"]["median_cpu_s"] / out["a"]["median_cpu_s"]
    if mask.any():
        out["ratio_b_over_a_where_a_has_50plus_contacts"] = (out["b"]["median_cpu_s_where_a_has_50plus_contacts"]
                                                             / out["a"]["median_cpu_s_where_a_has_50plus_contacts"])
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
