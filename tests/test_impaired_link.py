"""The simulated bad link in front of a follower's plan input."""

from __future__ import annotations

import pytest

from robot_agent.sim.impaired_link import ImpairedLink


def test_it_drops_about_the_requested_fraction_and_delivers_the_rest_in_order():
    received = []
    link = ImpairedLink(received.append, loss=0.2, latency=0.0, seed=3)
    for value in range(10_000):
        link.offer(value)
    assert link.deliver(now=float("inf")) == 10_000 - link.dropped
    assert 1800 < link.dropped < 2200  # binomial(10000, 0.2): 2000 ± 40 (1 σ)
    assert received == sorted(received) and len(set(received)) == len(received)


def test_a_message_is_held_back_until_its_latency_has_passed():
    received = []
    link = ImpairedLink(received.append, loss=0.0, latency=0.05)
    link.offer("plan")
    assert link.deliver(now=0.0) == 0 and received == []
    assert link.deliver(now=float("inf")) == 1 and received == ["plan"]


@pytest.mark.parametrize("loss, latency", [(1.0, 0.0), (-0.1, 0.0), (0.0, -1.0), (0.0, float("nan"))])
def test_bad_settings_are_refused(loss, latency):
    with pytest.raises(ValueError):
        ImpairedLink(print, loss, latency)
