"""The fused step (`Simulation.fused_step`, `sim_core._kernels_fused.mesh_step`) against the Python chain.

The fused step runs a step's solve, commit and detection in one compiled call; it must leave
every observable exactly as the Python chain does, in the steps it runs (contacts, friction) and
in the steps it hands back (sub-steps), since those run the chain from a start it must not have
disturbed. Two copies of the default scene insert into `curved`, one with the fused step off, and
are compared bit for bit at every step.
"""
from __future__ import annotations

import numpy as np
import pytest

from sim_core import Simulation

STEPS = 1400  # 70 mm at 50 mm/s: past the inlet, through the first bend (contacts, sub-steps)


@pytest.fixture(scope="module")
def insertion() -> dict[str, object]:
    fused, chain = Simulation.from_scene(None), Simulation.from_scene(None)
    chain.fused_step = False
    for sim in (fused, chain):
        sim.reset()
        sim.set_auto_insertion(0.05)
    record: dict[str, list[object]] = {"differences": [], "fused": [], "contacts": [], "substeps": []}
    for k in range(STEPS):
        fused.step()
        chain.step()
        fw, cw = fused.base_wrench(), chain.base_wrench()
        fc, cc = fused.contacts(), chain.contacts()
        same = (np.array_equal(fused.node_positions(), chain.node_positions())
                and np.array_equal(fused.node_quaternions(), chain.node_quaternions())
                and np.array_equal(fused.node_velocities(), chain.node_velocities())
                and np.array_equal(fw[0], cw[0]) and np.array_equal(fw[1], cw[1])
                and np.array_equal(fc.force, cc.force) and np.array_equal(fc.point, cc.point)
                and fused.stats.solver_iterations == chain.stats.solver_iterations
                and fused.stats.constraints == chain.stats.constraints
                and fused.min_clearance() == chain.min_clearance())
        if not same:
            record["differences"].append(k)
        record["fused"].append(fused.stats.fused)
        record["contacts"].append(fused.stats.active_contacts)
        record["substeps"].append(fused.stats.substeps)
        assert not chain.stats.fused
    return record


def test_the_fused_step_is_bit_for_bit_the_python_chain(insertion: dict[str, list[object]]) -> None:
    assert insertion["differences"] == []


def test_the_fused_step_ran_in_contact_and_handed_back_the_sub_stepped_steps(
        insertion: dict[str, list[object]]) -> None:
    fused = np.array(insertion["fused"])
    contacts = np.array(insertion["contacts"])
    substeps = np.array(insertion["substeps"])
    assert (fused & (contacts >= 20)).sum() > 100  # the fused path carried contact steps
    assert (substeps > 1).any(), "no step was sub-stepped: the hand-back was not exercised"
    assert not fused[substeps > 1].any()  # a sub-stepped step ran the Python chain
    assert fused.mean() > 0.9


def test_the_fused_step_runs_without_the_gil() -> None:
    """`mesh_step` is compiled ``nogil``: a service's other threads (its Zenoh callbacks, its
    status) run while a step runs, instead of waiting out a step (tens of ms when sub-stepped)."""
    from sim_core._kernels_fused import mesh_step

    assert mesh_step.targetoptions.get("nogil") is True
