"""Wire messages of the fleet, their compact encoding and their validation.

Every message carries the envelope: the schema version, the fleet, its sender's id, the sender's
*incarnation* (a random number drawn at process start: order is kept per sender and
incarnation, and a restarted sender is recognized as one), a sequence number and a fleet-clock
stamp [s]. :class:`comms.publisher.Publisher` fills it. Encoding: msgpack through ``msgspec``,
with each message a tagged array (no field names on the wire). msgspec decodes straight into
typed structs and rejects wrong types and shapes in compiled code; this module then checks what
types cannot say (version, finite numbers in plausible ranges, δ ≥ 1 ms, array sizes). What
depends on the receiver (who may send what, fleet-clock age, the fleet's own limits) is checked
where the message is used.

``decode(payload)`` returns a valid message or raises :class:`InvalidMessage`, nothing else,
whatever the bytes: receivers count and drop what fails, and nothing raises into the control loop.

Units: SI (m, s, rad, m/s); poses are (x, y, θ) in the world frame.
"""

from __future__ import annotations

import math
import secrets
from typing import Union

import msgspec

# 2: the envelope carries the sender's incarnation; 3: latches and their acknowledgements; 4: a
# state says whether its robot ran in this incarnation; 5: a state says whether its clock is
# synchronized, why a command holds it and its supply voltage, and a command may carry a pose;
# 6: a command may carry a body velocity (an operator driving a held robot).
SCHEMA_VERSION = 7
ROLE_NAMES = ("leader", "follower")  # RobotState.role; robot_agent.formation.roles has a class for each


def role_of(robot_id: int) -> str:
    """The role robot ``robot_id`` has in every formation: robot 0 leads, the others follow."""
    return ROLE_NAMES[0] if robot_id == 0 else ROLE_NAMES[1]


MAX_PAYLOAD_BYTES = 8192
MAX_HORIZON = 200
MAX_PATH_RATE = 10.0  # m/s; a plan beyond this is corrupt, not fast
MIN_STEP = 0.001  # s, the smallest plausible sampling period δ
MAX_STEP = 1.0  # s, the largest plausible sampling period δ
MAX_TIME = 1e10  # s: fleet-clock stamps and clock readings lie in [0, MAX_TIME] (317 years)
MAX_ARC = 1e7  # m: a leader's cumulative arc length s lies in ±MAX_ARC (it may start just behind 0)
MAX_COORDINATE = 1e4  # m: poses lie within ±10 km of the field's origin
MAX_ROBOT_ID = 255
MAX_INCARNATION = 2**63 - 1
MAX_LATCH = 2**31 - 1
COMMAND_ACTIONS = ("stop", "resume", "emergency_stop", "place", "drive", "home")
MOTIONS = ("", "drive", "home")  # RobotState.motion: none, or robot_agent.control.manual's two
MAX_DRIVE_SPEED = 2.0  # m/s: a drive command's |u|, |v| beyond this is corrupt (the robot bounds it far lower)
MAX_DRIVE_YAW_RATE = 10.0  # rad/s: the same for its |ω|
MAX_REASON = 200  # characters of RobotState.held_for
MAX_VOLTAGE = 200.0  # V: a supply voltage beyond this is corrupt
ALL_ROBOTS = -1


class InvalidMessage(ValueError):
    """A payload that is not a valid message of this schema; ``str()`` says why in one line."""


class OversizedMessage(InvalidMessage):
    """A payload longer than any message of this schema (refused before it is read)."""


def new_incarnation() -> int:
    """A random incarnation in 1 .. 2^63 - 1, drawn once per process start."""
    return 1 + secrets.randbelow(MAX_INCARNATION)


class LeaderPlan(msgspec.Struct, tag="plan", array_like=True, frozen=True):
    """What the leader broadcasts every cycle (paper, section IV-A).

    Attributes:
        version, fleet, sender, incarnation, seq, stamp: the envelope (stamp on the fleet clock [s]).
        s: the virtual vehicle's cumulative arc length s_k at ``stamp`` [m].
        s_dot: the optimal ṡ_k|k … ṡ_k+N-1|k [m/s], one per step of length ``dt``.
        dt: the leader's sampling period δ_k [s], the step of ``s_dot``.
        pose: the leader's pose estimate (x, y, θ).
        formation_version: the version of the formation file the leader uses.
    """

    version: int
    fleet: str
    sender: int
    incarnation: int
    seq: int
    stamp: float
    s: float
    s_dot: list[float]
    dt: float
    pose: tuple[float, float, float]
    formation_version: int


class RobotState(msgspec.Struct, tag="state", array_like=True, frozen=True):
    """Telemetry of one robot, every cycle.

    Attributes:
        role: "leader" or "follower".
        pose: pose estimate (x, y, θ); reference: its reference pose; errors: (x_e, y_e, θ_e).
        confidence: localization confidence in [0, 1].
        cycle_ms, solve_ms: the last cycle's duration and NMPC solve time [ms].
        solver_status: the NMPC status; fallbacks: NMPC fallbacks so far.
        safety_state: the safety supervisor's state.
        latch: the number of the newest stop this incarnation took (1, 2, ...; 0: none yet; a
            start held for the operator is stop 1). A resume clears a stop only if it names
            this number: robot_agent.safety.commands.
        ran: this incarnation of the robot has been running (a leader that restarted waits for
            a follower that ran and now waits, as for one it saw run: robot_agent.formation.followers).
        clock_synchronized: its fleet clock is synchronized to the time master (the leader).
        held_for: why a command holds it ("waiting for the start command", "emergency stop",
            ...); empty when none does.
        supply_voltage: its drives' supply (battery) voltage [V]; None when unknown.
        motion: an operator's motion of the held robot under way: "drive", "home" (to its start
            pose or a waypoint), or empty. It stays under way while it pauses (safety_state is then
            not "manual": a slow loop, lost localization) and goes on when the cause has gone.
    """

    version: int
    fleet: str
    sender: int
    incarnation: int
    seq: int
    stamp: float
    role: str
    pose: tuple[float, float, float]
    reference: tuple[float, float, float]
    errors: tuple[float, float, float]
    confidence: float
    cycle_ms: float
    solve_ms: float
    solver_status: str
    fallbacks: int
    safety_state: str
    latch: int = 0
    ran: bool = False
    clock_synchronized: bool = True
    held_for: str = ""
    supply_voltage: float | None = None
    motion: str = ""


class Acknowledgement(msgspec.Struct, array_like=True, frozen=True):
    """A resume's word that its operator saw ``robot``'s state: that incarnation, that latch."""

    robot: int
    incarnation: int
    latch: int


class Command(msgspec.Struct, tag="cmd", array_like=True, frozen=True):
    """An operator command: stop, resume, emergency stop or place, for one robot or all (target -1).

    ``stamp`` is the sender's fleet time when it sent the command: robots ignore a stop or a
    resume that is too old. An emergency stop is never ignored for its age or order. A resume
    names in ``acknowledges`` the latch of each robot it resumes, as that robot's state showed
    it to the operator; a robot whose newest stop it does not name stays stopped, whatever the
    clocks say. A place tells one held robot the ``pose`` it stands at (x, y [m], θ [rad], field
    frame), as an operator measured it. A drive moves one held robot at the ``velocity`` (u, v
    [m/s], ω [rad/s], body frame) for a moment (robot_agent.control.manual: a dead-man); a home
    sends a held robot to its formation start pose, which it knows, or with a ``pose`` to that
    waypoint on its way there."""

    version: int
    fleet: str
    sender: int
    incarnation: int
    seq: int
    stamp: float
    action: str
    target: int
    acknowledges: tuple[Acknowledgement, ...] = ()
    pose: tuple[float, float, float] | None = None
    velocity: tuple[float, float, float] | None = None


class ClockRequest(msgspec.Struct, tag="clock?", array_like=True, frozen=True):
    """A clock query: t1 is the client's local send time [s]."""

    version: int
    fleet: str
    sender: int
    incarnation: int
    seq: int
    t1: float


class ClockReply(msgspec.Struct, tag="clock!", array_like=True, frozen=True):
    """The time master's answer: t1 echoed, t2 receive and t3 send times on the fleet clock [s]."""

    version: int
    fleet: str
    sender: int
    incarnation: int
    seq: int
    t1: float
    t2: float
    t3: float


Message = Union[LeaderPlan, RobotState, Command, ClockRequest, ClockReply]  # noqa: UP007 — msgspec wants a Union

_ENCODER = msgspec.msgpack.Encoder()
_DECODER = msgspec.msgpack.Decoder(Message)


def encode(message: Message) -> bytes:
    """The message as bytes (validated first: an invalid message is never sent)."""
    _validate(message)
    return _ENCODER.encode(message)


def decode(payload: bytes) -> Message:
    """A valid message from ``payload``, or :class:`InvalidMessage` saying why."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise InvalidMessage(f"payload is {type(payload).__name__}, not bytes")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise OversizedMessage(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        message = _DECODER.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise InvalidMessage(f"malformed: {exc}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:  # defensive: never anything else
        raise InvalidMessage(f"malformed: {exc}") from None
    _validate(message)
    return message


def decode_received(payload) -> Message:
    """:func:`decode` of a received Zenoh payload (anything with ``len`` and ``to_bytes()``): its
    length is checked before it is copied out of Zenoh's buffer."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise OversizedMessage(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    return decode(payload.to_bytes())


def _finite(name: str, *values: float) -> None:
    for value in values:
        if not math.isfinite(value):
            raise InvalidMessage(f"{name} is not finite ({value})")


def _within(name: str, low: float, high: float, *values: float) -> None:
    for value in values:
        if not low <= value <= high:  # also False for NaN
            raise InvalidMessage(f"{name} {value} outside [{low:g}, {high:g}]")


def _validate(message: Message) -> None:
    if message.version != SCHEMA_VERSION:
        raise InvalidMessage(f"schema version {message.version}, this program speaks {SCHEMA_VERSION}")
    if not message.fleet or len(message.fleet) > 64:
        raise InvalidMessage("fleet name empty or longer than 64 characters")
    if not 0 <= message.sender <= MAX_ROBOT_ID:
        raise InvalidMessage(f"sender id {message.sender} outside 0..{MAX_ROBOT_ID}")
    if not 0 <= message.seq < 2**63:
        raise InvalidMessage(f"sequence number {message.seq} outside 0..2^63")
    if not 1 <= message.incarnation <= MAX_INCARNATION:
        raise InvalidMessage(f"incarnation {message.incarnation} outside 1..2^63-1")
    if isinstance(message, LeaderPlan | RobotState | Command):
        _within("stamp", 0.0, MAX_TIME, message.stamp)
    if isinstance(message, LeaderPlan):
        _within("s", -MAX_ARC, MAX_ARC, message.s)
        _within("pose", -MAX_COORDINATE, MAX_COORDINATE, *message.pose[:2])
        _finite("pose", message.pose[2])
        _finite("s_dot", *message.s_dot)
        _finite("dt", message.dt)
        if not 1 <= len(message.s_dot) <= MAX_HORIZON:
            raise InvalidMessage(f"s_dot has {len(message.s_dot)} entries, expected 1..{MAX_HORIZON}")
        if not MIN_STEP <= message.dt <= MAX_STEP:
            raise InvalidMessage(f"dt = {message.dt} s outside [{MIN_STEP}, {MAX_STEP}]")
        if any(not 0.0 <= value <= MAX_PATH_RATE for value in message.s_dot):
            raise InvalidMessage(f"s_dot outside [0, {MAX_PATH_RATE}] m/s")
        if not 0 <= message.formation_version < 2**31:
            raise InvalidMessage(f"formation version {message.formation_version} outside 0..2^31")
    elif isinstance(message, RobotState):
        _within("pose", -MAX_COORDINATE, MAX_COORDINATE, *message.pose[:2], *message.reference[:2])
        _finite("pose", *message.pose, *message.reference, *message.errors)
        _finite("timing", message.cycle_ms, message.solve_ms, message.confidence)
        if message.role not in ROLE_NAMES:
            raise InvalidMessage(f"unknown role {message.role!r}")
        if not 0.0 <= message.confidence <= 1.0:
            raise InvalidMessage(f"confidence {message.confidence} outside [0, 1]")
        if not 0 <= message.latch <= MAX_LATCH:
            raise InvalidMessage(f"latch {message.latch} outside 0..2^31-1")
        if len(message.held_for) > MAX_REASON:
            raise InvalidMessage(f"held_for of {len(message.held_for)} characters, at most {MAX_REASON}")
        if message.supply_voltage is not None:
            _within("supply voltage", 0.0, MAX_VOLTAGE, message.supply_voltage)
        if message.motion not in MOTIONS:
            raise InvalidMessage(f"unknown motion {message.motion!r}")
    elif isinstance(message, Command):
        if message.action not in COMMAND_ACTIONS:
            raise InvalidMessage(f"unknown command {message.action!r}")
        if not (message.target == ALL_ROBOTS or 0 <= message.target <= MAX_ROBOT_ID):
            raise InvalidMessage(f"command target {message.target} is neither -1 (all) nor a robot id")
        if len(message.acknowledges) > MAX_ROBOT_ID + 1:
            raise InvalidMessage(f"{len(message.acknowledges)} acknowledgements, at most {MAX_ROBOT_ID + 1}")
        for ack in message.acknowledges:
            if not 0 <= ack.robot <= MAX_ROBOT_ID or not 1 <= ack.incarnation <= MAX_INCARNATION:
                raise InvalidMessage(f"acknowledgement of robot {ack.robot}, incarnation {ack.incarnation}")
            if not 0 <= ack.latch <= MAX_LATCH:
                raise InvalidMessage(f"acknowledged latch {ack.latch} outside 0..2^31-1")
        if message.action == "place" and message.pose is None:
            raise InvalidMessage("a place command carries a pose")
        if message.pose is not None and message.action not in ("place", "home"):
            raise InvalidMessage("only a place command and a home command (its waypoint) carry a pose")
        if message.pose is not None:
            if message.target == ALL_ROBOTS:
                raise InvalidMessage(f"a {message.action} command with a pose is for one robot, not all")
            _within("pose", -MAX_COORDINATE, MAX_COORDINATE, *message.pose[:2])
            _finite("pose", message.pose[2])
        if (message.action == "drive") != (message.velocity is not None):
            raise InvalidMessage("a drive command carries a velocity, and only a drive command does")
        if message.velocity is not None:
            if message.target == ALL_ROBOTS:
                raise InvalidMessage("a drive command is for one robot, not all")
            _within("velocity", -MAX_DRIVE_SPEED, MAX_DRIVE_SPEED, *message.velocity[:2])
            _within("yaw rate", -MAX_DRIVE_YAW_RATE, MAX_DRIVE_YAW_RATE, message.velocity[2])
    elif isinstance(message, ClockReply):
        _within("clock", 0.0, MAX_TIME, message.t1, message.t2, message.t3)
    elif isinstance(message, ClockRequest):
        _within("clock", 0.0, MAX_TIME, message.t1)
