"""Contact force extraction: a catheter resting in a horizontal straight vessel under gravity."""
from __future__ import annotations

import numpy as np
import pytest

from sim_core import CatheterParams, Simulation
from sim_core.analytic_vessels import straight_tube
from sim_core.simulation import BARRIER_DISTANCE_M

PARAMS = CatheterParams()


def resting_catheter(friction: float) -> Simulation:
    """Catheter fully inside a horizontal tube of lumen radius 1.5 mm whose floor is one barrier
    distance below it: the gripper, which holds node 0 there, is at the edge of the contact skin
    (closer, the barrier would push the held base up and lever the catheter off the floor)."""
    r_lumen = 1.5e-3
    tube = straight_tube(r_lumen, 0.4, start=(-0.05, 0.0, r_lumen - PARAMS.outer_radius - BARRIER_DISTANCE_M))
    sim = Simulation(PARAMS, vessel=tube, friction=friction)
    s = np.arange(PARAMS.n_nodes) * PARAMS.element_length
    q = np.tile([0.0, 0.0, 0.0, 1.0], (PARAMS.n_nodes, 1))
    sim.set_configuration(np.stack([s, 0 * s, 0 * s], axis=1), q)
    return sim


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_contact_plus_base_force_equals_weight(friction):
    sim = resting_catheter(friction)
    sim.solve_static()
    c = sim.contacts()
    f_base, _ = sim.base_wrench()
    weight = PARAMS.total_mass * 9.81
    total = c.force.sum(axis=0) + f_base
    assert len(c) > 50  # the catheter rests along most of its length
    assert abs(total[2] / weight - 1.0) < 0.005
    assert np.abs(total[:2]).max() < 1e-3 * weight
    assert np.all(c.normal_force >= 0.0) and np.all(c.normal[:, 2] > 0.99)  # floor pushes up
    assert sim.max_penetration() <= 0.05 * PARAMS.outer_radius
    # the ordered per-node list carries the same total
    np.testing.assert_allclose(sim.node_contact_forces().sum(axis=0), c.force.sum(axis=0), rtol=1e-12)


def test_dynamic_rest_reaches_the_same_balance():
    sim = resting_catheter(0.1)
    sim.step(150)
    c = sim.contacts()
    f_base, _ = sim.base_wrench()
    weight = PARAMS.total_mass * 9.81
    assert abs((c.force.sum(axis=0)[2] + f_base[2]) / weight - 1.0) < 0.005
    assert sim.max_penetration() <= 0.05 * PARAMS.outer_radius
