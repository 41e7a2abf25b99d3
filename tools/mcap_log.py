"""The run log of a simulation as one MCAP file, for Foxglove (``run.mcap`` in omni-sim's output).

The agents write line-buffered JSON lines as they run (a crash loses at most the last cycle);
this converts them afterwards into MCAP with JSON-encoded messages, using Foxglove's own schemas
where one fits, so the 3D panel shows the robots and the path and the Plot panel any number:

=========================  ======================  ===========================================
topic                      schema                  content
=========================  ======================  ===========================================
``/path``                  foxglove.PosesInFrame   the path, a pose every 5 cm (once, at t = 0)
``/robotN/true``           foxglove.PoseInFrame    the simulated true pose
``/robotN/estimate``       foxglove.PoseInFrame    the localization estimate
``/robotN/reference``      foxglove.PoseInFrame    the reference pose the NMPC tracks
``/robotN/telemetry``      omniformation.Telemetry  state, errors, velocities, timings, wheels
=========================  ======================  ===========================================

All poses are in the frame ``field`` (x, y [m], heading θ [rad] about z). Log times are the
wall-clock time of the start command plus the fleet time elapsed since it. omni-sim writes the
file after each run; ``omni-log LOGDIR [--fleet fleet.toml]`` (:mod:`tools.log_export`) converts
the run logs of a robot (``/var/log/omniformation``) the same way.
"""

from __future__ import annotations

import json
import math
from pathlib import Path as FilePath

from mcap.writer import CompressionType, Writer

FRAME = "field"
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VECTOR = {"type": "object", "properties": {axis: {"type": "number"} for axis in "xyz"}}
_QUATERNION = {"type": "object", "properties": {axis: {"type": "number"} for axis in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VECTOR, "orientation": _QUATERNION}}
SCHEMAS = {
    "foxglove.PoseInFrame": {
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    },
    "foxglove.PosesInFrame": {
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": _POSE}},
    },
    "omniformation.Telemetry": {
        "type": "object",
        "description": "One control cycle of one robot (see the README's run log keys).",
        "properties": {
            "t": {"type": "number", "description": "fleet time since the start [s]"},
            "state": {"type": "string", "description": "the safety supervisor's state"},
            "errors": {"type": "array", "items": {"type": "number"}, "description": "x_e, y_e [m], θ_e [rad]"},
            "command": {"type": "array", "items": {"type": "number"}, "description": "u, v [m/s], ω [rad/s]"},
            "reference_velocity": {"type": "array", "items": {"type": "number"}, "description": "u_r, ω_r"},
            "wheel_setpoints": {"type": "array", "items": {"type": "number"}, "description": "[rad/s]"},
            "cycle_ms": {"type": "number"},
            "solve_ms": {"type": "number"},
            "dt": {"type": "number", "description": "the sampling period δ_k [s]"},
            "clock_error_ms": {"type": "number"},
            "s": {"type": "number", "description": "the leader's path parameter [m]"},
            "confidence": {"type": "number", "description": "the localization's confidence (0..1)"},
            "supply_v": {"type": ["number", "null"], "description": "the drives' supply voltage [V]"},
        },
    },
}
TELEMETRY_KEYS = tuple(SCHEMAS["omniformation.Telemetry"]["properties"])
PATH_TOPIC = "/path"
POSE_KINDS = ("true", "estimate", "reference")  # the run log's pose keys, each /robotN/<kind>


def stamp(seconds: float) -> dict:
    """A Foxglove time from seconds since the epoch."""
    whole = math.floor(seconds)
    return {"sec": int(whole), "nsec": int(round((seconds - whole) * 1e9)) % 1_000_000_000}


def pose(x: float, y: float, theta: float) -> dict:
    """A Foxglove pose in the field plane: position, and the heading as a rotation about z."""
    return {
        "position": {"x": x, "y": y, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)},
    }


def finite_pose(values) -> bool:
    """A run-log pose that is known: three finite numbers (not null, not NaN)."""
    return isinstance(values, list | tuple) and len(values) == 3 and all(math.isfinite(v) for v in values)


def path_poses(path, spacing: float = 0.05) -> list[tuple[float, float, float]]:
    """(x, y, θ) of ``path`` every ``spacing`` metres, for ``/path``."""
    samples = path.sample(spacing)
    return list(zip(samples.x.tolist(), samples.y.tolist(), samples.theta.tolist(), strict=True))


def write_run(
    file: FilePath,
    rows_by_robot: dict[int, list[dict]],
    path_samples: list[tuple[float, float, float]],
    t0: float,
    wall0: float,
) -> int:
    """Write ``file``; returns the number of messages. ``t0``: the fleet time of the start,
    ``wall0``: the wall-clock time [s since the epoch] it corresponds to."""
    with open(file, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="omniformation")
        schema_ids = {
            name: writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
            for name, schema in SCHEMAS.items()
        }
        channels: dict[str, int] = {}

        def channel(topic: str, schema: str) -> int:
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "json", schema_ids[schema])
            return channels[topic]

        count = 0

        def put(topic: str, schema: str, seconds: float, message: dict) -> None:
            nonlocal count
            nanoseconds = int(round(seconds * 1e9))
            writer.add_message(channel(topic, schema), nanoseconds, json.dumps(message).encode(), nanoseconds, count)
            count += 1

        if path_samples:
            put(PATH_TOPIC, "foxglove.PosesInFrame", wall0, path_message(path_samples, wall0))
        for _, robot, row in ordered_rows(rows_by_robot, t0):
            for message in row_messages(robot, row, t0, wall0):
                put(*message)
        writer.finish()
    return count


def ordered_rows(rows_by_robot: dict[int, list[dict]], t0: float) -> list[tuple[float, int, dict]]:
    """(t, robot, row) of every row from ``t0`` on, in time order (robots in id order at a tie)."""
    rows = ((row["t"], robot, row) for robot, robot_rows in rows_by_robot.items() for row in robot_rows)
    return sorted((item for item in rows if item[0] >= t0), key=lambda item: (item[0], item[1]))


def robot_topics(robot: int, true_pose: bool = True) -> dict[str, str]:
    """Robot ``robot``'s topics and their schemas (without ``true_pose``, no ``/robotN/true``)."""
    kinds = POSE_KINDS if true_pose else tuple(kind for kind in POSE_KINDS if kind != "true")
    topics = {f"/robot{robot}/{kind}": "foxglove.PoseInFrame" for kind in kinds}
    topics[f"/robot{robot}/telemetry"] = "omniformation.Telemetry"
    return topics


def path_message(path_samples: list[tuple[float, float, float]], seconds: float) -> dict:
    """The ``/path`` message (foxglove.PosesInFrame) at wall-clock ``seconds``."""
    return {"timestamp": stamp(seconds), "frame_id": FRAME, "poses": [pose(*p) for p in path_samples]}


def row_messages(robot: int, row: dict, t0: float, wall0: float) -> list[tuple[str, str, float, dict]]:
    """(topic, schema, wall-clock seconds, message) of one run-log row of robot ``robot``: its
    poses that are known, then its telemetry; ``t0`` and ``wall0`` as in :func:`write_run`."""
    seconds = wall0 + (row["t"] - t0)
    messages = []
    for kind in POSE_KINDS:
        if finite_pose(row.get(kind)):
            message = {"timestamp": stamp(seconds), "frame_id": FRAME, "pose": pose(*row[kind])}
            messages.append((f"/robot{robot}/{kind}", "foxglove.PoseInFrame", seconds, message))
    telemetry = {key: row[key] for key in TELEMETRY_KEYS if key in row and key != "t"}
    telemetry["t"] = row["t"] - t0
    messages.append((f"/robot{robot}/telemetry", "omniformation.Telemetry", seconds, json_safe(telemetry)))
    return messages


def json_safe(value):
    """NaN and infinities are not JSON: they become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list | tuple):
        return [json_safe(item) for item in value]
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    return value


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.mcap_log LOGDIR``: the older spelling of ``omni-log LOGDIR``
    (:mod:`tools.log_export`), kept for a while."""
    from tools.log_export import main as omni_log

    return omni_log(argv, prog="python -m tools.mcap_log")


if __name__ == "__main__":
    raise SystemExit(main())
