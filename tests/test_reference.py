"""The follower's estimate of the leader's reference point from plans: age, loss, latency, δ."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comms.messages import SCHEMA_VERSION, LeaderPlan
from robot_agent.geometry import follower_reference
from robot_agent.reference import ReferenceEstimator, leader_motion


def plan(stamp: float, s: float, rates, dt: float, seq: int = 1) -> LeaderPlan:
    return LeaderPlan(SCHEMA_VERSION, "lab", 0, seq, stamp, s, list(rates), dt, (0.0, 0.0, 0.0), 1)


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
    1 mm of the leader's true s_c (the issue's acceptance); 50 % and 100 ms is reported too.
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
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1)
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
    estimator = ReferenceEstimator(path=None, formation=None, follower_id=1, timeout=0.5)
    assert estimator.leader_lost(0.0)
    estimator.update(plan(10.0, 0.0, [0.4], 0.05, 1))
    assert not estimator.leader_lost(10.4)
    assert estimator.leader_lost(10.51)
    assert not estimator.update(plan(9.0, 0.0, [0.4], 0.05, 2))  # older stamp: ignored
    assert estimator.stale == 1


def test_the_reference_trajectory_on_the_follower_grid(lemniscate, paper):
    estimator = ReferenceEstimator(lemniscate, paper, follower_id=2)
    estimator.update(plan(5.0, 3.0, [0.4] * 20, 0.05))
    reference = estimator.reference(now=5.1, dt=0.03, steps=10)
    s_c = 3.0 + 0.4 * (0.1 + 0.03 * np.arange(11))
    expected = follower_reference(lemniscate, paper, 2, s_c, 0.4)
    np.testing.assert_allclose(reference.x, expected.x, atol=1e-12)
    np.testing.assert_allclose(reference.u, expected.u, atol=1e-12)
    with pytest.raises(RuntimeError, match="no leader plan"):
        ReferenceEstimator(lemniscate, paper, 1).reference(0.0, 0.03, 5)
