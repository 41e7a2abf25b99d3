"""When a robot's state message goes out (robot_agent/runtime/state_schedule.py): pure logic."""

from __future__ import annotations

import pytest

from robot_agent.runtime.state_schedule import StateSchedule


def sent(schedule: StateSchedule, cycles: list[tuple[float, str]]) -> list[float]:
    return [now for now, state in cycles if schedule.due(now, state)]


def test_at_the_rate_while_the_state_holds_with_no_drift_from_late_cycles():
    # 50 Hz cycles, each 3 ms late on its slot: at 10 Hz one state in five, on the period's grid.
    cycles = [(0.02 * k + 0.003, "running") for k in range(100)]
    times = sent(StateSchedule(10.0), cycles)
    assert len(times) == 20
    assert times[:3] == pytest.approx([0.003, 0.103, 0.203])


def test_a_change_of_safety_state_goes_out_in_its_own_cycle_and_restarts_the_period():
    schedule = StateSchedule(10.0)
    states = ["running"] * 3 + ["holding"] + ["running"] + ["running"] * 10
    times = sent(schedule, [(0.02 * k, state) for k, state in enumerate(states)])
    assert times == pytest.approx([0.0, 0.06, 0.08, 0.18, 0.28])


def test_after_a_stall_the_next_state_is_a_period_after_the_late_one():
    schedule = StateSchedule(10.0)
    assert sent(schedule, [(0.0, "running"), (0.5, "running"), (0.55, "running"), (0.6, "running")]) == [0.0, 0.5, 0.6]


def test_a_rate_that_is_not_positive_is_refused():
    with pytest.raises(ValueError, match="must be > 0 Hz"):
        StateSchedule(0.0)
