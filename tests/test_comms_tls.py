"""With mutual TLS, only fleet members (certificates from the fleet's CA) can deliver a plan."""

from __future__ import annotations

import json
import time

import pytest
from tls_helpers import make_ca, make_certificate
from zenoh_helpers import free_port

from comms import topics
from comms.access_control import fleet_access_control
from comms.messages import SCHEMA_VERSION, LeaderPlan, encode
from comms.receiver import Receiver
from comms.session import SessionError, SessionSettings, TlsSettings, open_session, zenoh_config


def plan(seq: int, s: float) -> LeaderPlan:
    return LeaderPlan(
        version=SCHEMA_VERSION, fleet="lab", sender=0, incarnation=3, seq=seq, stamp=100.0 + seq, s=s,
        s_dot=[0.4] * 20, dt=0.05, pose=(0.0, 0.0, 0.0), formation_version=1,
    )  # fmt: skip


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


def test_the_fleet_access_control_lets_each_member_send_only_what_it_may(tmp_path):
    """A follower's session with the fleet's ACL (keyed on the certificates' common names): a
    follower's certificate cannot deliver a plan or a resume, a station's can resume, anyone's
    emergency stop gets through, and a robot puts only its own state."""
    ca = make_ca(tmp_path, "fleet-ca")
    names = ["omni-1", "omni-2", "omni-3"]
    tls = {name: TlsSettings(ca[2], *make_certificate(tmp_path, ca, name)) for name in [*names, "base"]}
    acl = fleet_access_control("lab", names, ["base"])
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    follower = open_session(SessionSettings(listen=(endpoint,), tls=tls["omni-2"], access_control=acl))
    try:
        heard: dict[str, list[str]] = {}
        subscribers = [
            follower.declare_subscriber(
                key, lambda sample, key=key: heard.setdefault(key, []).append(sample.payload.to_bytes().decode())
            )
            for key in (
                topics.leader_plan("lab"),
                topics.command("lab"),
                topics.emergency_stop("lab"),
                topics.robot_state("lab"),
            )
        ]

        def put_as(name: str, key: str) -> None:
            session = open_session(SessionSettings(connect=(endpoint,), tls=tls[name]))  # no ACL of its own
            try:
                publisher = session.declare_publisher(key)
                time.sleep(0.5)
                for _ in range(5):
                    publisher.put(name.encode())
                    time.sleep(0.05)
                time.sleep(0.2)
            finally:
                session.close()

        put_as("omni-3", topics.leader_plan("lab"))  # a follower posing as the leader
        put_as("omni-3", topics.command("lab"))  # a follower resuming the fleet
        put_as("omni-3", topics.robot_state("lab", 0))  # a follower posing as robot 0
        put_as("omni-3", topics.emergency_stop("lab"))  # anyone may stop everything
        put_as("base", topics.command("lab"))  # the station resumes
        put_as("base", topics.leader_plan("lab"))  # ... but sends no plans
        put_as("omni-1", topics.leader_plan("lab"))  # the leader's plans
        put_as("omni-1", topics.robot_state("lab", 0))  # its own state
        for subscriber in subscribers:
            subscriber.undeclare()
    finally:
        follower.close()
    assert set(heard.get(topics.leader_plan("lab"), [])) == {"omni-1"}
    assert set(heard.get(topics.command("lab"), [])) == {"base"}
    assert set(heard.get(topics.emergency_stop("lab"), [])) == {"omni-3"}
    assert set(heard.get(topics.robot_state("lab"), [])) == {"omni-1"}  # not omni-3's forged state of robot 0


def without_nulls(value):
    """Zenoh's view of a table lists every optional field, absent ones as null."""
    if isinstance(value, dict):
        return {key: without_nulls(item) for key, item in value.items() if item is not None}
    if isinstance(value, list):
        return [without_nulls(item) for item in value]
    return value


def test_the_deployment_files_carry_the_access_control(tmp_path):
    from inventory_helpers import made_files

    from robot_agent.config.robot import load_fleet_config

    folder = made_files(tmp_path)
    fleet = load_fleet_config(folder / "fleet.toml")
    assert fleet.network.robot_names == ("omni-1", "omni-2", "omni-3") and fleet.network.station_names == ("base",)
    router = zenoh_config(SessionSettings(config_file=folder / "zenoh-router.json5"))
    expected = fleet_access_control(fleet.name, fleet.network.robot_names, fleet.network.station_names)
    assert without_nulls(json.loads(router.get_json("access_control"))) == expected
    assert "max_message_size: 65536" in (folder / "zenoh-router.json5").read_text()
