"""With mutual TLS, only fleet members (certificates from the fleet's CA) can deliver a plan."""

from __future__ import annotations

import time

import pytest
from tls_helpers import make_ca, make_certificate
from zenoh_helpers import free_port

from comms import topics
from comms.messages import SCHEMA_VERSION, LeaderPlan, encode
from comms.receiver import Receiver
from comms.session import SessionError, SessionSettings, TlsSettings, open_session


def plan(seq: int, s: float) -> LeaderPlan:
    return LeaderPlan(SCHEMA_VERSION, "lab", 0, seq, 100.0 + seq, s, [0.4] * 20, 0.05, (0.0, 0.0, 0.0), 1)


def publish_from(endpoint: str, tls: TlsSettings | None, message: LeaderPlan) -> bool:
    """Connect, publish ``message`` a few times, disconnect; False if the session did not even open."""
    try:
        session = open_session(SessionSettings(connect=(endpoint,), tls=tls))
    except SessionError:
        return False
    try:
        publisher = session.declare_publisher(topics.leader_plan("lab"))
        for _ in range(10):
            publisher.put(encode(message))
            time.sleep(0.05)
    finally:
        session.close()
    return True


def test_a_session_without_a_valid_certificate_cannot_inject_a_plan(tmp_path):
    fleet_ca, rogue_ca = make_ca(tmp_path, "fleet-ca"), make_ca(tmp_path, "rogue-ca")
    port = free_port()
    follower = open_session(
        SessionSettings(
            listen=(f"tls/127.0.0.1:{port}",),
            tls=TlsSettings(fleet_ca[2], *make_certificate(tmp_path, fleet_ca, "follower")),
        )
    )
    try:
        receiver = Receiver(follower, topics.leader_plan("lab"), LeaderPlan, "lab")
        endpoint = f"tls/127.0.0.1:{port}"
        rogue_certificate = make_certificate(tmp_path, rogue_ca, "rogue")
        attackers = {
            # trusts the fleet CA, so it could verify the follower, but has no fleet certificate
            "rogue certificate": TlsSettings(fleet_ca[2], *rogue_certificate),
            "rogue CA": TlsSettings(rogue_ca[2], *rogue_certificate),
        }
        for seq, (name, tls) in enumerate(attackers.items(), start=10):
            publish_from(endpoint, tls, plan(seq, 99.0))
            assert receiver.accepted == 0, f"{name} injected a plan"
        publish_from(f"tcp/127.0.0.1:{port}", None, plan(20, 99.0))  # no TLS at all
        assert receiver.accepted == 0
        # A fleet member with a certificate from the fleet CA gets through.
        leader_tls = TlsSettings(fleet_ca[2], *make_certificate(tmp_path, fleet_ca, "leader"))
        assert publish_from(endpoint, leader_tls, plan(30, 1.0))
        assert receiver.accepted >= 1
        message, _ = receiver.latest()
        assert message.s == pytest.approx(1.0) and message.seq == 30
        receiver.close()
    finally:
        follower.close()


def test_missing_certificate_files_are_reported(tmp_path):
    with pytest.raises(ValueError, match="TLS ca file not found"):
        SessionSettings(
            listen=("tls/127.0.0.1:7447",), tls=TlsSettings(tmp_path / "ca.pem", tmp_path / "c", tmp_path / "k")
        )
