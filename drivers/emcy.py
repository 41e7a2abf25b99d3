"""CANopen emergency (EMCY) messages of the EPOS4, named from maxon's device error table.

An EMCY frame (COB-ID 0x80 + node id) carries the error code (2 bytes, little endian), the error
register 0x1001 (1 byte) and 5 manufacturer-specific bytes, 8 bytes in all (CiA 301). Error code
0x0000 means "error reset or no error". The driver receives them through canopen's EMCY
consumer; what each code means and whether it is a warning is the drive's error table
(:mod:`drivers.epos4_errors` for the EPOS4, :mod:`drivers.cia301_errors` for any other drive).
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers import epos4_errors
from drivers.cia301_errors import DeviceError

EMCY_LENGTH = 8


@dataclass(frozen=True)
class Emergency:
    """One EMCY message from a node; ``table`` names its codes (the drive's own error table) and
    ``device`` what the node is called in messages ("EPOS node")."""

    node_id: int
    code: int
    register: int
    data: bytes
    table: Callable[[int], DeviceError] = field(default=epos4_errors.lookup, compare=False)
    device: str = field(default="EPOS node", compare=False)

    @property
    def name(self) -> str:
        return "no error" if self.is_reset else self.table(self.code).name

    @property
    def is_reset(self) -> bool:
        return self.code == 0x0000

    @property
    def is_warning(self) -> bool:
        return not self.is_reset and self.table(self.code).is_warning

    def __str__(self) -> str:
        code, register = f"0x{self.code:04X}", f"0x{self.register:02X}"
        return f"{self.device} {self.node_id}: EMCY {code} {self.name} (error register {register})"


def encode_emergency(code: int, register: int, data: bytes = b"") -> bytes:
    """An EMCY payload (for the simulated drives and the tests)."""
    return struct.pack("<HB", code, register) + bytes(data[:5]).ljust(5, b"\0")


class EmcyHistory:
    """What the driver keeps of the EMCYs it received: bounded however many come.

    A drive in trouble may send a hundred EMCYs a second for hours (canopen's consumer keeps
    every one, about 460 B each: 1.3 GB in 8 hours). This keeps a count per node, trims the
    consumer's lists to the newest ``keep``, and lets a log line through at most once per
    ``period`` for each (node, code), saying how many came since the last line.
    """

    def __init__(self, keep: int = 16, period: float = 5.0) -> None:
        self.keep, self.period = keep, period
        self.counts: Counter[int] = Counter()  # node id -> EMCYs received
        self._logged: dict[tuple[int, int], float] = {}  # (node, code) -> time of its last line
        self._since: Counter[tuple[int, int]] = Counter()  # (node, code) -> EMCYs since that line

    def record(self, emergency: Emergency, consumer, now: float) -> int | None:
        """Count ``emergency`` and trim ``consumer`` (canopen's ``EmcyConsumer`` of its node);
        returns how many of its kind came since its last log line when one is due, else None."""
        with consumer.emcy_received:
            del consumer.log[: -self.keep]
            del consumer.active[: -self.keep]
        self.counts[emergency.node_id] += 1
        kind = (emergency.node_id, emergency.code)
        self._since[kind] += 1
        if now - self._logged.get(kind, -math.inf) < self.period:
            return None
        self._logged[kind] = now
        since, self._since[kind] = self._since[kind], 0
        return since - 1
