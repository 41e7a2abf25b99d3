"""Wire messages: round trips, every rejection reason, and fuzzing (only InvalidMessage escapes)."""

from __future__ import annotations

import contextlib
import math

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms import topics
from comms.messages import (
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    ClockReply,
    ClockRequest,
    Command,
    InvalidMessage,
    LeaderPlan,
    RobotState,
    decode,
    encode,
)
from comms.receiver import Receiver


def plan(**changes) -> LeaderPlan:
    fields = dict(
        version=SCHEMA_VERSION,
        fleet="lab",
        sender=0,
        seq=7,
        stamp=12.5,
        s=3.25,
        s_dot=[0.4] * 20,
        dt=0.05,
        pose=(1.0, -0.5, 0.3),
        formation_version=1,
    )
    fields.update(changes)
    return LeaderPlan(**fields)


def state(**changes) -> RobotState:
    fields = dict(
        version=SCHEMA_VERSION,
        fleet="lab",
        sender=2,
        seq=1,
        stamp=1.0,
        role="follower",
        pose=(0.0, 0.0, 0.0),
        reference=(0.1, 0.0, 0.0),
        errors=(0.1, 0.0, 0.0),
        confidence=0.9,
        cycle_ms=8.0,
        solve_ms=0.7,
        solver_status="optimal",
        fallbacks=0,
        safety_state="running",
    )
    fields.update(changes)
    return RobotState(**fields)


MESSAGES = [
    plan(),
    state(),
    Command(SCHEMA_VERSION, "lab", 9, 3, 4.0, "emergency_stop", -1),
    ClockRequest(SCHEMA_VERSION, "lab", 1, 5, 100.25),
    ClockReply(SCHEMA_VERSION, "lab", 0, 5, 100.25, 100.5, 100.5001),
]


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: type(m).__name__)
def test_round_trip(message):
    payload = encode(message)
    assert decode(payload) == message
    assert len(payload) < 400  # compact: no field names on the wire


def raw(message) -> bytes:
    """Encoded without validation, as a broken or hostile sender would."""
    return msgspec.msgpack.encode(message)


@pytest.mark.parametrize(
    "payload, reason",
    [
        (raw(plan(version=2)), "schema version 2"),
        (raw(plan(stamp=math.nan)), "stamp is not finite"),
        (raw(plan(s_dot=[0.4, math.inf])), "s_dot is not finite"),
        (raw(plan(dt=0.0)), "dt = 0.0 s outside"),
        (raw(plan(dt=-0.05)), "dt = -0.05 s outside"),
        (raw(plan(s_dot=[])), "s_dot has 0 entries"),
        (raw(plan(s_dot=[0.4] * 201)), "s_dot has 201 entries"),
        (raw(plan(s_dot=[-0.1])), "s_dot outside"),
        (raw(plan(sender=300)), "sender id 300"),
        (raw(plan(fleet="")), "fleet name empty"),
        (raw(state(role="boss")), "unknown role"),
        (raw(state(confidence=1.5)), "confidence 1.5"),
        (raw(Command(SCHEMA_VERSION, "lab", 9, 3, 4.0, "self_destruct", -1)), "unknown command"),
        (raw(Command(SCHEMA_VERSION, "lab", 9, 3, 4.0, "stop", -5)), "command target -5"),
        (encode(plan())[:-3], "malformed"),
        (encode(plan()) + b"\x00", "malformed"),
        (b"", "malformed"),
        (b"\x93\x01\x02\x03", "malformed"),
        (b"\x00" * (MAX_PAYLOAD_BYTES + 1), "exceeds"),
    ],
)
def test_invalid_payloads_are_rejected_with_a_reason(payload, reason):
    with pytest.raises(InvalidMessage, match=reason.replace("(", r"\(").replace(".", r"\.")):
        decode(payload)


def test_invalid_messages_are_never_sent():
    with pytest.raises(InvalidMessage):
        encode(plan(dt=0.0))


def test_wrong_array_sizes_are_rejected():
    fields = list(msgspec.msgpack.decode(encode(plan())))
    fields[-2] = [1.0, 2.0]  # a pose of two numbers
    with pytest.raises(InvalidMessage, match="malformed"):
        decode(msgspec.msgpack.encode(fields))


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_random_bytes(payload):
    try:
        message = decode(payload)
    except InvalidMessage:
        return
    assert decode(encode(message)) == message  # anything accepted is a valid message


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(MESSAGES), st.integers(min_value=0, max_value=399), st.integers(min_value=0, max_value=7))
def test_fuzz_truncations_and_bit_flips(message, position, bit):
    payload = bytearray(encode(message))
    cut = position % (len(payload) + 1)
    with contextlib.suppress(InvalidMessage):  # anything else escaping fails the test
        decode(bytes(payload[:cut]))
    if cut < len(payload):
        payload[cut] ^= 1 << bit
        with contextlib.suppress(InvalidMessage):
            decode(bytes(payload))


@settings(max_examples=200, deadline=None)
@given(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
)
def test_fuzz_non_finite_fields(stamp, dt, rates):
    try:
        message = decode(raw(plan(stamp=stamp, dt=dt, s_dot=rates)))
    except InvalidMessage:
        return
    assert math.isfinite(message.stamp) and 0 < message.dt <= 1.0 and message.s_dot


def test_receiver_drops_duplicates_out_of_order_other_fleets_and_garbage():
    receiver = Receiver(None, topics.leader_plan("lab"), LeaderPlan, "lab")
    assert receiver.handle(encode(plan(seq=5))) is not None
    assert receiver.handle(encode(plan(seq=5))) is None
    assert receiver.handle(encode(plan(seq=4))) is None
    assert receiver.handle(encode(plan(seq=6, fleet="other"))) is None
    assert receiver.handle(encode(state())) is None
    assert receiver.handle(b"\xff\xff") is None
    assert receiver.handle(encode(plan(seq=9))) is not None
    assert receiver.drops == {"duplicate": 1, "out of order": 1, "other fleet": 1, "wrong type": 1, "invalid": 1}
    message, _ = receiver.latest()
    assert message.seq == 9 and receiver.accepted == 2


def test_topic_names():
    assert topics.leader_plan("lab") == "omni/lab/leader/plan"
    assert topics.clock("lab") == "omni/lab/clock"
    assert topics.robot_state("lab", 2) == "omni/lab/robot/2/state"
    assert topics.robot_state("lab") == "omni/lab/robot/*/state"
    assert topics.command("lab") == "omni/lab/cmd"
    with pytest.raises(ValueError):
        topics.command("lab/../x")
