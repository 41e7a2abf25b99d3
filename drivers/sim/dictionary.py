"""A CANopen slave's object dictionary that refuses what the real EPOS4 refuses.

canopen's ``LocalNode`` already aborts writes to missing objects (0x06020000), read-only objects
(0x06010002) and wrongly sized data (0x06070010). :class:`StrictLocalNode` adds, before any value
is stored or acted on:

* the value range of maxon's DCF (``LowLimit`` / ``HighLimit``): abort 0x06090030;
* CiA 301's PDO rules:
  - a valid PDO (COB-ID bit 31 clear) keeps its CAN id: a new id needs the PDO invalid first
    (0x06090030);
  - a valid PDO's mapping cannot change, and mapping entries 1..n only while sub-index 0 is 0
    (0x08000022, "present device state");
  - sub-index 0 = n checks entries 1..n: each names an existing, mappable object of the right
    size (0x06040041), and together they fit 64 bits (0x06040042).

Where maxon's documentation names no abort code for a case, the code is the one CiA 301 uses
for it; the driver never depends on which code it gets, only that the write was refused.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import canopen
from canopen import objectdictionary
from canopen.sdo import SdoAbortedError

from drivers import cia402

VALUE_RANGE = 0x06090030
DEVICE_STATE = 0x08000022
NOT_MAPPABLE = 0x06040041
PDO_TOO_LONG = 0x06040042
RTR_NOT_ALLOWED = 0x4000_0000
PDO_BITS = 64


def _pdo_kind(index: int) -> tuple[str, int, int] | None:
    """("rx" | "tx", the base index of its kind (0x1400, 0x1600, 0x1800 or 0x1A00), PDO number 0-3)."""
    for kind, parameters, mapping in (
        ("rx", cia402.RPDO_PARAMETERS, cia402.RPDO_MAPPING),
        ("tx", cia402.TPDO_PARAMETERS, cia402.TPDO_MAPPING),
    ):
        if parameters <= index < parameters + 4:
            return kind, parameters, index - parameters
        if mapping <= index < mapping + 4:
            return kind, mapping, index - mapping
    return None


class StrictLocalNode(canopen.LocalNode):
    """``canopen.LocalNode`` with the DCF's limits and CiA 301's PDO rules enforced on writes.

    ``stored_callbacks`` are called with (index, subindex) after a write is stored (canopen's
    write callbacks run before): for what the simulation derives from the dictionary.

    :meth:`value` keeps what it decoded until that object is written again (the simulated
    motors read their targets and ramps 250 times a second; decoding them through canopen's
    dictionary was most of their clock thread's time). Code that edits ``data_store`` directly
    calls :meth:`forget_values` afterwards.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.stored_callbacks: list[Callable[[int, int], None]] = []
        self._values: dict[tuple[int, int], int] = {}
        # Held while a value is read and kept, and while one is forgotten after a write: a
        # write stores before it forgets, so no reader keeps a value older than the last write.
        self._values_lock = threading.Lock()

    def set_data(self, index: int, subindex: int, data: bytes, check_writable: bool = False) -> None:
        obj = self._find_object(index, subindex)
        # Missing objects and wrong sizes: canopen's own checks (super().set_data). Read-only
        # comes first, so that its abort code wins over a range error, as on the drive.
        if check_writable and not obj.writable:
            raise SdoAbortedError(0x06010002)
        if obj.data_type in objectdictionary.INTEGER_TYPES and 8 * len(data) == len(obj):
            value = obj.decode_raw(data)
            if (obj.min is not None and value < obj.min) or (obj.max is not None and value > obj.max):
                raise SdoAbortedError(VALUE_RANGE)
            pdo = _pdo_kind(index)
            if pdo is not None:
                self._check_pdo_write(pdo, subindex, value)
        super().set_data(index, subindex, data, check_writable)
        with self._values_lock:
            self._values.pop((index, subindex), None)
        for callback in self.stored_callbacks:
            callback(index, subindex)

    def value(self, index: int, subindex: int = 0) -> int:
        """The stored (or default) value of an integer object; never a live one (the read
        callbacks' statusword, actual position, ...)."""
        key = (index, subindex)
        known = self._values.get(key)
        if known is not None:
            return known
        with self._values_lock:
            obj = self._find_object(index, subindex)
            data = self.data_store.get(index, {}).get(subindex)
            if data is None:
                default = obj.value if obj.value is not None else obj.default
                if default is None:
                    raise SdoAbortedError(0x060A0023)  # resource not available, as get_data
                data = obj.encode_raw(default)
            value = self._values[key] = int(obj.decode_raw(data))
            return value

    def forget_values(self) -> None:
        """After ``data_store`` was edited directly (a reset, a parameter saved)."""
        with self._values_lock:
            self._values.clear()

    def _check_pdo_write(self, pdo: tuple[str, int, int], subindex: int, value: int) -> None:
        kind, base, number = pdo
        parameters = (cia402.RPDO_PARAMETERS if kind == "rx" else cia402.TPDO_PARAMETERS) + number
        mapping = (cia402.RPDO_MAPPING if kind == "rx" else cia402.TPDO_MAPPING) + number
        cob_id = self.value(parameters, 1)
        valid = not cob_id & cia402.PDO_DISABLED
        if base in (cia402.RPDO_PARAMETERS, cia402.TPDO_PARAMETERS):
            if subindex != 1 or value & cia402.PDO_DISABLED:
                return
            if valid and (value ^ cob_id) & 0x1FFF_FFFF & ~RTR_NOT_ALLOWED:
                raise SdoAbortedError(VALUE_RANGE)
            return
        if valid:
            raise SdoAbortedError(DEVICE_STATE)
        if subindex != 0:
            if self.value(mapping, 0) != 0:
                raise SdoAbortedError(DEVICE_STATE)
            return
        total = 0
        for entry_index in range(1, value + 1):
            entry = self.value(mapping, entry_index)
            total += self._mapped_bits(kind, entry)
        if total > PDO_BITS:
            raise SdoAbortedError(PDO_TOO_LONG)

    def _mapped_bits(self, kind: str, entry: int) -> int:
        index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        try:
            obj = self._find_object(index, subindex)
        except SdoAbortedError:
            raise SdoAbortedError(NOT_MAPPABLE) from None
        usable = obj.writable if kind == "rx" else obj.readable
        if not obj.pdo_mappable or not usable or len(obj) != bits:
            raise SdoAbortedError(NOT_MAPPABLE)
        return bits
