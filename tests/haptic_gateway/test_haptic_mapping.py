"""Operator mapping, clutch, scaling, inverse force map and button edges, against hand values."""
from __future__ import annotations

import math

import numpy as np
import pytest

from haptic_gateway.errors import MappingError
from haptic_gateway.mapping import (
    BUTTON_1,
    BUTTON_2,
    ButtonEdges,
    ButtonEvent,
    ButtonParams,
    MappingParams,
    OperatorMapper,
    signed_permutation,
)

Z3 = np.zeros(3)


def feed(mapper: OperatorMapper, p_mm, gimbal=(0, 0, 0), buttons=BUTTON_1):  # type: ignore[no-untyped-def]
    mapper.step(np.asarray(p_mm, float) * 1e-3, np.asarray(gimbal, float), buttons)
    return mapper.dp_W.copy(), mapper.drot_W.copy()


def test_increments_are_the_matrix_formulas_on_random_readings() -> None:
    """dp_W = s_trans * A_WD (p_D - p_ref) and drot_W = s_rot * R_WG wrap(g - g_ref), bit for bit,
    over random readings with the clutch pressed and released (the step works on plain floats)."""
    from haptic_gateway.mapping import wrap_angle

    params = MappingParams(axis_map=("-z", "+y", "+x"), rotation_map=("-j6", "+j4", "+j5"),
                           translation_scale=(0.05, 0.5, 2.0), rotation_scale=(1.5, 0.25, 1.0), force_scale=1.0)
    m = OperatorMapper(params)
    rng = np.random.default_rng(11)
    p_ref, g_ref, held_before = Z3, Z3, False
    for _ in range(2000):
        p, g = rng.normal(size=3) * 0.05, rng.uniform(-math.pi, math.pi, size=3)
        held = bool(rng.random() < 0.8)
        m.step(p, g, BUTTON_1 if held else 0)
        if held and held_before:
            want_p = (m.s_trans * (m.A_WD @ (p - p_ref)))
            want_r = (m.s_rot * (m.R_WG @ wrap_angle(g - g_ref)))
            assert np.array_equal(m.dp_W, want_p) and np.array_equal(m.drot_W, want_r)
        else:
            assert not m.dp_W.any() and not m.drot_W.any()
        p_ref, g_ref, held_before = p, g, held


def test_study_axis_map_matrix() -> None:
    A = signed_permutation(("-z", "+y", "+x"), {"x": 0, "y": 1, "z": 2}, "axis_map")
    # X_W = -Z_D, Y_W = +Y_D, Z_W = +X_D
    assert A.tolist() == [[0, 0, -1], [0, 1, 0], [1, 0, 0]]


def test_20mm_along_minus_z_device_moves_the_gripper_1mm_along_plus_x_world() -> None:
    m = OperatorMapper(MappingParams())
    feed(m, (0, 0, 0))                      # clutch press: reference reset
    dp, _ = feed(m, (0, 0, -20))
    assert dp == pytest.approx([1e-3, 0, 0], abs=1e-15)


def test_y_and_z_world_translation_are_scaled_away_by_default() -> None:
    m = OperatorMapper(MappingParams())
    feed(m, (0, 0, 0))
    dp, _ = feed(m, (7, 5, 0))  # +X_D -> +Z_W (scale 0), +Y_D -> +Y_W (scale 0)
    assert dp == pytest.approx([0, 0, 0])
    m2 = OperatorMapper(MappingParams(translation_scale=(1, 0.5, 0.25)))
    feed(m2, (0, 0, 0))
    dp, _ = feed(m2, (8, 4, -2))
    assert dp == pytest.approx([2e-3, 2e-3, 2e-3])  # X_W=-(-2)*1, Y_W=4*0.5, Z_W=8*0.25 (mm)


def test_rotation_map_and_scale() -> None:
    m = OperatorMapper(MappingParams())  # J6 -> X_W (1/6), J4 -> Y_W (1), J5 -> Z_W (1)
    feed(m, (0, 0, 0), (0.0, 0.0, 0.0))
    _, drot = feed(m, (0, 0, 0), (0.1, -0.2, 0.6))
    assert drot == pytest.approx([0.1, 0.1, -0.2])


def test_gimbal_crossing_pi_gives_a_small_increment() -> None:
    m = OperatorMapper(MappingParams(rotation_scale=(1, 1, 1)))
    feed(m, (0, 0, 0), (0, 0, math.pi - 0.01))
    _, drot = feed(m, (0, 0, 0), (0, 0, -math.pi + 0.01))
    assert drot == pytest.approx([0.02, 0, 0])


def test_clutch_released_passes_nothing_and_press_does_not_jump() -> None:
    m = OperatorMapper(MappingParams())
    feed(m, (0, 0, 0))
    assert feed(m, (0, 0, -20))[0][0] == pytest.approx(1e-3)
    dp, drot = feed(m, (0, 0, -60), (1, 1, 1), buttons=0)    # moved while released
    assert not m.clutch and dp.tolist() == [0, 0, 0] and drot.tolist() == [0, 0, 0]
    dp, _ = feed(m, (0, 0, -100))                            # press again far away: no jump
    assert dp.tolist() == [0, 0, 0]
    dp, _ = feed(m, (0, 0, -120))
    assert dp[0] == pytest.approx(1e-3)
    dp, _ = feed(m, (0, 0, -100), buttons=BUTTON_1 | BUTTON_2)  # button 2 does not disturb the clutch
    assert dp[0] == pytest.approx(-1e-3)


def test_inverse_force_map_and_scale() -> None:
    m = OperatorMapper(MappingParams())
    out = np.zeros(3)
    m.force_to_device(np.array([0.1, 0.2, 0.3]), out)
    # f_D = 10 * A^T f_W: X_D = Z_W, Y_D = Y_W, Z_D = -X_W
    assert out == pytest.approx([3.0, 2.0, -1.0])


@pytest.mark.parametrize("axis_map", [("-z", "+y"), ("z", "+y", "+x"), ("-z", "+y", "+z"), ("-w", "+y", "+x")])
def test_bad_axis_maps_are_refused(axis_map) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(MappingError):
        MappingParams(axis_map=axis_map)


def test_bad_scales_are_refused() -> None:
    with pytest.raises(MappingError):
        MappingParams(translation_scale=(1.0, math.nan, 0.0))
    with pytest.raises(MappingError):
        MappingParams(force_scale=-1.0)


def run(edges: ButtonEdges, samples: list[tuple[float, int]]) -> list[tuple[float, ButtonEvent]]:
    return [(t, e) for t, b in samples if (e := edges.update(b, t)) is not None]


def test_button_2_press_cycles_mode_once_after_debounce_and_chord_window() -> None:
    edges = ButtonEdges(ButtonParams(debounce_s=0.02, chord_s=0.05))
    samples = [(k * 0.001, BUTTON_2 if 10 <= k < 200 else 0) for k in range(400)]
    events = run(edges, samples)
    # pressed at 10 ms, stable at 30 ms, no chord by 80 ms -> one cycle at 80 ms
    assert len(events) == 1 and events[0][1] == ButtonEvent(cycle_mode=True)
    assert events[0][0] == pytest.approx(0.080)


def test_bounces_shorter_than_debounce_are_ignored() -> None:
    edges = ButtonEdges(ButtonParams(debounce_s=0.02, chord_s=0.0))
    bouncy = [(k * 0.001, BUTTON_2 if (k % 10) < 5 else 0) for k in range(300)]  # 5 ms pulses
    assert run(edges, bouncy) == []


def test_both_buttons_toggle_grouping_and_do_not_cycle() -> None:
    edges = ButtonEdges(ButtonParams(debounce_s=0.02, chord_s=0.05))
    # button 2 at 10 ms, button 1 joins at 40 ms (within the chord window), both released at 300 ms
    samples = [(k * 0.001, (BUTTON_2 if 10 <= k < 300 else 0) | (BUTTON_1 if 40 <= k < 300 else 0))
               for k in range(500)]
    events = run(edges, samples)
    assert [e for _, e in events] == [ButtonEvent(toggle_grouping=True)]
    assert events[0][0] == pytest.approx(0.060)


def test_button_2_while_clutch_held_is_both_buttons() -> None:
    edges = ButtonEdges(ButtonParams(debounce_s=0.0, chord_s=0.05))
    samples = [(0.0, BUTTON_1), (0.1, BUTTON_1 | BUTTON_2), (0.2, BUTTON_1), (0.3, BUTTON_1 | BUTTON_2)]
    assert [e for _, e in run(edges, samples)] == [ButtonEvent(toggle_grouping=True)] * 2
