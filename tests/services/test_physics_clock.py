"""The physics' realtime clock: when the stepping thread steps (`services.physics.step_wait`), and
its ``--early-steps`` option."""
from __future__ import annotations

import pytest

from services.physics import EARLY_STEP, build_parser, main, step_wait

DT = 1e-3


def test_without_a_new_pose_a_step_waits_for_the_wall_clock() -> None:
    assert step_wait(0.0, False, DT) == 0.0
    assert step_wait(2e-4, False, DT) == 0.0  # behind: step at once (catching up)
    assert step_wait(-4e-4, False, DT) == pytest.approx(4e-4)


def test_a_new_pose_may_step_up_to_early_steps_ahead() -> None:
    # a second pose right after an early step: sim 1.9 steps ahead of the wall clock
    assert step_wait(-1.9 * DT, True, DT, early_steps=3.0) == 0.0
    assert step_wait(-1.9 * DT, True, DT, early_steps=0.9) == pytest.approx(1.0 * DT)
    assert step_wait(-3.5 * DT, True, DT, early_steps=3.0) == pytest.approx(0.5 * DT)
    assert step_wait(-0.5 * DT, True, DT, early_steps=0.0) == pytest.approx(0.5 * DT)


def test_early_steps_option_default_and_bad_values(capsys: pytest.CaptureFixture[str]) -> None:
    assert build_parser().parse_args([]).early_steps == EARLY_STEP == 3.0
    assert build_parser().parse_args(["--early-steps", "0.5"]).early_steps == 0.5
    for bad in ("-1", "nan", "1000"):
        assert main(["--early-steps", bad]) == 2
        assert "--early-steps must be within [0, 100]" in capsys.readouterr().out
