"""Which operator commands hold a robot (pure logic): an emergency stop is never lost, and a
resume clears only the stop its operator saw."""

from __future__ import annotations

from comms.messages import SCHEMA_VERSION, Acknowledgement, Command
from robot_agent.safety.commands import CommandLatch, CommandPolicy

POLICY = CommandPolicy.of({200, 201}, max_age=5.0, max_future=0.2)
ROBOT, INCARNATION = 1, 4242


def command(action: str, stamp: float, sender: int = 200, seq: int = 1, saw: tuple = ()) -> Command:
    """``saw``: the (robot, incarnation, latch) a resume acknowledges."""
    return Command(
        version=SCHEMA_VERSION, fleet="lab", sender=sender, incarnation=1, seq=seq, stamp=stamp, action=action,
        target=-1, acknowledges=tuple(Acknowledgement(*ack) for ack in saw),
    )  # fmt: skip


def resume(stamp: float, latch: int, robot: int = ROBOT, incarnation: int = INCARNATION, sender: int = 200) -> Command:
    return command("resume", stamp, sender=sender, saw=((robot, incarnation, latch),))


def new_latch(**options) -> CommandLatch:
    return CommandLatch(POLICY, ROBOT, INCARNATION, **options)


def test_an_emergency_stop_from_anyone_latches_until_a_resume_that_acknowledges_it():
    latch = new_latch()
    assert latch.cycle([]) is None and latch.latch == 0
    assert latch.cycle([(command("emergency_stop", 0.0, sender=3), 100.0)]) == "emergency stop"
    assert latch.latch == 1  # what the robot's state shows the station
    assert latch.cycle([]) == "emergency stop"  # latched
    assert latch.cycle([(command("resume", 101.0), 101.0)]) == "emergency stop"  # acknowledges nothing
    assert latch.cycle([(resume(101.1, latch=1, robot=2), 101.1)]) == "emergency stop"  # another robot's
    assert latch.cycle([(resume(101.1, latch=1, incarnation=7), 101.1)]) == "emergency stop"  # another run's
    assert latch.refused["unacknowledged"] == 3 and not latch.resumed
    assert latch.cycle([(resume(101.2, latch=1), 101.2)]) is None and latch.resumed


def test_a_resume_clicked_just_before_an_emergency_stop_does_not_clear_it_whatever_the_clocks():
    """The operator saw the robot running (latch 0) and clicked resume 10 ms before someone's
    emergency stop; the station's clock is 25 ms ahead of the robot's, so the resume's stamp is
    later than the stop's arrival. Stamps once decided this: the resume cleared the stop."""
    latch = new_latch()
    assert latch.cycle([]) is None
    assert latch.cycle([(command("emergency_stop", 100.000, sender=3), 100.000)]) == "emergency stop"
    assert latch.cycle([(resume(100.015, latch=0), 100.020)]) == "emergency stop"
    assert latch.refused["unacknowledged"] == 1


def test_a_stop_latched_at_a_late_fleet_time_is_resumed_after_the_leader_rebooted():
    """After the leader (the time master) reboots, fleet time counts from its boot again: a stop
    latched at fleet time 5000 s must not refuse every resume for the next 82 minutes."""
    latch = new_latch()
    assert latch.cycle([(command("stop", 5000.0), 5000.0)]) == "stop command"
    assert latch.cycle([(resume(12.0, latch=1), 12.0)]) is None


def test_a_stop_beats_a_resume_in_the_same_cycle_in_either_order():
    latch = new_latch()
    received = [(command("emergency_stop", 100.0), 100.0), (resume(100.01, latch=0), 100.01)]
    assert latch.cycle(received) == "emergency stop"  # the resume saw the robot before the stop
    received = [(resume(100.05, latch=1), 100.05), (command("stop", 100.04, seq=2), 100.05)]
    assert latch.cycle(received) == "stop command"  # cleared, then stopped again: stop 2
    assert latch.latch == 2 and latch.refused["unacknowledged"] == 1


def test_every_stop_taken_is_a_new_latch_the_operator_must_see():
    latch = new_latch()
    latch.cycle([(command("stop", 100.0), 100.0)])
    latch.cycle([(command("emergency_stop", 100.1, sender=3), 100.1)])  # from another station
    assert latch.latch == 2
    assert latch.cycle([(resume(100.2, latch=1), 100.2)]) == "emergency stop"
    assert latch.cycle([(resume(100.3, latch=2), 100.3)]) is None


def test_stop_and_resume_come_only_from_operators_and_only_fresh():
    latch = new_latch()
    assert latch.cycle([(command("stop", 100.0, sender=1), 100.0)]) is None  # a robot
    assert latch.cycle([(command("stop", 90.0), 100.0)]) is None  # 10 s old
    assert latch.cycle([(command("stop", 101.0), 100.0)]) is None  # 1 s ahead
    assert dict(latch.refused) == {"not from an operator": 1, "too old": 1, "from the future": 1}
    assert latch.cycle([(command("stop", 100.0, sender=201), 100.01)]) == "stop command"
    assert latch.cycle([(resume(100.1, latch=1, sender=1), 100.1)]) == "stop command"
    assert latch.cycle([(resume(90.0, latch=1), 100.2)]) == "stop command"  # a replay, 10 s old
    assert latch.cycle([(resume(100.2, latch=1), 100.2)]) is None


def test_an_old_emergency_stop_still_stops():
    latch = new_latch()
    assert latch.cycle([(command("emergency_stop", 1.0, seq=2**63 - 1), 500.0)]) == "emergency stop"


def test_a_robot_started_stopped_moves_only_on_a_resume_that_saw_this_run():
    latch = new_latch(start_stopped=True)
    assert latch.cycle([]) == "waiting for the start command" and latch.latch == 1
    replayed = resume(50.1, latch=1, incarnation=INCARNATION - 1)  # the previous run's start
    assert latch.cycle([(replayed, 50.1)]) == "waiting for the start command"
    assert latch.cycle([(resume(50.2, latch=1), 50.2)]) is None


def test_a_resume_while_running_that_saw_this_robot_counts_as_the_operators_word():
    """A follower takes a restarted leader wherever it starts once the operator vouches for it
    (robot_agent.formation.reference): a resume that acknowledged this robot's state, stopped or not."""
    latch = new_latch()
    assert latch.cycle([(resume(10.0, latch=0), 10.0)]) is None and latch.resumed
    assert latch.cycle([]) is None and not latch.resumed
    assert latch.cycle([(resume(10.1, latch=0, robot=2), 10.1)]) is None and not latch.resumed


def place(stamp: float, pose=(1.0, -0.5, 0.25), sender: int = 200) -> Command:
    return Command(
        version=SCHEMA_VERSION, fleet="lab", sender=sender, incarnation=1, seq=9, stamp=stamp, action="place",
        target=ROBOT, pose=pose,
    )  # fmt: skip


def test_a_place_moves_only_a_held_robots_estimate_and_neither_latches_nor_clears():
    held = new_latch(start_stopped=True)
    assert held.cycle([(place(10.0), 10.0)]) == "waiting for the start command"
    assert held.placed == (1.0, -0.5, 0.25) and held.latch == 1  # the start's hold stays, and its number
    assert held.cycle([]) == "waiting for the start command" and held.placed is None  # taken once
    # A robot that drives is not re-localized under its own wheels.
    running = new_latch()
    assert running.cycle([(place(10.0), 10.0)]) is None and running.placed is None
    assert running.refused["place while not held"] == 1
    # The rules of a stop: only an operator, only a fresh one.
    assert held.cycle([(place(10.0, sender=3), 10.0)]) and held.placed is None
    assert held.cycle([(place(10.0), 30.0)]) and held.placed is None
    assert held.refused["not from an operator"] == 1 and held.refused["too old"] == 1
