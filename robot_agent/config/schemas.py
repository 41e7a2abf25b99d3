"""The schemas of the robot, station, fleet, camera and field files: each key, its unit and bounds.

One :class:`~robot_agent.config.toml_reader.Schema` Struct per TOML table; :func:`robot_agent.config.toml_reader.decode`
checks a file against it (types, bounds, unknown keys) and :mod:`robot_agent.config.robot` builds the
run-time objects from the result, checking what involves several keys. Defaults are written
once: those of run-time settings below this module (``SupervisorSettings()``, ``SafetyLimits()``,
``FieldDimensions()``, …) are read from them, and ``robot_agent.config.robot``'s own dataclasses
(``FleetNetwork``, ``DrivesConfig``, ``CameraConfig``) read theirs from the Structs here.
``omni-fleet schema`` writes these as JSON Schema for editors.

File names inside a file are relative to that file's folder. Units are in the key names.
"""

from __future__ import annotations

from typing import Annotated, Literal

from msgspec import Meta

from drivers.cameras import CAMERAS
from drivers.cia402 import VELOCITY_UNITS
from drivers.wheel_drives import BACKENDS
from localization.field import MAX_RESOLUTION, FieldDimensions
from robot_agent.config.formation_file import FormationTable
from robot_agent.config.path_file import PathTable
from robot_agent.config.toml_reader import Finite, NonNegative, Positive, Schema
from robot_agent.control.settings import TABLE_I, ControlLimitSettings, MPCSettings, TerminalGains
from robot_agent.geometry.formation import SafetyLimits
from robot_agent.runtime.timing import SamplingSettings
from robot_agent.safety.supervisor import SupervisorSettings

SenderId = Annotated[int, Meta(ge=0, le=255)]
NodeId = Annotated[int, Meta(ge=1, le=127)]
Sign = Literal[1, -1]
FileName = Annotated[str, Meta(min_length=1, description="a file, relative to this file's folder")]
Endpoints = tuple[Annotated[str, Meta(description='a Zenoh endpoint such as "tls/192.168.10.11:7447"')], ...]

_SUPERVISOR = SupervisorSettings()
_SAMPLING = SamplingSettings()
_LIMITS = ControlLimitSettings()
_GAINS = TerminalGains()
_MPC = MPCSettings.__dataclass_fields__
_SAFETY = SafetyLimits()
_FIELD = FieldDimensions()


def _default(name: str):
    return _MPC[name].default


# -- the fleet file --------------------------------------------------------------------------------


class SafetyTable(Schema, frozen=True):
    """``[safety]``: the distances every formation is checked against, on the actual path."""

    robot_radius_m: Annotated[float, Meta(gt=0.0, description="the robot's footprint radius [m]")] = (
        _SAFETY.robot_radius
    )
    clearance_m: Annotated[float, Meta(ge=0.0, description="free space between two footprints [m]")] = _SAFETY.clearance
    curvature_margin: Annotated[float, Meta(ge=0.0, le=0.9, description="kept from 1 / curvature")] = (
        _SAFETY.curvature_margin
    )
    min_progress: Annotated[float, Meta(ge=0.0, le=0.9, description="least ds_i / ds_c of a follower")] = (
        _SAFETY.min_progress
    )


class FieldTable(Schema, frozen=True):
    """The field whose lines the cameras see (``[field]`` of a field file; defaults: RoboCup MSL)."""

    length: Positive = _FIELD.length
    width: Positive = _FIELD.width
    line_width: Positive = _FIELD.line_width
    center_circle_radius: Positive = _FIELD.center_circle_radius
    penalty_area_depth: Positive = _FIELD.penalty_area_depth
    penalty_area_width: Positive = _FIELD.penalty_area_width
    goal_area_depth: Positive = _FIELD.goal_area_depth
    goal_area_width: Positive = _FIELD.goal_area_width
    border: Annotated[float, Meta(gt=0.0, description="floor beyond the outer lines the camera sees [m]")] = (
        _FIELD.border
    )
    resolution: Annotated[float, Meta(gt=0.0, le=MAX_RESOLUTION, description="grid of the likelihood field [m]")] = (
        MAX_RESOLUTION
    )


class FieldFile(Schema, frozen=True):
    """A field file: its ``[field]`` table [m]."""

    field: FieldTable = FieldTable()


class FieldReference(Schema, frozen=True):
    """``[field]`` of a fleet file: ``file`` names a field file (absent: a RoboCup MSL field)."""

    file: FileName | None = None


class MembersTable(Schema, frozen=True):
    """``[network.members]``: the mTLS certificate common names that define the access control."""

    robots: tuple[Annotated[str, Meta(description="robot 0's, 1's, … certificate common name")], ...] = ()
    stations: tuple[Annotated[str, Meta(description="an operator station's certificate common name")], ...] = ()


class NetworkTable(Schema, frozen=True):
    """``[network]``: who may send what, and the limits every robot checks messages against."""

    operators: Annotated[
        tuple[SenderId, ...], Meta(min_length=1, description="sender ids that may stop and resume, stations' first")
    ] = (200,)
    max_path_rate_m_s: Annotated[float, Meta(gt=0.0, le=10.0, description="ṡ_max of the fleet [m/s]")] = 0.8
    min_period_s: Annotated[float, Meta(ge=0.001, le=1.0, description="the least δ a plan may have [s]")] = 0.005
    max_period_s: Annotated[float, Meta(ge=0.001, le=1.0, description="the largest δ a plan may have [s]")] = 1.0
    plan_timeout_s: Annotated[float, Meta(ge=0.05, le=10.0, description="an older plan: the leader is lost [s]")] = 0.5
    max_future_s: Annotated[float, Meta(ge=0.0, le=5.0, description="stamps further ahead are refused [s]")] = 0.2
    command_max_age_s: Annotated[
        float, Meta(ge=0.1, le=60.0, description="an older stop or resume is ignored (never an emergency stop) [s]")
    ] = 5.0
    clock_max_round_trip_ms: Annotated[float, Meta(ge=1.0, le=1000.0, description="longest clock exchange used")] = 50.0
    clock_max_jump_ms: Annotated[float, Meta(ge=1.0, le=10_000.0, description="largest offset change per exchange")] = (
        50.0
    )
    clock_max_drift_ppm: Annotated[
        float,
        Meta(ge=1.0, le=100_000.0, description="largest rate between two robots' clocks; beyond it a robot holds"),
    ] = 500.0
    state_rate_hz: Annotated[
        float, Meta(ge=1.0, le=1000.0, description="each robot's state message: this often, and on a change of state")
    ] = 10.0
    members: MembersTable = MembersTable()


class FleetFile(Schema, frozen=True):
    """A fleet file: what every robot of the fleet shares."""

    name: Annotated[str, Meta(description="the fleet's name: letters, digits, '-' and '_'")]
    path: PathTable
    formation: FormationTable
    speed_m_s: Annotated[float, Meta(ge=0.0, description="u_o, the leader's desired speed along the path [m/s]")] = 0.4
    safety: SafetyTable = SafetyTable()
    field: FieldReference = FieldReference()
    network: NetworkTable = NetworkTable()


# -- the robot file --------------------------------------------------------------------------------


class RobotTable(Schema, frozen=True):
    """``[robot]``: who this robot is."""

    id: Annotated[int, Meta(ge=0, le=255, description="the robot's id; 0 is the leader's formation slot")]
    name: Annotated[str, Meta(description="default: omni-<id>")] | None = None


class WheelTable(Schema, frozen=True):
    """``[[kinematics.wheels]]``: one omni wheel, in the drives' order (docs/wheel-geometry.md).
    Its place: ``angle_deg`` and ``distance_m``, or ``x_m`` and ``y_m``; the rest defaults to
    ``[kinematics]``'s."""

    angle_deg: (
        Annotated[float, Meta(ge=-360.0, le=360.0, description="direction of its contact point [deg]")] | None
    ) = None
    distance_m: (
        Annotated[float, Meta(ge=0.0, description="its contact point's distance from the centre [m]")] | None
    ) = None
    x_m: Annotated[float, Meta(description="its contact point, forward of the centre [m]")] | None = None
    y_m: Annotated[float, Meta(description="its contact point, left of the centre [m]")] | None = None
    rolling_deg: (
        Annotated[
            float,
            Meta(
                ge=-360.0,
                le=360.0,
                description="where a positive wheel speed drives the robot at the wheel (default: angle + 90°) [deg]",
            ),
        ]
        | None
    ) = None
    radius_m: Annotated[float, Meta(gt=0.0, description="default: [kinematics] wheel_radius_m [m]")] | None = None
    gear_ratio: Annotated[float, Meta(gt=0.0, description="default: [kinematics] gear_ratio")] | None = None
    encoder_counts_per_turn: Annotated[int, Meta(ge=1, description="default: [kinematics]'s")] | None = None
    sign: Annotated[Sign, Meta(description="-1 for a motor mounted the other way")] = 1


class KinematicsTable(Schema, frozen=True):
    """``[kinematics]``: eq. 7 and the drive train (docs/wheel-geometry.md): the paper's three
    wheels (``wheel_distance_m``, ``wheel_angle_deg``, ``wheel_signs``) or any layout of n wheels
    (``[[kinematics.wheels]]``)."""

    wheel_radius_m: Positive
    gear_ratio: Annotated[float, Meta(gt=0.0, description="motor turns per wheel turn")]
    encoder_counts_per_turn: Annotated[int, Meta(ge=1, description="per motor turn, after quadrature")]
    max_wheel_speed_rad_s: Positive
    wheel_distance_m: (
        Annotated[float, Meta(gt=0.0, description="the paper's layout: L_w, robot centre to each wheel [m]")] | None
    ) = None
    wheel_angle_deg: (
        Annotated[
            float,
            Meta(
                ge=-90.0,
                le=90.0,
                description="the paper's layout: δ, wheel 1 rolls towards +δ, mounted at δ - 90° (default 30) [deg]",
            ),
        ]
        | None
    ) = None
    wheel_signs: (
        Annotated[tuple[Sign, Sign, Sign], Meta(description="the paper's layout: -1 for a motor mounted the other way")]
        | None
    ) = None
    wheels: (
        Annotated[tuple[WheelTable, ...], Meta(min_length=3, max_length=8, description="any layout, in drive order")]
        | None
    ) = None


class ControlTable(Schema, frozen=True):
    """``[control]``: the NMPC (paper, section IV) and the adaptive sampling period; all optional."""

    table_i: (
        Annotated[
            Literal[tuple(TABLE_I)],  # type: ignore[valid-type]
            Meta(description="Q and R from Table I's column (default: the robot's role and slot)"),
        ]
        | None
    ) = None
    q: tuple[Positive, Positive, Positive] | None = None
    r: tuple[Positive, Positive, Positive] | None = None
    horizon: Annotated[int, Meta(ge=1, le=200, description="N steps of δ_k")] = _default("horizon")
    alpha: Annotated[float, Meta(ge=0.0, description="terminal controller gain, eq. 14")] = _GAINS.alpha
    beta: NonNegative = _GAINS.beta
    gamma: NonNegative = _GAINS.gamma
    max_wheel_acceleration_rad_s2: Positive = _LIMITS.max_wheel_acceleration
    max_speed_m_s: Positive = _LIMITS.max_speed
    max_yaw_rate_rad_s: Positive = _LIMITS.max_yaw_rate
    max_path_rate_m_s: Annotated[float, Meta(gt=0.0, description="ṡ_max of the leader's virtual vehicle")] = (
        _LIMITS.max_path_rate
    )
    path_rate_weight: Positive = _default("path_rate_weight")
    max_iterations: Annotated[int, Meta(ge=1, le=50, description="SQP iterations per solve")] = _default(
        "max_iterations"
    )
    cold_start_iterations: Annotated[int, Meta(ge=1, le=100)] = _default("cold_start_iterations")
    max_consecutive_failures: Annotated[int, Meta(ge=1)] = _default("max_consecutive_failures")
    min_period_s: Annotated[float, Meta(ge=0.005, le=1.0, description="least sampling period δ_k [s]")] = (
        _SAMPLING.minimum
    )
    max_period_s: Annotated[float, Meta(ge=0.005, le=1.0, description="largest sampling period δ_k [s]")] | None = None
    period_margin: Annotated[float, Meta(ge=0.0, le=5.0, description="δ_k over the measured cycle, less 1")] = (
        _SAMPLING.margin
    )
    period_window: Annotated[int, Meta(ge=1, le=1000, description="cycles measured for δ_k")] = _SAMPLING.window


class TlsTable(Schema, frozen=True):
    """``[comms.tls]``: mutual TLS, every fleet member with a certificate from the fleet CA."""

    ca: FileName
    certificate: FileName
    key: FileName
    mutual: bool = True


class CommsTable(Schema, frozen=True):
    """``[comms]``: the Zenoh session (loopback-safe defaults; multicast scouting off)."""

    mode: Literal["peer", "client"] = "peer"
    listen: Endpoints = ()
    connect: Endpoints = ()
    multicast_scouting: bool = False
    zenoh_config: Annotated[str, Meta(description="a Zenoh json5 file applied first")] | None = None
    tls: TlsTable | None = None


class DrivesTable(Schema, frozen=True):
    """``[drives]``: the wheel drives on CAN."""

    backend: Annotated[
        Literal[tuple(BACKENDS)],  # type: ignore[valid-type]
        Meta(description="the drives' driver: epos4 (maxon EPOS4) or cia402 (any CiA 402 drive, from its own EDS)"),
    ] = "epos4"
    dictionary: (
        Annotated[
            str,
            Meta(
                min_length=1,
                description="the drives' own EDS or DCF file, relative to this file (needed by cia402; epos4: maxon's)",
            ),
        ]
        | None
    ) = None
    velocity_unit: (
        Annotated[
            Literal[tuple(VELOCITY_UNITS)],  # type: ignore[valid-type]
            Meta(description="what the drives count 0x60FF and 0x606C in: rpm or increments_per_s (needed by cia402)"),
        ]
        | None
    ) = None
    can: Annotated[str, Meta(description="socketcan:IFACE or virtual:NAME")] = "socketcan:can0"
    node_ids: (
        Annotated[
            tuple[NodeId, ...],
            Meta(min_length=3, max_length=8, description="CANopen node ids of wheels 1 ... n (default: 1 ... n)"),
        ]
        | None
    ) = None
    serial_numbers: (
        Annotated[
            tuple[int, ...],
            Meta(min_length=3, max_length=8, description="0x1018:4 of each drive, so swapped wiring is found"),
        ]
        | None
    ) = None
    heartbeat_timeout_ms: Annotated[
        int, Meta(ge=100, le=5000, description="a drive without the host's heartbeat this long stops by itself")
    ] = 250
    sdo_timeout_ms: Annotated[int, Meta(ge=50, le=10_000, description="how long to wait for an SDO answer")] = 500
    low_supply_warning_v: (
        Annotated[float, Meta(gt=0.0, le=58.0, description="a supply voltage below this is warned about [V]")] | None
    ) = None
    low_supply_hold_v: (
        Annotated[float, Meta(gt=0.0, le=58.0, description="below this the robot holds until a resume [V]")] | None
    ) = None


class CameraTable(Schema, frozen=True):
    """``[camera]``: the omnidirectional camera."""

    source: Annotated[
        Literal[tuple(CAMERAS)],  # type: ignore[valid-type]
        Meta(description="v4l2 (the camera at device) or file (recorded frames: a video, or a folder of images)"),
    ] = "v4l2"
    device: Annotated[str, Meta(min_length=1, description="the V4L2 device, or the file or folder of frames")] = (
        "/dev/video0"
    )
    model: Annotated[str, Meta(description="the camera file of `omni-calibrate camera` (default: nominal)")] | None = (
        None
    )
    rate_hz: Annotated[
        float,
        Meta(
            ge=1.0, le=120.0, description="frames per second asked of the camera and read (the simulated one too) [Hz]"
        ),
    ] = 30.0
    pixel_format: Annotated[
        str,
        Meta(
            pattern="^[0-9A-Z]{4}$",
            description="v4l2: the pixel format, a FOURCC (YUYV, MJPG); the size is the camera model's",
        ),
    ] = "YUYV"


class SupervisorTable(Schema, frozen=True):
    """``[supervisor]``: the safety thresholds (robot_agent.safety.supervisor)."""

    min_confidence: Annotated[float, Meta(ge=0.0, le=1.0, description="least localization confidence")] = (
        _SUPERVISOR.min_confidence
    )
    camera_timeout_s: Annotated[float, Meta(ge=0.05, le=5.0, description="no frame for longer: the robot holds")] = (
        _SUPERVISOR.camera_timeout_s
    )
    max_overrun_streak: Annotated[int, Meta(ge=1, le=1000, description="overruns in a row before a stop")] = (
        _SUPERVISOR.max_overrun_streak
    )
    max_cycle_gap_s: (
        Annotated[float, Meta(ge=0.01, le=5.0, description="longest time between two cycles' starts (default 2 δ_max)")]
        | None
    ) = None
    max_tracking_error_m: (
        Annotated[float, Meta(gt=0.0, le=10.0, description="setting off further from its reference, a robot holds")]
        | None
    ) = None
    follower_timeout_s: Annotated[float, Meta(ge=0.05, le=10.0, description="leader: a follower's state is stale")] = (
        _SUPERVISOR.follower_timeout_s
    )
    wait_for_followers: Annotated[bool, Meta(description="leader: stop the virtual vehicle for a stale follower")] = (
        _SUPERVISOR.wait_for_followers
    )
    slow_down_error_m: Annotated[
        tuple[NonNegative, ...], Meta(description="leader: ṡ from u_o to 0 over [start, stop] of an error, or []")
    ] = tuple(_SUPERVISOR.slow_down_error_m or ())
    brake_m_s2: Annotated[float, Meta(ge=0.05, le=10.0, description="deceleration of a stop")] = _SUPERVISOR.brake_m_s2


class RobotFile(Schema, frozen=True):
    """A robot file: one robot of a fleet."""

    fleet: Annotated[str, Meta(min_length=1, description="the fleet file, relative to this file")]
    robot: RobotTable
    kinematics: KinematicsTable
    control: ControlTable = ControlTable()
    comms: CommsTable = CommsTable()
    drives: DrivesTable = DrivesTable()
    camera: CameraTable = CameraTable()
    supervisor: SupervisorTable = SupervisorTable()


class StationFile(Schema, frozen=True):
    """A station file: an operator station of ``omni-fleet``."""

    fleet: Annotated[str, Meta(min_length=1, description="the fleet file, relative to this file")]
    operator_id: SenderId | None = None
    comms: CommsTable = CommsTable()


# -- the camera file (omni-calibrate camera) -------------------------------------------------------


class RadialTable(Schema, frozen=True):
    """``[radial]``: the mirror's mapping, increasing together."""

    pixel_radius: Annotated[tuple[Finite, ...], Meta(min_length=2, description="[px] from the mirror's centre")]
    ground_distance_m: Annotated[tuple[Finite, ...], Meta(min_length=2, description="[m] seen at that radius")]


class MaskTable(Schema, frozen=True):
    """``[mask]``: the useful ring of the image [px]."""

    inner_px: NonNegative = 0.0
    outer_px: Positive | None = None


Level = Annotated[int, Meta(ge=0, le=255)]


class ColorsTable(Schema, frozen=True):
    """``[colors]``: the pixel classes the calibration learned (localization.lines.ColorClasses), BGR."""

    white_min: Annotated[Level, Meta(description="white: every channel at least this")]
    white_max_spread: Annotated[Level, Meta(description="white: channels differ by at most this")]
    green_min: Annotated[Level, Meta(description="green: G at least this")]
    green_margin: Annotated[Level, Meta(description="green: G - max(B, R) at least this")]


class CameraFile(Schema, frozen=True):
    """A camera file (``omni-calibrate camera``): the omnidirectional camera's model
    (localization.camera) and, once calibrated on the field, its colour classes."""

    center_px: Annotated[tuple[float, float], Meta(description="the mirror's centre in the image [px]")]
    radial: RadialTable
    angle_offset_rad: Finite = 0.0
    image_size: tuple[Annotated[int, Meta(ge=1)], Annotated[int, Meta(ge=1)]] = (480, 480)
    mask: MaskTable = MaskTable()
    colors: ColorsTable | None = None


SCHEMAS: dict[str, type] = {
    "robot": RobotFile,
    "station": StationFile,
    "fleet": FleetFile,
    "camera": CameraFile,
    "field": FieldFile,
}
"""The files of this module, by the name ``omni-fleet schema`` gives their JSON Schema."""
