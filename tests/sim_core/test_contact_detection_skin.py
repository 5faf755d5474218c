"""The detection's Verlet skin (rows provably clear are not queried again) changes nothing:
the same insertion with and without it gives bit-identical contact forces and configurations."""
from __future__ import annotations

import numpy as np

from sim_core import CatheterParams, Simulation
from sim_core.vessel import Vessel


def run(skin: bool, steps: int) -> tuple[list[np.ndarray], np.ndarray, list[int]]:
    sim = Simulation(CatheterParams(), vessel=Vessel.builtin("curved"))
    sim.detection_skin = skin
    sim.set_auto_insertion(0.05)
    forces, queried = [], []
    for _ in range(steps):
        sim.step()
        forces.append(sim.contacts().force.copy())
        queried.append(sim.stats.queried)
    return forces, sim.node_positions(), queried


def test_skin_gives_bit_identical_results_and_skips_queries() -> None:
    steps = 1500  # 75 mm: through the first bend, hundreds of constraints
    f_skin, p_skin, queried = run(True, steps)
    f_full, p_full, _ = run(False, steps)
    assert sum(len(f) for f in f_full) > 1000  # the wall was reached
    assert all(np.array_equal(a, b) for a, b in zip(f_skin, f_full))
    assert np.array_equal(p_skin, p_full)
    rows = 2 * (CatheterParams().n_nodes - 1) * 4 + 1
    assert np.mean(queried) < 0.8 * rows  # and it does skip rows


def test_repeated_probe_rows_are_answered_from_their_first() -> None:
    from sim_core import _kernels_detect as DK

    rng = np.random.default_rng(3)
    nn = 6
    rows = rng.normal(size=(nn, 4, 3))
    rows[3] = rows[1]                  # an exact repeat
    rows[5] = rows[0]                  # another
    rows[4, 0, 0] = rows[2, 0, 0]      # same first coordinate only: not a repeat
    probes = np.ascontiguousarray(rows.transpose(1, 0, 2).reshape(4 * nn, 3))  # direction-major
    pos, unique = DK.unique_probe_rows(probes, nn)
    assert pos.tolist() == [0, 1, 2, 1, 3, 0] and unique.shape == (4 * 4, 3)
    # answers computed from the unique points, laid out again, equal the answers of every point
    qn, qc = DK.expand_probe_rows(pos, np.ascontiguousarray(2.0 * unique), np.ascontiguousarray(unique + 1.0))
    assert np.array_equal(qn, 2.0 * probes) and np.array_equal(qc, probes + 1.0)


def test_facet_planes_from_the_unique_probes_equal_those_from_every_probe() -> None:
    from sim_core import _kernels_detect as DK
    from sim_core import simulation as S

    sim = Simulation(CatheterParams(), vessel=Vessel.builtin("curved"))
    sim.set_auto_insertion(0.05)
    sim.step(1200)  # 60 mm: in the first bend, ~250 constraints
    c = sim._cset
    near, probes = DK.neighbour_probes(sim.state.p, c.elem, c.s, c.normal, c.gap0, S.NEIGHBOUR_GAP,
                                       S.NEIGHBOUR_PROBE, sim._inlet_p, sim._inlet_d, 2.0 * sim.model.radius, True)
    pos, unique = DK.unique_probe_rows(probes, near.size)
    assert near.size > 20 and unique.shape[0] < probes.shape[0]  # there are repeats to save
    q = sim.vessel.query_points(probes)                          # every probe, as before
    want = DK.neighbour_planes(sim.state.p, c.elem, c.s, c.normal, c.sub, near, np.ascontiguousarray(q.normal),
                               np.ascontiguousarray(q.closest), S.NEIGHBOUR_COS, S.NEIGHBOUR_GAP + S.NEIGHBOUR_PROBE,
                               sim.model.radius)
    got = sim._neighbour_planes(c.elem, c.s, c.normal, c.gap0, c.sub)
    assert len(want[0]) > 0 and all(np.array_equal(a, b) for a, b in zip(got, want))
