"""Emergency error codes as CiA 301 and CiA 402 define them, for a drive without a table of its own.

An error code's high byte names its class (CiA 301, "Emergency error codes"; CiA 402 adds the
drive classes 0x84xx velocity control and 0x86xx positioning control). A vendor's own table
(:mod:`drivers.epos4_errors` for the maxon EPOS4) names each code and says how its drive reacts;
for any other CiA 402 drive this module names the class, and takes the safer reading wherever
the standards leave the reaction to the vendor:

* every code is an error, none a warning (a warning EMCY is a vendor's convention: a drive that
  reports one stops the robot here rather than being ignored);
* a communication error (0x81xx, 0x82xx) reacts as the abort connection option code 0x6007
  says, as CiA 402 defines it for a lost connection;
* a velocity or positioning control error (0x84xx, 0x86xx, a following error) reacts as the
  fault reaction option code 0x605E says;
* every other error switches the power stage off at once, the motor coasting (the simulated
  drive does so: a host must not count on a ramp the drive may not make).

Pure: a lookup.
"""

from __future__ import annotations

from dataclasses import dataclass

# Error register 0x1001 bits (CiA 301).
GENERIC = 0x01
CURRENT = 0x02
VOLTAGE = 0x04
TEMPERATURE = 0x08
COMMUNICATION = 0x10
DEVICE_PROFILE = 0x20
MOTION = 0x80  # manufacturer-specific bit; the EPOS4 reports motion errors in it

# How a drive reacts to an error (the letters of maxon's table, for every drive).
NO_SECURE_MOVEMENT = "d"  # power stage off at once (the motor coasts), then FAULT
FAULT_REACTION = "f"  # as 0x605E says, then FAULT
ABORT_CONNECTION = "a"  # as 0x6007 says (and 0x1029 for the NMT state)
WARNING = "w"  # statusword bit 7 and an EMCY; nothing else changes


@dataclass(frozen=True)
class DeviceError:
    """One row of an error table; ``first``..``last`` is a range of codes with one meaning."""

    first: int
    last: int
    name: str
    register: int
    reaction: str

    @property
    def is_warning(self) -> bool:
        return self.reaction == WARNING


# (first, last, class name, error register bit, reaction), by CiA 301's classes.
_CLASSES = (
    (0x1000, 0x1FFF, "generic error", GENERIC, NO_SECURE_MOVEMENT),
    (0x2000, 0x2FFF, "current error", CURRENT, NO_SECURE_MOVEMENT),
    (0x3000, 0x3FFF, "voltage error", VOLTAGE, NO_SECURE_MOVEMENT),
    (0x4000, 0x4FFF, "temperature error", TEMPERATURE, NO_SECURE_MOVEMENT),
    (0x5000, 0x5FFF, "device hardware error", GENERIC, NO_SECURE_MOVEMENT),
    (0x6000, 0x6FFF, "device software error", GENERIC, NO_SECURE_MOVEMENT),
    (0x7000, 0x7FFF, "additional modules error", GENERIC, NO_SECURE_MOVEMENT),
    (0x8100, 0x81FF, "communication error", COMMUNICATION, ABORT_CONNECTION),
    (0x8200, 0x82FF, "protocol error", COMMUNICATION, ABORT_CONNECTION),
    (0x8400, 0x84FF, "velocity control error", DEVICE_PROFILE, FAULT_REACTION),
    (0x8600, 0x86FF, "positioning control error", DEVICE_PROFILE, FAULT_REACTION),
    (0x8000, 0x8FFF, "monitoring error", GENERIC, NO_SECURE_MOVEMENT),
    (0x9000, 0x9FFF, "external error", GENERIC, NO_SECURE_MOVEMENT),
    (0xF000, 0xFEFF, "additional functions error", GENERIC, NO_SECURE_MOVEMENT),
    (0xFF00, 0xFFFF, "device specific error", GENERIC, NO_SECURE_MOVEMENT),
)
# The few codes CiA 301 and 402 name one by one (their classes say the rest).
_NAMED = {
    0x2310: "continuous overcurrent",
    0x3210: "DC link overvoltage",
    0x3220: "DC link undervoltage",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard or heartbeat error",
    0x8140: "recovered from bus off",
    0x8150: "CAN-ID collision",
    0x8210: "PDO not processed due to length error",
    0x8220: "PDO length exceeded",
    0x8250: "RPDO timeout",
    0x8611: "following error",
}


def lookup(code: int) -> DeviceError:
    """The class of ``code`` (its name where CiA 301/402 give one); a code outside every class
    is an error that switches the power stage off."""
    for first, last, name, register, reaction in _CLASSES:
        if first <= code <= last:
            return DeviceError(code, code, _NAMED.get(code, f"{name} 0x{code:04X}"), register, reaction)
    return DeviceError(code, code, f"error 0x{code:04X}", GENERIC, NO_SECURE_MOVEMENT)
