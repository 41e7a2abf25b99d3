"""The follower's estimate of the leader's reference point from plans: age, loss, latency, δ."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comms.messages import SCHEMA_VERSION, LeaderPlan
from robot_agent.formation.reference import PlanLimits, ReferenceEstimator, leader_motion
from robot_agent.geometry import follower_reference


def plan(stamp: float, s: float, rates, dt: float, seq: int = 1, incarnation: int = 1, version: int = 1) -> LeaderPlan:
    return LeaderPlan(
        version=SCHEMA_VERSION, fleet="lab", sender=0, incarnation=incarnation, seq=seq, stamp=stamp, s=s,
        s_dot=list(rates), dt=dt, pose=(0.0, 0.0, 0.0), formation_version=version,
    )  # fmt: skip


def test_leader_motion_integrates_the_piecewise_constant_rates():
    p = plan(10.0, 2.0, [0.4, 0.2, 0.0], 0.1)
    motion = leader_motion(p, [10.0, 10.05, 10.1, 10.15, 10.3, 11.0, 9.0])
    np.testing.assert_allclose(motion.s, [2.0, 2.02, 2.04, 2.05, 2.06, 2.06, 2.0])
    np.testing.assert_allclose(motion.s_dot, [0.4, 0.4, 0.2, 0.2, 0.0, 0.0, 0.4])


def test_beyond_the_horizon_the_last_rate_is_held():
    p = plan(0.0, 0.0, [0.4] * 3, 0.05)
    assert float(leader_motion(p, 1.0).s) == pytest.approx(0.4)


@pytest.mark.parametrize("loss, latency", [(0.0, 0.0), (0.2, 0.05), (0.5, 0.1)])
def test_the_estimate_of_s_c_follows_the_leader_through_loss_latency_and_other_delta(loss, latency):
    """The leader runs at its own δ (0.04-0.06 s), the follower at 0.033 s.

    The leader's ṡ varies smoothly around 0.4 m/s and each plan predicts its future ṡ on its own
    grid, as the NMPC does. With 20 % loss and 50 ms latency the follower's s_c stays within
    1 mm of the leader's true s_c (the acceptance bound); 50 % and 100 ms is reported too.
    """
    rng = np.random.default_rng(11)
    rate = lambda t: 0.4 + 0.02 * math.sin(0.5 * t)  # noqa: E731
    # The leader: true trajectory and its plans.
    t, s, leader_times, leader_s, plans = 0.0, 0.0, [], [], []
    for seq in range(1, 600):
        dt = float(rng.uniform(0.04, 0.06))
        rates = [rate(t + (j + 0.5) * dt) for j in range(20)]
        plans.append(plan(t, s, rates, dt, seq))
        leader_times.append(t)
        leader_s.append(s)
        s += rates[0] * dt
        t += dt
    leader_times, leader_s = np.array(leader_times), np.array(leader_s)
    first_rates = np.array([p.s_dot[0] for p in plans])

    def true_s(now: float) -> float:
        k = int(np.searchsorted(leader_times, now, side="right") - 1)
        return float(leader_s[k] + first_rates[k] * (now - leader_times[k]))

    delivered = [(p.stamp + latency, p) for p in plans if rng.random() >= loss]
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=PlanLimits())
    errors, next_delivery = [], 0
    for now in np.arange(1.0, t - 1.0, 0.033):
        while next_delivery < len(delivered) and delivered[next_delivery][0] <= now:
            estimator.update(delivered[next_delivery][1])
            next_delivery += 1
        errors.append(abs(float(estimator.s_c(now)) - true_s(now)))
    worst = max(errors)
    if (loss, latency) in ((0.0, 0.0), (0.2, 0.05)):
        assert worst <= 1e-3, worst
    else:
        assert worst <= 5e-3, worst


def test_a_stale_plan_means_the_leader_is_lost():
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, timeout=0.5, limits=PlanLimits())
    assert estimator.leader_lost(0.0)
    estimator.update(plan(10.0, 0.0, [0.4], 0.05, 1))
    assert not estimator.leader_lost(10.4)
    assert estimator.leader_lost(10.51)
    assert not estimator.update(plan(9.0, 0.0, [0.4], 0.05, 2))  # older stamp: ignored
    assert estimator.stale == 1
    assert estimator.leader_lost(9.99)  # a negative age is never fresh


def test_the_reference_trajectory_on_the_follower_grid(lemniscate, paper):
    estimator = ReferenceEstimator(lemniscate, paper, follower_id=2)
    estimator.update(plan(5.0, 3.0, [0.4] * 20, 0.05))
    reference = estimator.reference(now=5.1, dt=0.03, steps=10)
    s_c = 3.0 + 0.4 * (0.1 + 0.03 * np.arange(11))
    expected = follower_reference(lemniscate, paper, 2, s_c, 0.4)
    np.testing.assert_allclose(reference.x, expected.x, atol=1e-12)
    np.testing.assert_allclose(reference.u, expected.u, atol=1e-12)
    assert ReferenceEstimator(lemniscate, paper, 1).reference(0.0, 0.03, 5) is None  # no plan: hold


def offered(estimator, message, now):
    return estimator.offer(message, now)


def test_plans_that_do_not_fit_the_fleet_are_refused_and_counted():
    limits = PlanLimits(max_path_rate=0.8, min_period=0.01, max_period=0.2, max_future=0.2, formation_version=1)
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=limits)
    # A plan stamped 100 s ahead (from a peer with another clock) would lock the follower onto it.
    assert offered(estimator, plan(200.0, 0.0, [0.4], 0.05), now=100.0).startswith("from the future")
    assert offered(estimator, plan(100.0, 0.0, [0.4], 0.5), now=100.0).startswith("period")
    assert offered(estimator, plan(100.0, 0.0, [8.0], 0.05), now=100.0).startswith("rate")
    assert offered(estimator, plan(100.0, 0.0, [0.84], 0.05), now=100.0) is None  # within 5 %
    assert offered(estimator, plan(100.1, 0.04, [0.4], 0.05, seq=2, version=2), now=100.1).startswith("formation")
    assert estimator.problem.startswith("formation version: the leader uses version 2, this robot version 1")
    assert offered(estimator, plan(100.2, 50.0, [0.4], 0.05, seq=3), now=100.2).startswith("discontinuous")
    assert offered(estimator, plan(100.2, 0.084, [0.4], 0.05, seq=4), now=100.2) is None
    assert estimator.problem is None
    assert dict(estimator.refused) == {
        "from the future": 1,
        "period": 1,
        "rate": 1,
        "formation version": 1,
        "discontinuous": 1,
    }


def test_a_restarted_leader_starts_afresh():
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=PlanLimits())
    assert estimator.offer(plan(100.0, 40.0, [0.4], 0.05, incarnation=1), now=100.0, local=100.0) is None
    # A new incarnation, silent-old and where the leader stood: its stamps start again (a new clock).
    assert estimator.offer(plan(3.0, 40.05, [0.4], 0.05, incarnation=2), now=3.0, local=110.0) is None
    assert float(estimator.s_c(3.5)) == pytest.approx(40.25)
    # The old one, late or replayed, is never used again.
    late = plan(3.2, 40.1, [0.4], 0.05, seq=2, incarnation=1)
    assert estimator.offer(late, now=3.2, local=110.2).startswith("old incarnation")


def test_a_forged_incarnation_that_fails_the_checks_does_not_replace_the_leader():
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=PlanLimits())
    assert offered(estimator, plan(100.0, 40.0, [0.4], 0.05, incarnation=1), now=100.0) is None
    assert offered(estimator, plan(200.0, 1e5, [0.4], 0.05, incarnation=9), now=100.05).startswith("from the future")
    assert offered(estimator, plan(100.1, 40.04, [0.4], 0.05, seq=2, incarnation=1), now=100.1) is None


def test_the_estimator_never_raises_into_the_loop(lemniscate, paper):
    estimator = ReferenceEstimator(lemniscate, paper, follower_id=1)
    assert estimator.offer(plan(5.0, 3.0, [0.4] * 20, 0.05), now=5.0) is None
    assert estimator.reference(now=5.0, dt=math.nan, steps=10) is None
    assert estimator.failures == 1


def live_plans(start: float, count: int, seq: int = 1, s: float = 40.0):
    """``count`` plans of incarnation 1 every 0.05 s from fleet time ``start``, at 0.4 m/s."""
    return [plan(start + 0.05 * k, s + 0.02 * k, [0.4], 0.05, seq=seq + k) for k in range(count)]


def test_a_replayed_plan_of_an_unknown_incarnation_takes_nothing_from_the_live_leader():
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=PlanLimits())
    assert all(estimator.offer(p, now=p.stamp, local=p.stamp) is None for p in live_plans(100.0, 10))
    assert estimator.offer(plan(50.0, 10.0, [0.4], 0.05, incarnation=7), now=100.47, local=100.47) is not None
    taken = [estimator.offer(p, now=p.stamp, local=p.stamp) for p in live_plans(100.5, 50, seq=11, s=40.2)]
    assert taken == [None] * 50


def test_a_forged_new_incarnation_with_a_fresh_stamp_is_refused_while_the_leader_is_heard():
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=PlanLimits())
    for p in live_plans(100.0, 10):
        estimator.offer(p, now=p.stamp, local=p.stamp)
    before = float(estimator.s_c(100.5))
    reason = estimator.offer(plan(100.46, 43.1, [0.4], 0.05, incarnation=9), now=100.46, local=100.46)
    assert reason is not None and reason.startswith("new incarnation"), reason
    assert float(estimator.s_c(100.5)) == before
    assert estimator.offer(live_plans(100.5, 1, seq=11, s=40.2)[0], now=100.5, local=100.5) is None


def test_a_new_incarnation_is_taken_once_the_old_is_silent_where_the_leader_was_left_or_on_a_resume():
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=PlanLimits())
    for p in live_plans(100.0, 10):
        estimator.offer(p, now=p.stamp, local=p.stamp)  # the last at s = 40.18 m
    # The leader's computer rebooted: a new clock (fleet time from its boot), silent for 30 s.
    far = plan(3.0, 43.1, [0.4], 0.05, incarnation=2)
    assert estimator.offer(far, now=3.0, local=130.0).startswith("new incarnation at s = 43.100 m")
    near = plan(3.1, 40.2, [0.4], 0.05, seq=2, incarnation=2)
    assert estimator.offer(near, now=3.1, local=130.1) is None
    assert float(estimator.s_c(3.6)) == pytest.approx(40.4)
    # Elsewhere (the robot was carried, or its s restarted), only an operator's resume lets it on.
    estimator.confirm_restart()
    elsewhere = plan(1.0, 0.5, [0.4], 0.05, incarnation=3)
    assert estimator.offer(elsewhere, now=1.0, local=130.3).startswith("new incarnation")  # incarnation 2 is heard
    assert estimator.offer(elsewhere, now=1.0, local=131.2) is None  # silent 1.1 s, and confirmed


def test_a_plan_beyond_the_ends_of_an_open_path_is_refused(paper):
    from robot_agent.geometry import Path

    path = Path.from_waypoints(np.array([[0.0, 0.0], [10.0, 0.0]]), closed=False)
    estimator = ReferenceEstimator(path, paper, follower_id=1, limits=PlanLimits())
    assert estimator.offer(plan(5.0, 3.0, [0.4], 0.05), now=5.0) is None
    far = plan(5.05, 1.0e7, [0.4], 0.05, seq=2, incarnation=2)
    assert estimator.offer(far, now=5.05, local=100.0).startswith("off the path: s = 10000000.000 m")


def test_a_leader_that_starts_a_new_run_is_followed_only_after_a_pause_and_a_resume():
    """After ``omni-fleet home`` the leader's next run starts at s = 0 in the same incarnation:
    a jump back by the whole last run. While it drives, such a jump is refused; after it stood
    (no plan for longer than the timeout) it is refused too, until an operator's resume."""
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, limits=PlanLimits())
    for p in live_plans(100.0, 10, s=12.0):
        assert estimator.offer(p, now=p.stamp, local=p.stamp) is None
    jump = plan(100.55, 0.0, [0.4], 0.05, seq=11)
    assert estimator.offer(jump, now=100.55, local=100.55).startswith("discontinuous")  # no pause
    later = plan(101.6, 0.0, [0.4], 0.05, seq=12)  # 1.15 s later: within reach of 12.2 m it is not
    assert estimator.offer(later, now=101.6, local=101.6).startswith("discontinuous")  # no resume
    estimator.confirm_restart()
    assert estimator.offer(plan(101.65, 0.02, [0.4], 0.05, seq=13), now=101.65, local=101.65) is None
    assert float(estimator.s_c(101.7)) == pytest.approx(0.04)
    # One resume lets one new run on: a jump while it drives again is refused.
    assert estimator.offer(plan(101.7, 5.0, [0.4], 0.05, seq=14), now=101.7, local=101.7).startswith("discontinuous")
