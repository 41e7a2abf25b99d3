"""The leader's view of its followers: when it stops or slows its virtual vehicle (pure logic)."""

from __future__ import annotations

import pytest
from test_comms_messages import state

from robot_agent.formation.followers import FollowerWatch, SpeedRamp
from robot_agent.safety.supervisor import SupervisorSettings

SETTINGS = SupervisorSettings(follower_timeout_s=0.5, slow_down_error_m=(0.15, 0.4))


def watch(**changes) -> FollowerWatch:
    return FollowerWatch((1, 2), SupervisorSettings(**{**SETTINGS.__dict__, **changes}))


def test_followers_never_heard_are_not_waited_for():
    assert watch().pace(10.0).scale == 1.0


@pytest.mark.parametrize("safety_state", ["holding", "fault", "stopped_by_command", "stopping", "stopped"])
def test_a_follower_that_cannot_follow_stops_the_fleet(safety_state):
    followers = watch()
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0)), 10.0)
    followers.offer(state(sender=2, safety_state=safety_state), 10.0)
    pace = followers.pace(10.1)
    assert pace.scale == 0.0 and pace.reason == f"waiting for follower 2 {safety_state}"


@pytest.mark.parametrize("safety_state", ["waiting_for_leader", "starting", "synchronizing"])
def test_a_follower_that_waits_for_the_leader_before_it_ever_ran_is_no_reason_to_wait(safety_state):
    followers = watch()
    followers.offer(state(sender=1, safety_state=safety_state), 10.0)
    assert followers.pace(10.1).scale == 1.0


@pytest.mark.parametrize("safety_state", ["waiting_for_leader", "starting", "synchronizing"])
def test_a_follower_that_ran_and_then_waits_stops_the_fleet_until_it_runs_again(safety_state):
    """It stands still on the path where it stopped: the robot behind it would follow its
    reference through it, and the leader come round to it on the next lap."""
    followers = watch()
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0)), 10.0)
    followers.offer(state(sender=1, safety_state=safety_state), 10.1)
    pace = followers.pace(10.2)
    assert pace.scale == 0.0 and pace.reason == f"waiting for follower 1 {safety_state}"
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0)), 10.3)
    assert followers.pace(10.3).scale == 1.0


@pytest.mark.parametrize("safety_state", ["waiting_for_leader", "starting", "synchronizing"])
def test_a_restarted_leader_waits_for_a_follower_that_ran_before_it_restarted(safety_state):
    """The leader's new process has never seen the follower run; the follower's state says it
    did (in its own incarnation), and it stands where the old leader left it: driving on would
    leave it behind, metres from its reference when it runs again."""
    followers = watch()  # the restarted leader's watch: empty
    followers.offer(state(sender=1, safety_state=safety_state, ran=True), 10.0)
    pace = followers.pace(10.1)
    assert pace.scale == 0.0 and pace.reason == f"waiting for follower 1 {safety_state}"
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0), ran=True), 10.2)
    assert followers.pace(10.2).scale == 1.0


def test_a_restarted_leader_waits_for_a_follower_of_its_last_run_that_it_has_not_heard():
    """The follower was down (its agent faulted) when the leader restarted: a follower never heard
    is no reason to wait, and the fleet would drive on without it, leaving it metres behind."""
    followers = watch()
    followers.expect((2,))  # robot_agent.formation.leader_progress: robot 2 ran in the leader's last run
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0), ran=True), 10.0)
    pace = followers.pace(10.1)
    assert pace.scale == 0.0 and pace.reason == "waiting for follower 2 not heard (it ran in the leader's last run)"
    followers.offer(state(sender=2, safety_state="stopped_by_command"), 11.0)  # back, held
    assert followers.pace(11.0).scale == 0.0
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0), ran=True), 12.0)
    followers.offer(state(sender=2, errors=(0.0, 0.0, 0.0), ran=True), 12.0)
    assert followers.pace(12.0).scale == 1.0
    assert followers.ran() == (1, 2)


def test_a_silent_follower_stops_the_fleet_after_the_timeout_and_not_before():
    followers = watch()
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0)), 10.0)
    assert followers.pace(10.5).scale == 1.0
    pace = followers.pace(10.51)
    assert pace.scale == 0.0 and "follower 1 silent" in pace.reason
    followers.offer(state(sender=1, errors=(0.0, 0.0, 0.0)), 10.6)
    assert followers.pace(10.6).scale == 1.0


def test_a_lagging_follower_slows_the_leader_down_and_only_the_others_count():
    followers = watch()
    followers.offer(state(sender=1, errors=(0.2, 0.15, 0.0)), 10.0)  # 0.25 m off
    followers.offer(state(sender=2, errors=(0.01, 0.0, 0.0)), 10.0)
    followers.offer(state(sender=7, safety_state="fault"), 10.0)  # not a follower of this formation
    assert followers.pace(10.0).scale == pytest.approx((0.4 - 0.25) / (0.4 - 0.15))
    followers.offer(state(sender=1, errors=(0.5, 0.0, 0.0)), 10.0)
    assert followers.pace(10.0).scale == 0.0
    assert watch(slow_down_error_m=None).pace(10.0).scale == 1.0


def test_waiting_can_be_switched_off():
    followers = watch(wait_for_followers=False, slow_down_error_m=None)
    followers.offer(state(sender=1, safety_state="fault"), 10.0)
    assert followers.pace(20.0).scale == 1.0


def test_the_speed_target_changes_at_most_the_braking_rate():
    ramp = SpeedRamp(0.4, brake_m_s2=0.5)
    speeds = [ramp.toward(0.0, 0.05) for _ in range(20)]
    assert speeds[0] == pytest.approx(0.375) and speeds[15] == 0.0 and min(speeds) == 0.0
    assert ramp.toward(0.4, 0.1) == pytest.approx(0.05)
