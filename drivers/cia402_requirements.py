"""What a CiA 402 drive's object dictionary must hold for the driver's safety promises to hold.

A drive is described by its own EDS or DCF (CiA 306). Before the driver talks to a drive it checks
that file against :data:`REQUIRED`: each object the driver writes or maps must exist, be
writable (or readable, or PDO-mappable) as the driver needs it, and each one stands for a promise
of ``docs/safety.md``, which the refusal names. A drive without them is refused in one line,
before anything is sent: where a document cannot confirm that a drive reacts safely without an
object, the safer reading is that it does not.

:data:`OPTIONAL` are used when present (a range limit, the fault's code, the supply voltage) and
their absence only costs a check or a name, which :func:`missing_optional` lists.

Pure: it reads a ``canopen.ObjectDictionary`` and returns text; no bus.
"""

from __future__ import annotations

from dataclasses import dataclass

from canopen import objectdictionary

from drivers import cia402


@dataclass(frozen=True)
class Requirement:
    """One object the driver needs.

    Attributes:
        index, subindex: the object (subindex 0 for a variable).
        name: its CiA 301/402 name.
        access: "w" written by SDO, "r" read by SDO, "rx" mapped into an RxPDO, "tx" into a TxPDO.
        why: what breaks without it (the promise it keeps), in a few words.
    """

    index: int
    subindex: int
    name: str
    access: str
    why: str

    @property
    def address(self) -> str:
        return f"0x{self.index:04X}" if self.subindex == 0 else f"0x{self.index:04X}:{self.subindex:02X}"


REQUIRED: tuple[Requirement, ...] = (
    Requirement(cia402.CONTROLWORD, 0, "controlword", "rx", "the enable sequence, quick stop and fault reset"),
    Requirement(cia402.STATUSWORD, 0, "statusword", "tx", "the drive's state, watched every cycle"),
    Requirement(cia402.MODES_OF_OPERATION, 0, "modes of operation", "w", "profile velocity mode"),
    Requirement(cia402.TARGET_VELOCITY, 0, "target velocity", "rx", "the setpoint, zeroed before any enable"),
    Requirement(cia402.VELOCITY_ACTUAL, 0, "velocity actual value", "tx", "odometry and the standstill check"),
    Requirement(cia402.POSITION_ACTUAL, 0, "position actual value", "tx", "odometry"),
    Requirement(cia402.PROFILE_ACCELERATION, 0, "profile acceleration", "w", "the wheels' ramp"),
    Requirement(cia402.PROFILE_DECELERATION, 0, "profile deceleration", "w", "the wheels' ramp"),
    Requirement(cia402.QUICK_STOP_DECELERATION, 0, "quick stop deceleration", "w", "a quick stop's ramp"),
    Requirement(
        cia402.QUICK_STOP_OPTION, 0, "quick stop option code", "w", "a quick stop that holds the wheels at zero"
    ),
    Requirement(
        cia402.ABORT_CONNECTION_OPTION,
        0,
        "abort connection option code",
        "w",
        "a drive that loses the host's heartbeat quick-stops instead of keeping its last 0x60FF",
    ),
    Requirement(cia402.PRODUCER_HEARTBEAT, 0, "producer heartbeat time", "w", "the host's watch on each drive"),
    Requirement(
        cia402.CONSUMER_HEARTBEAT, 1, "consumer heartbeat time", "w", "the drive's watch on the host's heartbeat"
    ),
    Requirement(cia402.IDENTITY, 1, "vendor-ID", "r", "naming the drive"),
    Requirement(cia402.RPDO_PARAMETERS, 1, "RPDO1 COB-ID", "w", "the setpoints by RxPDO"),
    Requirement(cia402.RPDO_MAPPING, 0, "RPDO1 mapping", "w", "the setpoints by RxPDO"),
    Requirement(cia402.TPDO_PARAMETERS, 1, "TPDO1 COB-ID", "w", "the feedback by TxPDO on SYNC"),
    Requirement(cia402.TPDO_PARAMETERS, 2, "TPDO1 transmission type", "w", "the feedback by TxPDO on SYNC"),
    Requirement(cia402.TPDO_MAPPING, 0, "TPDO1 mapping", "w", "the feedback by TxPDO on SYNC"),
    Requirement(cia402.TPDO_PARAMETERS + 1, 1, "TPDO2 COB-ID", "w", "the speed feedback by TxPDO on SYNC"),
    Requirement(cia402.TPDO_MAPPING + 1, 0, "TPDO2 mapping", "w", "the speed feedback by TxPDO on SYNC"),
)
"""The objects without which the driver refuses a drive."""

OPTIONAL: tuple[Requirement, ...] = (
    Requirement(cia402.ERROR_BEHAVIOUR, 1, "error behaviour", "w", "pre-operational on a communication error"),
    Requirement(cia402.MAX_PROFILE_VELOCITY, 0, "max profile velocity", "w", "the drive's own speed limit"),
    Requirement(cia402.ERROR_CODE, 0, "error code", "r", "naming a fault"),
    Requirement(cia402.IDENTITY, 4, "serial number", "r", "finding swapped drives"),
)
"""Objects used when present."""


def _entry(dictionary: objectdictionary.ObjectDictionary, index: int, subindex: int):
    if index not in dictionary:
        return None
    entry = dictionary[index]
    if isinstance(entry, objectdictionary.ODVariable):
        return entry if subindex == 0 else None
    return entry.subindices.get(subindex)


def _fits(variable, access: str) -> bool:
    if access == "w":
        return variable.writable
    if access == "r":
        return variable.readable
    return variable.pdo_mappable and (variable.writable if access == "rx" else variable.readable)


def _problem(dictionary: objectdictionary.ObjectDictionary, requirement: Requirement) -> str | None:
    variable = _entry(dictionary, requirement.index, requirement.subindex)
    what = f"{requirement.address} {requirement.name}"
    if variable is None:
        return f"no {what}"
    if not _fits(variable, requirement.access):
        kind = {"w": "writable", "r": "readable", "rx": "mappable into an RxPDO", "tx": "mappable into a TxPDO"}
        return f"{what} is not {kind[requirement.access]} (access {variable.access_type})"
    return None


def requirement_problem(dictionary: objectdictionary.ObjectDictionary) -> str | None:
    """The first required object the dictionary lacks (or has with the wrong access), with what
    breaks without it, in one line; None when it has them all."""
    for requirement in REQUIRED:
        problem = _problem(dictionary, requirement)
        if problem is not None:
            return f"{problem}: without it, {requirement.why} cannot be relied on"
    return None


def missing_optional(dictionary: objectdictionary.ObjectDictionary) -> list[Requirement]:
    """The optional objects the dictionary lacks, in :data:`OPTIONAL`'s order."""
    return [requirement for requirement in OPTIONAL if _problem(dictionary, requirement) is not None]
