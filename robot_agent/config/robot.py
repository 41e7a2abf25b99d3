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

    [supervisor]                   # optional: the safety thresholds (robot_agent.safety.supervisor)
    camera_timeout_s = 0.3         # no new frame for longer: not localized, the robot holds
    follower_timeout_s = 0.5       # leader: a follower without a state for longer is stale
    wait_for_followers = true      # leader: stop the virtual vehicle for a stale/held follower
    slow_down_error_m = [0.15, 0.4] # leader: ṡ from u_o down to 0 over a follower's error

    # fleet.toml
    name = "lab"
    speed_m_s = 0.4                # u_o, the leader's desired speed along the path

    [path]                         # inline (see robot_agent.config.path_file) or file = "..."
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
from dataclasses import dataclass, field
from pathlib import Path as FilePath

import msgspec
import numpy as np

from comms.access_control import COMMON_NAME, fleet_access_control
from comms.clock import ClockLimits
from comms.session import SessionSettings, TlsSettings
from drivers.cameras import CaptureSettings
from drivers.identifiers import identifier_problems
from drivers.kinematics import OmniKinematics, Wheel, WheelGearing, paper_layout
from localization.camera import CameraModel
from localization.field import Field, FieldDimensions
from localization.lines import ColorClasses
from robot_agent.config.camera_file import read_camera_file
from robot_agent.config.formation_file import (
    BUILTIN_FORMATIONS,
    FormationTable,
    formation_from_table,
    read_formation_file,
)
from robot_agent.config.path_file import BUILTIN_PATHS, PathTable, path_from_table, read_path_file
from robot_agent.config.schemas import (
    CameraTable,
    CommsTable,
    ControlTable,
    DrivesTable,
    FieldFile,
    FieldReference,
    FleetFile,
    KinematicsTable,
    NetworkTable,
    RobotFile,
    SupervisorTable,
    WheelTable,
)
from robot_agent.config.toml_reader import ConfigError, Place, given_keys, load
from robot_agent.control.settings import (
    TABLE_I,
    ControlLimitSettings,
    MPCSettings,
    TerminalGains,
    Weights,
    table_i_column,
)
from robot_agent.geometry import LEADER, Formation, FormationError, Path, SafetyLimits
from robot_agent.runtime.timing import SamplingSettings
from robot_agent.safety.supervisor import SupervisorSettings
from robot_agent.safety.supply import SupplyLimits

_NETWORK, _DRIVES = NetworkTable(), DrivesTable()  # the files' defaults are the run-time defaults


def _clock_limits(table: NetworkTable) -> ClockLimits:
    """The clock keys of a ``[network]`` table, in seconds and s/s."""
    return ClockLimits(
        max_round_trip=table.clock_max_round_trip_ms / 1000.0,
        max_jump=table.clock_max_jump_ms / 1000.0,
        max_drift=table.clock_max_drift_ppm * 1e-6,
    )


_CLOCK_LIMITS = _clock_limits(_NETWORK)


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
        clock_limits: the longest clock exchange used, the largest offset change taken from one
            exchange, and the largest rate between the time master's clock and a robot's; a
            clock found outside that rate, or moved further from where it was first
            synchronized than the jump plus this rate over the time since, holds the robot.
        robot_names: the mTLS certificate common names of robot 0, 1, …; with ``station_names``
            they define the fleet's access control (empty: none).
        station_names: the common names of the operator stations' certificates.
        state_rate: how often each robot publishes its state [Hz]; a change of its safety
            state goes out at once, in the cycle that made it.
    """

    operators: tuple[int, ...] = _NETWORK.operators
    max_path_rate: float = _NETWORK.max_path_rate_m_s
    min_period: float = _NETWORK.min_period_s
    max_period: float = _NETWORK.max_period_s
    plan_timeout: float = _NETWORK.plan_timeout_s
    max_future: float = _NETWORK.max_future_s
    command_max_age: float = _NETWORK.command_max_age_s
    clock_limits: ClockLimits = _CLOCK_LIMITS
    robot_names: tuple[str, ...] = ()
    station_names: tuple[str, ...] = ()
    state_rate: float = _NETWORK.state_rate_hz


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
    """The omnidirectional camera: its source (``v4l2`` or ``file``: drivers.cameras) and device,
    and its model and colour classes from the camera file ``model_file`` (``omni-calibrate camera``).

    ``model_file`` is None when the robot uses the nominal model (an uncalibrated camera);
    ``colors`` is None when the file has no ``[colors]`` (the defaults, fit for the simulation).
    """

    device: str = CameraTable().device
    model: CameraModel | None = None
    model_file: FilePath | None = None
    colors: ColorClasses | None = None
    source: str = CameraTable().source
    rate_hz: float = CameraTable().rate_hz
    pixel_format: str = CameraTable().pixel_format

    @property
    def camera_model(self) -> CameraModel:
        return self.model if self.model is not None else CameraModel()

    @property
    def capture_settings(self) -> CaptureSettings:
        """How the agent, ``omni-doctor`` and ``omni-calibrate`` open the camera: the camera
        model's size, the file's rate and pixel format."""
        height, width = self.camera_model.image_size
        return CaptureSettings(int(width), int(height), self.rate_hz, self.pixel_format)


@dataclass(frozen=True)
class DriveTrainConfig:
    """Kinematics (eq. 7), gearing and the wheel speed limit [rad/s] of one robot; ``per_wheel``:
    the file describes each wheel (``[[kinematics.wheels]]``), not the paper's layout."""

    kinematics: OmniKinematics
    gearing: WheelGearing
    max_wheel_speed: float
    per_wheel: bool = False


@dataclass(frozen=True)
class DrivesConfig:
    """The wheel drives: their backend (:data:`drivers.wheel_drives.BACKENDS`), CAN bus spec,
    CANopen node ids of wheels 1 ... n, expected serial numbers.

    ``heartbeat_timeout_ms`` bounds both directions of the CANopen heartbeat watch: a drive that
    misses the host's heartbeat that long quick-stops by itself (0x1016), and the host faults a
    drive whose heartbeat is missing that long. ``sdo_timeout_ms``: how long the host waits for a
    drive's SDO answer (an EPOS4 answers within a millisecond; a slow host's own threads may not).
    ``supply``: the battery's thresholds (:class:`robot_agent.safety.supply.SupplyLimits`).
    ``dictionary``: the drives' own EDS or DCF (None: the backend's own, maxon's DCF for epos4);
    ``velocity_unit``: what they count velocities in (:data:`drivers.cia402.VELOCITY_UNITS`;
    None: the backend's, rpm for epos4).
    """

    backend: str = _DRIVES.backend
    can: str = _DRIVES.can
    dictionary: FilePath | None = None
    velocity_unit: str | None = None
    node_ids: tuple[int, ...] = (1, 2, 3)
    serial_numbers: tuple[int, ...] | None = None
    heartbeat_timeout_ms: int = _DRIVES.heartbeat_timeout_ms
    sdo_timeout_ms: int = _DRIVES.sdo_timeout_ms
    supply: SupplyLimits = field(default_factory=SupplyLimits)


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
    return fleet_from_file(*load(file, FleetFile))


def fleet_from_file(table: FleetFile, place: Place) -> FleetConfig:
    """The fleet of a decoded fleet file at ``place`` (a fleet file, or a scenario's ``[fleet]``)."""
    if not table.name or not all(ch.isalnum() or ch in "-_" for ch in table.name):
        raise place.error("name", "fleet names use letters, digits, '-' and '_' only")
    safety = table.safety
    limits = SafetyLimits(
        robot_radius=safety.robot_radius_m,
        clearance=safety.clearance_m,
        curvature_margin=safety.curvature_margin,
        min_progress=safety.min_progress,
    )
    field = field_from_table(table.field, place.at("field"))
    network = network_from_table(table.network, place.at("network"))
    path = _path(table.path, place.at("path"))
    formation = _formation(table.formation, place.at("formation"))
    try:
        formation.check(path, limits)
    except FormationError as exc:
        raise place.error("formation", f"formation {formation.name!r} on path {path.name}: {exc}") from None
    for operator in network.operators:
        if operator == LEADER or operator in formation.followers:
            raise place.at("network").error(
                "operators",
                f"{operator} is robot {operator}'s id in formation {formation.name!r}: a station's stop and "
                "resume and that robot's messages could not be told apart (take an id above the robots', 200)",
            )
    return FleetConfig(
        name=table.name,
        path=path,
        formation=formation,
        limits=limits,
        speed=table.speed_m_s,
        field=field,
        file=place.file,
        network=network,
    )


def network_from_table(table: NetworkTable, place: Place) -> FleetNetwork:
    """``[network]`` of the fleet file (see :class:`NetworkTable` and :class:`FleetNetwork`)."""
    operators, members = table.operators, table.members
    if table.max_period_s < table.min_period_s:
        minimum, maximum = table.min_period_s, table.max_period_s
        raise place.error("max_period_s", f"must be >= min_period_s ({minimum:g}), got {maximum:g}")
    for key in ("robots", "stations"):
        if not all(COMMON_NAME.fullmatch(name) for name in getattr(members, key)):
            raise place.at("members").error(
                key, "expected an array of certificate common names (letters, digits, '.', '-', '_')"
            )
    if len(set(members.robots) | set(members.stations)) != len(members.robots) + len(members.stations):
        raise place.error("members", "every member needs a common name of its own")
    if len(set(operators)) != len(operators):
        raise place.error("operators", f"each sender id once, got {list(operators)}")
    if len(operators) < len(members.stations):
        raise place.error(
            "operators",
            f"one sender id per station of [network.members] stations, in their order (the first ids are "
            f"theirs): {len(members.stations)} stations, got {list(operators)}",
        )
    return FleetNetwork(
        operators=operators,
        max_path_rate=table.max_path_rate_m_s,
        min_period=table.min_period_s,
        max_period=table.max_period_s,
        plan_timeout=table.plan_timeout_s,
        max_future=table.max_future_s,
        command_max_age=table.command_max_age_s,
        clock_limits=_clock_limits(table),
        robot_names=members.robots,
        station_names=members.stations,
        state_rate=table.state_rate_hz,
    )


def field_from_table(table: FieldReference, place: Place) -> Field | None:
    """``[field]``: ``file`` names a field file (:class:`FieldFile`); absent: RoboCup MSL."""
    if table.file is None:
        return None
    try:
        return read_field(place.file_path(table.file))
    except ConfigError as exc:
        raise place.error("file", exc.args[0]) from None


def read_field(file: FilePath) -> Field:
    """The field of a field file; a ConfigError names the file and the key."""
    table, place = load(file, FieldFile)
    values = msgspec.structs.asdict(table.field)
    resolution = values.pop("resolution")
    try:
        return Field(FieldDimensions(**values), resolution)
    except ValueError as exc:
        raise place.error("field", str(exc)) from None


def camera_from_table(table: CameraTable, place: Place) -> CameraConfig:
    """``[camera]``: the ``source`` and its ``device``, and the ``model`` camera file (absent: the
    nominal model)."""
    model_file = calibration = None
    if table.model is not None:
        model_file = place.file_path(table.model)
        try:
            calibration = read_camera_file(model_file)
        except ConfigError as exc:
            raise place.error("model", exc.args[0]) from None
    return CameraConfig(
        device=table.device,
        model=calibration.model if calibration else None,
        model_file=model_file,
        colors=calibration.colors if calibration else None,
        source=table.source,
        rate_hz=table.rate_hz,
        pixel_format=table.pixel_format,
    )


def _path(table: PathTable, place: Place) -> Path:
    """``[path]``: a path file (``file``, unless the curve is waypoints), ``builtin``, or a curve."""
    if table.builtin is None and (table.file is None or table.curve is not None):
        return path_from_table(table, place)
    return _file_or_builtin(table, place, BUILTIN_PATHS, read_path_file, "a curve")


def _formation(table: FormationTable, place: Place) -> Formation:
    """``[formation]``: a formation file (``file``), ``builtin``, or the formation itself."""
    if table.file is None and table.builtin is None:
        return formation_from_table(table, place)
    return _file_or_builtin(table, place, BUILTIN_FORMATIONS, read_formation_file, "the formation's keys")


def _file_or_builtin(table: PathTable | FormationTable, place: Place, builtins: dict, read_file, other: str):
    """What the table's ``file`` or ``builtin`` names, read by ``read_file``; either alone in the table."""
    keys = given_keys(table)
    if len(keys) > 1:
        raise place.error(None, f"either file, builtin or {other}, got {', '.join(keys)}")
    return read_file(builtins[table.builtin] if table.builtin is not None else place.file_path(str(table.file)))


def load_robot_config(file: str | FilePath) -> RobotConfig:
    """Load and validate a robot file and the fleet file it names."""
    table, place = load(file, RobotFile)
    fleet = load_fleet_config(place.file_path(table.fleet))
    control_place = place.at("control")
    drive = drive_train_from_table(table.kinematics, place.at("kinematics"))
    sampling = sampling_from_table(table.control, control_place)
    control = control_from_table(table.control, control_place, drive, fleet.speed)
    _check_against_fleet(control_place, control, sampling, fleet)
    supervisor = supervisor_from_table(table.supervisor, place.at("supervisor"), sampling)
    _check_follower_timeout(place.at("supervisor"), supervisor, fleet)
    comms = with_access_control(comms_from_table(table.comms, place.at("comms")), fleet)
    return RobotConfig(
        id=table.robot.id,
        name=f"omni-{table.robot.id}" if table.robot.name is None else table.robot.name,
        drive=drive,
        control=control,
        comms=comms,
        fleet=fleet,
        drives=drives_from_table(table.drives, place.at("drives"), drive.kinematics.count),
        camera=camera_from_table(table.camera, place.at("camera")),
        sampling=sampling,
        supervisor=supervisor,
        weights_given=any(value is not None for value in (table.control.table_i, table.control.q, table.control.r)),
        file=place.file,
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


def _check_against_fleet(place: Place, control: MPCSettings, sampling: SamplingSettings, fleet: FleetConfig) -> None:
    """The robot's own limits within the fleet's: a leader never sends a plan its followers refuse."""
    network, where = fleet.network, f"the fleet file's [network] ({fleet.file})"
    if control.limits.max_path_rate > network.max_path_rate:
        raise place.error(
            "max_path_rate_m_s",
            f"{control.limits.max_path_rate:g} exceeds {where} max_path_rate_m_s = {network.max_path_rate:g}",
        )
    if sampling.minimum < network.min_period:
        raise place.error(
            "min_period_s", f"{sampling.minimum:g} is below {where} min_period_s = {network.min_period:g}"
        )
    if sampling.maximum > network.max_period:
        raise place.error("max_period_s", f"{sampling.maximum:g} exceeds {where} max_period_s = {network.max_period:g}")


def _check_follower_timeout(place: Place, supervisor: SupervisorSettings, fleet: FleetConfig) -> None:
    """A leader's follower timeout spans at least three of the followers' state periods: one
    lost state must not make a running follower stale."""
    period = 1.0 / fleet.network.state_rate
    if supervisor.follower_timeout_s < 3.0 * period:
        raise place.error(
            "follower_timeout_s",
            f"{supervisor.follower_timeout_s:g} s is shorter than three state periods of the fleet file's "
            f"[network] state_rate_hz = {fleet.network.state_rate:g} ({3.0 * period:g} s; {fleet.file})",
        )


def drives_from_table(table: DrivesTable, place: Place, wheels: int = 3) -> DrivesConfig:
    """``[drives]`` (see :class:`DrivesTable`) of a robot on ``wheels`` wheels, one drive each."""
    interface, _, channel = table.can.partition(":")
    if interface not in ("socketcan", "virtual") or not channel:
        raise place.error("can", f"expected socketcan:IFACE or virtual:NAME, got {table.can!r}")
    node_ids = tuple(range(1, wheels + 1)) if table.node_ids is None else table.node_ids
    if len(node_ids) != wheels or len(set(node_ids)) != wheels:
        raise place.error(
            "node_ids", f"{wheels} different CANopen node ids, one per wheel of [kinematics], got {list(node_ids)}"
        )
    problems = identifier_problems(node_ids)
    if problems:
        raise place.error("node_ids", problems[0])
    if table.serial_numbers is not None and len(table.serial_numbers) != wheels:
        raise place.error(
            "serial_numbers", f"one per wheel of [kinematics] ({wheels}), got {len(table.serial_numbers)}"
        )
    if table.serial_numbers is not None and any(value < 0 for value in table.serial_numbers):
        raise place.error("serial_numbers", "serial numbers are non-negative integers")
    warning, hold = table.low_supply_warning_v, table.low_supply_hold_v
    if warning is not None and hold is not None and hold >= warning:
        raise place.error(
            "low_supply_hold_v", f"{hold:g} V: must be below low_supply_warning_v ({warning:g} V), or it never warns"
        )
    dictionary, unit = _drive_dictionary(table, place), table.velocity_unit
    if table.backend == "cia402" and unit is None:
        raise place.error(
            "velocity_unit", "the cia402 backend needs the drives' unit: rpm or increments_per_s (see its manual)"
        )
    if table.backend == "epos4" and unit not in (None, "rpm"):
        raise place.error("velocity_unit", f"{unit!r}: the EPOS4 counts in rpm (0x60A9, checked at start)")
    return DrivesConfig(
        backend=table.backend,
        can=table.can,
        dictionary=dictionary,
        velocity_unit=unit,
        node_ids=node_ids,
        serial_numbers=table.serial_numbers,
        heartbeat_timeout_ms=table.heartbeat_timeout_ms,
        sdo_timeout_ms=table.sdo_timeout_ms,
        supply=SupplyLimits(warning_v=warning, hold_v=hold),
    )


def _drive_dictionary(table: DrivesTable, place: Place) -> FilePath | None:
    """``[drives] dictionary``, checked now: the file exists, parses, and has every object the
    driver's safety promises need (:mod:`drivers.cia402_requirements`), so a drive that cannot be
    driven safely is a configuration error rather than a refusal at the robot's start."""
    if table.dictionary is None:
        if table.backend == "cia402":
            raise place.error("dictionary", "the cia402 backend needs the drives' own EDS or DCF file")
        return None
    file = place.file_path(table.dictionary)
    if not file.is_file():
        raise place.error("dictionary", f"file not found: {file}")
    from drivers.cia402_requirements import requirement_problem
    from drivers.object_dictionary import load_dictionary

    try:
        parsed = load_dictionary(file, 1)
    except Exception as exc:  # canopen raises what configparser and its own parser raise
        why = " ".join(str(exc).split())  # configparser's messages span lines
        raise place.error("dictionary", f"{file.name} is no EDS or DCF canopen can read: {why}") from None
    problem = requirement_problem(parsed)
    if problem is not None:
        raise place.error("dictionary", f"{file.name}: {problem}")
    return file


def comms_from_table(table: CommsTable, place: Place) -> SessionSettings:
    """Zenoh session settings from a ``[comms]`` table (see :class:`CommsTable`); the TLS files
    and ``zenoh_config`` are relative to the file."""
    config_file = place.file_path(table.zenoh_config) if table.zenoh_config is not None else None
    if config_file is not None and not config_file.is_file():
        raise place.error("zenoh_config", f"file not found: {config_file}")
    tls = None
    if table.tls is not None:
        at = place.at("tls")
        tls = TlsSettings(
            ca=at.file_path(table.tls.ca),
            certificate=at.file_path(table.tls.certificate),
            key=at.file_path(table.tls.key),
            mutual=table.tls.mutual,
        )
    try:
        return SessionSettings(
            mode=table.mode,
            listen=table.listen,
            connect=table.connect,
            multicast_scouting=table.multicast_scouting,
            tls=tls,
            config_file=config_file,
        )
    except ValueError as exc:
        raise place.error(None, str(exc)) from None


def supervisor_from_table(table: SupervisorTable, place: Place, sampling: SamplingSettings) -> SupervisorSettings:
    """The safety thresholds of ``[supervisor]`` (see :class:`SupervisorTable`); the longest gap
    between cycles is twice the sampling period's maximum unless the table names one (at least
    that maximum: a loop at its slowest must not hold every cycle)."""
    gap = 2.0 * sampling.maximum if table.max_cycle_gap_s is None else table.max_cycle_gap_s
    if gap < sampling.maximum:
        raise place.error(
            "max_cycle_gap_s", f"{gap:g} s is shorter than [control] max_period_s = {sampling.maximum:g} s"
        )
    slow = table.slow_down_error_m
    if slow and (len(slow) != 2 or not slow[0] < slow[1]):
        raise place.error(
            "slow_down_error_m", f"expected [start, stop] with 0 <= start < stop [m], or [], got {list(slow)}"
        )
    return SupervisorSettings(
        min_confidence=table.min_confidence,
        camera_timeout_s=table.camera_timeout_s,
        max_overrun_streak=table.max_overrun_streak,
        max_cycle_gap_s=gap,
        max_tracking_error_m=table.max_tracking_error_m,
        follower_timeout_s=table.follower_timeout_s,
        wait_for_followers=table.wait_for_followers,
        slow_down_error_m=(slow[0], slow[1]) if slow else None,
        brake_m_s2=table.brake_m_s2,
    )


def sampling_from_table(table: ControlTable, place: Place) -> SamplingSettings:
    """The adaptive sampling period's bounds from ``[control]``: ``min_period_s``, ``max_period_s``
    (default: the larger of 0.075 s and the minimum), ``period_margin`` and ``period_window``."""
    defaults = SamplingSettings()
    minimum = table.min_period_s
    maximum = max(defaults.maximum, minimum) if table.max_period_s is None else table.max_period_s
    if maximum < minimum:
        raise place.error("max_period_s", f"must be >= {minimum:g}, got {maximum:g}")
    return SamplingSettings(
        window=table.period_window,
        margin=table.period_margin,
        minimum=minimum,
        maximum=maximum,
        initial=min(max(defaults.initial, minimum), maximum),
    )


def control_from_table(table: ControlTable, place: Place, drive: DriveTrainConfig, desired_speed: float) -> MPCSettings:
    """NMPC settings from a ``[control]`` table (see :class:`ControlTable`).

    ``table_i`` names a column of the paper's Table I (leader, follower1, follower2) for Q and
    R; ``q`` and ``r`` override it (without any of them, the leader's until
    :func:`with_role_weights`). The wheel speed limit comes from the ``[kinematics]`` table.
    """
    base = TABLE_I["leader" if table.table_i is None else table.table_i]
    if desired_speed > table.max_path_rate_m_s:
        raise place.error("max_path_rate_m_s", f"must be >= the fleet's speed_m_s ({desired_speed:g})")
    limits = ControlLimitSettings(
        max_wheel_speed=drive.max_wheel_speed,
        max_wheel_acceleration=table.max_wheel_acceleration_rad_s2,
        max_speed=table.max_speed_m_s,
        max_yaw_rate=table.max_yaw_rate_rad_s,
        max_path_rate=table.max_path_rate_m_s,
    )
    try:
        return MPCSettings(
            wheel_matrix=drive.kinematics.wheel_rows,
            horizon=table.horizon,
            weights=Weights(base.q if table.q is None else table.q, base.r if table.r is None else table.r),
            terminal=TerminalGains(alpha=table.alpha, beta=table.beta, gamma=table.gamma),
            limits=limits,
            path_rate_weight=table.path_rate_weight,
            desired_speed=desired_speed,
            max_iterations=table.max_iterations,
            cold_start_iterations=table.cold_start_iterations,
            max_consecutive_failures=table.max_consecutive_failures,
        )
    except ValueError as exc:
        raise place.error(None, str(exc)) from None


PAPER_WHEEL_ANGLE_DEG = 30.0  # δ of the paper's robot: its wheels 120° apart


def drive_train_from_table(table: KinematicsTable, place: Place) -> DriveTrainConfig:
    """Kinematics and gearing from a ``[kinematics]`` table (see :class:`KinematicsTable`): the
    paper's three wheels, or the layout ``[[kinematics.wheels]]`` describes."""
    if table.wheels is None:
        if table.wheel_distance_m is None:
            raise place.error(
                "wheel_distance_m",
                "missing: the paper's three wheels need L_w (or describe each wheel in [[kinematics.wheels]])",
            )
        delta = PAPER_WHEEL_ANGLE_DEG if table.wheel_angle_deg is None else table.wheel_angle_deg
        try:
            kinematics = paper_layout(delta, table.wheel_distance_m, table.wheel_radius_m)
        except ValueError as exc:
            raise place.error("wheel_angle_deg", str(exc)) from None
        signs = table.wheel_signs or (1, 1, 1)
        gearing = WheelGearing.uniform(table.gear_ratio, table.encoder_counts_per_turn, signs)
        return DriveTrainConfig(kinematics=kinematics, gearing=gearing, max_wheel_speed=table.max_wheel_speed_rad_s)
    both = [key for key in ("wheel_distance_m", "wheel_angle_deg", "wheel_signs") if getattr(table, key) is not None]
    if both:
        raise place.error(
            both[0], "describes the paper's three wheels; this file describes its wheels in [[kinematics.wheels]]"
        )
    wheels = tuple(_wheel(wheel, table, place.at(f"wheels[{i}]")) for i, wheel in enumerate(table.wheels))
    try:
        kinematics = OmniKinematics(wheels)
    except ValueError as exc:
        raise place.error("wheels", str(exc)) from None
    gearing = WheelGearing(
        tuple(table.gear_ratio if wheel.gear_ratio is None else wheel.gear_ratio for wheel in table.wheels),
        tuple(
            table.encoder_counts_per_turn if wheel.encoder_counts_per_turn is None else wheel.encoder_counts_per_turn
            for wheel in table.wheels
        ),
        tuple(wheel.sign for wheel in table.wheels),
    )
    return DriveTrainConfig(kinematics, gearing, table.max_wheel_speed_rad_s, per_wheel=True)


def _wheel(table: WheelTable, kinematics: KinematicsTable, place: Place) -> Wheel:
    """One ``[[kinematics.wheels]]`` entry: placed by angle and distance or by x and y."""
    polar = (table.angle_deg, table.distance_m)
    cartesian = (table.x_m, table.y_m)
    radius = kinematics.wheel_radius_m if table.radius_m is None else table.radius_m
    if all(value is not None for value in polar) and all(value is None for value in cartesian):
        angle, distance = float(table.angle_deg), float(table.distance_m)  # type: ignore[arg-type]
    elif all(value is not None for value in cartesian) and all(value is None for value in polar):
        x, y = float(table.x_m), float(table.y_m)  # type: ignore[arg-type]
        angle, distance = math.degrees(math.atan2(y, x)), math.hypot(x, y)
    else:
        given = [key for key in ("angle_deg", "distance_m", "x_m", "y_m") if getattr(table, key) is not None]
        raise place.error(
            None,
            f"place the wheel with angle_deg and distance_m, or with x_m and y_m (given: {', '.join(given) or 'none'})",
        )
    rolling = angle + 90.0 if table.rolling_deg is None else table.rolling_deg
    return Wheel(angle, distance, rolling, radius)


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
    "fleet_from_file",
    "load_fleet_config",
    "load_robot_config",
    "network_from_table",
    "read_field",
    "sampling_from_table",
    "with_access_control",
]
