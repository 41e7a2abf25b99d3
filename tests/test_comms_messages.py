"""Wire messages: round trips, every rejection reason, and fuzzing (only InvalidMessage escapes)."""

from __future__ import annotations

import contextlib
import math
import re

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms import topics
from comms.messages import (
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    Acknowledgement,
    ClockReply,
    ClockRequest,
    Command,
    InvalidMessage,
    LeaderPlan,
    Message,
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
        incarnation=77,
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
        incarnation=88,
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


def command(**changes) -> Command:
    fields = dict(
        version=SCHEMA_VERSION, fleet="lab", sender=9, incarnation=99, seq=3, stamp=4.0, action="emergency_stop",
        target=-1,
    )  # fmt: skip
    fields.update(changes)
    return Command(**fields)


MESSAGES = [
    plan(),
    state(),
    state(latch=3),
    command(),
    command(action="resume", acknowledges=(Acknowledgement(1, 77, 3), Acknowledgement(2, 78, 0))),
    command(action="drive", target=2, velocity=(0.1, -0.2, 0.5)),
    command(action="home", target=1),
    ClockRequest(version=SCHEMA_VERSION, fleet="lab", sender=1, incarnation=11, seq=5, t1=100.25),
    ClockReply(version=SCHEMA_VERSION, fleet="lab", sender=0, incarnation=7, seq=5, t1=100.25, t2=100.5, t3=100.5001),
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
        (raw(state(latch=-1)), "latch -1 outside"),
        (raw(command(acknowledges=(Acknowledgement(300, 1, 1),))), "acknowledgement of robot 300"),
        (raw(command(acknowledges=(Acknowledgement(1, 0, 1),))), "acknowledgement of robot 1, incarnation 0"),
        (raw(command(acknowledges=(Acknowledgement(1, 1, 2**31),))), "acknowledged latch 2147483648 outside"),
        (raw(command(acknowledges=(Acknowledgement(1, 1, 1),) * 257)), "257 acknowledgements, at most 256"),
        (raw(plan(version=1)), "schema version 1"),
        (raw(plan(stamp=math.nan)), "stamp nan outside"),
        (raw(plan(stamp=-1e300)), "stamp -1e+300 outside"),
        (raw(plan(stamp=1e300)), "stamp 1e+300 outside"),
        (raw(plan(s=1e300)), "s 1e+300 outside"),
        (raw(plan(s=-1e300)), "s -1e+300 outside"),
        (raw(plan(pose=(1e9, 0.0, 0.0))), "pose 1000000000.0 outside"),
        (raw(plan(incarnation=0)), "incarnation 0 outside"),
        (raw(plan(formation_version=-1)), "formation version -1"),
        (raw(plan(s_dot=[0.4, math.inf])), "s_dot is not finite"),
        (raw(plan(dt=0.0)), "dt = 0.0 s outside"),
        (raw(plan(dt=1e-30)), "dt = 1e-30 s outside"),
        (raw(plan(dt=-0.05)), "dt = -0.05 s outside"),
        (raw(plan(s_dot=[])), "s_dot has 0 entries"),
        (raw(plan(s_dot=[0.4] * 201)), "s_dot has 201 entries"),
        (raw(plan(s_dot=[-0.1])), "s_dot outside"),
        (raw(plan(sender=300)), "sender id 300"),
        (raw(plan(fleet="")), "fleet name empty"),
        (raw(state(role="boss")), "unknown role"),
        (raw(state(confidence=1.5)), "confidence 1.5"),
        (raw(state(motion="dance")), "unknown motion 'dance'"),
        (raw(command(action="self_destruct")), "unknown command"),
        (raw(command(action="stop", target=-5)), "command target -5"),
        (raw(command(stamp=math.inf)), "stamp inf outside"),
        (raw(command(action="drive", target=1)), "a drive command carries a velocity"),
        (raw(command(action="stop", target=1, velocity=(0.0, 0.0, 0.0))), "only a drive command does"),
        (raw(command(action="drive", velocity=(0.1, 0.0, 0.0))), "a drive command is for one robot"),
        (raw(command(action="drive", target=1, velocity=(math.nan, 0.0, 0.0))), "velocity nan outside"),
        (raw(command(action="drive", target=1, velocity=(0.0, 0.0, 50.0))), "yaw rate 50.0 outside"),
        (encode(plan())[:-3], "malformed"),
        (encode(plan()) + b"\x00", "malformed"),
        (b"", "malformed"),
        (b"\x93\x01\x02\x03", "malformed"),
        (b"\x00" * (MAX_PAYLOAD_BYTES + 1), "exceeds"),
    ],
)
def test_invalid_payloads_are_rejected_with_a_reason(payload, reason):
    with pytest.raises(InvalidMessage, match=re.escape(reason)):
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
    assert 0.0 <= message.stamp <= 1e10 and 0.001 <= message.dt <= 1.0 and message.s_dot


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


def test_order_is_kept_per_incarnation_and_a_restarted_sender_is_heard_at_once():
    receiver = Receiver(None, topics.leader_plan("lab"), LeaderPlan, "lab")
    assert receiver.handle(encode(plan(incarnation=1, seq=1000))) is not None
    assert receiver.handle(encode(plan(incarnation=2, seq=1))) is not None  # restarted: seq from 1 again
    assert receiver.restarts == 1
    assert receiver.handle(encode(plan(incarnation=2, seq=1))) is None  # its own order
    assert receiver.handle(encode(plan(incarnation=1, seq=999))) is None
    # Which incarnation is the leader is the consumer's call (robot_agent.formation.reference retires the old).
    assert receiver.handle(encode(plan(incarnation=1, seq=1001))) is not None


def test_a_receiver_takes_only_its_senders_and_unordered_messages_skip_the_order():
    receiver = Receiver(None, topics.leader_plan("lab"), LeaderPlan, "lab", senders={0})
    assert receiver.handle(encode(plan(sender=3))) is None
    assert receiver.drops["sender not allowed"] == 1
    stops = Receiver(None, topics.emergency_stop("lab"), Command, "lab", unordered=lambda _: True)
    assert stops.handle(encode(command(seq=2**63 - 1))) is not None  # a poisoned seq ...
    assert stops.handle(encode(command(seq=1))) is not None  # ... does not hide the next emergency stop
    assert stops.handle(encode(command(seq=1))) is not None


def test_topic_names():
    assert topics.leader_plan("lab") == "omni/lab/leader/plan"
    assert topics.clock("lab") == "omni/lab/clock"
    assert topics.robot_state("lab", 2) == "omni/lab/robot/2/state"
    assert topics.robot_state("lab") == "omni/lab/robot/*/state"
    assert topics.command("lab") == "omni/lab/cmd/operator"
    assert topics.emergency_stop("lab") == "omni/lab/cmd/estop"
    assert topics.alive("lab", 3) == "omni/lab/alive/3" and topics.robot_of("omni/lab/alive/3") == 3
    with pytest.raises(ValueError):
        topics.command("lab/../x")


def test_a_message_its_consumer_refuses_does_not_advance_the_senders_order():
    """A plan with the live incarnation and seq 2^63 - 1 that the follower refuses (from the
    future, say) would otherwise make every later live plan "out of order"."""
    refused = {2**63 - 1}
    receiver = Receiver(
        None, topics.leader_plan("lab"), LeaderPlan, "lab",
        on_message=lambda message: "refused" if message.seq in refused else None,
    )  # fmt: skip
    assert receiver.handle(encode(plan(seq=5))) is not None
    assert receiver.handle(encode(plan(seq=2**63 - 1))) is None
    assert receiver.drops["refused by its consumer"] == 1
    assert receiver.handle(encode(plan(seq=6))) is not None
    assert receiver.handle(encode(plan(seq=6))) is None  # taken ones still count for the order


# -- the wire layout: a change of it is a new SCHEMA_VERSION -----------------------------------------

# The bytes of one fixed message of each kind, at the schema version they were recorded for. A
# message whose fields change (added, removed, reordered, retyped) encodes differently: robots of
# the old and the new layout would then misread each other unless the version says they differ.
WIRE_BYTES = {
    4: {
        "LeaderPlan": "9ca4706c616e04a36c6162000703cb4029000000000000cb3ff400000000000092cb3fd999999999999acb3fd8000000"
        "000000cb3fa999999999999a93cb3fe0000000000000cbbfd0000000000000cb3ff000000000000002",
        "RobotState": "dc0013a5737461746504a36c6162020804cb4029000000000000a8666f6c6c6f77657293cb3fe0000000000000cbbfd"
        "0000000000000cb3ff000000000000093cb3fe0000000000000cbbfd0000000000000cb3ff000000000000093cb00000000000000"
        "00cb3fc0000000000000cb0000000000000000cb3fe8000000000000cb4020000000000000cb3fe0000000000000a76f7074696d61"
        "6c01a772756e6e696e6702c3",
        "Command": "9aa3636d6404a36c6162ccc80905cb4029000000000000a6726573756d65ff9193020802",
        "ClockRequest": "97a6636c6f636b3f04a36c6162010a06cb400c000000000000",
        "ClockReply": "99a6636c6f636b2104a36c6162000706cb400c000000000000cb4028800000000000cb4029000000000000",
    },
    5: {
        "LeaderPlan": "9ca4706c616e05a36c6162000703cb4029000000000000cb3ff400000000000092cb3fd999999999999acb3fd8000000"
        "000000cb3fa999999999999a93cb3fe0000000000000cbbfd0000000000000cb3ff000000000000002",
        "RobotState": "dc0016a5737461746505a36c6162020804cb4029000000000000a8666f6c6c6f77657293cb3fe0000000000000cbbfd"
        "0000000000000cb3ff000000000000093cb3fe0000000000000cbbfd0000000000000cb3ff000000000000093cb00000000000000"
        "00cb3fc0000000000000cb0000000000000000cb3fe8000000000000cb4020000000000000cb3fe0000000000000a76f7074696d61"
        "6c01a772756e6e696e6702c3c2ae656d657267656e63792073746f70cb4038800000000000",
        "Command": "9ba3636d6405a36c6162ccc80905cb4029000000000000a6726573756d65ff9193020802c0",
        "ClockRequest": "97a6636c6f636b3f05a36c6162010a06cb400c000000000000",
        "ClockReply": "99a6636c6f636b2105a36c6162000706cb400c000000000000cb4028800000000000cb4029000000000000",
    },
    6: {
        "LeaderPlan": "9ca4706c616e06a36c6162000703cb4029000000000000cb3ff400000000000092cb3fd999999999999acb3fd8000000"
        "000000cb3fa999999999999a93cb3fe0000000000000cbbfd0000000000000cb3ff000000000000002",
        "RobotState": "dc0016a5737461746506a36c6162020804cb4029000000000000a8666f6c6c6f77657293cb3fe0000000000000cbbfd"
        "0000000000000cb3ff000000000000093cb3fe0000000000000cbbfd0000000000000cb3ff000000000000093cb00000000000000"
        "00cb3fc0000000000000cb0000000000000000cb3fe8000000000000cb4020000000000000cb3fe0000000000000a76f7074696d61"
        "6c01a772756e6e696e6702c3c2ae656d657267656e63792073746f70cb4038800000000000",
        "Command": "9ca3636d6406a36c6162ccc80905cb4029000000000000a6726573756d65ff9193020802c0c0",
        "ClockRequest": "97a6636c6f636b3f06a36c6162010a06cb400c000000000000",
        "ClockReply": "99a6636c6f636b2106a36c6162000706cb400c000000000000cb4028800000000000cb4029000000000000",
    },
    7: {
        "LeaderPlan": "9ca4706c616e07a36c6162000703cb4029000000000000cb3ff400000000000092cb3fd999999999999acb3fd8000000"
        "000000cb3fa999999999999a93cb3fe0000000000000cbbfd0000000000000cb3ff000000000000002",
        "RobotState": "dc0017a5737461746507a36c6162020804cb4029000000000000a8666f6c6c6f77657293cb3fe0000000000000cbbfd0"
        "000000000000cb3ff000000000000093cb3fe0000000000000cbbfd0000000000000cb3ff000000000000093cb00000000000000"
        "00cb3fc0000000000000cb0000000000000000cb3fe8000000000000cb4020000000000000cb3fe0000000000000a76f7074696d"
        "616c01a772756e6e696e6702c3c2ae656d657267656e63792073746f70cb4038800000000000a4686f6d65",
        "Command": "9ca3636d6407a36c6162ccc80905cb4029000000000000a6726573756d65ff9193020802c0c0",
        "ClockRequest": "97a6636c6f636b3f07a36c6162010a06cb400c000000000000",
        "ClockReply": "99a6636c6f636b2107a36c6162000706cb400c000000000000cb4028800000000000cb4029000000000000",
    },
}


def fixed_messages() -> dict[str, object]:
    """One message of each kind, every field that its helper does not fix given here."""
    v = SCHEMA_VERSION
    return {
        "LeaderPlan": plan(
            incarnation=7, seq=3, s=1.25, s_dot=[0.4, 0.375], pose=(0.5, -0.25, 1.0), formation_version=2
        ),
        "RobotState": state(
            incarnation=8,
            seq=4,
            stamp=12.5,
            pose=(0.5, -0.25, 1.0),
            reference=(0.5, -0.25, 1.0),
            errors=(0.0, 0.125, 0.0),
            confidence=0.75,
            solve_ms=0.5,
            fallbacks=1,
            latch=2,
            ran=True,
            clock_synchronized=False,
            held_for="emergency stop",
            supply_voltage=24.5,
            motion="home",
        ),
        "Command": command(
            sender=200,
            incarnation=9,
            seq=5,
            stamp=12.5,
            action="resume",
            acknowledges=(Acknowledgement(robot=2, incarnation=8, latch=2),),
        ),
        "ClockRequest": ClockRequest(version=v, fleet="lab", sender=1, incarnation=10, seq=6, t1=3.5),
        "ClockReply": ClockReply(version=v, fleet="lab", sender=0, incarnation=7, seq=6, t1=3.5, t2=12.25, t3=12.5),
    }


def test_every_kind_of_message_has_its_bytes_recorded():
    assert set(fixed_messages()) == {kind.__name__ for kind in Message.__args__}


@pytest.mark.parametrize("kind", sorted(WIRE_BYTES[max(WIRE_BYTES)]))
def test_a_message_layout_changes_only_with_a_new_schema_version(kind):
    assert SCHEMA_VERSION in WIRE_BYTES, (
        f"schema version {SCHEMA_VERSION} is new: record its messages' bytes in WIRE_BYTES "
        "(encode(fixed_messages()[kind]).hex())"
    )
    encoded = encode(fixed_messages()[kind]).hex()
    assert encoded == WIRE_BYTES[SCHEMA_VERSION][kind], (
        f"{kind}'s wire layout changed at schema version {SCHEMA_VERSION}: bump comms.messages.SCHEMA_VERSION "
        "(robots of the two layouts must refuse each other), then record the new bytes here"
    )
