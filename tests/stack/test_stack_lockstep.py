"""The running stack in lockstep, driven by a mocked stylus (real processes on loopback).

Each test launches ``cathlab up --clock lockstep`` (physics, kinematics, forces, gateway with the
mock device, recorder) and asserts on the recorded messages. Issue 8, tests 1, 2, 3, 4 and 6.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from protocol import decode, encode
from sim_core.scene import load_scene
from tests.stack.harness import StackRun, gripper_x, trajectory_csv

pytestmark = pytest.mark.timeout(400)

SCENE = load_scene(None)
DT = SCENE.simulation.dt
FORCE_SCALE = SCENE.haptics.force_scale
MAX_FORCE = SCENE.haptics.max_force


def clutch_runs(tmp: Path, wiggle: bool) -> StackRun:
    """0–0.2 s: clutch released, stylus wiggling (or at rest); 0.25–0.45 s: clutch held, −20 mm along Z_D."""
    phase_a = ([(0.0, 0, 0, 0, 0), (0.05, 30, -20, 15, 0), (0.10, -10, 25, -40, 0), (0.15, 5, 5, 60, 0),
                (0.2, 0, 0, 0, 0)] if wiggle else [(0.0, 0, 0, 0, 0), (0.2, 0, 0, 0, 0)])
    phase_b = [(0.22, 0, 0, 0, 1), (0.25, 0, 0, 0, 1), (0.45, 0, 0, -20, 1), (0.6, 0, 0, -20, 1)]
    run = StackRun(tmp, trajectory=trajectory_csv(phase_a + phase_b), steps=560, args=["--no-fmu"])
    assert run.wait() == 0, run.stderr()
    return run


@pytest.fixture(scope="module")
def clutch_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[StackRun, StackRun]:
    return (clutch_runs(tmp_path_factory.mktemp("wiggle"), wiggle=True),
            clutch_runs(tmp_path_factory.mktemp("rest"), wiggle=False))


def test_clutch_released_nothing_moves(clutch_pair: tuple[StackRun, StackRun]) -> None:
    wiggle, rest = clutch_pair
    poses = [p for p in wiggle.messages("kinematics", "gripper_pose") if p.step <= 200]
    assert len(poses) >= 190
    p0 = poses[0]
    for p in poses:  # the gripper does not move at all: bit-identical poses
        assert np.array_equal(p.p_W.numpy(), p0.p_W.numpy()) and np.array_equal(p.quat_W.numpy(), p0.quat_W.numpy())
    # the catheter does exactly what it does with the stylus at rest (it only settles under gravity)
    a = {m.step: m for m in wiggle.messages("physics", "catheter_state") if m.step <= 200}
    b = {m.step: m for m in rest.messages("physics", "catheter_state") if m.step <= 200}
    common = sorted(set(a) & set(b))
    assert len(common) >= 10
    for k in common:
        assert np.array_equal(a[k].p_W.numpy(), b[k].p_W.numpy()), f"catheter moved differently at step {k}"


def test_clutch_held_20mm_push_advances_gripper_1mm(clutch_pair: tuple[StackRun, StackRun]) -> None:
    run = clutch_pair[0]
    poses = run.messages("kinematics", "gripper_pose")
    x = gripper_x(poses)
    steps = np.array([p.step for p in poses])
    advance = x[steps >= 500].mean() - x[steps <= 200].mean()
    assert advance == pytest.approx(1e-3, rel=0.01)   # 20 mm × 1/20, along +X_W
    # the catheter base follows the gripper
    state = [m for m in run.messages("physics", "catheter_state") if m.step >= 500][-1]
    final = [p for p in poses if p.step == state.step][0]
    assert np.allclose(state.p_W.numpy()[0], final.p_W.numpy(), atol=1e-9)


# --- into the wall of `curved`: forces, buttons, determinism ------------------------------------
PUSH = [(0.0, 0, 0, 0, 0), (0.05, 0, 0, 0, 1), (0.95, 0, 0, -900, 1), (1.0, 0, 0, -900, 1),  # 45 mm at 50 mm/s
        (1.02, 0, 0, -900, 0), (1.10, 0, 0, -900, 0), (1.11, 0, 0, -900, 2), (1.20, 0, 0, -900, 2),  # button 2
        (1.21, 0, 0, -900, 0), (1.4, 0, 0, -900, 0)]
STACK_MODE3 = '[services.forces]\nargs = ["--mode", "3"]\n'


def wall_run(tmp: Path) -> StackRun:
    run = StackRun(tmp, trajectory=trajectory_csv(PUSH), steps=1380, args=["--no-fmu"], stack_toml=STACK_MODE3)
    assert run.wait() == 0, run.stderr()
    return run


@pytest.fixture(scope="module")
def wall_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[StackRun, StackRun]:
    return wall_run(tmp_path_factory.mktemp("wall1")), wall_run(tmp_path_factory.mktemp("wall2"))


def inverse_axis_map(f_W: np.ndarray) -> np.ndarray:
    """World -> device for the study's map X_W = −Z_D, Y_W = +Y_D, Z_W = +X_D."""
    return np.array([f_W[2], f_W[1], -f_W[0]])


def test_tip_in_the_wall_renders_an_opposing_scaled_clamped_force(wall_pair: tuple[StackRun, StackRun]) -> None:
    run = wall_pair[0]
    contacts = run.messages("physics", "contacts")
    assert max(len(c.node.numpy()) for c in contacts) > 0, "the catheter never touched the wall"
    haptic = {h.step: h for h in run.messages("forces", "haptic_force")}
    rendered = run.messages("gateway", "rendered_force")
    before_switch = [r for r in rendered if 0 < r.step < 1050 and r.step in haptic]
    assert before_switch
    exact = 0
    for r in before_switch:   # device force = clamp(scale · inverse map(world force of that step))
        expected = FORCE_SCALE * inverse_axis_map(haptic[r.step].force_W.numpy())
        norm = np.linalg.norm(expected)
        if norm > MAX_FORCE:
            expected *= MAX_FORCE / norm
        f_D = r.force_D.numpy()
        assert np.linalg.norm(f_D) <= MAX_FORCE + 1e-12
        # ... or that force ramped down (0 <= alpha <= 1) when the next one was late in wall time
        alpha = float(f_D @ expected / (expected @ expected)) if norm > 0 else 0.0
        assert -1e-12 <= alpha <= 1 + 1e-12 and np.allclose(f_D, alpha * expected, atol=1e-12), r.step
        exact += bool(np.allclose(f_D, expected, atol=1e-12))
    assert exact >= 0.8 * len(before_switch)
    # once the tip is in the bend's wall, the rendered force opposes the insertion (+X_W): +Z_D
    touching = {c.step for c in contacts if len(c.node.numpy())}
    z = np.array([haptic[r.step].force_W.numpy()[0] for r in before_switch if r.step in touching])
    z_D = np.array([r.force_D.numpy()[2] for r in before_switch if r.step in touching])
    assert len(z) > 50 and np.all(z < 0.0)                       # the vessel pushes the catheter back
    assert np.median(z_D) > 0.0 and np.all(z_D >= 0.0)          # ... felt along +Z_D (ramps only shrink it)


def test_button_2_switches_mode_with_a_blend(wall_pair: tuple[StackRun, StackRun]) -> None:
    run = wall_pair[0]
    commands = run.messages("gateway", "force_command")
    assert len(commands) == 1 and commands[0].cycle_mode
    h = sorted(run.messages("forces", "haptic_force"), key=lambda m: m.step)
    modes = np.array([m.mode for m in h])
    assert modes[0] == 3 and modes[-1] == 4
    k_switch = int(np.argmax(modes == 4))
    blend = [m for m in h[k_switch:] if m.blending]
    n_blend = len(blend)
    assert abs(n_blend - round(SCENE.forces.blend_time_s / DT)) <= 2
    f = np.array([m.force_W.numpy() for m in h])
    jump = np.linalg.norm(f[k_switch + n_blend + 5] - f[k_switch - 1])
    steps = np.linalg.norm(np.diff(f[k_switch - 1:k_switch + n_blend + 1], axis=0), axis=1)
    assert jump > 1e-4, "modes 3 and 4 give the same force here: the test cannot see a blend"
    assert steps.max() < 0.2 * jump   # no jump: the change is spread over the blend


def test_the_contacts_carry_the_base_wrench_of_their_step(wall_pair: tuple[StackRun, StackRun]) -> None:
    run = wall_pair[0]
    wrench = {m.step: m for m in run.messages("physics", "base_wrench")}
    contacts = run.messages("physics", "contacts")
    assert len(contacts) >= 1380 and any(np.linalg.norm(m.base_force_W.numpy()) > 1e-3 for m in contacts)
    for m in contacts:
        assert m.base_force_W.numpy().tobytes() == wrench[m.step].force_W.numpy().tobytes(), m.step
        assert m.base_torque_W.numpy().tobytes() == wrench[m.step].torque_W.numpy().tobytes(), m.step
    # mode 4 renders the reaction of that base force, step by step, once the blend is over
    base = {m.step: m.base_force_W.numpy() for m in contacts}
    mode4 = [h for h in run.messages("forces", "haptic_force") if h.mode == 4 and not h.blending]
    assert len(mode4) > 100
    for h in mode4:
        np.testing.assert_array_equal(h.force_W.numpy(), -base[h.step])


def test_lockstep_runs_are_bit_identical(wall_pair: tuple[StackRun, StackRun]) -> None:
    a, b = (r.messages("physics", "contacts") for r in wall_pair)
    n = min(len(a), len(b))   # the launcher stops each run at some step >= --steps
    assert n >= 1380 and [m.step for m in a[:n]] == [m.step for m in b[:n]] == list(range(1, n + 1))
    assert sum(len(m.node.numpy()) for m in a) > 0
    for ma, mb in zip(a[:n], b[:n]):
        # everything but the wall-clock stamps (publication, trace) must be equal, byte for byte
        assert encode(type(ma)(**{**_fields(ma), **_CLOCKS})) == encode(type(mb)(**{**_fields(mb), **_CLOCKS}))


_CLOCKS = {"stamp_ns": 0, "trace_ns": 0}


def _fields(msg: object) -> dict:
    return {f: getattr(msg, f) for f in msg.__struct_fields__}  # type: ignore[attr-defined]
