"""Typed configuration of a robot and of its fleet, loaded from TOML at start-up.

A robot file names the fleet file it belongs to (shared by every robot of the fleet)::

    # robot.toml
    fleet = "fleet.toml"           # relative to this file

    [robot]
    id = 1                         # robot id in the fleet (0 is the leader's formation slot)
    name = "omni-1"

    [control]                      # NMPC; every key optional (Table I defaults)
    table_i = "follower1"          # Q, R from a column of Table I (or q = [...], r = [...]);
                                   # none of the three: the column of the robot's role and slot
    horizon = 20                   # N steps of δ_k

    [kinematics]                   # eq. 7 and the drive train
    wheel_angle_deg = 30.0         # δ, wheel orientation in the body frame
    wheel_distance_m = 0.185       # L_w
    wheel_radius_m = 0.04
    gear_ratio = 12.0              # motor turns per wheel turn
    encoder_counts_per_turn = 2000 # per motor turn, after quadrature
    wheel_signs = [1, 1, 1]
    max_wheel_speed_rad_s = 25.0

    [camera]                       # optional
    device = "/dev/video0"
    model = "camera.toml"          # from `omni-calibrate camera` (default: the nominal model)

    [supervisor]                   # optional: the safety thresholds (robot_agent.supervisor)
    camera_timeout_s = 0.3         # no new frame for longer: not localized, the robot holds
    follower_timeout_s = 0.5       # leader: a follower without a state for longer is stale
    wait_for_followers = true      # leader: stop the virtual vehicle for a stale/held follower
    slow_down_error_m = [0.15, 0.4] # leader: ṡ from u_o down to 0 over a follower's error

    # fleet.toml
    name = "lab"
    speed_m_s = 0.4                # u_o, the leader's desired speed along the path

    [path]                         # inline (see robot_agent.geometry.path_file) or file = "..."
    curve = "lemniscate"
    a = 2.3

    [formation]                    # builtin = "paper", or file = "formation.toml"
    builtin = "paper"

    [safety]
    robot_radius_m = 0.25
    clearance_m = 0.1

    [field]                        # optional: the field whose lines the cameras see
    file = "field.toml"            # (default: a RoboCup MSL field)

Loading checks everything, the formation included (collisions, curvature, progress, on the
actual path), and raises a one-line :class:`ConfigError` naming the file and key of the first
problem. Programs print it and exit with code 2, before any motor moves.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path as FilePath

import numpy as np

from comms.access_control import fleet_access_control
from comms.clock import ClockSynchronizer, FleetClock
from comms.publisher import Identity
from comms.session import SessionSettings, TlsSettings
from drivers.kinematics import OmniKinematics, WheelGearing
from localization.camera import CameraModel
from localization.field import Field
from robot_agent.control.settings import (
    TABLE_I,
    ControlLimitSettings,
    MPCSettings,
    TerminalGains,
    Weights,
    table_i_column,
)
from robot_agent.geometry import LEADER, Formation, FormationError, Path, SafetyLimits
from robot_agent.geometry.formation import BUILTIN_FORMATIONS
from robot_agent.geometry.formation_file import formation_from_table, read_formation_file
from robot_agent.geometry.path_file import path_from_table, read_path_file
from robot_agent.supervisor import SupervisorSettings
from robot_agent.timing import SamplingSettings
from robot_agent.toml_reader import ConfigError, Table, load_toml

_COMMON_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
BUILTIN_PATHS = {"lemniscate": FilePath(__file__).resolve().parent / "data" / "paths" / "lemniscate.toml"}
"""Paths shipped with the package, by name."""


@dataclass(frozen=True)
class FleetNetwork:
    """Who may send what on the fleet network, and the limits every robot checks messages against.

    Robot 0 (the leader) alone sends plans and is the time master.

    Attributes:
        operators: the sender ids that may stop and resume (each station has its own). With
            ``station_names``, the first ones are the stations', in their order: the station
            whose certificate is ``station_names[k]`` sends as ``operators[k]``.
        max_path_rate: ṡ_max of the fleet [m/s]; a plan above it by more than 5 % is refused.
        min_period, max_period: the δ a plan may have [s].
        plan_timeout: a plan older than this means the leader is lost [s].
        max_future: a plan or command stamped further ahead of the receiver's fleet clock is
            refused [s].
        command_max_age: a stop or resume older than this is ignored (an emergency stop never) [s].
        clock_max_round_trip: the longest clock exchange used [s].
        clock_max_jump: the largest clock offset change taken from one exchange [s].
        robot_names: the mTLS certificate common names of robot 0, 1, …; with ``station_names``
            they define the fleet's access control (empty: none).
        station_names: the common names of the operator stations' certificates.
    """

    operators: tuple[int, ...] = (200,)
    max_path_rate: float = 0.8
    min_period: float = 0.005
    max_period: float = 1.0
    plan_timeout: float = 0.5
    max_future: float = 0.2
    command_max_age: float = 5.0
    clock_max_round_trip: float = 0.05
    clock_max_jump: float = 0.05
    robot_names: tuple[str, ...] = ()
    station_names: tuple[str, ...] = ()

    def clock_synchronizer(self, session, identity: Identity, clock: FleetClock) -> ClockSynchronizer:
        """A synchronizer with the fleet's time master (robot 0, the leader) and clock limits."""
        return ClockSynchronizer(
            session,
            identity,
            clock,
            master=LEADER,
            max_round_trip=self.clock_max_round_trip,
            max_jump=self.clock_max_jump,
        )


@dataclass(frozen=True)
class FleetConfig:
    """What every robot of a fleet shares: the path, the formation, the safety distances and
    the network's rules."""

    name: str
    path: Path
    formation: Formation
    limits: SafetyLimits
    speed: float = 0.4
    field: Field | None = None
    file: FilePath | None = None
    network: FleetNetwork = dataclasses.field(default_factory=FleetNetwork)  # `field` is taken above

    @property
    def field_map(self) -> Field:
        """The field whose lines the cameras see (``[field]``; a RoboCup MSL field by default)."""
        return self.field if self.field is not None else Field()


@dataclass(frozen=True)
class CameraConfig:
    """The omnidirectional camera: its V4L2 device and its model (from ``omni-calibrate camera``).

    ``model_file`` is None when the robot uses the nominal model (an uncalibrated camera).
    """

    device: str = "/dev/video0"
    model: CameraModel | None = None
    model_file: FilePath | None = None

    @property
    def camera_model(self) -> CameraModel:
        return self.model if self.model is not None else CameraModel()


@dataclass(frozen=True)
class DriveTrainConfig:
    """Kinematics (eq. 7), gearing and the wheel speed limit [rad/s] of one robot."""

    kinematics: OmniKinematics
    gearing: WheelGearing
    max_wheel_speed: float


@dataclass(frozen=True)
class DrivesConfig:
    """The wheel drives: CAN bus spec, CANopen node ids of wheels 1-3, expected serial numbers.

    ``heartbeat_timeout_ms`` bounds both directions of the CANopen heartbeat watch: a drive that
    misses the host's heartbeat that long quick-stops by itself (0x1016), and the host faults a
    drive whose heartbeat is missing that long. ``sdo_timeout_ms``: how long the host waits for a
    drive's SDO answer (an EPOS4 answers within a millisecond; a slow host's own threads may not).
    """

    can: str = "socketcan:can0"
    node_ids: tuple[int, int, int] = (1, 2, 3)
    serial_numbers: tuple[int, int, int] | None = None
    heartbeat_timeout_ms: int = 250
    sdo_timeout_ms: int = 500


@dataclass(frozen=True)
class RobotConfig:
    """One robot: its identity, drive train, controller and fleet."""

    id: int
    name: str
    drive: DriveTrainConfig
    control: MPCSettings
    comms: SessionSettings
    fleet: FleetConfig
    drives: DrivesConfig = DrivesConfig()
    camera: CameraConfig = CameraConfig()
    sampling: SamplingSettings = field(default_factory=SamplingSettings)
    supervisor: SupervisorSettings = field(default_factory=SupervisorSettings)
    weights_given: bool = True  # [control] names table_i, q or r; else the agent takes its role's column
    file: FilePath | None = None


def load_fleet_config(file: str | FilePath) -> FleetConfig:
    """Load and validate a fleet file (path, formation, safety)."""
    return fleet_from_table(load_toml(file))


def fleet_from_table(table: Table) -> FleetConfig:
    name = table.string("name")
    if not name or not all(ch.isalnum() or ch in "-_" for ch in name):
        raise table.error("name", "fleet names use letters, digits, '-' and '_' only")
    speed = table.number("speed_m_s", 0.4, minimum=0.0)
    safety = table.table("safety", optional=True)
    limits = SafetyLimits(
        robot_radius=safety.number("robot_radius_m", 0.25, positive=True),
        clearance=safety.number("clearance_m", 0.1, minimum=0.0),
        curvature_margin=safety.number("curvature_margin", 0.2, minimum=0.0, maximum=0.9),
        min_progress=safety.number("min_progress", 0.05, minimum=0.0, maximum=0.9),
    )
    safety.finish()
    field = field_from_table(table.table("field", optional=True))
    network = network_from_table(table.table("network", optional=True))
    path = _path(table.table("path"))
    formation_table = table.table("formation")
    formation = _formation(formation_table)
    try:
        formation.check(path, limits)
    except FormationError as exc:
        raise formation_table.error(None, f"formation {formation.name!r} on path {path.name}: {exc}") from None
    table.finish()
    return FleetConfig(
        name=name,
        path=path,
        formation=formation,
        limits=limits,
        speed=speed,
        field=field,
        file=table.file,
        network=network,
    )


def network_from_table(table: Table) -> FleetNetwork:
    """``[network]`` of the fleet file (every key optional; see :class:`FleetNetwork`):
    ``operators``, ``max_path_rate_m_s``, ``min_period_s``, ``max_period_s``, ``plan_timeout_s``,
    ``max_future_s``, ``command_max_age_s``, ``clock_max_round_trip_ms``, ``clock_max_jump_ms``,
    and ``[network.members]`` with ``robots`` and ``stations`` (certificate common names)."""
    d = FleetNetwork()
    operators = table.numbers("operators", list(d.operators))
    if not operators or any(not (0 <= v <= 255 and v == int(v)) for v in operators):
        raise table.error("operators", f"sender ids in 0..255, at least one, got {operators}")
    minimum = table.number("min_period_s", d.min_period, minimum=0.001, maximum=1.0)
    maximum = table.number("max_period_s", d.max_period, minimum=minimum, maximum=1.0)
    members = table.table("members", optional=True)
    names = {}
    for key in ("robots", "stations"):
        value = members.raw(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) and _COMMON_NAME.fullmatch(v) for v in value):
            raise members.error(key, "expected an array of certificate common names (letters, digits, '.', '-', '_')")
        names[key] = tuple(value)
    if len(set(names["robots"]) | set(names["stations"])) != len(names["robots"]) + len(names["stations"]):
        raise members.error(None, "every member needs a common name of its own")
    members.finish()
    if len(set(operators)) != len(operators):
        raise table.error("operators", f"each sender id once, got {[int(v) for v in operators]}")
    if len(operators) < len(names["stations"]):
        raise table.error(
            "operators",
            f"one sender id per station of [network.members] stations, in their order (the first ids are "
            f"theirs): {len(names['stations'])} stations, got {[int(v) for v in operators]}",
        )
    network = FleetNetwork(
        operators=tuple(int(v) for v in operators),
        max_path_rate=table.number("max_path_rate_m_s", d.max_path_rate, positive=True, maximum=10.0),
        min_period=minimum,
        max_period=maximum,
        plan_timeout=table.number("plan_timeout_s", d.plan_timeout, minimum=0.05, maximum=10.0),
        max_future=table.number("max_future_s", d.max_future, minimum=0.0, maximum=5.0),
        command_max_age=table.number("command_max_age_s", d.command_max_age, minimum=0.1, maximum=60.0),
        clock_max_round_trip=table.number("clock_max_round_trip_ms", 50.0, minimum=1.0, maximum=1000.0) / 1000.0,
        clock_max_jump=table.number("clock_max_jump_ms", 50.0, minimum=1.0, maximum=10_000.0) / 1000.0,
        robot_names=names["robots"],
        station_names=names["stations"],
    )
    table.finish()
    return network


def field_from_table(table: Table) -> Field | None:
    """``[field]``: ``file`` names a field TOML (``localization.field``); absent: RoboCup MSL."""
    if not table.has("file"):
        table.finish()
        return None
    file = table.file_path("file")
    table.finish()
    try:
        return Field.load(file)
    except (OSError, ValueError, TypeError) as exc:  # tomllib.TOMLDecodeError is a ValueError
        raise table.error("file", _one_line(exc)) from None


def camera_from_table(table: Table) -> CameraConfig:
    """``[camera]``: ``device`` (default /dev/video0) and ``model``, the camera TOML written by
    ``omni-calibrate camera`` (relative to the robot file; absent: the nominal model)."""
    device = table.string("device", "/dev/video0")
    if not device:
        raise table.error("device", "expected a device such as /dev/video0")
    model = model_file = None
    if table.has("model"):
        model_file = table.file_path("model")
        try:
            model = CameraModel.load(model_file)
        except (OSError, ValueError, TypeError) as exc:
            raise table.error("model", _one_line(exc)) from None
    table.finish()
    return CameraConfig(device=device, model=model, model_file=model_file)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return f"cannot read {exc.filename}: {exc.strerror}"
    return " ".join(str(exc).split())


def _path(table: Table) -> Path:
    return _file_builtin_or_inline(table, BUILTIN_PATHS, read_path_file, path_from_table)


def _formation(table: Table) -> Formation:
    return _file_builtin_or_inline(table, BUILTIN_FORMATIONS, read_formation_file, formation_from_table)


def _file_builtin_or_inline(table: Table, builtins: dict, read_file, from_table):
    """A table that says ``file = "..."``, ``builtin = "name"``, or holds the definition itself."""
    if not (table.has("file") or table.has("builtin")):
        return from_table(table)
    if table.has("file"):
        value = read_file(table.file_path("file"))
    else:
        value = read_file(builtins[table.string("builtin", choices=tuple(builtins))])
    table.finish()
    return value


def load_robot_config(file: str | FilePath) -> RobotConfig:
    """Load and validate a robot file and the fleet file it names."""
    table = load_toml(file)
    fleet = load_fleet_config(table.file_path("fleet"))
    robot = table.table("robot")
    robot_id = robot.integer("id", minimum=0, maximum=255)
    name = robot.string("name", f"omni-{robot_id}")
    robot.finish()
    drive = drive_train_from_table(table.table("kinematics"))
    control_table = table.table("control", optional=True)
    weights_given = any(key in control_table.data for key in ("table_i", "q", "r"))
    sampling = sampling_from_table(control_table)
    control = control_from_table(control_table, drive, fleet.speed)
    _check_against_fleet(control_table, control, sampling, fleet)
    comms = with_access_control(comms_from_table(table.table("comms", optional=True)), fleet)
    drives = drives_from_table(table.table("drives", optional=True))
    camera = camera_from_table(table.table("camera", optional=True))
    supervisor = supervisor_from_table(table.table("supervisor", optional=True))
    table.finish()
    return RobotConfig(
        id=robot_id,
        name=name,
        drive=drive,
        control=control,
        comms=comms,
        fleet=fleet,
        drives=drives,
        camera=camera,
        sampling=sampling,
        supervisor=supervisor,
        weights_given=weights_given,
        file=table.file,
    )


def with_role_weights(config: RobotConfig, slot: int) -> RobotConfig:
    """``config`` with Q and R of formation slot ``slot``'s Table I column (0: the leader) when
    the robot file names none (``table_i``, ``q`` or ``r``); unchanged otherwise."""
    if config.weights_given:
        return config
    control = dataclasses.replace(config.control, weights=TABLE_I[table_i_column(slot)])
    return dataclasses.replace(config, control=control, weights_given=True)


STABILITY_STEPS = 6  # δ values checked for condition (12), from min_period_s to max_period_s


def check_condition_12(config: RobotConfig, role: str) -> None:
    """Condition (12) for this robot's weights, terminal gains and every δ it may run at, in the
    controller's own discrete time (:func:`robot_agent.control.terminal.discrete_condition_12_margin`);
    a ConfigError naming the margin and the δ where it fails.

    The references checked are every one the robot could drive: for the leader the path's
    curvature from -max to +max with ṡ from 0 to ṡ_max, for a follower reference speeds from 0 to
    the robot's speed limit and yaw rates across its yaw-rate limit. Call it with the role's
    weights (after :func:`with_role_weights`)."""
    from robot_agent.control.terminal import discrete_condition_12_margin

    control, sampling, limits = config.control, config.sampling, config.control.limits
    if role == "leader":
        samples = config.fleet.path.curvature(np.linspace(0.0, config.fleet.path.length, 2001))
        kappa = float(np.max(np.abs(samples)))
        references = [(k, s) for k in (-kappa, 0.0, kappa) for s in (0.0, limits.max_path_rate)]
    else:
        references = [(u, w) for u in (0.0, limits.max_speed) for w in (-limits.max_yaw_rate, 0.0, limits.max_yaw_rate)]
    for dt in np.linspace(sampling.minimum, sampling.maximum, STABILITY_STEPS):
        margin = discrete_condition_12_margin(control.weights, control.terminal, float(dt), role, references)
        if margin > 0.0:
            w, g = control.weights, control.terminal
            raise ConfigError(
                config.file,
                "control",
                f"condition (12) fails at δ = {dt:.3g} s for Q {list(w.q)}, R {list(w.r)} and terminal gains "
                f"{list(g.vector)} ({role}): V(x+) - V(x) + δ F = {margin:+.2g} ‖x‖² near x_e = 0; "
                "lower max_period_s or change the weights or the gains",
            )


def with_access_control(comms: SessionSettings, fleet: FleetConfig) -> SessionSettings:
    """``comms`` with the fleet's access control when it applies: mutual TLS, a peer (in the mesh,
    each link's certificate is the sender's; behind a router, the router enforces it), and the
    fleet file naming its members' certificates."""
    network = fleet.network
    if comms.tls is None or not comms.tls.mutual or comms.mode != "peer" or not network.robot_names:
        return comms
    acl = fleet_access_control(fleet.name, network.robot_names, network.station_names)
    return dataclasses.replace(comms, access_control=acl)


def _check_against_fleet(table: Table, control: MPCSettings, sampling: SamplingSettings, fleet: FleetConfig) -> None:
    """The robot's own limits within the fleet's: a leader never sends a plan its followers refuse."""
    network, where = fleet.network, f"the fleet file's [network] ({fleet.file})"
    if control.limits.max_path_rate > network.max_path_rate:
        raise table.error(
            "max_path_rate_m_s",
            f"{control.limits.max_path_rate:g} exceeds {where} max_path_rate_m_s = {network.max_path_rate:g}",
        )
    if sampling.minimum < network.min_period:
        raise table.error(
            "min_period_s", f"{sampling.minimum:g} is below {where} min_period_s = {network.min_period:g}"
        )
    if sampling.maximum > network.max_period:
        raise table.error("max_period_s", f"{sampling.maximum:g} exceeds {where} max_period_s = {network.max_period:g}")


def drives_from_table(table: Table) -> DrivesConfig:
    """``[drives]``: ``can`` (bus spec), ``node_ids`` (wheels 1-3), optional ``serial_numbers``
    ``heartbeat_timeout_ms`` (100..5000, default 250) and ``sdo_timeout_ms`` (50..10000, default 500)."""
    can = table.string("can", "socketcan:can0")
    interface, _, channel = can.partition(":")
    if interface not in ("socketcan", "virtual") or not channel:
        raise table.error("can", f"expected socketcan:IFACE or virtual:NAME, got {can!r}")
    ids = table.numbers("node_ids", [1, 2, 3], length=3)
    if any(not (1 <= v <= 127 and v == int(v)) for v in ids) or len(set(ids)) != 3:
        raise table.error("node_ids", f"three different CANopen node ids in 1..127, got {ids}")
    serials = None
    if table.has("serial_numbers"):
        values = table.numbers("serial_numbers", length=3)
        if any(v < 0 or v != int(v) for v in values):
            raise table.error("serial_numbers", "serial numbers are non-negative integers")
        serials = (int(values[0]), int(values[1]), int(values[2]))
    timeout = table.number("heartbeat_timeout_ms", 250, minimum=100, maximum=5000)
    sdo_timeout = table.number("sdo_timeout_ms", 500, minimum=50, maximum=10000)
    table.finish()
    return DrivesConfig(
        can=can,
        node_ids=(int(ids[0]), int(ids[1]), int(ids[2])),
        serial_numbers=serials,
        heartbeat_timeout_ms=int(timeout),
        sdo_timeout_ms=int(sdo_timeout),
    )


def comms_from_table(table: Table) -> SessionSettings:
    """Zenoh session settings from a ``[comms]`` table (all optional; loopback-safe defaults).

    Keys: ``mode`` (peer|client), ``listen`` and ``connect`` (arrays of endpoints such as
    "tls/192.168.10.11:7447"), ``multicast_scouting`` (default false), ``zenoh_config`` (a Zenoh
    json5 file applied first), and a ``[comms.tls]`` table with ``ca``, ``certificate``, ``key``
    (file paths relative to the robot file) and ``mutual`` (default true).
    """
    mode = table.string("mode", "peer", choices=("peer", "client"))
    listen = tuple(_strings(table, "listen"))
    connect = tuple(_strings(table, "connect"))
    multicast = table.boolean("multicast_scouting", False)
    config_file = table.file_path("zenoh_config") if table.has("zenoh_config") else None
    if config_file is not None and not config_file.is_file():
        raise table.error("zenoh_config", f"file not found: {config_file}")
    tls = None
    if table.has("tls"):
        tls_table = table.table("tls")
        tls = TlsSettings(
            ca=tls_table.file_path("ca"),
            certificate=tls_table.file_path("certificate"),
            key=tls_table.file_path("key"),
            mutual=tls_table.boolean("mutual", True),
        )
        tls_table.finish()
    table.finish()
    try:
        return SessionSettings(
            mode=mode, listen=listen, connect=connect, multicast_scouting=multicast, tls=tls, config_file=config_file
        )
    except ValueError as exc:
        raise table.error(None, str(exc)) from None


def _strings(table: Table, key: str) -> list[str]:
    values = table.raw(key, [])
    if not isinstance(values, list) or not all(isinstance(value, str) for value in values):
        raise table.error(key, "expected an array of strings")
    return values


def supervisor_from_table(table: Table) -> SupervisorSettings:
    """The safety thresholds of ``[supervisor]``; every key optional (see SupervisorSettings):
    ``min_confidence``, ``camera_timeout_s``, ``max_overrun_streak``, ``follower_timeout_s``,
    ``wait_for_followers``, ``slow_down_error_m`` ([start, stop], or [] for never) and ``brake_m_s2``."""
    defaults = SupervisorSettings()
    slow_default = list(defaults.slow_down_error_m or ())
    slow = table.numbers("slow_down_error_m", slow_default)
    if slow and (len(slow) != 2 or not 0.0 <= slow[0] < slow[1]):
        raise table.error("slow_down_error_m", f"expected [start, stop] with 0 <= start < stop [m], or [], got {slow}")
    settings = SupervisorSettings(
        min_confidence=table.number("min_confidence", defaults.min_confidence, minimum=0.0, maximum=1.0),
        camera_timeout_s=table.number("camera_timeout_s", defaults.camera_timeout_s, minimum=0.05, maximum=5.0),
        max_overrun_streak=table.integer("max_overrun_streak", defaults.max_overrun_streak, minimum=1, maximum=1000),
        follower_timeout_s=table.number("follower_timeout_s", defaults.follower_timeout_s, minimum=0.05, maximum=10.0),
        wait_for_followers=table.boolean("wait_for_followers", defaults.wait_for_followers),
        slow_down_error_m=(slow[0], slow[1]) if slow else None,
        brake_m_s2=table.number("brake_m_s2", defaults.brake_m_s2, minimum=0.05, maximum=10.0),
    )
    table.finish()
    return settings


def sampling_from_table(table: Table) -> SamplingSettings:
    """The adaptive sampling period's bounds from ``[control]``: ``min_period_s`` (default 0.02),
    ``max_period_s`` (0.075), ``period_margin`` (0.25) and ``period_window`` (20 cycles)."""
    defaults = SamplingSettings()
    minimum = table.number("min_period_s", defaults.minimum, minimum=0.005, maximum=1.0)
    maximum = table.number("max_period_s", max(defaults.maximum, minimum), minimum=minimum, maximum=1.0)
    return SamplingSettings(
        window=table.integer("period_window", defaults.window, minimum=1, maximum=1000),
        margin=table.number("period_margin", defaults.margin, minimum=0.0, maximum=5.0),
        minimum=minimum,
        maximum=maximum,
        initial=min(max(defaults.initial, minimum), maximum),
    )


def control_from_table(table: Table, drive: DriveTrainConfig, desired_speed: float) -> MPCSettings:
    """NMPC settings from a ``[control]`` table; every key is optional (Table I defaults).

    ``table_i`` names a column of the paper's Table I (leader, follower1, follower2) for Q and
    R; ``q`` and ``r`` (three numbers each) override it. The wheel speed limit comes from the
    ``[kinematics]`` table.
    """
    column = table.string("table_i", "leader", choices=tuple(TABLE_I))  # see RobotConfig.weights_given
    base = TABLE_I[column]
    q = tuple(table.numbers("q", list(base.q), length=3))
    r = tuple(table.numbers("r", list(base.r), length=3))
    for key, values in (("q", q), ("r", r)):
        if any(value <= 0.0 for value in values):
            raise table.error(key, f"weights must be > 0, got {list(values)}")
    gains = TerminalGains(
        alpha=table.number("alpha", 2.0, minimum=0.0),
        beta=table.number("beta", 2.0, minimum=0.0),
        gamma=table.number("gamma", 2.0, minimum=0.0),
    )
    defaults = ControlLimitSettings()
    max_path_rate = table.number("max_path_rate_m_s", defaults.max_path_rate, positive=True)
    if desired_speed > max_path_rate:
        raise table.error("max_path_rate_m_s", f"must be >= the fleet's speed_m_s ({desired_speed:g})")
    limits = ControlLimitSettings(
        max_wheel_speed=drive.max_wheel_speed,
        max_wheel_acceleration=table.number(
            "max_wheel_acceleration_rad_s2", defaults.max_wheel_acceleration, positive=True
        ),
        max_speed=table.number("max_speed_m_s", defaults.max_speed, positive=True),
        max_yaw_rate=table.number("max_yaw_rate_rad_s", defaults.max_yaw_rate, positive=True),
        max_path_rate=max_path_rate,
    )
    try:
        settings = MPCSettings(
            kinematics=drive.kinematics,
            horizon=table.integer("horizon", 20, minimum=1, maximum=200),
            weights=Weights(q, r),  # type: ignore[arg-type]
            terminal=gains,
            limits=limits,
            path_rate_weight=table.number("path_rate_weight", 1.0, positive=True),
            desired_speed=desired_speed,
            max_iterations=table.integer("max_iterations", 1, minimum=1, maximum=50),
            cold_start_iterations=table.integer("cold_start_iterations", 10, minimum=1, maximum=100),
            max_consecutive_failures=table.integer("max_consecutive_failures", 5, minimum=1),
        )
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise table.error(None, str(exc)) from None
    table.finish()
    return settings


def drive_train_from_table(table: Table) -> DriveTrainConfig:
    """Kinematics and gearing from a ``[kinematics]`` table (units in the key names)."""
    delta = math.radians(table.number("wheel_angle_deg", 30.0, minimum=-90.0, maximum=90.0))
    distance = table.number("wheel_distance_m", positive=True)
    radius = table.number("wheel_radius_m", positive=True)
    try:
        kinematics = OmniKinematics(delta, distance, radius)
    except ValueError as exc:
        raise table.error("wheel_angle_deg", str(exc)) from None
    gear_ratio = table.number("gear_ratio", positive=True)
    counts = table.integer("encoder_counts_per_turn", minimum=1)
    signs = table.numbers("wheel_signs", [1, 1, 1], length=3)
    if any(sign not in (-1.0, 1.0) for sign in signs):
        raise table.error("wheel_signs", f"each sign is 1 or -1, got {signs}")
    gearing = WheelGearing(gear_ratio, counts, (int(signs[0]), int(signs[1]), int(signs[2])))
    max_speed = table.number("max_wheel_speed_rad_s", positive=True)
    table.finish()
    return DriveTrainConfig(kinematics=kinematics, gearing=gearing, max_wheel_speed=max_speed)


__all__ = [
    "BUILTIN_PATHS",
    "CameraConfig",
    "ConfigError",
    "DriveTrainConfig",
    "DrivesConfig",
    "FleetConfig",
    "FleetNetwork",
    "RobotConfig",
    "camera_from_table",
    "comms_from_table",
    "control_from_table",
    "drive_train_from_table",
    "field_from_table",
    "fleet_from_table",
    "load_fleet_config",
    "load_robot_config",
    "network_from_table",
    "sampling_from_table",
    "with_access_control",
]
