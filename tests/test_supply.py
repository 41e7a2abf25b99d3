"""The battery's thresholds: warned once per fall, held (latched) below the hold level."""

from __future__ import annotations

import pytest

from comms.messages import SCHEMA_VERSION, Command
from robot_agent.config.toml_reader import ConfigError
from robot_agent.safety.commands import CommandLatch, CommandPolicy
from robot_agent.safety.supply import SupplyLimits, SupplyWatch


def test_a_falling_supply_warns_once_then_holds_once():
    watch = SupplyWatch(SupplyLimits(warning_v=22.5, hold_v=21.5))
    assert watch.check(None).hold is None and watch.check(None).warning is None
    assert watch.check(23.0).warning is None
    first = watch.check(22.4)
    assert first.warning is not None and "22.4 V" in first.warning and first.hold is None
    assert watch.check(22.3).warning is None  # said once
    low = watch.check(21.4)
    assert low.hold == "supply 21.4 V below 21.5 V: charge or swap the battery"
    assert watch.check(21.3).hold is None  # latched already: not a new stop every second
    assert watch.check(22.0).hold is None  # back above the hold level, below the warning one
    assert watch.check(21.2).hold is not None  # a new fall is a new stop


def test_without_thresholds_nothing_holds():
    watch = SupplyWatch(SupplyLimits())
    assert watch.check(1.0) == watch.check(0.5)
    assert watch.check(0.1).hold is None


def test_a_supply_hold_latches_until_a_resume_acknowledges_it():
    from comms.messages import Acknowledgement

    latch = CommandLatch(CommandPolicy.of([200]), robot=0, incarnation=7)
    latch.hold_for("supply 21.4 V below 21.5 V: charge or swap the battery")
    assert latch.holding and latch.latch == 1
    assert latch.cycle([]) is not None  # nothing clears it by itself

    def resume(acknowledged: int) -> Command:
        return Command(SCHEMA_VERSION, "lab", 200, 1, 1, 10.0, "resume", 0, (Acknowledgement(0, 7, acknowledged),))

    assert latch.cycle([(resume(0), 10.0)]) is not None  # a resume from before the hold
    assert latch.cycle([(resume(1), 10.0)]) is None


def test_an_emergency_stop_stays_the_reason_shown_over_a_flat_battery():
    latch = CommandLatch(CommandPolicy.of([200]), robot=0, incarnation=7)
    latch.cycle([(Command(SCHEMA_VERSION, "lab", 5, 1, 1, 0.0, "emergency_stop", -1), 0.0)])
    latch.hold_for("supply 20.0 V below 21.5 V: charge or swap the battery")
    assert latch.reason == "emergency stop" and latch.latch == 2


def test_a_hold_level_above_the_warning_level_is_refused(tmp_path):
    from agent_helpers import configs

    from robot_agent.config.robot import load_robot_config

    leader, _ = configs(tmp_path)
    text = leader.read_text().replace("low_supply_hold_v = 21.5", "low_supply_hold_v = 23.0")
    leader.write_text(text)
    with pytest.raises(ConfigError, match=r"low_supply_hold_v.*below low_supply_warning_v"):
        load_robot_config(leader)
