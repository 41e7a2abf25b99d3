"""Scenarios of the fleet simulation: which fleet, how many robots, where they start, what fails.

A scenario file (``omni-sim --scenario FILE.toml``; the built-in ``paper`` is
``tools/data/scenarios/paper.toml``)::

    name = "paper"
    duration_s = 45.0            # from the start command to the end [s]
    seed = 0                     # start poses (and nothing else: the agents seed their own noise)
    clock_offset_s = 0.3         # followers' injected clock offsets, alternately + and - [s]
    clock_drift = 1e-4           # followers' injected clock drift, alternately + and -
    plan_loss = 0.0              # followers drop each leader plan with this probability
    plan_latency_ms = 0.0        # leader plans reach the followers this late
    snapshots_s = [0, 15.4, 23.1, 39.5]  # optional: Fig. 6's moments; by default t = 0 and the
                                 # start and end of each formation change (s_c / speed)

    [fleet]                      # what a fleet file holds (examples/fleet.toml): name, speed_m_s,
    name = "lab"                 # [fleet.path], [fleet.formation], [fleet.safety], [fleet.field];
    speed_m_s = 0.4              # a `file` in them is relative to the scenario file
    [fleet.path]
    builtin = "lemniscate"
    [fleet.formation]
    builtin = "paper"

    [robots]
    count = 3                    # the leader (0) and followers 1 .. count-1 of the formation
    start_spread_m = 0.12        # each robot starts near its formation place at s = 0, off by up
    start_spread_rad = 0.25      # to this much (uniform, seeded), as in the paper
    min_period_s = 0.05          # optional: every robot's lower bound of the sampling period δ_k
    camera_rate_hz = 15.0        # optional: every robot's camera rate (default: the robot file's 30)
    build = "paper"              # every robot's wheels (tools/sim_robots.py): paper, four-x, four-plus
    [[robots.build_of]]          # or one robot's
    id = 0
    build = "paper"
    [[robots.start]]             # or exactly here (any robot)
    id = 1
    pose = [-0.5, 0.4, 0.7]      # x [m], y [m], θ [rad]

    [[faults]]                   # injected faults, in seconds after the start
    robot = 0
    at_s = 20.0
    kind = "kill"                # kill (SIGKILL the agent), overcurrent or silence (of drive `node`)
    # node = 2

Loading checks everything, the fleet included (the formation on its path, for every robot), and
raises a one-line :class:`ConfigError` naming the file and key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Annotated, Literal

from msgspec import Meta

from robot_agent.config.robot import FleetConfig, fleet_from_file
from robot_agent.config.schemas import FleetFile
from robot_agent.config.toml_reader import ConfigError, Place, Schema, decode, read_toml
from robot_agent.geometry import LEADER
from tools.sim_robots import BUILDS

SCENARIOS = FilePath(__file__).resolve().parent / "data" / "scenarios"
BUILTIN_SCENARIOS = {path.stem: path for path in sorted(SCENARIOS.glob("*.toml"))}
"""Scenarios shipped with the package, by name."""
FAULT_KINDS = ("kill", "overcurrent", "silence")
_FILE_TABLES = ("path", "formation", "field")  # fleet sub-tables whose `file` is a path


class StartTable(Schema, frozen=True):
    """One ``[[robots.start]]``: where a robot starts."""

    id: Annotated[int, Meta(ge=0)]
    pose: Annotated[tuple[float, float, float], Meta(description="x [m], y [m], θ [rad]")]


class BuildTable(Schema, frozen=True):
    """One ``[[robots.build_of]]``: how one robot is built."""

    id: Annotated[int, Meta(ge=0)]
    build: Annotated[Literal[tuple(BUILDS)], Meta(description="its wheels (tools/sim_robots.py)")]  # type: ignore[valid-type]


class RobotsTable(Schema, frozen=True):
    """``[robots]``: how many robots run, and where they start."""

    count: Annotated[int, Meta(ge=1, le=32, description="the leader (0) and followers 1 .. count-1")] = 3
    start_spread_m: Annotated[float, Meta(ge=0.0, le=1.0, description="start off the formation place by up to")] = 0.12
    start_spread_rad: Annotated[float, Meta(ge=0.0, le=3.2, description="start heading off by up to")] = 0.25
    min_period_s: Annotated[float, Meta(gt=0.0, le=1.0, description="every robot's least δ_k [s]")] | None = None
    camera_rate_hz: Annotated[float, Meta(ge=1.0, le=120.0, description="every robot's camera rate [Hz]")] | None = None
    build: Annotated[Literal[tuple(BUILDS)], Meta(description="every robot's wheels (tools/sim_robots.py)")] = "paper"  # type: ignore[valid-type]
    build_of: tuple[BuildTable, ...] = ()
    start: tuple[StartTable, ...] = ()


class FaultTable(Schema, frozen=True):
    """One ``[[faults]]``: a fault injected into ``robot`` at ``at_s`` seconds after the start."""

    robot: Annotated[int, Meta(ge=0)]
    at_s: Annotated[float, Meta(ge=0.0)]
    kind: Annotated[Literal[FAULT_KINDS], Meta(description="kill the agent; overcurrent or silence drive `node`")]  # type: ignore[valid-type]
    node: Annotated[int, Meta(ge=1, le=127)] = 1


class ScenarioFile(Schema, frozen=True):
    """A scenario file of ``omni-sim``."""

    name: str
    fleet: Annotated[FleetFile, Meta(description="a fleet file's content; its files relative to the scenario's")]
    duration_s: Annotated[float, Meta(gt=0.0, description="from the start command to the end [s]")] = 45.0
    seed: Annotated[int, Meta(description="of the start poses")] = 0
    clock_offset_s: Annotated[float, Meta(ge=-10.0, le=10.0, description="followers' clock offsets, + and - [s]")] = 0.0
    clock_drift: Annotated[float, Meta(ge=-1e-3, le=1e-3, description="followers' clock drift, + and -")] = 0.0
    plan_loss: Annotated[float, Meta(ge=0.0, le=0.99, description="each plan dropped with this probability")] = 0.0
    plan_latency_ms: Annotated[float, Meta(ge=0.0, le=5000.0, description="plans reach the followers this late")] = 0.0
    snapshots_s: Annotated[tuple[float, ...], Meta(description="Fig. 6's moments [s]")] | None = None
    robots: RobotsTable = RobotsTable()
    faults: tuple[FaultTable, ...] = ()


@dataclass(frozen=True)
class Fault:
    """A fault injected ``at`` seconds after the start into robot ``robot``."""

    robot: int
    at: float
    kind: str  # one of FAULT_KINDS
    node: int = 1  # the drive, for overcurrent and silence


@dataclass(frozen=True)
class Scenario:
    """One simulation run's set-up (see the module docstring for the file format).

    ``fleet_table`` is the fleet file's content, with file paths made absolute, for the agents'
    fleet file; ``fleet`` is the same, loaded and checked.
    """

    name: str
    duration: float
    seed: int
    clock_offset: float
    clock_drift: float
    plan_loss: float
    plan_latency_ms: float
    fleet_table: dict
    fleet: FleetConfig
    robots: tuple[int, ...]
    start_poses: dict[int, tuple[float, float, float]]
    start_spread_m: float = 0.12
    start_spread_rad: float = 0.25
    min_period_s: float | None = None  # every robot's lower bound of δ_k; None: the robot default
    camera_rate_hz: float | None = None  # every robot's camera rate [Hz]; None: the robot default
    faults: tuple[Fault, ...] = ()
    file: FilePath | None = None
    snapshots_s: tuple[float, ...] | None = None  # Fig. 6's moments [s]; None: from the formation
    build: str = "paper"  # every robot's wheels (tools.sim_robots.BUILDS) ...
    build_of: dict[int, str] = dataclasses.field(default_factory=dict)  # ... but these robots'

    @property
    def builds(self) -> dict[int, str]:
        """Each robot's build (tools.sim_robots.BUILDS)."""
        return {robot: self.build_of.get(robot, self.build) for robot in self.robots}

    @property
    def snapshot_times(self) -> tuple[float, ...]:
        """Fig. 6's moments [s after the start]: ``snapshots_s`` if the file gives them, else
        t = 0 and where each formation change begins and ends, at the fleet's speed (s_c / u_o),
        those within the run."""
        if self.snapshots_s is not None:  # those after the end of a shortened run are not drawn
            return tuple(t for t in self.snapshots_s if t <= self.duration)
        times = [0.0, *(edge for window in self.formation_changes_s for edge in window)]
        return tuple(sorted({round(t, 2) for t in times if t <= self.duration}))

    @property
    def formation_changes_s(self) -> tuple[tuple[float, float], ...]:
        """When the formation changes shape, (begin, end) [s after the start] of each schedule
        window at the fleet's speed (s_c / u_o); none at speed 0."""
        if self.fleet.speed <= 0.0:
            return ()
        windows = [entry.window for entry in self.fleet.formation.schedule[1:] if entry.window is not None]
        return tuple((begin / self.fleet.speed, end / self.fleet.speed) for begin, end in windows)

    @property
    def followers(self) -> tuple[int, ...]:
        return tuple(robot for robot in self.robots if robot != LEADER)


def load_scenario(name_or_file: str | FilePath) -> Scenario:
    """A built-in scenario by name, or a scenario file."""
    text = str(name_or_file)
    file = BUILTIN_SCENARIOS.get(text, FilePath(text))
    if text not in BUILTIN_SCENARIOS and not text.endswith(".toml"):
        names = ", ".join(BUILTIN_SCENARIOS)
        raise ConfigError(None, None, f"--scenario {text}: expected a built-in scenario ({names}) or a .toml file")
    return scenario_from_table(read_toml(file), Place(FilePath(file)))


def scenario_from_table(data: dict, place: Place) -> Scenario:
    """The scenario of a scenario file's content ``data`` at ``place``."""
    table = decode(data, ScenarioFile, place)
    robots = table.robots
    scenario = Scenario(
        snapshots_s=table.snapshots_s,
        name=table.name,
        duration=table.duration_s,
        seed=table.seed,
        clock_offset=table.clock_offset_s,
        clock_drift=table.clock_drift,
        plan_loss=table.plan_loss,
        plan_latency_ms=table.plan_latency_ms,
        fleet_table=_absolute_files(data["fleet"], place),
        fleet=fleet_from_file(table.fleet, place.at("fleet")),
        robots=tuple(range(robots.count)),
        start_poses={start.id: start.pose for start in robots.start},
        start_spread_m=robots.start_spread_m,
        start_spread_rad=robots.start_spread_rad,
        min_period_s=robots.min_period_s,
        camera_rate_hz=robots.camera_rate_hz,
        build=robots.build,
        build_of={entry.id: entry.build for entry in robots.build_of},
        faults=tuple(
            sorted((Fault(f.robot, f.at_s, f.kind, f.node) for f in table.faults), key=lambda fault: fault.at)
        ),
        file=place.file,
    )
    return check(scenario, place)


def check(scenario: Scenario, place: Place | None = None) -> Scenario:
    """The robots exist in the formation, and the start poses and faults name robots that run."""

    def error(key: str, message: str) -> ConfigError:
        return (place or Place(scenario.file)).error(key, message)

    defined = scenario.fleet.formation.followers
    missing = [robot for robot in scenario.followers if robot not in defined]
    if missing:
        raise error(
            "robots.count",
            f"{len(scenario.robots)} robots need followers 1..{len(scenario.robots) - 1}; formation "
            f"{scenario.fleet.formation.name!r} defines {list(defined)} (give a formation for that many)",
        )
    for robot in scenario.build_of:
        if robot not in scenario.robots:
            raise error("robots.build_of", f"robot {robot} does not run (robots 0..{len(scenario.robots) - 1})")
    for robot in scenario.start_poses:
        if robot not in scenario.robots:
            raise error("robots.start", f"robot {robot} does not run (robots 0..{len(scenario.robots) - 1})")
    for fault in scenario.faults:
        if fault.robot not in scenario.robots:
            raise error("faults", f"robot {fault.robot} does not run (robots 0..{len(scenario.robots) - 1})")
        if fault.at >= scenario.duration:
            raise error("faults", f"a fault at {fault.at:g} s is after the end ({scenario.duration:g} s)")
    bound = scenario.fleet.network.clock_limits.max_drift
    if abs(scenario.clock_drift) > bound:
        raise error(
            "clock_drift",
            f"{scenario.clock_drift:g} is beyond the fleet's clock_max_drift_ppm = {bound * 1e6:g}: "
            "every follower would hold",
        )
    for moment in scenario.snapshots_s or ():
        if moment < 0.0:
            raise error("snapshots_s", f"{moment:g} s is before the start")
    return scenario


def with_formation(scenario: Scenario, file: FilePath) -> Scenario:
    """The scenario with another formation file (``omni-sim --formation``), checked on the path."""
    fleet_table = {**scenario.fleet_table, "formation": {"file": str(FilePath(file).resolve())}}
    place = Place(FilePath(file), "fleet")
    fleet = fleet_from_file(decode(fleet_table, FleetFile, place), place)
    return check(dataclasses.replace(scenario, fleet_table=fleet_table, fleet=fleet))


def _absolute_files(fleet: dict, place: Place) -> dict:
    """A copy of the ``[fleet]`` table (decoded already) whose `file` keys are absolute (they are
    relative to the scenario file, and the agents read the fleet file from elsewhere)."""
    copy = {key: (dict(value) if isinstance(value, dict) else value) for key, value in fleet.items()}
    for name in _FILE_TABLES:
        sub = copy.get(name)
        if isinstance(sub, dict) and isinstance(sub.get("file"), str):
            sub["file"] = str(place.file_path(sub["file"]).resolve())
    return copy
