"""The safety supervisor's states and stop causes (pure logic)."""

from __future__ import annotations

import math

from robot_agent.safety.supervisor import Inputs, State, Supervisor, SupervisorSettings


def test_a_follower_goes_through_the_start_sequence():
    supervisor = Supervisor(is_follower=True)
    assert supervisor.update(Inputs(clock_synchronized=False)).state is State.SYNCHRONIZING
    waiting = supervisor.update(Inputs(leader_plan_fresh=False))
    assert waiting.state is State.WAITING_FOR_LEADER and not waiting.may_move
    assert not supervisor.has_run
    running = supervisor.update(Inputs())
    assert running.state is State.RUNNING and running.may_move
    assert running.transition.previous is State.WAITING_FOR_LEADER
    supervisor.update(Inputs(leader_plan_fresh=False))
    assert supervisor.has_run  # for good: its state tells a restarted leader (RobotState.ran)


def test_transient_causes_hold_and_resume_by_themselves():
    supervisor = Supervisor(is_follower=True, settings=SupervisorSettings(max_overrun_streak=3))
    supervisor.update(Inputs())
    for inputs, reason in (
        (Inputs(camera_silent_s=0.31), "not localized: no new camera frame (0.31 s)"),
        (Inputs(camera_silent_s=math.inf), "not localized: no new camera frame (none yet)"),
        (Inputs(localization_confident=False), "localization confidence lost"),
        (Inputs(nmpc_unable=True), "NMPC unable to control"),
        (Inputs(overrun_streak=3), "3 cycle overruns in a row"),
    ):
        decision = supervisor.update(inputs)
        assert decision.state is State.HOLDING and not decision.may_move and decision.reason == reason
        assert supervisor.update(Inputs()).may_move


def test_a_follower_without_its_leader_waits_for_it_whenever_that_happens():
    """Not "holding": the leader waits for a holding follower, and must not wait for one that
    only waits for the leader's plans (that would never end)."""
    supervisor = Supervisor(is_follower=True)
    supervisor.update(Inputs())
    decision = supervisor.update(Inputs(leader_plan_fresh=False))
    assert decision.state is State.WAITING_FOR_LEADER and decision.reason == "no fresh leader plan"
    assert supervisor.update(Inputs()).may_move


def test_a_commanded_stop_holds_while_it_lasts():
    supervisor = Supervisor(is_follower=False)
    supervisor.update(Inputs())
    for _ in range(5):  # every other cause gone, but the command still holds
        decision = supervisor.update(Inputs(commanded_stop="emergency stop"))
        assert decision.state is State.STOPPED_BY_COMMAND and not decision.may_move
        assert decision.reason == "emergency stop"
    assert supervisor.update(Inputs()).may_move


def test_a_refused_plan_is_the_reason_a_follower_holds():
    supervisor = Supervisor(is_follower=True)
    supervisor.update(Inputs())
    problem = "formation version: the leader uses version 2, this robot version 1: holding until they agree"
    decision = supervisor.update(Inputs(leader_plan_fresh=False, leader_problem=problem))
    assert decision.state is State.WAITING_FOR_LEADER and decision.reason == problem


def test_a_drive_fault_is_final():
    supervisor = Supervisor(is_follower=False)
    supervisor.update(Inputs())
    fault = supervisor.update(Inputs(drive_fault="EPOS node 2: EMCY 0x2310 overcurrent"))
    assert fault.state is State.FAULT and "overcurrent" in fault.reason
    assert supervisor.update(Inputs()).state is State.FAULT
    assert supervisor.finish() is None


def test_a_shutdown_stops_cleanly_and_is_final():
    supervisor = Supervisor(is_follower=False)
    supervisor.update(Inputs())
    assert supervisor.update(Inputs(shutdown_requested=True)).state is State.STOPPING
    assert supervisor.finish().state is State.STOPPED
    assert not supervisor.update(Inputs()).may_move


def test_a_hold_whose_cause_changes_says_so_once():
    """A robot that held for a late camera frame and now holds for overruns must not look, in its
    log, as if it still waited for the camera (in a slow guest one did, for three minutes)."""
    supervisor = Supervisor(is_follower=False, settings=SupervisorSettings(max_overrun_streak=3))
    supervisor.update(Inputs())
    first = supervisor.update(Inputs(camera_silent_s=0.5))
    assert first.transition is not None and first.transition.previous is State.RUNNING
    assert supervisor.update(Inputs(camera_silent_s=0.6)).transition is None  # the same cause
    changed = supervisor.update(Inputs(overrun_streak=3))
    assert changed.state is State.HOLDING and changed.transition is not None
    assert (changed.transition.previous, changed.transition.reason) == (State.HOLDING, "3 cycle overruns in a row")
    assert supervisor.update(Inputs(overrun_streak=4)).transition is None  # the streak grows: no news
    assert supervisor.update(Inputs()).transition.state is State.RUNNING


def test_a_refused_plan_of_the_same_kind_is_one_transition_whatever_its_figures():
    supervisor = Supervisor(is_follower=True)
    supervisor.update(Inputs())
    problems = [f"from the future: stamped +{ahead:.3f} s ahead of this robot's fleet clock" for ahead in (1, 2, 3)]
    decisions = [supervisor.update(Inputs(leader_plan_fresh=False, leader_problem=p)) for p in problems]
    assert [d.transition is not None for d in decisions] == [True, False, False]
    assert decisions[-1].reason == problems[-1]  # the robot state still shows the newest figures


def test_a_slow_loop_holds_on_the_time_since_its_last_cycle_not_on_a_count_of_overruns():
    """A loop that completes a cycle every 220 ms keeps the wheels on setpoints that old (the
    drives' heartbeat watch, 250 ms, does not see it): it holds from the first such cycle, not
    after ten of them (2.4 s)."""
    supervisor = Supervisor(is_follower=False, settings=SupervisorSettings(max_cycle_gap_s=0.15))
    assert supervisor.update(Inputs(cycle_gap_s=0.02)).may_move
    for _ in range(3):
        decision = supervisor.update(Inputs(cycle_gap_s=0.22, overrun_streak=1))
        assert decision.state is State.HOLDING and not decision.may_move
        assert decision.reason == "slow loop: 0.22 s since the last cycle (at most 0.15 s)"
    assert supervisor.update(Inputs(cycle_gap_s=0.02)).may_move


def test_a_robot_far_from_its_reference_holds_instead_of_crossing_the_field():
    """A reference 3.3 m away (a leader restarted elsewhere on its path) sent two followers
    across the field at full wheel speed, past a third robot at 0.49 m (contact 0.5 m)."""
    from robot_agent.safety.supervisor import tracking_problem

    assert tracking_problem(3.31, SupervisorSettings()) is None  # off by default
    settings = SupervisorSettings(max_tracking_error_m=1.0)
    assert tracking_problem(0.9, settings) is None
    problem = tracking_problem(3.31, settings)
    assert problem is not None and problem.startswith("3.31 m from its reference (at most 1 m)")
    supervisor = Supervisor(is_follower=True, settings=settings)
    assert supervisor.update(Inputs()).state is State.RUNNING
    held = supervisor.update(Inputs(command_blocked=problem))
    assert held.state is State.HOLDING and not held.may_move and held.reason == problem
    assert supervisor.update(Inputs(command_blocked=tracking_problem(3.2, settings))).transition is None  # one line
    assert supervisor.update(Inputs()).state is State.RUNNING


def test_the_decision_says_whether_to_solve():
    """Holding because the NMPC could not control, or because its command was blocked, the robot
    keeps solving (applying nothing) until it can again; any other hold solves nothing."""
    supervisor = Supervisor(is_follower=False)
    running = supervisor.update(Inputs())
    assert running.may_move and running.solve
    unable = supervisor.update(Inputs(nmpc_unable=True))
    assert unable.state is State.HOLDING and not unable.may_move and unable.solve
    blocked = supervisor.update(Inputs(command_blocked="too close to robot 2 (0.40 m)"))
    assert blocked.state is State.HOLDING and blocked.solve
    camera = supervisor.update(Inputs(nmpc_unable=True, camera_silent_s=9.0))
    assert camera.state is State.HOLDING and not camera.solve
    assert not supervisor.update(Inputs(shutdown_requested=True)).solve
