"""Every key of the robot and fleet files reaches the run-time configuration it sets.

A key that is parsed, bounded and documented but then dropped on the way to the object it
configures looks like it works: the file loads, the schema shows it, and the robot ignores it.
So for each key of the robot file's and the fleet file's schemas, the test writes a valid value
other than the base one and checks that the loaded :class:`RobotConfig` differs from the base
one's. A key added to a schema without a row in :data:`VALUES` fails here, by name.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import shutil
import typing
from pathlib import PurePath

import msgspec
import numpy as np
import pytest

from robot_agent.config import schemas
from robot_agent.config.robot import load_robot_config

ROBOT = """\
fleet = "fleet.toml"

[robot]
id = 1
name = "omni-1"

[kinematics]
wheel_distance_m = 0.185
wheel_radius_m = 0.04
gear_ratio = 12.0
encoder_counts_per_turn = 2000
max_wheel_speed_rad_s = 40.0

[control]

[comms]
listen = ["tcp/127.0.0.1:7448"]

[drives]

[camera]

[supervisor]
"""

FLEET = """\
name = "lab"

[path]
builtin = "lemniscate"

[formation]
builtin = "paper"

[safety]

[field]

[network]

[network.members]
"""

# (file, table, key) -> the TOML value it is set to. Tables are dotted ("" for top-level keys).
VALUES: dict[tuple[str, str, str], str] = {
    ("robot", "", "fleet"): '"other-fleet.toml"',
    ("robot", "robot", "id"): "2",
    ("robot", "robot", "name"): '"omni-9"',
    ("robot", "kinematics", "wheel_distance_m"): "0.2",
    ("robot", "kinematics", "wheel_radius_m"): "0.05",
    ("robot", "kinematics", "gear_ratio"): "10.0",
    ("robot", "kinematics", "encoder_counts_per_turn"): "4096",
    ("robot", "kinematics", "max_wheel_speed_rad_s"): "30.0",
    ("robot", "kinematics", "wheel_angle_deg"): "25.0",
    ("robot", "kinematics", "wheel_signs"): "[1, -1, 1]",
    # Each wheel's own keys reach the configuration in tests/test_wheel_layouts.py.
    ("robot", "kinematics", "wheels"): "["
    + ", ".join(f"{{ angle_deg = {angle}, distance_m = 0.2 }}" for angle in (45.0, 135.0, -135.0, -45.0))
    + "]",
    ("robot", "control", "table_i"): '"leader"',
    ("robot", "control", "q"): "[2.0, 2.0, 2.0]",
    ("robot", "control", "r"): "[0.5, 0.5, 0.5]",
    ("robot", "control", "horizon"): "10",
    ("robot", "control", "alpha"): "1.5",
    ("robot", "control", "beta"): "1.5",
    ("robot", "control", "gamma"): "1.5",
    ("robot", "control", "max_wheel_acceleration_rad_s2"): "80.0",
    ("robot", "control", "max_speed_m_s"): "1.0",
    ("robot", "control", "max_yaw_rate_rad_s"): "2.5",
    ("robot", "control", "max_path_rate_m_s"): "0.7",
    ("robot", "control", "path_rate_weight"): "2.0",
    ("robot", "control", "max_iterations"): "2",
    ("robot", "control", "cold_start_iterations"): "5",
    ("robot", "control", "max_consecutive_failures"): "3",
    ("robot", "control", "min_period_s"): "0.025",
    ("robot", "control", "max_period_s"): "0.07",
    ("robot", "control", "period_margin"): "0.5",
    ("robot", "control", "period_window"): "30",
    ("robot", "comms", "mode"): '"client"',
    ("robot", "comms", "listen"): '["tcp/127.0.0.1:7449"]',
    ("robot", "comms", "connect"): '["tcp/127.0.0.1:7446"]',
    ("robot", "comms", "multicast_scouting"): "true",
    ("robot", "comms", "zenoh_config"): '"zenoh.json5"',
    ("robot", "comms", "tls"): '{ ca = "ca.pem", certificate = "robot.pem", key = "robot.key" }',
    ("robot", "comms.tls", "ca"): '"other-ca.pem"',
    ("robot", "comms.tls", "certificate"): '"other.pem"',
    ("robot", "comms.tls", "key"): '"other.key"',
    ("robot", "comms.tls", "mutual"): "false",
    ("robot", "drives", "backend"): '"cia402"',
    ("robot", "drives", "dictionary"): '"epos4.dcf"',
    ("robot", "drives", "velocity_unit"): '"rpm"',
    ("robot", "drives", "can"): '"socketcan:can1"',
    ("robot", "drives", "node_ids"): "[4, 5, 6]",
    ("robot", "drives", "serial_numbers"): "[11, 12, 13]",
    ("robot", "drives", "heartbeat_timeout_ms"): "300",
    ("robot", "drives", "sdo_timeout_ms"): "600",
    ("robot", "drives", "low_supply_warning_v"): "22.0",
    ("robot", "drives", "low_supply_hold_v"): "20.0",
    ("robot", "camera", "source"): '"file"',
    ("robot", "camera", "device"): '"/dev/video2"',
    ("robot", "camera", "model"): '"camera.toml"',
    ("robot", "camera", "rate_hz"): "25.0",
    ("robot", "camera", "pixel_format"): '"MJPG"',
    ("robot", "supervisor", "min_confidence"): "0.3",
    ("robot", "supervisor", "camera_timeout_s"): "0.4",
    ("robot", "supervisor", "max_overrun_streak"): "12",
    ("robot", "supervisor", "max_cycle_gap_s"): "0.2",
    ("robot", "supervisor", "max_tracking_error_m"): "0.3",
    ("robot", "supervisor", "follower_timeout_s"): "0.6",
    ("robot", "supervisor", "wait_for_followers"): "false",
    ("robot", "supervisor", "slow_down_error_m"): "[0.2, 0.5]",
    ("robot", "supervisor", "brake_m_s2"): "0.6",
    ("fleet", "", "name"): '"lab2"',
    ("fleet", "", "speed_m_s"): "0.3",
    ("fleet", "path", "curve"): '"circle"',
    ("fleet", "path", "a"): "2.5",
    ("fleet", "path", "b"): "2.2",
    ("fleet", "path", "radius"): "2.8",
    ("fleet", "path", "center"): "[0.5, 0.0]",
    ("fleet", "path", "closed"): "false",
    (
        "fleet",
        "path",
        "points",
    ): "[[3.2, 0.0], [2.1, 2.1], [0.0, 3.2], [-2.1, 2.1], [-3.2, 0.0], [-2.1, -2.1], [0.0, -3.2]]",
    ("fleet", "path", "file"): '"track2.csv"',
    ("fleet", "path", "builtin"): '"lemniscate"',
    ("fleet", "formation", "name"): '"other"',
    ("fleet", "formation", "version"): "7",
    ("fleet", "formation", "shapes"): "{ line = { 1 = [-0.8, 0.5], 2 = [-0.8, -0.5] } }",
    ("fleet", "formation", "schedule"): '[{ shape = "line" }, { shape = "wide", window = [6.2, 9.2] }]',
    ("fleet", "formation", "file"): '"formation2.toml"',
    ("fleet", "formation", "builtin"): '"paper"',
    ("fleet", "safety", "robot_radius_m"): "0.2",
    ("fleet", "safety", "clearance_m"): "0.12",
    ("fleet", "safety", "curvature_margin"): "0.3",
    ("fleet", "safety", "min_progress"): "0.1",
    ("fleet", "field", "file"): '"field.toml"',
    ("fleet", "network", "operators"): "[201]",
    ("fleet", "network", "max_path_rate_m_s"): "0.9",
    ("fleet", "network", "min_period_s"): "0.01",
    ("fleet", "network", "max_period_s"): "0.9",
    ("fleet", "network", "plan_timeout_s"): "0.6",
    ("fleet", "network", "max_future_s"): "0.3",
    ("fleet", "network", "command_max_age_s"): "4.0",
    ("fleet", "network", "clock_max_round_trip_ms"): "40",
    ("fleet", "network", "clock_max_jump_ms"): "40",
    ("fleet", "network", "clock_max_drift_ppm"): "400",
    ("fleet", "network", "state_rate_hz"): "12",
    ("fleet", "network.members", "robots"): '["leader", "follower-1", "follower-2"]',
    ("fleet", "network.members", "stations"): '["station"]',
}

# Keys that go with others: the rest of their table in the base file, and what else changes
# with the key's row of VALUES in the changed one. None removes a key.
NO_BUILTIN = {"builtin": None}
RING = "[[3.0, 0.0], [2.1, 2.1], [0.0, 3.0], [-2.1, 2.1], [-3.0, 0.0], [-2.1, -2.1], [0.0, -3.0], [2.1, -2.1]]"
WAYPOINTS = {**NO_BUILTIN, "curve": '"waypoints"', "closed": "true", "points": RING}
CIRCLE = {**NO_BUILTIN, "curve": '"circle"', "radius": "2.5"}
TLS = {"ca": '"ca.pem"', "certificate": '"robot.pem"', "key": '"robot.key"'}
LINE = "{ line = { 1 = [-0.7, 0.5], 2 = [-0.7, -0.5] } }"
WIDE = "{ line = { 1 = [-0.7, 0.5], 2 = [-0.7, -0.5] }, wide = { 1 = [-0.8, 0.6], 2 = [-0.8, -0.6] } }"
INLINE = {**NO_BUILTIN, "name": '"inline"', "shapes": LINE, "schedule": '[{ shape = "line" }]'}
CONTEXT: dict[tuple[str, str, str], tuple[dict[str, str | None], dict[str, str | None]]] = {
    ("robot", "comms", "mode"): ({}, {"connect": '["tcp/127.0.0.1:7447"]'}),
    ("robot", "kinematics", "wheels"): ({}, {"wheel_distance_m": None}),
    ("robot", "drives", "backend"): ({}, {"dictionary": '"drive.eds"', "velocity_unit": '"increments_per_s"'}),
    ("robot", "control", "q"): ({"q": "[1.0, 1.0, 1.0]", "r": "[0.5, 0.5, 0.5]"}, {}),
    ("robot", "control", "r"): ({"q": "[2.0, 2.0, 2.0]", "r": "[1.0, 1.0, 1.0]"}, {}),
    ("robot", "comms.tls", "ca"): (TLS, {}),
    ("robot", "comms.tls", "certificate"): (TLS, {}),
    ("robot", "comms.tls", "key"): (TLS, {}),
    ("robot", "comms.tls", "mutual"): (TLS, {}),
    ("fleet", "path", "curve"): ({}, {**NO_BUILTIN, "radius": "2.5"}),
    ("fleet", "path", "a"): ({**NO_BUILTIN, "curve": '"lemniscate"', "a": "2.3"}, {}),
    ("fleet", "path", "b"): ({**NO_BUILTIN, "curve": '"ellipse"', "a": "3.0", "b": "2.0"}, {}),
    ("fleet", "path", "radius"): (CIRCLE, {}),
    ("fleet", "path", "center"): (CIRCLE, {}),
    ("fleet", "path", "closed"): (WAYPOINTS, {}),
    ("fleet", "path", "points"): (WAYPOINTS, {}),
    ("fleet", "path", "file"): ({**WAYPOINTS, "points": None, "file": '"track.csv"'}, {}),
    ("fleet", "path", "builtin"): (CIRCLE, {"curve": None, "radius": None}),
    ("fleet", "formation", "name"): (INLINE, {}),
    ("fleet", "formation", "version"): (INLINE, {}),
    ("fleet", "formation", "shapes"): (INLINE, {}),
    ("fleet", "formation", "schedule"): ({**INLINE, "shapes": WIDE}, {}),
    ("fleet", "formation", "file"): ({**NO_BUILTIN, "file": '"formation.toml"'}, {}),
    ("fleet", "formation", "builtin"): (INLINE, {"name": None, "shapes": None, "schedule": None}),
    ("fleet", "network.members", "stations"): ({"robots": '["leader", "follower-1", "follower-2"]'}, {}),
}

# Keys whose base value is their only valid one today; the test says so instead of passing them.
ONE_VALUE: dict[tuple[str, str, str], str] = {}
# A key standing for a whole table of its own, set by its keys' rows.
TABLES = {("robot", "comms", "tls"): "comms.tls"}


def schema_keys(struct: type, file: str, table: str = "") -> list[tuple[str, str, str]]:
    """Every leaf key of ``struct`` as (file, table, key); nested Structs are tables."""
    keys = []
    hints = typing.get_type_hints(struct, include_extras=True)
    for field in msgspec.structs.fields(struct):
        nested = _struct_of(hints[field.name])
        if (file, table, field.name) in TABLES:
            keys.append((file, table, field.name))
            keys.extend(schema_keys(nested, file, TABLES[(file, table, field.name)]))
        elif nested is not None and (file, table, field.name) not in VALUES:
            keys.extend(schema_keys(nested, file, f"{table}.{field.name}".lstrip(".")))
        else:
            keys.append((file, table, field.name))
    return keys


def _struct_of(hint) -> type | None:
    """The Struct type ``hint`` is (or is optionally), None for any other type."""
    while typing.get_origin(hint) is typing.Annotated:
        hint = typing.get_args(hint)[0]
    union = typing.get_origin(hint) in (typing.Union, type(int | None))
    options = [a for a in typing.get_args(hint) if a is not type(None)] if union else [hint]
    for option in options:
        if isinstance(option, type) and issubclass(option, msgspec.Struct):
            return option
    return None


def fingerprint(value, depth: int = 0):
    """A comparable image of a run-time configuration: dataclasses, Structs, plain objects and
    arrays by their contents (two loads of one file give equal images)."""
    if depth > 16:
        return "..."
    if value is None or isinstance(value, (bool, int, float, str, bytes)):
        return value
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, np.ndarray):
        return ("array", value.shape, hashlib.sha1(np.ascontiguousarray(value).tobytes()).hexdigest())
    if isinstance(value, (list, tuple)):
        return tuple(fingerprint(item, depth + 1) for item in value)
    if isinstance(value, (set, frozenset)):
        return tuple(sorted(repr(fingerprint(item, depth + 1)) for item in value))
    if isinstance(value, dict):
        return tuple(sorted((repr(key), fingerprint(item, depth + 1)) for key, item in value.items()))
    if callable(value) and not hasattr(value, "__dict__"):
        return getattr(value, "__qualname__", repr(value))
    if dataclasses.is_dataclass(value):
        fields = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    elif isinstance(value, msgspec.Struct):
        fields = {name: getattr(value, name) for name in value.__struct_fields__}
    elif hasattr(value, "__dict__"):
        fields = {name: item for name, item in vars(value).items() if not callable(item) or hasattr(item, "__dict__")}
    elif hasattr(value, "__slots__"):
        fields = {name: getattr(value, name) for name in value.__slots__ if hasattr(value, name)}
    else:
        return repr(value)
    return (
        type(value).__qualname__,
        tuple((name, fingerprint(item, depth + 1)) for name, item in sorted(fields.items())),
    )


def with_key(text: str, table: str, key: str, value: str | None) -> str:
    """``text`` (TOML) with ``key`` of ``table`` set to ``value`` (None: removed)."""
    lines = text.splitlines()
    if table and f"[{table}]" not in lines:
        lines += ["", f"[{table}]"]
    start = 0 if table == "" else lines.index(f"[{table}]") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("[")), len(lines))
    kept = [line for line in lines[start:end] if not line.startswith(f"{key} =")]
    if value is not None:
        kept.insert(0, f"{key} = {value}")
    return "\n".join([*lines[:start], *kept, *lines[end:]]) + "\n"


def write_files(folder, settings: dict[tuple[str, str, str], str | None]) -> None:
    texts = {"robot": ROBOT, "fleet": FLEET}
    for (file, table, key), value in settings.items():
        texts[file] = with_key(texts[file], table, key, value)
    (folder / "robot.toml").write_text(texts["robot"])
    (folder / "fleet.toml").write_text(texts["fleet"])


@pytest.fixture
def folder(tmp_path):
    from localization.camera import CameraModel
    from robot_agent.config.camera_file import camera_file_text

    (tmp_path / "other-fleet.toml").write_text(with_key(FLEET, "", "name", '"other"'))
    (tmp_path / "zenoh.json5").write_text("{}\n")
    for name in ("ca.pem", "robot.pem", "robot.key", "other-ca.pem", "other.pem", "other.key"):
        (tmp_path / name).write_text("not read when the configuration loads\n")
    (tmp_path / "camera.toml").write_text(camera_file_text(CameraModel(center_px=(241.5, 238.0))))
    ring = [(3.0, 0.0), (2.1, 2.1), (0.0, 3.0), (-2.1, 2.1), (-3.0, 0.0), (-2.1, -2.1), (0.0, -3.0), (2.1, -2.1)]
    for name, scale in (("track.csv", 1.0), ("track2.csv", 1.1)):
        (tmp_path / name).write_text("".join(f"{x * scale},{y * scale}\n" for x, y in ring))
    for name, p in (("formation.toml", -0.7), ("formation2.toml", -0.8)):
        text = f'name = "file"\nversion = 3\n\n[shapes.line]\n1 = [{p}, 0.5]\n2 = [{p}, -0.5]\n'
        (tmp_path / name).write_text(text + '\n[[schedule]]\nshape = "line"\n')
    (tmp_path / "field.toml").write_text("[field]\nlength = 10.0\nwidth = 7.0\n")
    data = PurePath(__file__).parent.parent / "drivers" / "data"
    for name, source in (("epos4.dcf", "epos4_50_15_node1.dcf"), ("drive.eds", "cia402_drive.eds")):
        shutil.copyfile(data / source, tmp_path / name)
    return tmp_path


def loaded(folder, settings: dict[tuple[str, str, str], str | None]):
    write_files(folder, settings)
    return fingerprint(load_robot_config(folder / "robot.toml"))


def test_every_key_of_the_robot_and_fleet_files_has_a_row():
    keys = set(schema_keys(schemas.RobotFile, "robot")) | set(schema_keys(schemas.FleetFile, "fleet"))
    covered = set(VALUES) | set(ONE_VALUE)
    assert not keys - covered, f"keys without a row in VALUES: {sorted(keys - covered)}"
    assert not covered - keys, f"rows for keys the schemas do not have: {sorted(covered - keys)}"


@pytest.mark.parametrize("key", sorted(VALUES), ids=lambda key: ".".join(part for part in key if part))
def test_a_key_reaches_the_configuration(folder, key):
    file, table, _ = key
    base_table, changed_table = CONTEXT.get(key, ({}, {}))
    settings = {(file, table, name): value for name, value in base_table.items()}
    base = loaded(folder, settings)
    settings.update({(file, table, name): value for name, value in changed_table.items()})
    changed = loaded(folder, {**settings, key: VALUES[key]})
    assert changed != base, f"{key} = {VALUES[key]} loads, and changes nothing in the run-time configuration"
