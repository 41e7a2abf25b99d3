"""CANopen emergency (EMCY) messages: decoding, and names for the common EPOS error codes.

An EMCY frame (COB-ID 0x80 + node id) carries the error code (2 bytes, little endian), the error
register 0x1001 (1 byte) and 5 manufacturer-specific bytes. Error code 0x0000 means "error reset
or no error".
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

ERROR_NAMES = {
    0x0000: "no error",
    0x1000: "generic error",
    0x2310: "overcurrent",
    0x3210: "overvoltage",
    0x3220: "undervoltage",
    0x4210: "thermal overload",
    0x5113: "logic supply voltage too low",
    0x6100: "internal software error",
    0x7320: "position sensor error",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN passive mode",
    0x8130: "heartbeat error",
    0x8150: "CAN transmit COB-ID collision",
    0x81FD: "CAN bus off",
    0x8611: "following error",
    0xFF01: "generic device error",
}


@dataclass(frozen=True)
class Emergency:
    """One EMCY message from a node."""

    node_id: int
    code: int
    register: int
    data: bytes

    @property
    def name(self) -> str:
        return ERROR_NAMES.get(self.code, f"error 0x{self.code:04X}")

    @property
    def is_reset(self) -> bool:
        return self.code == 0x0000

    def __str__(self) -> str:
        return f"node {self.node_id}: EMCY 0x{self.code:04X} {self.name} (error register 0x{self.register:02X})"


def decode_emergency(node_id: int, payload: bytes) -> Emergency:
    """Decode an EMCY payload (8 bytes; shorter payloads are padded with zeros)."""
    padded = bytes(payload[:8]).ljust(8, b"\0")
    code, register = struct.unpack_from("<HB", padded)
    return Emergency(node_id, code, register, padded[3:])


def encode_emergency(code: int, register: int, data: bytes = b"") -> bytes:
    """An EMCY payload (for the simulated drives)."""
    return struct.pack("<HB", code, register) + bytes(data[:5]).ljust(5, b"\0")
