"""The simulated robot's battery: one supply for all its drives, whose voltage sags with load.

A lead or lithium pack of open-circuit voltage ``open_circuit_v`` behind an internal resistance:
the drives see ``open_circuit_v - internal_resistance_ohm * current``, the current being the
drives' idle draw plus a part proportional to how fast their motors turn (the copper and
friction losses of a robot that drives at a steady speed; accelerations are not modelled). At
the paper's 0.4 m/s (about 1150 rpm per motor on the shipped robot) that is 0.2 + 3 × 1.15 A
≈ 3.6 A and 0.7 V of sag at the default 0.2 Ω.

Units: V, Ω, A, rpm.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from dataclasses import dataclass


@dataclass
class SimulatedBattery:
    """The pack (see the module docstring); :meth:`set_open_circuit` makes it low, as a fault."""

    open_circuit_v: float = 24.0
    internal_resistance_ohm: float = 0.2
    idle_current_a: float = 0.2
    current_per_krpm_a: float = 1.0  # each motor's draw per 1000 rpm of its speed

    def __post_init__(self) -> None:
        self._lock = threading.Lock()

    def set_open_circuit(self, volts: float) -> None:
        with self._lock:
            self.open_circuit_v = volts

    def voltage(self, motor_rpm: Iterable[float]) -> float:
        """The supply voltage the drives measure while their motors turn at ``motor_rpm`` [V]."""
        current = self.idle_current_a + self.current_per_krpm_a * sum(abs(rpm) for rpm in motor_rpm) / 1000.0
        with self._lock:
            return max(0.0, self.open_circuit_v - self.internal_resistance_ohm * current)
