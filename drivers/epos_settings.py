"""The EPOS4's settings: the driver's options, what bring-up writes, and the check of what the
drive keeps itself (step 2 of :mod:`drivers.epos`'s bring-up), on maxon's objects beside the
standard ones (:mod:`drivers.cia402_settings` is the same for any CiA 402 drive).

Pure: the writes are a table of (index, subindex, value), the check reads through the callable
it is given, so both are tested without a bus, and the writes against maxon's own dictionary.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from drivers import cia402
from drivers.cia402_settings import DriveOptions, ramp_problem, serial_problem
from drivers.epos_pdo import pdo_writes

DEFAULT_DCF = Path(__file__).resolve().parent / "data" / "epos4_50_15_node1.dcf"
"""The EPOS4 object dictionary published by maxon (BSD-3, see drivers/data/LICENSE.epos4-dcf)."""


@dataclass(frozen=True)
class EposOptions(DriveOptions):
    """The options of :class:`drivers.cia402_settings.DriveOptions` (every one has a default
    here): the drives' dictionary is maxon's DCF unless the robot file names another, and the
    velocity unit is rpm, which the bring-up checks in 0x60A9."""

    dcf: Path | None = DEFAULT_DCF

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.velocity_unit != "rpm":
            raise ValueError(f"the EPOS4 backend works in rpm (0x60A9), not velocity_unit {self.velocity_unit!r}")


def configuration(options: EposOptions, position: int = 0) -> list[tuple[int, int, int]]:
    """(index, subindex, value) of every SDO write of the bring-up of the drive at ``position`` in
    wheel order (its gear ratio sets the rpm of the limits), in order.

    The same table drives :meth:`drivers.epos.EposBank.start` and the test that checks each object against the
    real EPOS4 dictionary (exists, writable, value fits the type). PDO COB-IDs are
    node-relative (the node id is added per drive).
    """
    o = options
    rpm_per_rad_s = o.rpm_per_wheel_rad_s(position)
    writes = [
        (cia402.MODES_OF_OPERATION, 0, cia402.PROFILE_VELOCITY_MODE),
        (cia402.MAX_PROFILE_VELOCITY, 0, math.ceil(o.max_wheel_speed * rpm_per_rad_s)),
        (cia402.PROFILE_ACCELERATION, 0, round(o.acceleration * rpm_per_rad_s)),
        (cia402.PROFILE_DECELERATION, 0, round(o.acceleration * rpm_per_rad_s)),
        (cia402.QUICK_STOP_DECELERATION, 0, round(o.quick_stop_deceleration * rpm_per_rad_s)),
        (cia402.QUICK_STOP_OPTION, 0, cia402.QUICK_STOP_AND_HOLD),
        (cia402.ABORT_CONNECTION_OPTION, 0, cia402.ABORT_CONNECTION_QUICK_STOP),
        (cia402.ERROR_BEHAVIOUR, 1, cia402.COMMUNICATION_ERROR_PRE_OPERATIONAL),
        (cia402.PRODUCER_HEARTBEAT, 0, o.drive_heartbeat_ms),
        (cia402.CONSUMER_HEARTBEAT, 1, (o.host_id << 16) | o.consumer_timeout_ms),
    ]
    return writes + pdo_writes()


def settings_problem(
    options: EposOptions, read: Callable[[int, int], int], position: int, configuration: list[tuple[int, int, int]]
) -> str | None:
    """The first of a drive's own settings that does not fit the configuration, in one line
    (None: all fit). ``read(index, subindex)`` reads the drive's object (and raises when it does
    not answer); ``position`` is the drive's place in wheel order (for its serial number)."""
    o = options
    problem = None
    unit = read(cia402.SI_UNIT_VELOCITY, 0)
    resolution = read(cia402.AXIS_CONFIGURATION, 5)
    numerator, denominator = read(cia402.GEAR_CONFIGURATION, 1), read(cia402.GEAR_CONFIGURATION, 2)
    writes = {(index, sub): value for index, sub, value in configuration}
    profile = writes[(cia402.MAX_PROFILE_VELOCITY, 0)]
    limits = [
        (cia402.MAX_MOTOR_SPEED, 0, "0x6080 max motor speed"),
        (cia402.AXIS_CONFIGURATION, 6, "0x3000:06 max system speed"),
    ]
    if unit != cia402.RPM_UNIT:
        problem = f"0x60A9 SI unit velocity is 0x{unit:08X}; the driver needs 0x{cia402.RPM_UNIT:08X} (rpm)"
    elif resolution != o.gearing.encoder_counts[position]:
        problem = (
            f"0x3000:05 main sensor resolution is {resolution} increments per turn; the robot file says "
            f"encoder_counts_per_turn = {o.gearing.encoder_counts[position]}"
        )
    elif numerator != denominator:
        problem = (
            f"0x3003 gear reduction is {numerator}:{denominator} in the drive; the driver applies the robot "
            f"file's gear_ratio itself and needs 1:1 there"
        )
    for index, sub, name in limits:
        value = read(index, sub)
        if problem is None and profile > value:
            problem = (
                f"{name} is {value} rpm, below the configured 0x607F max profile velocity {profile} rpm "
                f"(max_wheel_speed {o.max_wheel_speed:g} rad/s)"
            )
    ramps = ramp_problem(read, writes, "rpm/s")
    if problem is None:
        problem = ramps
    return problem if problem is not None else serial_problem(o, read, position)
