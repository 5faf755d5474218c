"""Compile the physics kernels into numba's on-disk cache at build time (run by ``make build``).

numba compiles a kernel at its first call and keeps it in ``__pycache__`` beside its source. A
fresh checkout has none: the first process that steps the default scene compiles them all
(~3-4 min of CPU on a 2-core machine), and a service doing that at start-up is not alive for that
long (a launcher or test waiting for it gives up). `build` steps the default scene the way the
services do (the automatic insertion into contact, gripper poses, a static solve, every output)
so that the kernels they call are compiled once, here; with a warm cache it only loads them (~3 s).
"""
from __future__ import annotations

import sys
import time


def build() -> None:
    from sim_core import CatheterParams, Simulation, load_kernels
    from sim_core.forces import warm_kernel

    t0 = time.perf_counter()
    loaded = load_kernels()
    if loaded == 0:
        print("cathlab build: compiling the physics kernels (first build only, a few minutes) ...",
              file=sys.stderr, flush=True)
    sim = Simulation.from_scene(None)
    sim.set_auto_insertion(0.05)
    for _ in range(13):  # 65 mm: past the inlet, into the first bend (contacts, sub-steps)
        sim.step(100)
    sim.contacts()
    sim.base_wrench()
    sim.internal_forces()
    sim.node_contact_forces()
    p, q = sim.gripper_pose()
    sim.set_auto_insertion(None)
    sim.set_gripper_pose(p + 1e-5 * sim.vessel.insertion_direction, q)  # a gripper driven by poses
    sim.step(5)
    free = Simulation(CatheterParams())  # no vessel: the static solver and free steps
    free.set_external_force(node=-1, force=(0.0, 0.0, -0.01))
    free.solve_static()
    free.step(3)
    warm_kernel()  # handle_forces' kernel, for the arrays its callers pass
    print(f"cathlab build: physics kernels ready ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)


if __name__ == "__main__":
    build()
