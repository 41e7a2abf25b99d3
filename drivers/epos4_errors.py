"""The EPOS4's device errors: code, name, error register bit and how the drive reacts.

Source: maxon, *EPOS4 Firmware Specification*, chapter "Error Handling", table "Device errors"
(error code, name, error register and the fault-reaction column). The reaction letters are
maxon's own:

* ``d``: a secure movement is no longer possible; the power stage is switched off at once (the
  motor coasts) and the drive goes to FAULT;
* ``f``: the drive reacts as the fault reaction option code 0x605E says, then FAULT;
* ``a``: the drive reacts as the abort connection option code 0x6007 says (communication errors;
  0x1029 decides the NMT state);
* ``w``: a warning: statusword bit 7, an EMCY, and nothing else changes.

Codes outside the table are errors: the safer reading for a code this table does not know.
The driver stops the robot on every error and only logs warnings; the simulated drives use the
same table for their reactions, so both read one source.
"""

from __future__ import annotations

from drivers.cia301_errors import (  # the row and its letters are CiA 301's, shared with other drives
    ABORT_CONNECTION,
    COMMUNICATION,
    CURRENT,
    DEVICE_PROFILE,
    FAULT_REACTION,
    GENERIC,
    MOTION,
    NO_SECURE_MOVEMENT,
    TEMPERATURE,
    VOLTAGE,
    WARNING,
    DeviceError,
)

__all__ = [
    "ABORT_CONNECTION", "COMMUNICATION", "CURRENT", "DEVICE_ERRORS", "DEVICE_PROFILE", "FAULT_REACTION",
    "GENERIC", "MOTION", "NO_SECURE_MOVEMENT", "TEMPERATURE", "VOLTAGE", "WARNING", "DeviceError", "lookup",
]  # fmt: skip


def _rows() -> tuple[DeviceError, ...]:
    d, f, a, w = NO_SECURE_MOVEMENT, FAULT_REACTION, ABORT_CONNECTION, WARNING
    table = [
        (0x1000, 0x1000, "generic error", GENERIC, d),
        (0x1080, 0x1088, "generic initialization error", GENERIC, d),
        (0x1090, 0x1090, "firmware incompatibility error", GENERIC, d),
        (0x2310, 0x2310, "overcurrent error", CURRENT, d),
        (0x2320, 0x2320, "power stage protection error", CURRENT, d),
        (0x3210, 0x3210, "overvoltage error", VOLTAGE, d),
        (0x3220, 0x3220, "undervoltage error", VOLTAGE, d),
        (0x4210, 0x4210, "thermal overload error", TEMPERATURE, d),
        (0x4380, 0x4380, "thermal motor overload error", TEMPERATURE, d),
        (0x5113, 0x5113, "logic supply voltage too low error", VOLTAGE, d),
        (0x5280, 0x5280, "hardware defect error", GENERIC, d),
        (0x5281, 0x5281, "hardware incompatibility error", GENERIC, d),
        (0x5282, 0x5282, "STO card detection error", GENERIC, d),
        (0x5480, 0x5483, "hardware error", GENERIC, d),
        (0x6080, 0x6080, "sign of life error", GENERIC, d),
        (0x6081, 0x6081, "extension 1 watchdog error", GENERIC, a),
        (0x6180, 0x61F0, "internal software error", GENERIC, d),
        (0x6320, 0x6320, "software parameter error", GENERIC, f),
        (0x6380, 0x6380, "persistent parameter corrupt error", GENERIC, d),
        (0x7320, 0x7320, "position sensor error", DEVICE_PROFILE, d),
        (0x7380, 0x7380, "position sensor breach error", DEVICE_PROFILE, d),
        (0x7381, 0x7381, "position sensor resolution error", DEVICE_PROFILE, d),
        (0x7382, 0x7382, "position sensor index error", DEVICE_PROFILE, d),
        (0x7388, 0x7388, "hall sensor error", DEVICE_PROFILE, d),
        (0x7389, 0x7389, "hall sensor not found error", DEVICE_PROFILE, d),
        (0x738A, 0x738A, "hall angle detection error", DEVICE_PROFILE, d),
        (0x738C, 0x738C, "SSI sensor error", DEVICE_PROFILE, d),
        (0x738D, 0x738D, "SSI sensor frame error", DEVICE_PROFILE, d),
        (0x7390, 0x7390, "missing main sensor error", DEVICE_PROFILE, d),
        (0x7391, 0x7391, "missing commutation sensor error", DEVICE_PROFILE, d),
        (0x7392, 0x7392, "main sensor direction error", DEVICE_PROFILE, d),
        (0x8110, 0x8110, "CAN overrun error (object lost)", COMMUNICATION, a),
        (0x8111, 0x8111, "CAN overrun error", COMMUNICATION, a),
        (0x8120, 0x8120, "CAN passive mode error", COMMUNICATION, a),
        (0x8130, 0x8130, "CAN heartbeat error", COMMUNICATION, a),
        (0x8150, 0x8150, "CAN PDO COB-ID collision", COMMUNICATION, a),
        (0x8180, 0x8180, "EtherCAT communication error", COMMUNICATION, a),
        (0x8181, 0x8181, "EtherCAT initialization error", COMMUNICATION, d),
        (0x8182, 0x8184, "EtherCAT communication error", COMMUNICATION, a),
        (0x81FD, 0x81FD, "CAN bus turned off", COMMUNICATION, a),
        (0x81FE, 0x81FE, "CAN Rx queue overflow", COMMUNICATION, a),
        (0x81FF, 0x81FF, "CAN Tx queue overflow", COMMUNICATION, a),
        (0x8210, 0x8210, "CAN PDO length error", COMMUNICATION, a),
        (0x8250, 0x8250, "RPDO timeout", COMMUNICATION, a),
        (0x8280, 0x8281, "EtherCAT PDO/SDO communication error", COMMUNICATION, a),
        (0x8611, 0x8611, "following error", MOTION, f),
        (0x8A80, 0x8A80, "negative limit switch error", MOTION, f),
        (0x8A81, 0x8A81, "positive limit switch error", MOTION, f),
        (0x8A82, 0x8A82, "software position limit error", MOTION, f),
        (0x8A88, 0x8A88, "STO error", GENERIC, d),
        (0x8A8A, 0x8A8A, "STO card ready warning", GENERIC, d),
        (0x8A8B, 0x8A8B, "STO card inactive state error", GENERIC, d),
        (0xFF01, 0xFF01, "system overloaded", 0x00, w),
        (0xFF02, 0xFF02, "watchdog error", GENERIC, d),
        (0xFF0B, 0xFF0B, "system peak overloaded error", GENERIC, d),
        (0xFF10, 0xFF10, "controller gain error", DEVICE_PROFILE, f),
        (0xFF11, 0xFF24, "auto tuning error", DEVICE_PROFILE, d),
    ]
    return tuple(DeviceError(*row) for row in table)


DEVICE_ERRORS = _rows()


def lookup(code: int) -> DeviceError:
    """The table's row for ``code``; an unknown code is an error of its own (reaction ``d``)."""
    for row in DEVICE_ERRORS:
        if row.first <= code <= row.last:
            return row
    return DeviceError(code, code, f"unknown EPOS4 error 0x{code:04X}", GENERIC, NO_SECURE_MOVEMENT)
