"""Dynamics of the beam: natural frequencies, gravity equilibrium through time stepping,
gripper commands, determinism and divergence handling."""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from sim_core import CatheterParams, Simulation, SimulationDiverged

DEFAULT = CatheterParams()
BETA_L = (1.8751, 4.6941, 7.8548)  # clamped-free Euler-Bernoulli roots


def test_first_three_bending_frequencies_within_2_percent():
    sim = Simulation(DEFAULT, gravity=(0.0, 0.0, 0.0))
    f = sim.natural_frequencies(6)  # bending modes come in (y, z) pairs for a round section
    EI, mu, L = DEFAULT.bending_stiffness, DEFAULT.mass_per_length, DEFAULT.length
    ref = np.array([b**2 / (2.0 * math.pi * L**2) * math.sqrt(EI / mu) for b in BETA_L])
    np.testing.assert_allclose(f[0::2], ref, rtol=0.02)
    np.testing.assert_allclose(f[1::2], ref, rtol=0.02)


def test_time_stepping_settles_to_the_static_cantilever_under_gravity():
    """Backward Euler with Rayleigh damping relaxes to the static solution; base force = weight."""
    dyn = Simulation(DEFAULT, rayleigh_mass=40.0, rayleigh_stiffness=0.0)
    dyn.step(500)
    st = Simulation(DEFAULT)
    st.solve_static()
    sag = -st.node_positions()[-1, 2]
    np.testing.assert_allclose(dyn.node_positions(), st.node_positions(), atol=1e-3 * sag)
    f, _ = dyn.base_wrench()
    np.testing.assert_allclose(f, [0.0, 0.0, DEFAULT.total_mass * 9.81], rtol=1e-4, atol=1e-9)


def test_auto_insertion_and_increments_move_the_base():
    sim = Simulation(DEFAULT, gravity=(0.0, 0.0, 0.0))
    sim.set_auto_insertion(0.05)
    sim.step(20)
    assert sim.node_positions()[0] == pytest.approx([20 * 1e-3 * 0.05, 0.0, 0.0], abs=1e-15)
    sim.set_auto_insertion(None)
    sim.move_gripper(translation=(0.0, 1e-3, 0.0), rotation=(math.radians(5.0), 0.0, 0.0))
    sim.step(1)
    p, q = sim.gripper_pose()
    assert p == pytest.approx([1e-3, 1e-3, 0.0])
    assert q == pytest.approx([math.sin(math.radians(2.5)), 0.0, 0.0, math.cos(math.radians(2.5))])
    np.testing.assert_allclose(sim.node_quaternions()[0], q, atol=1e-12)
    assert sim.time == pytest.approx(21e-3) and sim.step_index == 21
    sim.reset()
    assert sim.step_index == 0 and sim.node_positions()[0] == pytest.approx([0.0, 0.0, 0.0])



def test_set_gripper_pose_copies_its_arrays_and_takes_read_only_views():
    """The stack hands the pose over as read-only views of a message buffer; the target must be
    the values at the call (not an alias of the caller's array) and step like any other pose."""
    sim = Simulation(DEFAULT, gravity=(0.0, 0.0, 0.0))
    position = np.array([1e-4, 0.0, 0.0])
    sim.set_gripper_pose(position, (0.0, 0.0, 0.0, 1.0))
    position[0] = 1.0  # the caller reuses its array
    assert sim.gripper_pose()[0] == pytest.approx([1e-4, 0.0, 0.0])
    view = np.frombuffer(np.array([2e-4, 0.0, 0.0]).tobytes())  # read-only, as Array.numpy() gives
    assert not view.flags.writeable
    sim.set_gripper_pose(view, np.frombuffer(np.array([0.0, 0.0, 0.0, 1.0]).tobytes()))
    sim.step(1)
    assert sim.node_positions()[0] == pytest.approx([2e-4, 0.0, 0.0], abs=1e-15)

def test_the_gripper_rotation_is_the_kernels_quaternion_map_bit_for_bit():
    """`set_gripper_pose` turns the quaternion into the target rotation on plain floats (cheaper
    than a kernel call): the same operations as `quat_to_mat`, so the same bits, unit or not."""
    from sim_core import _kernels as K
    from sim_core.simulation import _quat_to_R

    rng = np.random.default_rng(7)
    for scale in (1e-6, 1.0, 1e3):
        for q in rng.normal(size=(5000, 4)) * scale:
            R = np.empty((3, 3))
            K.quat_to_mat(q, R)
            assert np.array_equal(_quat_to_R(q), R)


def test_the_newton_guess_follows_an_unevenly_driven_gripper():
    """In the stack the gripper pose and the physics steps are not in phase: the base moves by 0, 1
    or 2 increments a step. The guess that moves the catheter with the gripper's unpredicted
    displacement converges in one Newton iteration where the velocity guess needs ~1.6, to the
    same motion (within Newton's tolerance)."""
    p = CatheterParams(length=0.2, n_nodes=100, outer_radius=1e-3, inner_radius=0.8e-3,
                       young_modulus=1e10, poisson_ratio=0.49, density=1550.0)
    runs = {}
    for follow in (True, False):
        sim = Simulation(p, vessel=None, dt=1e-3, gravity=(0.0, 0.0, -9.81), friction=0.1)
        sim.guess_follows_gripper = follow
        pos, q = sim.gripper_pose()
        rng = np.random.default_rng(3)
        iterations = []
        for _ in range(300):
            pos = pos + np.array([1e-6 * rng.choice([0.0, 1.0, 1.0, 2.0]), 0.0, 0.0])
            sim.set_gripper_pose(pos, q)
            sim.step(1)
            iterations.append(sim.stats.solver_iterations)
        runs[follow] = (float(np.mean(iterations[50:])), sim.node_positions())
    assert runs[True][0] <= 1.05
    assert runs[False][0] >= 1.4
    assert np.abs(runs[True][1] - runs[False][1]).max() < 1e-8  # m: the same motion


def test_the_newton_guess_stays_in_the_trust_region():
    """In a vessel the velocity step of the Newton guess reaches no farther than the solve's trust
    region (after a snap a node moves metres per second: extrapolated, the guess landed beyond
    the region Newton may search, at the next buckled shape, and the sub-steps chattered); a
    slower node keeps its whole velocity step."""
    sim = Simulation.from_scene(None)
    sim.set_auto_insertion(0.05)
    sim.step(5)
    axis = np.asarray(sim.vessel.insertion_direction, float)  # the catheter lies along it
    trust = sim.settings.max_dx_step
    for speed, moved in ((5.0, trust), (0.02, 0.02 * sim.dt)):  # m/s: a snap; a slow node
        sim.state.v[:] = 0.0
        sim.state.v[50] = speed * axis  # along the axis: no gap closes, the guess is taken
        sim._v_prev[:] = sim.state.v  # the previous step's velocities too (the guess takes their mean)
        sim._prepare_guess(False)
        d = sim._guess.p - sim.state.p
        rel = (d[50] - d[49]) @ axis  # node 49 (at rest) moved only by the gripper's rigid shift
        assert rel == pytest.approx(moved, rel=1e-9)


def test_twisting_the_gripper_turns_a_free_rod_rigidly():
    sim = Simulation(DEFAULT, gravity=(0.0, 0.0, 0.0))
    th = 0.1
    sim.move_gripper(rotation=(th, 0.0, 0.0))
    sim.solve_static()
    _, tau = sim.base_wrench()
    assert np.abs(tau).max() < 1e-9  # free tip: rigid rotation about the axis, no torque
    rot = sim.node_quaternions()[-1]
    assert rot == pytest.approx([math.sin(th / 2), 0.0, 0.0, math.cos(th / 2)], abs=1e-9)


def test_simulation_is_deterministic():
    def run():
        sim = Simulation(DEFAULT)
        sim.set_auto_insertion(0.05)
        sim.move_gripper(rotation=(0.0, 0.0, 0.01))
        sim.step(30)
        return sim.node_positions(), sim.node_quaternions(), sim.base_wrench()[0]

    a, b = run(), run()
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_divergence_raises_and_restores_the_last_good_state():
    sim = Simulation(DEFAULT)
    sim.step(3)
    good = sim.node_positions()
    sim.settings = dataclasses.replace(sim.settings, max_speed=1e-9)  # any motion counts as exploding
    sim.move_gripper(translation=(1e-3, 0.0, 0.0))
    with pytest.raises(SimulationDiverged, match="state restored"):
        sim.step()
    assert np.array_equal(sim.node_positions(), good) and sim.step_index == 3


def test_outputs_are_fresh_arrays():
    sim = Simulation(DEFAULT)
    p = sim.node_positions()
    p[:] = 1.0
    f, _ = sim.base_wrench()
    f[:] = 1.0
    assert sim.node_positions()[0, 0] == 0.0 and sim.base_wrench()[0][0] != 1.0


def test_pre_shaped_tip_rest_shape_is_stress_free():
    p = CatheterParams(tip_angle=math.radians(90.0), tip_length=0.02)
    sim = Simulation(p, gravity=(0.0, 0.0, 0.0))
    sim.solve_static()
    assert np.abs(sim.internal_forces()).max() < 1e-9
    t = sim.node_quaternions()[-1]
    # the tip tangent turned by 90 deg about the material z axis
    assert t == pytest.approx([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)], abs=1e-9)


def test_the_newton_economies_change_a_step_by_less_than_its_tolerance():
    """The frozen beam tangent and the chord test of the last increment (sim_core.integrator) end a
    step where the full Newton iteration ends it, to within its tolerance: from the same states
    along the insertion into `curved` (the first 750 steps with contacts, up to ~90 of them, snaps
    and sub-stepped steps included), one step with them and one without differ by less than
    2 tol_x per solve at every node (each ends within ~tol_x of the exact solution; a sub-stepped
    step adds its sub-steps' errors), and by less than 20 mN in the base force. They are engaged:
    some steps do differ."""
    sim = Simulation.from_scene(None)
    sim.set_auto_insertion(0.05)
    sim.step(850)  # the tip has just reached the first bend's wall
    tol = sim.settings.tol_x
    shared = {id(sim.vessel): sim.vessel}  # the vessel is read-only: not copied
    diffs = []
    for _ in range(30):
        with_, without = copy.deepcopy(sim, dict(shared)), copy.deepcopy(sim, dict(shared))
        without.settings = dataclasses.replace(without.settings, freeze_distance=0.0, chord_below=0.0)
        with_.step()
        without.step()
        solves = max(with_.stats.substeps, without.stats.substeps)
        dp = np.abs(with_.node_positions() - without.node_positions()).max()
        df = np.abs(with_.base_wrench()[0] - without.base_wrench()[0]).max()
        diffs.append(dp)
        assert dp < 2.0 * tol * solves
        assert df < 0.02
        sim.step(25)
    assert max(diffs) > 0.0
