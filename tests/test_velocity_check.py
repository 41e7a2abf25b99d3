"""The speed/encoder comparison on its own (drivers.velocity_check): samples in, a verdict out."""

from __future__ import annotations

import pytest

from drivers.velocity_check import WINDOW_S, VelocityAgreement

MIN_INCREMENTS = 2000 / 8.0  # an eighth of a turn of a 2000-increment encoder, as the bank asks


def verdicts(samples) -> list[float]:
    """Every disagreement that ``samples`` of (position time [s], counts, speed [increments/s]) raise."""
    agreement = VelocityAgreement(MIN_INCREMENTS)
    found = [agreement.sample(t, counts, speed) for t, counts, speed in samples]
    return [ratio for ratio in found if ratio is not None]


def test_a_wheel_that_moves_between_its_speed_reports_raises_no_disagreement():
    """An overloaded host (twenty agents on two cores) runs its loop at a few hertz and toggles
    between running and holding: a wheel turns for a cycle and stops again between two speed
    reports, each of which finds it standing. Three reported speeds of exactly 0 were "steady",
    and the encoder's 358 increments against them a disagreement of "0 ×": the drive faulted as
    if its velocity unit were wrong, and the robot stopped (omni-sim --scenario twenty)."""
    samples = [(0.1 * k, 33197, 0.0) for k in range(8)]  # standing, reports every 0.1 s
    samples.append((0.82, 33555, 0.0))  # a pulse of motion between two reports that both see it stand
    samples += [(0.82 + 0.1 * k, 33555, 0.0) for k in range(1, 8)]
    assert verdicts(samples) == []


def test_a_pulse_seen_by_one_report_raises_no_disagreement():
    """The same pulse with one report taken while the wheel turned (the speed not steady then)."""
    samples = [(0.1 * k, 1000, 0.0) for k in range(5)]
    samples += [(0.5, 1400, 9000.0), (0.6, 1600, 0.0)]
    samples += [(0.6 + 0.1 * k, 1600, 0.0) for k in range(1, 6)]
    assert verdicts(samples) == []


@pytest.mark.parametrize("ratio", [1 / 33.3, 33.3])
def test_a_wrong_unit_in_steady_motion_is_a_disagreement(ratio):
    """A wheel turning steadily at 2000 increments/s, its speed reported ``ratio`` times that."""
    samples = [(0.05 * k, 100 * k, 2000.0 * ratio) for k in range(12)]
    found = verdicts(samples)
    assert found and found[0] == pytest.approx(ratio, rel=0.05)


def test_a_speed_that_always_reads_0_while_the_encoder_turns_steadily_is_a_disagreement():
    """The case the pulse must not hide: a velocity object that reads 0 (another sensor, not
    mapped) while the encoder turns the wheel steadily."""
    found = verdicts([(0.05 * k, 100 * k, 0.0) for k in range(12)])
    assert found and set(found) == {0.0}


def test_steady_motion_in_the_right_unit_raises_no_disagreement():
    samples = [(0.05 * k, 100 * k, 2000.0 + (40.0 if k % 2 else -40.0)) for k in range(40)]
    assert verdicts(samples) == [] and WINDOW_S < 40 * 0.05
