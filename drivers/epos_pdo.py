"""The EPOS4's process data: which objects each PDO carries, and their SDO configuration (CiA 301).

One :class:`PdoLayout` per PDO gives both the ``struct`` format its frames are packed with and
the mapping written at bring-up, so the two cannot disagree.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from drivers import cia402


@dataclass(frozen=True)
class PdoEntry:
    """One mapped object: its index, size [bits] and whether it is signed."""

    index: int
    bits: int
    signed: bool


@dataclass(frozen=True)
class PdoLayout:
    """The objects of one PDO in order; the SDO mapping and the ``struct`` format both come from it."""

    entries: tuple[PdoEntry, ...]
    transmission: int  # RxPDO: 255 (applied on arrival); TxPDO: sent every n-th SYNC

    # Cached: every TxPDO received (six a cycle) and every RxPDO sent asks for both.
    @functools.cached_property
    def format(self) -> str:
        codes = {(16, False): "H", (16, True): "h", (32, False): "I", (32, True): "i"}
        return "<" + "".join(codes[(entry.bits, entry.signed)] for entry in self.entries)

    @functools.cached_property
    def size(self) -> int:
        return sum(entry.bits for entry in self.entries) // 8

    def mapping(self) -> list[int]:
        return [(entry.index << 16) | entry.bits for entry in self.entries]


RX_PDO1 = PdoLayout((PdoEntry(cia402.CONTROLWORD, 16, False), PdoEntry(cia402.TARGET_VELOCITY, 32, True)), 255)
TX_PDO1 = PdoLayout((PdoEntry(cia402.STATUSWORD, 16, False), PdoEntry(cia402.POSITION_ACTUAL, 32, True)), 1)
# The speed every second SYNC: odometry integrates positions, and this keeps the bus load of a
# 100 Hz loop under 10 % of 1 Mbit/s with the host heartbeat sent by the loop.
TX_PDO2 = PdoLayout((PdoEntry(cia402.VELOCITY_ACTUAL, 32, True),), 2)


def pdo_writes() -> list[tuple[int, int, int]]:
    """PDO configuration as CiA 301 orders it: invalid, mapping cleared, entries, count, valid."""
    layout = [
        (cia402.RPDO_PARAMETERS, cia402.RPDO_MAPPING, cia402.RPDO_BASES, 0, [RX_PDO1, None, None, None]),
        (cia402.TPDO_PARAMETERS, cia402.TPDO_MAPPING, cia402.TPDO_BASES, cia402.PDO_NO_RTR,
         [TX_PDO1, TX_PDO2, None, None]),
    ]  # fmt: skip
    writes = []
    for parameters, mapping, bases, flags, pdos in layout:
        for number, pdo in enumerate(pdos):
            writes.append((parameters + number, 1, cia402.PDO_DISABLED | flags | bases[number]))
            if pdo is None:
                continue
            writes.append((parameters + number, 2, pdo.transmission))
            writes.append((mapping + number, 0, 0))
            writes.extend((mapping + number, sub, value) for sub, value in enumerate(pdo.mapping(), start=1))
            writes.append((mapping + number, 0, len(pdo.entries)))
            writes.append((parameters + number, 1, flags | bases[number]))
    return writes
