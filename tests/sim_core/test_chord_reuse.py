"""The chord step's reuse (`_SolverSettings.chord_reuse`) against the solve without it.

With the option the chord check takes the contact terms of the line search's accepted trial
instead of evaluating them again at the same iterate, and a solve it ends keeps that iterate (its
chord increment, below a tenth of the tolerance, is not applied) with its forces instead of
evaluating them after the increment. From the same state, a step with and a step without it must
give the same catheter to within that chord bound, the same contacts and base wrench to within
the solver's own force accuracy, in the same number of Newton iterations. The steps are taken in contact past the first bend of `curved`
(>= 50 active contacts), where the chord check ends most solves.
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from sim_core import Simulation

WARM_UP = 1400  # 70 mm at 50 mm/s: past the first bend
STEPS = 30


@pytest.fixture(scope="module")
def pairs() -> list[dict[str, float]]:
    sim = Simulation.from_scene(None)
    sim.settings = dataclasses.replace(sim.settings, chord_reuse=False)
    sim.reset()
    sim.set_auto_insertion(0.05)
    sim.step(WARM_UP)
    out = []
    for _ in range(STEPS):
        old = copy.deepcopy(sim)  # the same state, stepped without the reuse
        sim.settings = dataclasses.replace(sim.settings, chord_reuse=True)
        sim.step()
        old.step()
        new_c, old_c = sim.contacts(), old.contacts()
        same_set = np.array_equal(new_c.node, old_c.node)
        out.append({
            "position": float(np.abs(sim.node_positions() - old.node_positions()).max()),
            "velocity": float(np.abs(sim.node_velocities() - old.node_velocities()).max()),
            "base_force": float(np.abs(sim.base_wrench()[0] - old.base_wrench()[0]).max()),
            "base_torque": float(np.abs(sim.base_wrench()[1] - old.base_wrench()[1]).max()),
            "contact_force": float(np.abs(new_c.force - old_c.force).max()) if same_set and len(new_c.node) else 0.0,
            "same_contacts": float(same_set),
            "iterations": float(sim.stats.solver_iterations == old.stats.solver_iterations),
            "active": float(sim.stats.active_contacts),
        })
        sim.settings = dataclasses.replace(sim.settings, chord_reuse=False)
    return out


def test_the_steps_are_contact_steps(pairs: list[dict[str, float]]) -> None:
    assert np.median([p["active"] for p in pairs]) >= 50


def test_the_reuse_leaves_the_step_within_the_chord_bound(pairs: list[dict[str, float]]) -> None:
    # a chord step ends a solve where its increment is below a tenth of the tolerance: that is as
    # far as keeping the iterate may move the result (tol_x = 5e-7 m; seen here: 1e-20 to 4.7e-8 m)
    bound = 0.1 * Simulation.from_scene(None).settings.tol_x * (1.0 + 1e-9)
    assert max(p["position"] for p in pairs) <= bound
    assert max(p["velocity"] for p in pairs) <= bound / 1e-3  # m/s, over dt = 1 ms
    assert all(p["same_contacts"] and p["iterations"] for p in pairs)
    # the option did something (a chord step ended solves with and without it differently)
    assert any(p["position"] > 0.0 for p in pairs)


def test_the_reported_forces_are_those_of_the_step_without_it(pairs: list[dict[str, float]]) -> None:
    # newtons, against contact forces of ~2 N and a base force of ~4 N here (seen: <= 4 mN and
    # <= 0.4 mN; the solver's tolerance itself leaves ~13 mN in a contact force, _SolverSettings)
    assert max(p["contact_force"] for p in pairs) <= 1e-2
    assert max(p["base_force"] for p in pairs) <= 1e-3
    assert max(p["base_torque"] for p in pairs) <= 1e-4
