"""Comms over real Zenoh sessions on tcp/127.0.0.1 (multicast off): plans, clock sync, errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from zenoh_helpers import free_port, session_pair

from comms import topics
from comms.clock import ClockServer, ClockSyncError, ClockSynchronizer, FleetClock, SkewedClock
from comms.messages import SCHEMA_VERSION, LeaderPlan, encode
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
        sent = [
            LeaderPlan(SCHEMA_VERSION, "lab", 0, seq, 10.0 + seq, 0.4 * seq, [0.4] * 20, 0.05, (1, 2, 3), 1)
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


@pytest.mark.parametrize("offset, drift", [(0.5, 100e-6), (-0.5, -100e-6), (0.0, 0.0)])
def test_clock_sync_with_injected_offset_and_drift_is_within_a_millisecond(offset, drift):
    with session_pair() as (master_session, follower_session, _):
        master = FleetClock(SkewedClock(offset=0.1, drift=20e-6))
        server = ClockServer(master_session, "lab", 0, master)
        follower = FleetClock(SkewedClock(offset=offset, drift=drift))
        sync = ClockSynchronizer(follower_session, "lab", 2, follower)
        sync.synchronize(exchanges=16, timeout=5.0)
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
    assert np.percentile(errors, 95) <= 1e-3, np.percentile(errors, 95)


def test_clock_sync_without_a_master_fails_clearly():
    with session_pair() as (_, follower_session, _):
        sync = ClockSynchronizer(follower_session, "lab", 2, FleetClock())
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
            sync = ClockSynchronizer(session, "lab", 1, clock)
            sync.synchronize(exchanges=16, timeout=5.0)
            receiver = Receiver(session, topics.leader_plan("lab"), LeaderPlan, "lab")
            assert wait_for(lambda: receiver.accepted >= 5, 4.0)
            from robot_agent.reference import leader_motion

            plan, _ = receiver.latest()
            now = clock.time()
            # The leader's s grows at 0.4 m/s of its fleet time from t = 1000 s.
            truth = 0.4 * (now - 1000.0)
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
