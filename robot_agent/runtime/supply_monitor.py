"""The drives' supply voltage, read beside the loop.

The EPOS4 has its supply voltage (0x2200:01) only as an SDO object, not PDO-mappable: reading it
waits for the drive's answer, which the control loop never does. A thread reads it every
``period`` seconds (:meth:`drivers.wheel_drives.WheelDrives.supply_voltage`); the loop takes
the newest value without waiting.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)

PERIOD_S = 1.0  # how often the voltage is read [s]: a battery sags over minutes, not cycles


class SupplyMonitor:
    """``read()`` (blocking) every ``period`` s on a thread of its own; :attr:`volts` the newest."""

    def __init__(self, read: Callable[[], float | None], period: float = PERIOD_S) -> None:
        self._read, self._period = read, period
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.volts: float | None = None  # the newest reading [V] (None: none yet, or none answered)

    def start(self) -> SupplyMonitor:
        self._thread = threading.Thread(target=self._run, name="supply-voltage", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.volts = self._read()
            except Exception:  # a reading that fails is unknown, and the loop goes on without it
                log.exception("reading the supply voltage")
                self.volts = None
            self._stop.wait(self._period)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
