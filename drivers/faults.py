"""Why the drives stopped the wheels: one record per fault, shared by the driver and its bus monitor."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DriveFault:
    """Why a drive (or the bus) stopped the wheels.

    Attributes:
        node_id: the drive's node id, or None for the bus itself.
        kind: "emcy", "fault", "state", "nmt", "feedback", "heartbeat", "malformed", "bus",
            "identifier" (someone else sends the host's heartbeat), "setpoint" (a non-finite one) or
            "velocity" (its reported speed disagrees with its encoder: a wrong velocity unit).
        message: one line naming the drive and the cause.
        code: the EMCY error code, for kind "emcy".
    """

    node_id: int | None
    kind: str
    message: str
    code: int = 0
