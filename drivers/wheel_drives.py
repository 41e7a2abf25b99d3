"""The seam between the agent and its wheel drives: one protocol, its records, the backends by name.

The agent, ``omni-doctor`` and ``omni-calibrate`` talk to :class:`WheelDrives` only; a backend
(the maxon EPOS4, :class:`drivers.epos.EposBank`, or any CiA 402 drive described by its own
EDS, :class:`drivers.cia402_drives.Cia402Bank`) is chosen by the robot file's
``[drives] backend`` from :data:`BACKENDS`, as python-can picks an interface by name. The
simulated drives (:mod:`drivers.sim`) are not a backend: they stand on the other side of the
bus, and the agent's backend talks to them as it would to real drives.

Units: wheel rad and rad/s, in wheel order (the robot file's ``node_ids``); what a drive counts
in (rpm, encoder increments) stays inside its backend. A new backend is one module with a class
that has these methods and takes ``(bus, node_ids, **options)``, and one line in
:data:`BACKENDS`; ``docs/design/drives.md`` says what it must promise.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import can
from numpy.typing import ArrayLike, NDArray

from drivers.cia402 import State
from drivers.faults import DriveFault


class DriveError(RuntimeError):
    """A drive that cannot be started or controlled; the message names the node."""


@dataclass(frozen=True)
class WheelFeedback:
    """The drives' latest report, in wheel units and wheel order.

    Attributes:
        angles: wheel angles [rad] (cumulative, unwrapped from the 32-bit encoder counter).
        speeds: wheel angular speeds [rad/s].
        statuswords: the raw CiA 402 statuswords.
        states: the CiA 402 states they encode.
        faults: every fault seen since the last successful bring-up (empty when healthy).
        warnings: the warning EMCYs seen since then (the wheels keep turning).
        stamp: ``time.monotonic()`` of the *oldest* of the drives' newest reports [s].
    """

    angles: NDArray
    speeds: NDArray
    statuswords: tuple[int, ...]
    states: tuple[State, ...]
    faults: tuple[DriveFault, ...]
    warnings: tuple[str, ...]
    stamp: float

    @property
    def enabled(self) -> bool:
        return all(state is State.OPERATION_ENABLED for state in self.states)


@dataclass(frozen=True)
class DriveInspection:
    """One drive as a preflight check found it (:meth:`WheelDrives.inspect`).

    Attributes:
        node_id: its CANopen node id.
        booted: it answered NMT reset communication with its boot-up message.
        identity: 0x1018:01-04 (vendor id, product code, revision number, serial number); None
            when it did not boot or did not answer by SDO.
        state: its CiA 402 state (statusword 0x6041), None likewise.
        heartbeat_s: the mean period of its heartbeats at the configured 0x1017 [s]; None when
            fewer than two came.
        heartbeat_setting_ms: the 0x1017 it was timed at [ms].
        problem: what is wrong with it, in one line; None when nothing is.
    """

    node_id: int
    booted: bool
    identity: tuple[int, int, int, int] | None = None
    state: State | None = None
    heartbeat_s: float | None = None
    heartbeat_setting_ms: int | None = None
    problem: str | None = None


@dataclass(frozen=True)
class DriveIdentity:
    """What a started drive says it is, for commissioning (``omni-calibrate wheels``).

    Attributes:
        node_id: its CANopen node id.
        vendor, product, serial: 0x1018:01, :02 and :04.
        increments_per_turn: its encoder's increments per motor turn; None when the drive has no
            object that says (then only the turning wheel checks it).
        resolution_object, resolution_name: the object the drive keeps that in, and its name
            (the EPOS4's "0x3000:05", "main sensor resolution"; CiA 402's "0x608F", "position
            encoder resolution").
    """

    node_id: int
    vendor: int
    product: int
    serial: int
    increments_per_turn: int | None
    resolution_object: str
    resolution_name: str


class WheelDrives(Protocol):
    """A robot's wheel drives on one bus, as the agent's loop and the tools use them.

    The safety contract every backend keeps (``docs/safety.md``): :meth:`start` brings the
    drives up with a zero setpoint and refuses settings that do not fit the robot file; a wheel
    turns only on :meth:`set_wheel_speeds` of a loop that is calling it now (the host heartbeat
    goes out from that call, and a drive that misses it stops by itself); any fault stops every
    wheel and is named in :meth:`read`'s ``faults``; a non-finite setpoint is a fault.
    """

    node_ids: tuple[int, ...]

    def start(self) -> None:
        """Bring every drive up to enabled at zero speed; DriveError naming the drive if not."""

    def set_wheel_speeds(self, speeds: ArrayLike, sync: bool = True) -> None:
        """One setpoint per wheel [rad/s], and the host heartbeat; ``sync`` also asks for the
        drives' reports now (else :meth:`sync` does, after the cycle's work)."""

    def sync(self) -> None:
        """Ask every drive for its report (a CANopen SYNC)."""

    def read(self) -> WheelFeedback:
        """The drives' latest report, and every fault since the last bring-up."""

    def quick_stop(self) -> None:
        """Stop every wheel now, powered and held at zero speed."""

    def close(self) -> None:
        """Quick stop, wait for standstill, disable; never raises."""

    def inspect(self, heartbeats: int = 4) -> list[DriveInspection]:
        """A preflight look at every drive that enables none and moves nothing."""

    def identities(self) -> list[DriveIdentity]:
        """Who each started drive is, in wheel order; DriveError when one does not answer."""

    def supply_voltage(self) -> float | None:
        """The drives' supply (battery) voltage [V], None when unknown; may block for SDO
        answers: never called from the loop's thread."""

    def wheel_position(self, wheel: int) -> int:
        """Wheel ``wheel``'s (0-based) encoder position now [increments], read from the drive."""

    def motor_positions(self) -> list[float]:
        """Each motor's position [increments] from the drives' newest reports, checking and
        sending nothing: for a simulated body moved by real drives (``omni-agent --hil``)."""


# The backends by the name the robot file gives them: "module:class", imported when chosen.
BACKENDS = {"epos4": "drivers.epos:EposBank", "cia402": "drivers.cia402_drives:Cia402Bank"}


def open_wheel_drives(backend: str, bus: can.BusABC, node_ids: Sequence[int], **options) -> WheelDrives:
    """The drives of ``backend`` (a key of :data:`BACKENDS`) on ``bus``, not started yet."""
    try:
        module, name = BACKENDS[backend].split(":")
    except KeyError:
        raise ValueError(f"no drive backend {backend!r}; there are {', '.join(sorted(BACKENDS))}") from None
    cls = getattr(importlib.import_module(module), name)
    return cls(bus, node_ids, **options)
