"""``omni-sim``: the paper's experiment (or another scenario) on simulated hardware, with figures
and a summary.

    omni-sim [--scenario paper|four-wheel|six|ten|FILE.toml] [--robots N] [--formation FILE.toml]
             [--duration S] [--out DIR] [--seed N] [--clock-offset S] [--plan-loss P]
             [--plan-latency MS] [--kill-leader-at S] [--expect-failure ROBOT,...] [--runs N]
             [--format png,svg,pdf] [--quiet] [--live [--live-host ADDR] [--live-port N]]

Starts one ``omni-agent --sim`` process per robot, each in its own process group, on free
loopback ports with multicast off: the leader first (the fleet's time master) and held still
(``--start-stopped``), then the followers with their clocks offset and drifting. When every agent
runs (the leader stopped, each follower synchronized and waiting for plans) it sends the start
command (``resume``) to the leader, so all robots start together at t = 0, lets them run for the
duration with a progress bar on stderr (``--quiet``: none), injects the scenario's faults, and
stops them all (SIGTERM; SIGKILL for what is left) at the end, on Ctrl-C or when an agent hangs.
It writes into ``--out`` (default ``runs/<timestamp>/``):

* ``fig6_snapshots.png``: the path, the true trajectories and the formation at the scenario's
  ``snapshots_s`` (the paper scenario: t = 0, 15.4, 23.1 and 39.5 s, the paper's Fig. 6), or by
  default at t = 0 and where each formation change begins and ends;
* ``fig7_pose_errors.png``: each robot's x_e, y_e, θ_e over time (Fig. 7);
* ``fig8_velocities.png``: each robot's commanded u, v, ω against its reference (Fig. 8); in
  both, one y-scale per row across the robots and the formation changes shaded; every figure
  also as SVG or PDF with ``--format png,svg,pdf``;
* ``run.mcap``: the whole run for Foxglove (see ``tools/mcap_log.py``);
* ``logs/``: each agent's log and JSON-lines run log; ``config/``: the files they ran with;
* ``summary.json`` (keys documented in the README).

With ``--live`` the run is also served to Foxglove while it lasts (``tools/live_view.py``: the
topics of ``run.mcap``, on ws://127.0.0.1:8765 unless ``--live-host``/``--live-port`` say otherwise).

With ``--runs N`` the fleet runs N times: after each run but the last it is stopped, driven home
(``omni-fleet home``: tools/fleet_motion.py) and started again from its start poses through the
same go/no-go; ``summary.json`` then also has ``runs``, each run's own figures (the figures and
the top-level keys are the first run's).

Exit code 0 when every agent stopped cleanly (exit 0), 1 naming the agents that did not, 2 for
bad arguments or a bad scenario (one line). A fault-injection run names the agents its faults
must bring down (``--expect-failure ROBOT``, repeated): it exits 0 when exactly those failed and
every other agent stopped cleanly, 1 otherwise (an expected failure that did not happen too).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import TYPE_CHECKING

import numpy as np
from tomli_w import dumps

from comms.messages import ALL_ROBOTS, role_of
from comms.session import free_loopback_port
from robot_agent.command_line import comma_list, current_spellings, new_parser
from robot_agent.completion import parse_command_line
from robot_agent.config.robot import FleetConfig
from robot_agent.config.toml_reader import ConfigError
from robot_agent.control.settings import table_i_column
from robot_agent.entry_point import guarded
from robot_agent.geometry import LEADER
from robot_agent.geometry import start_pose as formation_start
from robot_agent.geometry.angles import wrap_angle
from robot_agent.version import add_version_option
from tools.live_view import DEFAULT_HOST, DEFAULT_PORT, LiveView, LiveViewError, RunLogFollower
from tools.machine_pace import AFTER_SLEEP, BACK_TO_BACK, baseline
from tools.mcap_log import json_safe, path_poses, write_run
from tools.readiness import StartTolerance, go_no_go, start_poses
from tools.scenario import BUILTIN_SCENARIOS, Fault, Scenario, check, load_scenario, with_formation
from tools.sim_analysis import WHOLE, Window, analyse, load, start_time
from tools.sim_figures import FIGURES, FORMATS, figures
from tools.sim_robots import drives_table, kinematics_table, wheel_count

if TYPE_CHECKING:
    from comms.messages import RobotState

PACE_REPEATS = 25  # of each fixed piece of work after the run (about 1 s)
READY_TIMEOUT_S = 60.0  # for every agent to start (the first run compiles the NMPC code)
BACKSTOP_S = 120.0  # agents stop by themselves this long after the planned end, if omni-sim died
HOME_ALLOWANCE_S = 120.0  # between two runs: the stop, the drive home and the go/no-go [s]


# Several robots share this machine's CPU, which real robots do not: a host heartbeat can be a
# few hundred milliseconds late without anything being wrong, so the simulated drives wait 1 s.
SIM_HEARTBEAT_TIMEOUT_MS = 1000


def robot_table(
    robot: int,
    port: int,
    fleet_file: str = "fleet.toml",
    watch_port: int | None = None,
    min_period: float | None = None,
    peer_ports: dict[int, int] | None = None,
    build: str = "paper",
    camera_rate: float | None = None,
) -> dict:
    """Robot ``robot``'s file for a fleet on this one machine, as a table.

    The leader (robot 0) listens on ``tcp/127.0.0.1:port`` and a follower connects to it
    (loopback only, multicast stays off). With ``peer_ports`` (robot id: port, the leader's
    ``port`` among them) the robots form a mesh instead: each listens on its own port and
    connects to every robot of a lower id, so each hears every other's state (the proximity
    guard: robot_agent.safety.proximity). Every robot also connects to ``watch_port`` when given
    (omni-sim's own session: Zenoh peers do not relay for each other, so it must hear each robot
    directly). Table I weights by role; ``min_period`` bounds δ_k from below [s]; ``camera_rate``
    sets the camera's frames a second (default: the robot file's own); the simulated
    drives wait ``SIM_HEARTBEAT_TIMEOUT_MS`` for the host's heartbeat; ``build``: the robot's
    wheels and drive train (:data:`tools.sim_robots.BUILDS`), one drive per wheel.
    """
    watch = [f"tcp/127.0.0.1:{watch_port}"] if watch_port is not None else []
    if peer_ports is None:
        listen = [f"tcp/127.0.0.1:{port}"] if robot == LEADER else []
        connect = [] if robot == LEADER else [f"tcp/127.0.0.1:{port}"]
    else:
        listen = [f"tcp/127.0.0.1:{peer_ports[robot]}"]
        connect = [f"tcp/127.0.0.1:{peer_ports[other]}" for other in sorted(peer_ports) if other < robot]
    return {
        "fleet": fleet_file,
        "robot": {"id": robot, "name": f"omni-{robot}"},
        "kinematics": kinematics_table(build),
        "control": {
            "table_i": table_i_column(robot),
            "horizon": 20,
            **({"min_period_s": min_period} if min_period is not None else {}),
        },
        "comms": {
            "mode": "peer",
            "listen": listen,
            "connect": connect + watch,
            "multicast_scouting": False,
        },
        "drives": {
            **drives_table(build),
            "node_ids": list(range(1, wheel_count(build) + 1)),
            "heartbeat_timeout_ms": SIM_HEARTBEAT_TIMEOUT_MS,
            "low_supply_warning_v": 22.5,
            "low_supply_hold_v": 21.5,
        },
        **({"camera": {"rate_hz": camera_rate}} if camera_rate is not None else {}),
    }


def robot_file_text(robot: int, port: int, fleet_file: str = "fleet.toml", **options) -> str:
    """:func:`robot_table` as TOML text."""
    return dumps(robot_table(robot, port, fleet_file, **options))


def write_configs(
    folder: FilePath,
    robots: list[int],
    fleet_table: dict,
    watch_port: int | None = None,
    min_period: float | None = None,
    builds: dict[int, str] | None = None,
    camera_rate: float | None = None,
) -> dict[int, FilePath]:
    """A fleet file and one robot file per robot, in a mesh on free loopback ports (see
    :func:`robot_table`); ``builds``: robot id → its build (default: the paper's)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "fleet.toml").write_text(dumps(fleet_table))
    ports = {robot: free_loopback_port() for robot in robots}
    files = {}
    for robot in robots:
        files[robot] = folder / f"robot{robot}.toml"
        build = (builds or {}).get(robot, "paper")
        text = robot_file_text(
            robot,
            ports[LEADER],
            watch_port=watch_port,
            min_period=min_period,
            peer_ports=ports,
            build=build,
            camera_rate=camera_rate,
        )
        files[robot].write_text(text)
    return files


def start_pose(scenario: Scenario, robot: int, rng: np.random.Generator) -> tuple[float, float, float]:
    """The scenario's start pose of ``robot``, or near its formation place at s_c = 0 but off it
    (uniformly within the scenario's spread, as in the paper)."""
    if robot in scenario.start_poses:
        return scenario.start_poses[robot]
    x, y, theta = formation_start(scenario.fleet.path, scenario.fleet.formation, robot)
    dx, dy = rng.uniform(-scenario.start_spread_m, scenario.start_spread_m, 2)
    dtheta = rng.uniform(-scenario.start_spread_rad, scenario.start_spread_rad)
    return (float(x + dx), float(y + dy), float(theta + dtheta))


def agent_command(
    scenario: Scenario, robot: int, index: int, file: FilePath, logs: FilePath, pose, runs: int = 1
) -> list[str]:
    """The ``omni-agent --sim`` command line of one robot of the scenario. Every value is joined
    to its option (``--start-pose=-1.2,0,0``): a value that starts with "-" and is not a plain
    number would otherwise be taken for an option, and the agent would refuse its command line."""
    role = role_of(robot)
    options: dict[str, object] = {
        "role": role,
        "robot": robot,
        "config": file,
        "log-dir": logs,
        "start-pose": ",".join(f"{value:.4f}" for value in pose),
        "duration": runs * scenario.duration + (runs - 1) * HOME_ALLOWANCE_S + READY_TIMEOUT_S + BACKSTOP_S,
    }
    if robot != LEADER:
        sign = 1 if index % 2 else -1
        options["clock-offset"] = sign * scenario.clock_offset
        options["clock-drift"] = sign * scenario.clock_drift
        if scenario.plan_loss or scenario.plan_latency_ms:
            options["plan-loss"], options["plan-latency"] = scenario.plan_loss, scenario.plan_latency_ms
    command = [sys.executable, "-m", "robot_agent.cli", "--sim", "--start-stopped"]  # as on a robot: held
    command += [f"--{name}={value}" for name, value in options.items()]
    for fault in scenario.faults:
        if fault.robot == robot and fault.kind != "kill":
            command.append(f"--sim-fault={fault.kind}@{fault.at:g}:{fault.node}")
    return command


class FleetWatch:
    """omni-sim's own view of the fleet over Zenoh: the robots' states, and the start command."""

    def __init__(self, fleet: str, port: int) -> None:
        """Listens on ``tcp/127.0.0.1:port``; every robot connects to it."""
        from comms import topics
        from comms.messages import RobotState
        from comms.receiver import Receiver
        from comms.session import SessionSettings, open_session

        self.fleet = fleet
        self.session = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
        self.states = Receiver(self.session, topics.robot_state(fleet), RobotState, fleet)
        self._link = None  # (fleet clock, command publisher), once the first command needs them

    def newest(self) -> dict[int, tuple[RobotState, float]]:
        """Each robot's newest state and its age [s]."""
        from tools.fleet import newest_states

        return newest_states(self.states)

    def _commands(self):
        """(the fleet clock, synchronized with the leader, and the operator's command publisher)."""
        if self._link is None:
            from comms.publisher import Identity
            from robot_agent.config.robot import FleetNetwork
            from tools.fleet import OPERATOR_ID, command_publisher, synchronized_clock

            identity = Identity.new(self.fleet, OPERATOR_ID)
            clock = synchronized_clock(self.session, identity, FleetNetwork(), timeout=5.0)
            self._link = clock, command_publisher(self.session, identity, "resume", clock.time)
        return self._link

    def start(self) -> float:
        """The start command, as an operator's station sends it (``omni-fleet start``): one
        resume for every robot, stamped on the fleet clock (the leader is the time master);
        the fleet time it went out [s]."""
        from tools.fleet import acknowledgements, send_command

        clock, publisher = self._commands()
        sent = clock.time()
        send_command(publisher, "resume", ALL_ROBOTS, acknowledgements(self.states, ALL_ROBOTS))
        return sent

    def stop(self) -> None:
        """Every robot stopped (``omni-fleet stop``), and a moment for each to say so."""
        from tools.fleet import send_command

        send_command(self._commands()[1], "stop", ALL_ROBOTS)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            newest = self.newest()
            if all(robot in newest and newest[robot][0].safety_state == "stopped_by_command" for robot in newest):
                break
            time.sleep(0.1)
        time.sleep(0.5)  # the robots' newest states, standing

    def home(self, fleet: FleetConfig) -> int:
        """Every robot driven to its start pose (``omni-fleet home``); 0 when all are there."""
        from tools.fleet_motion import home_fleet

        return home_fleet(self.states, self._commands()[1], fleet)

    def close(self) -> None:
        if self._link is not None:
            self._link[1].close()
        self.states.close()
        self.session.close()


def start_tolerance(scenario: Scenario) -> StartTolerance:
    """The go/no-go's tolerance of the scenario: its robots start off their formation places on
    purpose (the paper's spread, or poses it gives), so a robot may stand as far off as the
    scenario puts it, and a little more for its localization's own error."""
    spread = math.hypot(scenario.start_spread_m, scenario.start_spread_m)
    heading = scenario.start_spread_rad
    starts = start_poses(scenario.fleet.path, scenario.fleet.formation)
    for robot, (x, y, theta) in scenario.start_poses.items():
        sx, sy, stheta = starts[robot]
        spread = max(spread, math.hypot(x - sx, y - sy))
        heading = max(heading, abs(wrap_angle(theta - stheta)))
    return StartTolerance(position_m=spread + 0.05, heading_rad=min(math.pi, heading + math.radians(5.0)))


def _not_ready(watch: FleetWatch, scenario: Scenario) -> dict[int, str]:
    """The fleet's go/no-go (tools/readiness.py): every robot held for the start, synchronized,
    localized and where the scenario put it; the robots not ready yet, with why."""
    fleet = scenario.fleet
    starts = start_poses(fleet.path, fleet.formation)
    return go_no_go(scenario.robots, watch.newest(), starts, start_tolerance(scenario))


@dataclasses.dataclass(frozen=True)
class RunResult:
    """The agents' exit codes by robot, the wall-clock time of the first start command [s since
    the epoch] (None when the run never started: an agent was not ready), and the fleet time of
    each run's start command [s]."""

    codes: dict[int, int]
    started_wall: float | None
    starts: tuple[float, ...] = ()


def run_agents(
    scenario: Scenario, out: FilePath, show_progress: bool = True, live: LiveView | None = None, runs: int = 1
) -> RunResult:
    """Start, synchronize, start together, watch and stop the agents, ``runs`` times with the
    fleet driven home between two; with ``live``, their run logs are shown there as they are
    written."""
    watch_port = free_loopback_port()
    files = write_configs(
        out / "config",
        list(scenario.robots),
        scenario.fleet_table,
        watch_port=watch_port,
        min_period=scenario.min_period_s,
        builds=scenario.builds,
        camera_rate=scenario.camera_rate_hz,
    )
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(scenario.seed)
    processes: dict[int, subprocess.Popen] = {}
    outputs = {}
    watch = None
    started = None
    starts: list[float] = []
    follower = None
    if live is not None:
        follower = RunLogFollower({robot: logs / f"robot{robot}.jsonl" for robot in scenario.robots}, _live_feed(live))
    try:
        watch = FleetWatch(scenario.fleet.name, watch_port)
        for index, robot in enumerate(scenario.robots):
            pose = start_pose(scenario, robot, rng)
            command = agent_command(scenario, robot, index, files[robot], logs, pose, runs)
            outputs[robot] = open(logs / f"robot{robot}.log", "w")  # noqa: SIM115
            processes[robot] = subprocess.Popen(
                command, stdout=outputs[robot], stderr=subprocess.STDOUT, start_new_session=True
            )
        for run in range(runs):
            if run > 0:
                print(f"omni-sim: run {run} done: stopping the fleet and driving it home", file=sys.stderr)
                watch.stop()
                if watch.home(scenario.fleet) != 0:
                    break
            if not _wait_until_ready(watch, scenario, processes):
                break
            started = started or time.time()
            starts.append(watch.start())
            _run(scenario, processes, show_progress)
    except KeyboardInterrupt:
        print("\nomni-sim: interrupted; stopping the agents", file=sys.stderr)
    finally:
        codes = _stop(processes, outputs, watch)
        if follower is not None:
            follower.close()
    return RunResult(codes, started, tuple(starts))


def _live_feed(live: LiveView):
    """Run-log rows to the live view, on the wall clock: the first row's fleet time is now (the
    robots' clocks are synchronized to one fleet clock, so one offset fits every robot)."""
    origin: list[float] = []

    def deliver(robot: int, row: dict) -> None:
        if not origin:
            origin.extend((row["t"], time.time()))
        live.log_row(robot, row, origin[0], origin[1])

    return deliver


def _wait_until_ready(watch: FleetWatch, scenario: Scenario, processes: dict[int, subprocess.Popen]) -> bool:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        exited = [robot for robot, process in processes.items() if process.poll() is not None]
        if exited:
            print(f"omni-sim: agents {exited} exited before the start; see their logs", file=sys.stderr)
            return False
        if not _not_ready(watch, scenario):
            return True
        time.sleep(0.1)
    for robot, problem in _not_ready(watch, scenario).items():
        print(f"omni-sim: robot {robot} not ready after {READY_TIMEOUT_S:g} s: {problem}", file=sys.stderr)
    return False


def _run(scenario: Scenario, processes: dict[int, subprocess.Popen], show_progress: bool) -> None:
    """From the start command to the end: progress, kill faults, and a watch for early exits."""
    started = time.monotonic()
    kills: list[Fault] = [fault for fault in scenario.faults if fault.kind == "kill"]
    shown = -math.inf
    while True:
        elapsed = time.monotonic() - started
        if elapsed >= scenario.duration:
            break
        while kills and elapsed >= kills[0].at:
            fault = kills.pop(0)
            if processes[fault.robot].poll() is None:
                os.killpg(processes[fault.robot].pid, signal.SIGKILL)
                print(f"\nomni-sim: killed agent {fault.robot} at {elapsed:.1f} s (fault injection)", file=sys.stderr)
        if all(process.poll() is not None for process in processes.values()):
            break
        if show_progress and sys.stderr.isatty():
            bar = "#" * int(40 * min(1.0, elapsed / scenario.duration))
            sys.stderr.write(f"\romni-sim [{bar:<40s}] {elapsed:5.1f} / {scenario.duration:.0f} s")
            sys.stderr.flush()
        elif show_progress and elapsed - shown >= 10.0:
            shown = elapsed
            print(f"omni-sim: {elapsed:5.1f} / {scenario.duration:.0f} s", file=sys.stderr, flush=True)
        time.sleep(0.1)
    if show_progress and sys.stderr.isatty():
        print(file=sys.stderr)


def _stop(processes: dict[int, subprocess.Popen], outputs: dict, watch: FleetWatch | None) -> dict[int, int]:
    """SIGTERM to every agent still running (SIGKILL after 10 s); their exit codes."""
    for process in processes.values():
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGTERM)
    deadline = time.monotonic() + 10.0
    for process in processes.values():
        try:
            process.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(5)
    for stream in outputs.values():
        stream.close()
    if watch is not None:
        watch.close()
    return {robot: process.returncode for robot, process in processes.items()}


def write_mcap(out: FilePath, scenario: Scenario, started_wall: float) -> None:
    """``run.mcap`` from the agents' JSON-lines logs (see tools/mcap_log.py)."""
    data = {robot: load(out / "logs", robot) for robot in scenario.robots}
    if not data[LEADER]:
        return
    write_run(out / "run.mcap", data, path_poses(scenario.fleet.path), start_time(data[LEADER]), started_wall)


def _formats(text: str) -> tuple[str, ...]:
    formats = tuple(dict.fromkeys(part.strip().lower() for part in text.split(",") if part.strip()))
    unknown = [name for name in formats if name not in FORMATS]
    if unknown or not formats:
        raise argparse.ArgumentTypeError(f"expected some of {', '.join(FORMATS)}, got {text!r}")
    return formats


RENAMED = {"--loss": "--plan-loss", "--latency": "--plan-latency"}  # earlier names of options, still read


def build_parser() -> argparse.ArgumentParser:
    parser = new_parser(
        "omni-sim",
        "The paper's formation experiment (or another scenario) on simulated hardware.",
        "omni-sim",
        "omni-sim --scenario ten --duration 20 --out runs/ten",
        "omni-sim --plan-loss 0.2 --plan-latency 50 --format png,svg",
    )
    parser.add_argument("--scenario", default="paper", help=f"{', '.join(BUILTIN_SCENARIOS)}, or a scenario FILE.toml")
    parser.add_argument(
        "--robots", type=int, help="how many robots (the formation must define that many; default: the scenario's)"
    )
    parser.add_argument("--formation", type=FilePath, help="a formation file (default: the scenario's)")
    parser.add_argument(
        "--duration", type=float, help="simulated (= real) seconds after the start (default: the scenario's; paper 45)"
    )
    parser.add_argument("--out", type=FilePath, help="results folder (default: runs/<timestamp>)")
    parser.add_argument("--seed", type=int, help="seed of the start poses (default: the scenario's)")
    parser.add_argument(
        "--clock-offset",
        type=float,
        help="followers' injected clock offsets ±S [s] (default: the scenario's; paper 0.3)",
    )
    parser.add_argument(
        "--plan-loss",
        type=float,
        metavar="P",
        help="followers drop leader plans with probability P (default: the scenario's; paper 0)",
    )
    parser.add_argument(
        "--plan-latency",
        type=float,
        metavar="MS",
        help="leader plans arrive MS ms late (default: the scenario's; paper 0)",
    )
    parser.add_argument(
        "--kill-leader-at",
        type=float,
        metavar="S",
        help="fault injection: SIGKILL the leader S seconds after the start (default: no fault)",
    )
    parser.add_argument(
        "--format",
        type=_formats,
        default=("png",),
        metavar="png,svg,pdf",
        help="the figures' file formats, a comma list (default: png)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress (it goes to stderr) while the run lasts")
    parser.add_argument(
        "--live", action="store_true", help="serve the run to Foxglove as it happens (docs/foxglove-layout.json)"
    )
    parser.add_argument("--live-host", default=DEFAULT_HOST, help="with --live: the address")
    parser.add_argument("--live-port", type=int, default=DEFAULT_PORT, help="with --live: the port")
    parser.add_argument(
        "--runs",
        type=int,
        default=1,
        metavar="N",
        help="run N times, the fleet driven home (omni-fleet home) and started again between two",
    )
    parser.add_argument(
        "--expect-failure",
        type=comma_list(int),
        action="extend",
        default=[],
        metavar="ROBOTS",
        help="the run passes (exit 0) only if exactly these agents fail (a comma list of ids, or repeat), as an "
        "injected fault should make them; every other agent must still stop cleanly (default: none may fail)",
    )
    add_version_option(parser)
    return parser


def run_windows(starts: Sequence[float], duration: float) -> list[Window]:
    """Each run's span of fleet time [s]: from its start command for ``duration`` (a moment
    more for the last one's stop), and never into the next run; one unbounded span when no run
    started, or only one."""
    if len(starts) < 2:
        return [WHOLE]
    ends = [*(start - 0.5 for start in starts[1:]), math.inf]
    return [(start - 0.5, min(end, start + duration + 0.5)) for start, end in zip(starts, ends, strict=True)]


def verdict(codes: dict[int, int], expected: Sequence[int], started: bool) -> tuple[int, str | None]:
    """omni-sim's exit code from the agents' (robot → exit code) and the robots expected to fail
    (``--expect-failure``), with the line that says why (None: a plain success)."""
    failed = sorted(robot for robot, code in codes.items() if code != 0)
    if not started:
        return 1, "the run did not start"
    if failed == sorted(set(expected)):
        if not failed:
            return 0, None
        return 0, f"agents {failed} failed, as expected (exit codes {[codes[robot] for robot in failed]})"
    unexpected = [robot for robot in failed if robot not in expected]
    if unexpected:
        exits = [codes[robot] for robot in unexpected]
        return 1, f"agents {unexpected} did not stop cleanly (exit codes {exits})"
    clean = sorted(robot for robot in set(expected) if codes.get(robot) == 0)
    return 1, f"agents {clean} were expected to fail (--expect-failure) and stopped cleanly"


def scenario_from_arguments(args) -> Scenario:
    """The scenario, with the command line's values in place of the file's; ConfigError if bad."""
    scenario = load_scenario(args.scenario)
    if args.formation is not None:
        scenario = with_formation(scenario, args.formation)
    changes = {}
    for name, field in (("duration", "duration"), ("seed", "seed"), ("clock_offset", "clock_offset")):
        if getattr(args, name) is not None:
            changes[field] = getattr(args, name)
    if args.plan_loss is not None:
        changes["plan_loss"] = args.plan_loss
    if args.plan_latency is not None:
        changes["plan_latency_ms"] = args.plan_latency
    if args.robots is not None:
        changes["robots"] = tuple(range(args.robots))
    if args.kill_leader_at is not None:
        changes["faults"] = tuple(
            sorted((*scenario.faults, Fault(LEADER, args.kill_leader_at, "kill")), key=lambda f: f.at)
        )
    scenario = dataclasses.replace(scenario, **changes)
    if not scenario.duration > 0:
        raise ConfigError(None, "--duration", "must be > 0 s")
    if not 0.0 <= scenario.plan_loss < 1.0 or not 0.0 <= scenario.plan_latency_ms <= 5000.0:
        raise ConfigError(None, None, "--plan-loss is in [0, 1) and --plan-latency in [0, 5000] ms")
    if not 1 <= len(scenario.robots) <= 32:
        raise ConfigError(None, "--robots", "from 1 to 32 robots")
    for robot in args.expect_failure:
        if robot not in scenario.robots:
            raise ConfigError(None, "--expect-failure", f"robot {robot} does not run (robots {list(scenario.robots)})")
    return check(scenario)


@guarded("omni-sim")
def main(argv: list[str] | None = None) -> int:
    given = current_spellings(sys.argv[1:] if argv is None else list(argv), RENAMED, "omni-sim")
    args = parse_command_line(build_parser(), given)
    if isinstance(args, int):
        return args
    try:
        scenario = scenario_from_arguments(args)
    except ConfigError as exc:
        print(f"omni-sim: {exc}", file=sys.stderr)
        return 2
    out = args.out or FilePath("runs") / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"omni-sim: scenario {scenario.name!r}: {len(scenario.robots)} robots, formation "
        f"{scenario.fleet.formation.name!r} on {scenario.fleet.path.name}, {scenario.duration:g} s"
    )
    live = None
    if args.live:
        try:
            live = LiveView(scenario.robots, path_poses(scenario.fleet.path), args.live_host, args.live_port)
        except LiveViewError as exc:
            print(f"omni-sim: {exc}", file=sys.stderr)
            return 2
        print(f"omni-sim: live view on {live.url} (Foxglove: Open connection, Foxglove WebSocket)", flush=True)
    started = time.monotonic()
    try:
        result = run_agents(scenario, out, show_progress=not args.quiet, live=live, runs=args.runs)
    finally:
        if live is not None:
            live.close()
    codes = result.codes
    wall = time.monotonic() - started
    # The machine's pace right after the run: its figures beside a baseline of the same phase.
    pace = {row["measure"]: row["median_ms"] for row in baseline(repeats=PACE_REPEATS)}
    windows = run_windows(result.starts, scenario.duration)
    summary = analyse(out, codes, scenario, wall, windows[0])
    if args.runs > 1:
        summary["runs"] = [analyse(out, codes, scenario, wall, window) for window in windows]
    summary["machine_baseline_ms"] = pace
    (out / "summary.json").write_text(json.dumps(json_safe(summary), indent=2))  # NaN (no data) is null
    figures(out, scenario, args.format, windows[0])
    write_mcap(out, scenario, result.started_wall or time.time())
    kinds = args.format[0] if len(args.format) == 1 else "{" + ",".join(args.format) + "}"
    shown = ", ".join(f"{name}.{kinds}" for name in FIGURES)
    print(f"results in {out}/ (summary.json, {shown},")
    print("  run.mcap, logs/, config/)")
    if "formation_error_rms_m" in summary:
        rms, worst = summary["formation_error_rms_m"] * 100, summary["formation_error_max_m"] * 100
        print(
            f"formation error RMS {rms:.1f} cm (max {worst:.1f} cm), "
            f"closest robots {summary['min_robot_distance_m']:.2f} m, "
            f"leader speed {summary['leader_speed_mean_mps']:.3f} m/s"
        )
        print(
            f"overruns {summary['overruns_percent']:.2f} % of cycles, CPU per robot "
            f"{summary['robot_cpu_percent']:.1f} % of a core (agent {summary['agent_cpu_percent']:.1f} %)"
        )
    print(
        f"machine baseline: fixed work {pace[BACK_TO_BACK]:.2f} ms back to back, "
        f"{pace[AFTER_SLEEP]:.2f} ms after a sleep of 20 ms (tools/machine_pace.py)"
    )
    for index, run in enumerate(summary.get("runs", [])):
        if "formation_error_rms_m" in run:
            rms, worst = run["formation_error_rms_m"] * 100, run["formation_error_max_m"] * 100
            print(f"run {index + 1}: formation error RMS {rms:.1f} cm (max {worst:.1f} cm)")
    code, why = verdict(codes, args.expect_failure, result.started_wall is not None)
    if code == 0 and len(result.starts) < args.runs:
        code, why = 1, f"{len(result.starts)} of {args.runs} runs started"
    if why is not None:
        print(f"omni-sim: {why}; see {out / 'logs'}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
