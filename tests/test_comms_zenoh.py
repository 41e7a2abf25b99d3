"""Comms over real Zenoh sessions on tcp/127.0.0.1 (multicast off): plans, clock sync, errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from zenoh_helpers import free_port, session_pair

from comms import topics
from comms.clock import ClockServer, ClockSyncError, ClockSynchronizer, FleetClock, SkewedClock
from comms.messages import SCHEMA_VERSION, Command, LeaderPlan, RobotState, encode
from comms.publisher import Identity
from comms.receiver import Receiver
from comms.session import SessionError, SessionSettings, open_session, zenoh_config

PEER = Path(__file__).resolve().parent / "peers" / "leader_peer.py"


def wait_for(condition, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        time.sleep(0.01)
    return condition()


def test_sessions_are_loopback_only_with_multicast_off():
    config = zenoh_config(SessionSettings(listen=("tcp/127.0.0.1:7447",)))
    text = config.get_json("scouting/multicast/enabled")
    assert text == "false"
    assert "127.0.0.1" in config.get_json("listen/endpoints")


def test_a_plan_goes_from_leader_to_follower():
    with session_pair() as (leader, follower, _):
        receiver = Receiver(follower, topics.leader_plan("lab"), LeaderPlan, "lab")
        publisher = leader.declare_publisher(topics.leader_plan("lab"))
        fields = dict(version=SCHEMA_VERSION, fleet="lab", sender=0, incarnation=5, s_dot=[0.4] * 20, dt=0.05)
        sent = [
            LeaderPlan(**fields, seq=seq, stamp=10.0 + seq, s=0.4 * seq, pose=(1, 2, 3), formation_version=1)
            for seq in range(1, 6)
        ]
        assert wait_for(lambda: (publisher.put(encode(sent[0])), receiver.accepted > 0)[1])
        for message in sent[1:]:
            publisher.put(encode(message))
        assert wait_for(lambda: receiver.latest() is not None and receiver.latest()[0].seq == 5)
        assert receiver.latest()[0] == sent[-1]
        publisher.put(b"garbage")
        publisher.put(encode(sent[2]))  # an old one again
        assert wait_for(lambda: receiver.drops["invalid"] == 1 and receiver.drops["out of order"] >= 1)
        receiver.close()


def _plans(first: int, last: int) -> list[LeaderPlan]:
    fields = dict(version=SCHEMA_VERSION, fleet="lab", sender=0, incarnation=5, s_dot=[0.4] * 20, dt=0.05)
    return [
        LeaderPlan(**fields, seq=seq, stamp=10.0 + seq, s=0.4 * seq, pose=(1, 2, 3), formation_version=1)
        for seq in range(first, last + 1)
    ]


def test_a_queued_receiver_runs_no_python_on_arrival_and_the_taker_gets_the_newest_in_order():
    """The loop takes the states and plans it hears once a cycle: nothing of theirs runs on
    Zenoh's threads (a callback each, the GIL taken each time, on a thread woken for it), and a
    loop that stalled finds the newest, in order, with the oldest dropped from the full ring."""
    with session_pair() as (leader, follower, _):
        threads = []
        queued = Receiver(
            follower, topics.leader_plan("lab"), LeaderPlan, "lab", queued=16,
            on_message=lambda plan: threads.append(threading.current_thread()),
        )  # fmt: skip
        on_arrival = Receiver(follower, topics.leader_plan("lab"), LeaderPlan, "lab")
        publisher = leader.declare_publisher(topics.leader_plan("lab"))
        plans = _plans(1, 41)
        assert wait_for(lambda: (publisher.put(encode(plans[0])), on_arrival.accepted > 0)[1])
        for plan in plans[1:40]:
            publisher.put(encode(plan))
        # Zenoh hands each sample to both subscribers in turn: once the one that handles them on
        # arrival has the 41st, the ring has had the first 40.
        assert wait_for(lambda: on_arrival.latest() is not None and on_arrival.latest()[0].seq == 40)
        publisher.put(encode(plans[40]))
        assert wait_for(lambda: on_arrival.latest()[0].seq == 41)
        assert threads == [] and queued.accepted == 0  # nothing ran until the take
        taken = [plan.seq for plan in queued.take()]
        assert len(taken) == 16 and taken == list(range(taken[0], taken[0] + 16)) and taken[-1] >= 40
        assert set(threads) == {threading.current_thread()} and len(threads) == 16
        assert queued.take() == [] and queued.latest()[0].seq == taken[-1]
        queued.close()
        on_arrival.close()


def test_a_message_taken_counts_as_heard_at_the_take_before_it():
    """A message waiting in the ring came after the previous take, and no later than this one:
    it is recorded at the previous take, so a robot heard only before a stall of the loop is
    not taken for one heard just now (the proximity guard's and the leader's silences)."""
    with session_pair() as (leader, follower, _):
        instants = iter([100.0, 105.0, 107.0])
        queued = Receiver(
            follower, topics.leader_plan("lab"), LeaderPlan, "lab", queued=8, clock=lambda: next(instants)
        )
        on_arrival = Receiver(follower, topics.leader_plan("lab"), LeaderPlan, "lab")
        publisher = leader.declare_publisher(topics.leader_plan("lab"))
        plans = _plans(1, 2)
        assert wait_for(lambda: (publisher.put(encode(plans[0])), on_arrival.accepted > 0)[1])
        assert [plan.seq for plan in queued.take()] == [1]  # the first take: heard at it
        assert queued.latest() == (plans[0], 100.0)
        publisher.put(encode(plans[1]))
        assert wait_for(lambda: on_arrival.latest()[0].seq == 2)
        assert [plan.seq for plan in queued.take()] == [2]
        assert queued.latest() == (plans[1], 100.0)  # not 105: it may have come right after 100
        assert queued.take() == []
        queued.close()
        on_arrival.close()
        with pytest.raises(ValueError, match="at least 1"):
            Receiver(None, topics.leader_plan("lab"), LeaderPlan, "lab", queued=0)


@pytest.mark.parametrize("offset, drift", [(0.5, 100e-6), (-0.5, -100e-6), (0.0, 0.0)])
def test_clock_sync_with_injected_offset_and_drift_is_within_a_millisecond(offset, drift):
    """Within 1 ms, or, on a machine loaded enough that the exchanges' round trips exceed 2 ms,
    within half the longest round trip the first estimate used (an exchange cannot tell a
    one-way delay from an offset: 1.04 ms was seen with the suite in parallel on a slow machine),
    plus 0.1 ms of drift before the drift is estimated."""
    with session_pair() as (master_session, follower_session, _):
        master = FleetClock(SkewedClock(offset=0.1, drift=20e-6))
        server = ClockServer(master_session, Identity.new("lab", 0), master)
        follower = FleetClock(SkewedClock(offset=offset, drift=drift))
        sync = ClockSynchronizer(follower_session, Identity.new("lab", 2), follower)
        sync.synchronize(exchanges=16, timeout=5.0)
        used = sorted(sample.round_trip for sample in sync.samples)[: sync.best]
        bound = max(1e-3, 0.5 * used[-1] + 1e-4)
        sync.start(period=0.2, exchanges=4)
        errors = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            errors.append(follower.time() - master.time())
            time.sleep(0.02)
        sync.close()
        server.close()
    errors = np.abs(np.asarray(errors))
    assert follower.synchronized and server.answered >= 16
    assert np.percentile(errors, 95) <= bound, (np.percentile(errors, 95), used)


class SteppingClock:
    """A local clock that steps ``step`` [s] forward every ``every`` [s] (each step under the
    synchronizer's max_jump, so no single answer looks like a jump)."""

    def __init__(self, step: float, every: float) -> None:
        self.step, self.every, self._origin = step, every, time.monotonic()

    def now(self) -> float:
        now = time.monotonic()
        return now + self.step * int((now - self._origin) / self.every)


@pytest.mark.parametrize(
    "walk",
    [SkewedClock(drift=0.02), SteppingClock(step=0.04, every=1.0)],
    ids=["ramp 20 ms per s", "steps of 40 ms each second"],
)
def test_a_time_master_that_walks_its_answers_leaves_the_follower_unsynchronized(walk):
    """A master whose answers move by less than max_jump at a time, but far more than any
    oscillator drifts: the follower's clock must not follow it beyond max_jump plus the drift
    bound over the elapsed time, and must say it is unsynchronized (the robot holds) for as long
    as the walk goes on."""
    with session_pair() as (master_session, follower_session, _):
        server = ClockServer(master_session, Identity.new("lab", 0), FleetClock(walk))
        follower = FleetClock()
        sync = ClockSynchronizer(follower_session, Identity.new("lab", 2), follower)
        sync.synchronize(exchanges=16, timeout=5.0)
        first, since = follower.offset(), time.monotonic()
        sync.start(period=0.2, exchanges=4)
        readings = []  # (s since the first estimate, synchronized, offset moved [s])
        deadline = since + 30.0
        while time.monotonic() < deadline and follower.synchronized:
            readings.append((time.monotonic() - since, follower.synchronized, follower.offset() - first))
            time.sleep(0.02)
        held_from = time.monotonic()
        while time.monotonic() < held_from + 2.0:  # the walk goes on: so does the hold
            readings.append((time.monotonic() - since, follower.synchronized, follower.offset() - first))
            time.sleep(0.02)
        sync.close()
        server.close()
    followed = [
        (t, moved)
        for t, synchronized, moved in readings
        if synchronized and abs(moved) > sync.max_jump + sync.max_drift * t + 0.005
    ]
    assert not followed, followed[:3]
    assert not any(synchronized for t, synchronized, _ in readings if t >= held_from - since), "synchronized again"
    assert sync.out_of_bounds >= 1


def test_clock_sync_without_a_master_fails_clearly():
    with session_pair() as (_, follower_session, _):
        sync = ClockSynchronizer(follower_session, Identity.new("lab", 2), FleetClock())
        with pytest.raises(ClockSyncError, match="no answer from the time master on omni/lab/clock"):
            sync.synchronize(exchanges=4, timeout=0.5)


def test_a_follower_process_tracks_a_leader_process():
    """Separate processes: clock sync and plans across a real process boundary."""
    port = free_port()
    peer = subprocess.Popen(
        [sys.executable, str(PEER), str(port), "6", "0.37"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert peer.stdout.readline().strip() == "READY"
        session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{port}",)))
        try:
            clock = FleetClock(SkewedClock(offset=-0.4, drift=-100e-6))
            sync = ClockSynchronizer(session, Identity.new("lab", 1), clock)
            sync.synchronize(exchanges=16, timeout=5.0)
            receiver = Receiver(session, topics.leader_plan("lab"), LeaderPlan, "lab")
            assert wait_for(lambda: receiver.accepted >= 5, 4.0)
            from robot_agent.formation.reference import leader_motion

            plan, _ = receiver.latest()
            now = clock.time()
            # The leader's s grows at 0.4 m/s of its fleet time from t = -1000 s (the peer's default).
            truth = 0.4 * (now + 1000.0)
            assert abs(float(leader_motion(plan, now).s) - truth) < 1e-3
            receiver.close()
        finally:
            session.close()
    finally:
        if peer.poll() is None:
            os.killpg(peer.pid, signal.SIGTERM)
        peer.wait(timeout=10)


def test_a_port_in_use_is_one_clear_line():
    port = free_port()
    first = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    try:
        with pytest.raises(SessionError) as info:
            open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
        message = str(info.value)
        assert f"listen tcp/127.0.0.1:{port}" in message and "in use" in message and "\n" not in message
        assert ".rs:" not in message
    finally:
        first.close()


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"listen": ("127.0.0.1:80",)}, "expected PROTOCOL/HOST:PORT"),
        ({"mode": "router"}, "'peer' or 'client'"),
        ({"mode": "client"}, "needs at least one connect endpoint"),
    ],
)
def test_bad_session_settings(settings, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        SessionSettings(**settings)


def test_publishers_fill_the_envelope_and_carry_their_qos():
    from comms.publisher import COMMAND_QOS, PLAN_QOS, STATE_QOS, Publisher

    with session_pair() as (first, second, _):
        receiver = Receiver(second, topics.leader_plan("lab"), LeaderPlan, "lab", senders={0})
        identity = Identity.new("lab", 0)
        plans = Publisher(first, topics.leader_plan("lab"), LeaderPlan, identity, lambda: 42.0, PLAN_QOS)
        fields = dict(s=1.0, s_dot=[0.4] * 20, dt=0.05, pose=(0.0, 0.0, 0.0), formation_version=1)
        assert wait_for(lambda: (plans.put(**fields), receiver.accepted > 0)[1])
        message, _ = receiver.latest()
        assert (message.sender, message.incarnation, message.stamp) == (0, identity.incarnation, 42.0)
        assert 1 <= message.seq <= plans.seq
        assert plans._publisher.priority == PLAN_QOS.priority == COMMAND_QOS.priority
        assert str(PLAN_QOS.priority).endswith("REAL_TIME") and COMMAND_QOS.express
        commands = Publisher(first, topics.emergency_stop("lab"), Command, identity, lambda: 1.0, COMMAND_QOS)
        assert commands._publisher.congestion_control == COMMAND_QOS.congestion_control
        assert str(COMMAND_QOS.congestion_control).endswith("BLOCK")
        states = Publisher(first, topics.robot_state("lab", 0), RobotState, identity, lambda: 1.0, STATE_QOS)
        assert states._publisher.reliability == STATE_QOS.reliability
        assert str(STATE_QOS.reliability).endswith("BEST_EFFORT")
        for publisher in (plans, commands, states):
            publisher.close()
        receiver.close()


def test_every_session_caps_zenohs_message_size_at_64_kib(tmp_path):
    default = zenoh_config(SessionSettings(listen=("tcp/127.0.0.1:7447",)))
    assert int(default.get_json("transport/link/rx/max_message_size")) == 65536
    huge = tmp_path / "huge.json5"
    huge.write_text("{ transport: { link: { rx: { max_message_size: 1073741824 } } } }")
    capped = zenoh_config(SessionSettings(config_file=huge, extra={"transport/link/rx/max_message_size": 2**30}))
    assert int(capped.get_json("transport/link/rx/max_message_size")) == 65536
