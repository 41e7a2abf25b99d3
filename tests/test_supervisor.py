"""The safety supervisor's states and stop causes (pure logic)."""

from __future__ import annotations

from robot_agent.supervisor import Inputs, State, Supervisor


def test_a_follower_goes_through_the_start_sequence():
    supervisor = Supervisor(is_follower=True)
    assert supervisor.update(Inputs(clock_synchronized=False)).state is State.SYNCHRONIZING
    waiting = supervisor.update(Inputs(leader_plan_fresh=False))
    assert waiting.state is State.WAITING_FOR_LEADER and not waiting.may_move
    running = supervisor.update(Inputs())
    assert running.state is State.RUNNING and running.may_move
    assert running.transition.previous is State.WAITING_FOR_LEADER


def test_transient_causes_hold_and_resume_by_themselves():
    supervisor = Supervisor(is_follower=True, max_overrun_streak=3)
    supervisor.update(Inputs())
    for inputs, reason in (
        (Inputs(leader_plan_fresh=False), "no fresh leader plan"),
        (Inputs(localization_confident=False), "localization confidence lost"),
        (Inputs(nmpc_unable=True), "NMPC unable to control"),
        (Inputs(overrun_streak=3), "3 cycle overruns in a row"),
    ):
        decision = supervisor.update(inputs)
        assert decision.state is State.HOLDING and not decision.may_move and decision.reason == reason
        assert supervisor.update(Inputs()).may_move


def test_an_emergency_stop_holds_until_resume():
    supervisor = Supervisor(is_follower=False)
    supervisor.update(Inputs())
    assert not supervisor.update(Inputs(command="emergency_stop")).may_move
    for _ in range(5):
        decision = supervisor.update(Inputs())  # every cause gone, but no resume yet
        assert decision.state is State.STOPPED_BY_COMMAND and not decision.may_move
    assert not supervisor.update(Inputs(command="stop")).may_move
    assert supervisor.update(Inputs(command="resume")).may_move


def test_a_robot_started_stopped_moves_only_after_resume():
    supervisor = Supervisor(is_follower=False, start_stopped=True)
    for _ in range(3):
        decision = supervisor.update(Inputs())
        assert decision.state is State.STOPPED_BY_COMMAND and not decision.may_move
        assert decision.reason == "waiting for the start command"
    assert supervisor.update(Inputs(command="resume")).may_move


def test_a_drive_fault_is_final():
    supervisor = Supervisor(is_follower=False)
    supervisor.update(Inputs())
    fault = supervisor.update(Inputs(drive_fault="EPOS node 2: EMCY 0x2310 overcurrent"))
    assert fault.state is State.FAULT and "overcurrent" in fault.reason
    assert supervisor.update(Inputs(command="resume")).state is State.FAULT
    assert supervisor.finish() is None


def test_a_shutdown_stops_cleanly_and_is_final():
    supervisor = Supervisor(is_follower=False)
    supervisor.update(Inputs())
    assert supervisor.update(Inputs(shutdown_requested=True)).state is State.STOPPING
    assert supervisor.finish().state is State.STOPPED
    assert not supervisor.update(Inputs()).may_move
