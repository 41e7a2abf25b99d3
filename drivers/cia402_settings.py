"""A CiA 402 drive's settings: the driver's options, what bring-up writes, and the check of what
the drive keeps itself, on the standard objects only (step 2 of :mod:`drivers.cia402_drives`'s
bring-up). :mod:`drivers.epos_settings` is the same for the maxon EPOS4, with its own objects.

Units: CiA 402 leaves a drive's velocity unit to the drive (its factor group, or 0x60A9 where it
has one), so the robot file states it (``[drives] velocity_unit``, :data:`VELOCITY_UNITS`): motor
rpm, or encoder increments per second at the motor. Accelerations are in that unit per second.

Pure: the writes are a table of (index, subindex, value), the check reads through the callable it
is given, so both are tested without a bus, and the writes against the drive's own dictionary.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from canopen import objectdictionary

from drivers import cia402
from drivers.epos_pdo import pdo_writes
from drivers.identifiers import HOST_NODE_ID
from drivers.kinematics import WheelGearing

VELOCITY_UNITS = cia402.VELOCITY_UNITS
"""The velocity units of 0x60FF/0x606C/0x607F the driver converts to, by the robot file's name."""


@dataclass(frozen=True)
class DriveOptions:
    """Everything the driver needs besides the bus; every option but ``dcf`` has a default.

    Attributes:
        gearing: wheel ↔ motor conversions (gear ratio, encoder increments, per-wheel sign).
        max_wheel_speed: wheel speed limit [rad/s], written as 0x607F where the drive has it
            (the driver clips every setpoint to it anyway).
        acceleration: profile acceleration and deceleration of the wheels [rad/s²].
        quick_stop_deceleration: wheel deceleration on a quick stop [rad/s²].
        host_id: the host's node id for its heartbeat (0x700 + host_id).
        host_listen_window: how long a bring-up listens, at the least, for anyone else sending
            the host's heartbeat before it configures the drives [s] (a sender with a longer
            period is caught while commanding: a fault).
        host_heartbeat_period: the shortest time between two host heartbeats [s]; they are sent
            by ``set_wheel_speeds``, so only while the control loop runs.
        drive_heartbeat_ms: the drives' heartbeat period (0x1017) [ms].
        consumer_timeout_ms: how long a drive waits for the host's heartbeat (0x1016) [ms].
        drive_timeout: how long the host waits for a drive's heartbeat [s].
        feedback_timeout: the oldest TxPDO of a drive accepted while commanding [s].
        boot_timeout: wait for boot-up messages and for NMT operational [s].
        state_timeout: wait for each CiA 402 transition, and for standstill [s].
        sdo_timeout: SDO response timeout [s].
        fault_reset_attempts: bounded retries of a drive's fault reset.
        serial_numbers: 0x1018:04 expected of each drive, in node order (None: not checked).
        check_settings: check the drive's own settings at start (step 2 of the bring-up).
            False only for a commissioning tool that reads and reports them itself
            (``omni-calibrate wheels``); the agent always checks.
        dcf: the drives' own object dictionary (EDS or DCF, CiA 306).
        velocity_unit: what the drives count 0x60FF, 0x606C and 0x607F in (:data:`VELOCITY_UNITS`).
    """

    gearing: WheelGearing = field(default_factory=lambda: WheelGearing.uniform(12.0, 2000))
    max_wheel_speed: float = 40.0
    acceleration: float = 100.0
    quick_stop_deceleration: float = 200.0
    host_id: int = HOST_NODE_ID
    host_listen_window: float = 0.3
    host_heartbeat_period: float = 0.05
    drive_heartbeat_ms: int = 100
    consumer_timeout_ms: int = 250
    drive_timeout: float = 0.25
    feedback_timeout: float = 0.25
    boot_timeout: float = 2.0
    state_timeout: float = 1.0
    sdo_timeout: float = 0.5
    fault_reset_attempts: int = 3
    serial_numbers: tuple[int, ...] | None = None
    check_settings: bool = True
    dcf: Path | None = None
    velocity_unit: str = "rpm"

    def __post_init__(self) -> None:
        if self.velocity_unit not in VELOCITY_UNITS:
            raise ValueError(f"velocity_unit {self.velocity_unit!r}: one of {', '.join(VELOCITY_UNITS)}")

    def units_per_rpm(self, position: int) -> float:
        """The drive's velocity units per motor rpm, for the drive at ``position`` in wheel order."""
        if self.velocity_unit == "rpm":
            return 1.0
        return self.gearing.encoder_counts[position] / 60.0

    def rpm_per_wheel_rad_s(self, position: int) -> float:
        """Motor rpm per wheel rad/s of the drive at ``position`` (its gear ratio)."""
        return self.gearing.gear_ratios[position] * 60.0 / (2.0 * math.pi)

    def units_per_wheel_rad_s(self, position: int) -> float:
        """The drive's velocity units per wheel rad/s (its gear ratio and the unit)."""
        return self.rpm_per_wheel_rad_s(position) * self.units_per_rpm(position)


def has_object(dictionary: objectdictionary.ObjectDictionary, index: int, subindex: int = 0) -> bool:
    """Whether the dictionary holds ``index:subindex`` (subindex 0 of a variable)."""
    if index not in dictionary:
        return False
    entry = dictionary[index]
    if isinstance(entry, objectdictionary.ODVariable):
        return subindex == 0
    return subindex in entry.subindices


def configuration(
    options: DriveOptions, position: int, dictionary: objectdictionary.ObjectDictionary
) -> list[tuple[int, int, int]]:
    """(index, subindex, value) of every SDO write of the bring-up of the drive at ``position``,
    in order: the standard objects of :data:`drivers.cia402_requirements.REQUIRED`, and the
    optional 0x607F max profile velocity and 0x1029:01 error behaviour where ``dictionary`` has
    them. PDO COB-IDs are node-relative (the node id is added per drive)."""
    o = options
    per_rad_s = o.units_per_wheel_rad_s(position)
    writes = [(cia402.MODES_OF_OPERATION, 0, cia402.PROFILE_VELOCITY_MODE)]
    if has_object(dictionary, cia402.MAX_PROFILE_VELOCITY):
        writes.append((cia402.MAX_PROFILE_VELOCITY, 0, math.ceil(o.max_wheel_speed * per_rad_s)))
    writes += [
        (cia402.PROFILE_ACCELERATION, 0, round(o.acceleration * per_rad_s)),
        (cia402.PROFILE_DECELERATION, 0, round(o.acceleration * per_rad_s)),
        (cia402.QUICK_STOP_DECELERATION, 0, round(o.quick_stop_deceleration * per_rad_s)),
        (cia402.QUICK_STOP_OPTION, 0, cia402.QUICK_STOP_AND_HOLD),
        (cia402.ABORT_CONNECTION_OPTION, 0, cia402.ABORT_CONNECTION_QUICK_STOP),
    ]
    if has_object(dictionary, cia402.ERROR_BEHAVIOUR, 1):
        writes.append((cia402.ERROR_BEHAVIOUR, 1, cia402.COMMUNICATION_ERROR_PRE_OPERATIONAL))
    writes += [
        (cia402.PRODUCER_HEARTBEAT, 0, o.drive_heartbeat_ms),
        (cia402.CONSUMER_HEARTBEAT, 1, (o.host_id << 16) | o.consumer_timeout_ms),
    ]
    return writes + pdo_writes()


def serial_problem(options: DriveOptions, read: Callable[[int, int], int], position: int) -> str | None:
    """The drive's serial number 0x1018:04 against the robot file's, when it names them."""
    if options.serial_numbers is None:
        return None
    serial, expected = read(cia402.IDENTITY, 4), options.serial_numbers[position]
    if serial == expected:
        return None
    return (
        f"serial number {serial}, the robot file's serial_numbers expect {expected} at this node "
        "(a swapped cable, a wrong node id or a replaced drive?)"
    )


def ramp_problem(read: Callable[[int, int], int], writes: dict[tuple[int, int], int], unit: str) -> str | None:
    """The configured ramps (``writes``: (index, subindex) → value) that exceed the drive's 0x60C5
    max acceleration, in one line naming them (``unit``: the acceleration unit, to print)."""
    acceleration = read(cia402.MAX_ACCELERATION, 0)
    ramps = [
        (cia402.PROFILE_ACCELERATION, "0x6083 profile acceleration"),
        (cia402.PROFILE_DECELERATION, "0x6084 profile deceleration"),
        (cia402.QUICK_STOP_DECELERATION, "0x6085 quick stop deceleration"),
    ]
    too_fast = [f"{name} {writes[(index, 0)]}" for index, name in ramps if writes[(index, 0)] > acceleration]
    if not too_fast:
        return None
    suffix = f" {unit}" if unit else ""
    return f"0x60C5 max acceleration is {acceleration}{suffix}, below the configured {', '.join(too_fast)}{suffix}"


def encoder_resolution(read: Callable[[int, int], int]) -> int | None:
    """Increments per motor turn from 0x608F position encoder resolution (:01 increments per :02
    motor revolutions), None when :02 is 0 or the turns do not divide the increments."""
    increments, revolutions = read(cia402.POSITION_ENCODER_RESOLUTION, 1), read(cia402.POSITION_ENCODER_RESOLUTION, 2)
    if revolutions <= 0 or increments % revolutions:
        return None
    return increments // revolutions


def settings_problem(
    options: DriveOptions,
    read: Callable[[int, int], int],
    position: int,
    configuration: list[tuple[int, int, int]],
    dictionary: objectdictionary.ObjectDictionary,
) -> str | None:
    """The first of a drive's own settings that does not fit the configuration, in one line
    (None: all fit), on the standard objects the drive's ``dictionary`` has: the velocity unit
    0x60A9, the encoder resolution 0x608F, the max motor speed 0x6080 [rpm], the max acceleration
    0x60C5, and the serial number 0x1018:04. ``read(index, subindex)`` reads the drive's object."""
    o = options
    writes = {(index, sub): value for index, sub, value in configuration}
    if has_object(dictionary, cia402.SI_UNIT_VELOCITY):
        unit = read(cia402.SI_UNIT_VELOCITY, 0)
        says_rpm = unit == cia402.RPM_UNIT
        if says_rpm != (o.velocity_unit == "rpm"):
            return (
                f"0x60A9 SI unit velocity is 0x{unit:08X}; the robot file says velocity_unit = "
                f"{o.velocity_unit!r} ({VELOCITY_UNITS[o.velocity_unit]})"
            )
    if has_object(dictionary, cia402.POSITION_ENCODER_RESOLUTION, 2):
        resolution = encoder_resolution(read)
        if resolution != o.gearing.encoder_counts[position]:
            increments = read(cia402.POSITION_ENCODER_RESOLUTION, 1)
            turns = read(cia402.POSITION_ENCODER_RESOLUTION, 2)
            return (
                f"0x608F position encoder resolution is {increments} increments per {turns} motor turns; the "
                f"robot file says encoder_counts_per_turn = {o.gearing.encoder_counts[position]}"
            )
    if has_object(dictionary, cia402.MAX_MOTOR_SPEED):
        limit = read(cia402.MAX_MOTOR_SPEED, 0)
        needed = math.ceil(o.max_wheel_speed * o.rpm_per_wheel_rad_s(position))
        if needed > limit:
            return (
                f"0x6080 max motor speed is {limit} rpm, below the {needed} rpm of max_wheel_speed "
                f"{o.max_wheel_speed:g} rad/s"
            )
    if has_object(dictionary, cia402.MAX_ACCELERATION):
        problem = ramp_problem(read, writes, "")
        if problem is not None:
            return problem
    return serial_problem(o, read, position)
