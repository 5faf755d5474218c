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
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sim_core import Simulation


def build() -> None:
    from sim_core import CatheterParams, Simulation, load_kernels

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
    _warm_force_handling(sim)
    print(f"cathlab build: physics kernels ready ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)


def _warm_force_handling(sim: Simulation) -> None:
    """`handle_forces`' kernel for the arrays the forces service passes (read-only int32 and
    float64 views of a received message) and for the int64 nodes of plain numpy callers."""
    import numpy as np

    from sim_core import handle_forces

    c = sim.contacts()
    n_nodes = sim.params.n_nodes
    node = np.asarray(c.node, np.int64) if len(c.node) else np.array([n_nodes - 1])
    force = np.asarray(c.force, np.float64) if len(c.node) else np.ones((1, 3))
    wire = (np.frombuffer(node.astype("<i4").tobytes(), "<i4"),
            np.frombuffer(force.tobytes(), "<f8").reshape(-1, 3))
    for n, f in ((node, force), wire):
        handle_forces(n, f, n_nodes=n_nodes, force_threshold=0.0, grouping_model=0, mode=1,
                      clusterization_factor=1)


if __name__ == "__main__":
    build()
