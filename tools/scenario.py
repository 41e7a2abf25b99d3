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

from robot_agent.config import FleetConfig, fleet_from_table
from robot_agent.geometry import LEADER
from robot_agent.toml_reader import ConfigError, Table, load_toml

SCENARIOS = FilePath(__file__).resolve().parent / "data" / "scenarios"
BUILTIN_SCENARIOS = {path.stem: path for path in sorted(SCENARIOS.glob("*.toml"))}
"""Scenarios shipped with the package, by name."""
FAULT_KINDS = ("kill", "overcurrent", "silence")
_FILE_TABLES = ("path", "formation", "field")  # fleet sub-tables whose `file` is a path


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
    faults: tuple[Fault, ...] = ()
    file: FilePath | None = None
    snapshots_s: tuple[float, ...] | None = None  # Fig. 6's moments [s]; None: from the formation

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
    return scenario_from_table(load_toml(file))


def scenario_from_table(table: Table) -> Scenario:
    fleet_table = _absolute_files(table.raw("fleet"), table)
    fleet_view = table.table("fleet")
    robots_table = table.table("robots", optional=True)
    count = robots_table.integer("count", 3, minimum=1, maximum=32)
    starts = {}
    for start in robots_table.tables("start", optional=True):
        robot = start.integer("id", minimum=0)
        pose = start.numbers("pose", length=3)
        starts[robot] = (pose[0], pose[1], pose[2])
        start.finish()
    spread_m = robots_table.number("start_spread_m", 0.12, minimum=0.0, maximum=1.0)
    spread_rad = robots_table.number("start_spread_rad", 0.25, minimum=0.0, maximum=3.2)
    min_period = robots_table.number("min_period_s", 0.0, minimum=0.0, maximum=1.0) or None
    robots_table.finish()
    faults = []
    for fault in table.tables("faults", optional=True):
        kind = fault.string("kind", choices=FAULT_KINDS)
        faults.append(
            Fault(
                robot=fault.integer("robot", minimum=0),
                at=fault.number("at_s", minimum=0.0),
                kind=kind,
                node=fault.integer("node", 1, minimum=1, maximum=127),
            )
        )
        fault.finish()
    snapshots = table.numbers("snapshots_s") if table.has("snapshots_s") else None
    scenario = Scenario(
        snapshots_s=tuple(snapshots) if snapshots is not None else None,
        name=table.string("name"),
        duration=table.number("duration_s", 45.0, positive=True),
        seed=table.integer("seed", 0),
        clock_offset=table.number("clock_offset_s", 0.0, minimum=-10.0, maximum=10.0),
        clock_drift=table.number("clock_drift", 0.0, minimum=-1e-3, maximum=1e-3),
        plan_loss=table.number("plan_loss", 0.0, minimum=0.0, maximum=0.99),
        plan_latency_ms=table.number("plan_latency_ms", 0.0, minimum=0.0, maximum=5000.0),
        fleet_table=fleet_table,
        fleet=fleet_from_table(fleet_view),
        robots=tuple(range(count)),
        start_poses=starts,
        start_spread_m=spread_m,
        start_spread_rad=spread_rad,
        min_period_s=min_period,
        faults=tuple(sorted(faults, key=lambda f: f.at)),
        file=table.file,
    )
    table.finish()
    return check(scenario, table)


def check(scenario: Scenario, table: Table | None = None) -> Scenario:
    """The robots exist in the formation, and the start poses and faults name robots that run."""

    def error(key: str, message: str) -> ConfigError:
        return table.error(key, message) if table is not None else ConfigError(scenario.file, key, message)

    defined = scenario.fleet.formation.followers
    missing = [robot for robot in scenario.followers if robot not in defined]
    if missing:
        raise error(
            "robots.count",
            f"{len(scenario.robots)} robots need followers 1..{len(scenario.robots) - 1}; formation "
            f"{scenario.fleet.formation.name!r} defines {list(defined)} (give a formation for that many)",
        )
    for robot in scenario.start_poses:
        if robot not in scenario.robots:
            raise error("robots.start", f"robot {robot} does not run (robots 0..{len(scenario.robots) - 1})")
    for fault in scenario.faults:
        if fault.robot not in scenario.robots:
            raise error("faults", f"robot {fault.robot} does not run (robots 0..{len(scenario.robots) - 1})")
        if fault.at >= scenario.duration:
            raise error("faults", f"a fault at {fault.at:g} s is after the end ({scenario.duration:g} s)")
    for moment in scenario.snapshots_s or ():
        if moment < 0.0:
            raise error("snapshots_s", f"{moment:g} s is before the start")
    return scenario


def with_formation(scenario: Scenario, file: FilePath) -> Scenario:
    """The scenario with another formation file (``omni-sim --formation``), checked on the path."""
    fleet_table = {**scenario.fleet_table, "formation": {"file": str(FilePath(file).resolve())}}
    fleet = fleet_from_table(Table(fleet_table, FilePath(file), "fleet"))
    return check(dataclasses.replace(scenario, fleet_table=fleet_table, fleet=fleet))


def _absolute_files(fleet: object, table: Table) -> dict:
    """A copy of the ``[fleet]`` table whose `file` keys are absolute (they are relative to the
    scenario file, and the agents read the fleet file from elsewhere)."""
    if not isinstance(fleet, dict):
        raise table.error("fleet", "expected a table (a fleet file's content)")
    copy = {key: (dict(value) if isinstance(value, dict) else value) for key, value in fleet.items()}
    for name in _FILE_TABLES:
        sub = copy.get(name)
        if isinstance(sub, dict) and isinstance(sub.get("file"), str):
            path = FilePath(sub["file"]).expanduser()
            folder = table.file.parent if table.file is not None else FilePath.cwd()
            sub["file"] = str(path if path.is_absolute() else (folder / path).resolve())
    return copy
