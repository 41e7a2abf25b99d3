"""``omni-fleet``: watch the fleet and command it (stop, resume, emergency stop) over Zenoh.

    omni-fleet [--config FILE] status [--once] [--json] [--wait S]
    omni-fleet [--config FILE] start [--robot ID ...] [--tolerance M] [--heading-tolerance DEG]
                                     [--min-confidence C] [--wait S]
    omni-fleet [--config FILE] place ROBOT X,Y,THETA [--wait S]
    omni-fleet [--config FILE] home [--wait S]
    omni-fleet [--config FILE] drive ROBOT [--speed M_S] [--yaw-rate RAD_S]
    omni-fleet [--config FILE] stop|resume|estop [--robot ID] [--wait S]
    omni-fleet [--config FILE] live [--live-host ADDR] [--live-port N] [--duration S]
    omni-fleet [--config FILE] access-control
    omni-fleet schema [KIND] [--out DIR]

Options go anywhere on the line (``omni-fleet status --config FILE`` works too). Without
``--config``: ``$OMNIFORMATION_CONFIG``, else ``/etc/omniformation/robot.toml`` or
``/etc/omniformation/station.toml`` (where ``deploy/install.sh`` puts a robot's or a station's
file). FILE is a robot file (on a robot: the tool joins
the fleet beside the running agent, listening on nothing and connecting to the agent and to the
robots it connects to) or a station file (``fleet = "fleet.toml"`` and a ``[comms]`` table, for
the base station).

``status`` prints one line per robot each second from the robots' state messages (on a terminal
the table is redrawn in place; ``--once``: one table after ``--wait`` seconds; ``--json``: one
JSON document after ``--wait`` seconds, for scripts), and a robot whose agent's liveliness
token vanished as gone at once. Everything printed from the network is stripped of control characters. A command goes
to one robot (``--robot``; the leader is 0) or to all, and the tool waits until each addressed
robot reports that it acted on it: exit 0 when every one confirmed, 1 when a robot did not within
``--wait`` seconds or none was seen, 2 for bad arguments or configuration.

``live`` serves the robots' state messages to Foxglove over its WebSocket protocol
(``tools/live_view.py``: each robot's estimate, reference and telemetry, the topics of
omni-sim's ``run.mcap``; ws://127.0.0.1:8765 unless ``--live-host``/``--live-port`` say otherwise).

``schema`` prints the JSON Schema of a configuration file kind (robot, station, fleet, path,
formation, scenario, camera, field) for editors, or writes them all into ``--out DIR``
(``tools/schema.py``); it needs no configuration.

``start`` is the fleet's go/no-go (``tools/readiness.py``): every robot of the formation present,
held for the start, its clock synchronized, localized with confidence and within a tolerance of
its formation start pose, no emergency stop latched; it prints one line per robot that is not
ready and exits 1, else resumes them all with one command and waits for each to confirm. Every
agent on a robot comes up held for it. ``place`` tells one held robot the pose it stands at
(x, y [m], θ [rad], field frame), as an operator measured it: its localization starts again
there. ``home`` drives every held robot back to its formation start pose, and ``drive ROBOT``
moves one held robot from the keyboard, with a dead-man (``tools/fleet_motion.py``).

``estop`` is sent at once, to the emergency-stop topic that every fleet member may use, and
holds the robots until a resume. ``stop`` and ``resume`` come from the station's operator id
(with mTLS and the fleet file's ``[network.members] stations``, the one its certificate's name has
there: ``operators[k]`` for ``stations[k]``, so no two stations share one; otherwise
``operator_id`` in the station file, needed when the fleet has several operators; from a robot
file, the robot's id, which the fleet's ``[network] operators`` must list) and carry fleet-clock
stamps, so the tool first synchronizes with the time master (the leader) and refuses to send
without it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path as FilePath

from comms import topics
from comms.access_control import fleet_access_control
from comms.clock import ClockSyncError, ClockSynchronizer, FleetClock
from comms.messages import ALL_ROBOTS, Acknowledgement, Command, RobotState
from comms.preflight import certificate_subject
from comms.presence import Presence
from comms.publisher import COMMAND_QOS, Identity, Publisher
from comms.receiver import Receiver
from comms.session import SessionError, SessionSettings, open_session
from robot_agent.command_line import add_command, comma_list, new_parser
from robot_agent.completion import parse_command_line
from robot_agent.config.robot import (
    FleetConfig,
    FleetNetwork,
    comms_from_table,
    load_fleet_config,
    load_robot_config,
    with_access_control,
)
from robot_agent.config.schemas import StationFile
from robot_agent.config.toml_reader import ConfigError, Place, decode, read_toml
from robot_agent.entry_point import guarded
from robot_agent.geometry import LEADER
from robot_agent.negative_values import negative_positionals, pose_argument
from robot_agent.version import add_version_option
from tools import schema
from tools.readiness import StartTolerance, go_no_go, start_poses

# Where deploy/install.sh puts a robot's file (--robot) and a station's (--station).
ROBOT_CONFIG = FilePath("/etc/omniformation/robot.toml")
DEFAULT_CONFIGS = (ROBOT_CONFIG, FilePath("/etc/omniformation/station.toml"))
_DEFAULTS_TEXT = " or ".join(str(file) for file in DEFAULT_CONFIGS)
CONFIG_VARIABLE = "OMNIFORMATION_CONFIG"
OPERATOR_ID = 200  # the fleet file's operator unless it says otherwise (robots are 0..)
ACTIONS = {"stop": "stop", "resume": "resume", "estop": "emergency_stop"}
STOPPED = "stopped_by_command"


@dataclass(frozen=True)
class StationConfig:
    """What the tool needs: the fleet (its name, network rules, path and formation), how to join
    its network, and the sender id of its commands."""

    fleet_config: FleetConfig
    comms: SessionSettings
    operator_id: int

    @property
    def fleet(self) -> str:
        return self.fleet_config.name

    @property
    def network(self) -> FleetNetwork:
        return self.fleet_config.network


def load_station_config(file: FilePath) -> StationConfig:
    """A robot file (its session turned into an observer's) or a station file."""
    data = read_toml(file)
    if "robot" in data:
        robot = load_robot_config(file)
        return StationConfig(robot.fleet, robot.comms.observer(), robot.id)
    place = Place(FilePath(file))
    table = decode(data, StationFile, place)
    fleet = load_fleet_config(place.file_path(table.fleet))
    comms = with_access_control(comms_from_table(table.comms, place.at("comms")), fleet)
    return StationConfig(fleet, comms, station_operator_id(place, fleet.network, comms, table.operator_id))


def station_operator_id(place: Place, network: FleetNetwork, comms: SessionSettings, given: int | None) -> int:
    """The station's sender id: with mTLS and ``[network.members] stations``, the one its
    certificate's common name has in the fleet file (``operators[k]`` for ``stations[k]``), so
    two stations never share one; otherwise the file's ``operator_id``, which may be left out
    only when the fleet has a single operator."""
    operators, stations = network.operators, network.station_names
    if stations and comms.tls is not None:
        try:
            name = certificate_subject(comms.tls)
        except ValueError as exc:
            raise place.error("comms.tls", f"its certificate makes no link: {exc}") from None
        if name not in stations:
            raise place.error(
                "comms.tls",
                f"the certificate's common name {name!r} is not among [network.members] stations {list(stations)}",
            )
        own = operators[stations.index(name)]
        if given is not None and given != own:
            raise place.error(
                "operator_id",
                f"{given}, but station {name!r} sends as {own} (operators[{stations.index(name)}] for "
                f"stations[{stations.index(name)}] in the fleet file): leave operator_id out",
            )
        return own
    if given is not None:
        return given
    if len(operators) > 1:
        raise place.error(None, f"the fleet has the operators {list(operators)}: give this station its own operator_id")
    return operators[0]


def printable(text: str) -> str:
    """``text`` with every control character (escape sequences, newlines) replaced by '?'."""
    return "".join(ch if ch.isprintable() else "?" for ch in str(text))


def synchronized_clock(session, identity: Identity, network: FleetNetwork, timeout: float) -> FleetClock:
    """A fleet clock synchronized with the time master (the leader); ClockSyncError without it."""
    clock = FleetClock()
    sync = ClockSynchronizer(session, identity, clock, master=LEADER, limits=network.clock_limits)
    sync.synchronize(exchanges=4, timeout=timeout)
    return clock


def command_publisher(session, identity: Identity, action: str, stamp) -> Publisher:
    """The publisher for ``action``: emergency stops on their own topic, the others on the operators'."""
    key = topics.emergency_stop(identity.fleet) if action == "emergency_stop" else topics.command(identity.fleet)
    return Publisher(session, key, Command, identity, stamp, COMMAND_QOS)


def build_parser() -> argparse.ArgumentParser:
    # --config before or after the command: the same option on both parsers, each leaving the
    # other's value alone unless given (SUPPRESS), so the last one given counts.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--config",
        type=FilePath,
        default=argparse.SUPPRESS,
        help=f"a robot or station file (default: ${CONFIG_VARIABLE}, else {_DEFAULTS_TEXT})",
    )
    parser = new_parser(
        "omni-fleet",
        "Watch and command the fleet over Zenoh.",
        "omni-fleet status",
        "omni-fleet start",
        "omni-fleet --config /etc/omniformation/station.toml stop --robot 2",
        parents=[common],
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    status = add_command(
        commands,
        "status",
        "each robot's state, pose, errors and timings",
        "omni-fleet status",
        "omni-fleet status --once --wait 5",
        "omni-fleet status --json > fleet.json",
        parents=[common],
    )
    status.add_argument("--once", action="store_true", help="print one table and exit (default: a watch, to Ctrl-C)")
    status.add_argument("--json", action="store_true", help="print one JSON document (after --wait) and exit")
    status.add_argument("--wait", type=float, default=2.0, help="with --once or --json: listen this long first [s]")
    live = add_command(
        commands,
        "live",
        "serve the fleet to Foxglove (WebSocket) until Ctrl-C",
        "omni-fleet live",
        "omni-fleet live --live-port 8766 --duration 600",
        parents=[common],
    )
    live.add_argument("--live-host", default="127.0.0.1", help="the address to listen on")
    live.add_argument("--live-port", type=int, default=8765, help="the port")
    live.add_argument("--duration", type=float, help="stop after this long [s] (default: until Ctrl-C)")
    add_command(
        commands,
        "access-control",
        "print the fleet's Zenoh access_control table (JSON) for a router's json5 file, from [network.members]",
        "omni-fleet --config /etc/omniformation/station.toml access-control > access-control.json",
        parents=[common],
    )
    schema.add_arguments(
        add_command(
            commands,
            "schema",
            "print the JSON Schema of a configuration file kind, or --out DIR for all",
            "omni-fleet schema robot > robot.schema.json",
            "omni-fleet schema --out docs/schema",
        )
    )
    default = StartTolerance()
    start = add_command(
        commands,
        "start",
        "check that every robot is ready (go/no-go), then start them all together",
        "omni-fleet start",
        "omni-fleet start --robot 1,2 --tolerance 0.05",
        parents=[common],
    )
    start.add_argument("--tolerance", type=float, default=default.position_m, metavar="M",
                       help="the farthest a robot may stand from its formation start pose [m]")  # fmt: skip
    start.add_argument("--heading-tolerance", type=float, default=math.degrees(default.heading_rad), metavar="DEG",
                       help="the largest heading difference from its start pose [°]")  # fmt: skip
    start.add_argument("--min-confidence", type=float, default=default.min_confidence, metavar="C",
                       help="the least localization confidence (0..1)")  # fmt: skip
    start.add_argument("--max-state-age", type=float, default=default.max_age_s, metavar="S",
                       help="the oldest a robot's newest state may be (a slow link, a slow computer) [s]")  # fmt: skip
    start.add_argument("--robot", type=comma_list(int), action="extend", metavar="IDS",
                       help="start only these robots, a comma list of ids (or repeat; default: every robot of the"
                       " formation)")  # fmt: skip
    start.add_argument("--wait", type=float, default=3.0, help="wait this long for states and confirmations [s]")
    place = add_command(
        commands,
        "place",
        "tell a held robot the pose it stands at (its localization starts again there)",
        "omni-fleet place 1 -1.5,0.5,0",
        parents=[common],
    )
    place.add_argument("robot", type=int, metavar="ROBOT", help="the robot's id")
    place.add_argument(
        "pose", type=pose_argument, metavar="X,Y,THETA", help="where it stands: x, y [m], θ [rad], field frame"
    )
    place.add_argument("--wait", type=float, default=3.0, help="wait this long for the robot to confirm [s]")
    home = add_command(
        commands,
        "home",
        "drive every held robot to its formation start pose, keeping the robots apart",
        "omni-fleet home",
        parents=[common],
    )
    home.add_argument("--wait", type=float, default=3.0, help="wait this long for the robots' states [s]")
    drive = add_command(
        commands,
        "drive",
        "move one held robot from the keyboard (w/s, a/d, q/e; a key moves it for 0.3 s)",
        "omni-fleet drive 2 --speed 0.1",
        parents=[common],
    )
    drive.add_argument("robot", type=int, metavar="ROBOT", help="the robot's id")
    drive.add_argument("--speed", type=float, default=0.2, metavar="M_S", help="the speed of w/s/a/d [m/s]")
    drive.add_argument("--yaw-rate", type=float, default=0.5, metavar="RAD_S", help="the turn rate of q/e [rad/s]")
    drive.add_argument("--wait", type=float, default=3.0, help="wait this long for the robot's state [s]")
    for name, action in ACTIONS.items():
        command = add_command(
            commands,
            name,
            f"send {action} and wait for the robots to confirm",
            f"omni-fleet {name}",
            f"omni-fleet {name} --robot 2",
            parents=[common],
        )
        command.add_argument("--robot", type=int, default=ALL_ROBOTS, metavar="ID",
                             help="one robot's id (default: all)")  # fmt: skip
        command.add_argument("--wait", type=float, default=3.0, help="wait this long for confirmations [s]")
    add_version_option(parser)
    return parser


def format_state(state: RobotState, age: float) -> str:
    x, y, theta = state.pose
    ex, ey, etheta = state.errors
    supply = f"{state.supply_voltage:4.1f} V" if state.supply_voltage is not None else "  ? V"
    held = f"  held: {state.held_for}" if state.held_for else ""
    if state.motion:  # an operator's motion, under way or paused (comms.messages.RobotState.motion)
        held += f"  {state.motion}{'' if state.safety_state == 'manual' else ' paused'}"
    return printable(
        f"robot {state.sender}  {state.role:8s} {state.safety_state:18s} "
        f"pose ({x:+6.2f}, {y:+6.2f}, {theta:+5.2f})  error ({ex * 100:+5.1f} cm, {ey * 100:+5.1f} cm, "
        f"{etheta:+5.2f} rad)  confidence {state.confidence:.2f}  solve {state.solve_ms:4.1f} ms  "
        f"cycle {state.cycle_ms:4.1f} ms  {state.solver_status}  battery {supply}  stop {state.latch}  "
        f"seen {age:.1f} s ago{held}"
    )


def _robots_seen(states: Receiver, presence: Presence | None):
    """Every robot heard or present, in id order: (id, gone, its newest (state, arrival) or None).
    ``gone``: its agent's liveliness token vanished."""
    alive = presence.alive() if presence is not None else {}
    for robot in sorted(set(states.senders()) | set(alive)):
        yield robot, alive.get(robot) is False, states.latest(robot)


def _table(states: Receiver, presence: Presence | None = None) -> list[str]:
    now = time.monotonic()
    rows = []
    for robot, gone, latest in _robots_seen(states, presence):
        if gone:
            rows.append(f"robot {robot}  gone: its agent's liveliness token vanished")
        elif latest is None:
            rows.append(f"robot {robot}  alive, no state yet")
        else:
            rows.append(format_state(latest[0], now - latest[1]))
    return rows


HEADER_FIELDS = ("version", "fleet", "sender", "incarnation", "seq")  # every message's; "id" says the sender
STATE_FIELDS = tuple(name for name in RobotState.__struct_fields__ if name not in HEADER_FIELDS)


def status_document(fleet: str, states: Receiver, presence: Presence | None = None) -> dict:
    """``status --json``: every robot seen, with its newest state's fields (None before the
    first) and whether its agent's liveliness token vanished (``gone``)."""
    now = time.monotonic()
    robots = []
    for robot, gone, latest in _robots_seen(states, presence):
        entry: dict = {"id": robot, "gone": gone, "seen_s_ago": None, "state": None}
        if latest is not None:
            state, arrived = latest
            entry["seen_s_ago"] = round(now - arrived, 3)
            entry["state"] = {name: getattr(state, name) for name in STATE_FIELDS}
        robots.append(entry)
    return {"fleet": fleet, "robots": robots}


def status_command(session, station: StationConfig, args) -> int:
    states = Receiver(session, topics.robot_state(station.fleet), RobotState, station.fleet)
    presence = Presence(session, station.fleet)
    try:
        if args.json:
            time.sleep(max(0.0, args.wait))
            document = status_document(station.fleet, states, presence)
            print(json.dumps(document, indent=2))
            return 0 if document["robots"] else 1
        if args.once:
            time.sleep(max(0.0, args.wait))
            rows = _table(states, presence)
            print("\n".join(rows) if rows else f"no robot of fleet {station.fleet!r} seen in {args.wait:g} s")
            return 0 if rows else 1
        terminal = sys.stdout.isatty()
        while True:  # until Ctrl-C
            time.sleep(1.0)
            rows = _table(states, presence)
            if terminal:  # redrawn in place: cursor home, clear to the end of the screen
                sys.stdout.write("\x1b[H\x1b[J")
            print("\n".join(rows) if rows else f"no robot of fleet {station.fleet!r} seen yet", flush=True)
            if not terminal:
                print(flush=True)
    except KeyboardInterrupt:
        return 0
    finally:
        presence.close()
        states.close()


def live_command(session, station: StationConfig, args) -> int:
    """``live``: the robots' state messages to Foxglove (tools/live_view.py), each robot's newest
    one every 50 ms, until Ctrl-C or ``--duration``."""
    from tools.live_view import LiveView, LiveViewError, state_row
    from tools.mcap_log import path_poses

    fleet = station.fleet_config
    try:
        robots = (LEADER, *fleet.formation.followers)
        view = LiveView(robots, path_poses(fleet.path), args.live_host, args.live_port, true_pose=False)
    except LiveViewError as exc:
        print(f"omni-fleet: {exc}", file=sys.stderr)
        return 1
    states = Receiver(session, topics.robot_state(station.fleet), RobotState, station.fleet)
    print(f"omni-fleet: live view of fleet {station.fleet!r} on {view.url} (Foxglove: Open connection)", flush=True)
    shown: dict[int, tuple[int, int]] = {}
    origin: tuple[float, float] | None = None  # (a state's fleet time, the wall clock when it came)
    deadline = time.monotonic() + args.duration if args.duration is not None else math.inf
    try:
        while time.monotonic() < deadline:
            for robot in states.senders():
                latest = states.latest(robot)
                if latest is None or shown.get(robot) == (latest[0].incarnation, latest[0].seq):
                    continue
                state = latest[0]
                shown[robot] = (state.incarnation, state.seq)
                origin = origin or (state.stamp, time.time())
                view.log_row(robot, state_row(state), *origin)
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        states.close()
        view.close()
    return 0


def acknowledgements(states: Receiver, target: int = ALL_ROBOTS) -> tuple[Acknowledgement, ...]:
    """What a resume for ``target`` acknowledges: each addressed robot's newest stop as its
    newest state shows it (robots not heard yet are not acknowledged, and stay stopped)."""
    robots = states.senders() if target == ALL_ROBOTS else [target]
    newest = [(robot, states.latest(robot)) for robot in sorted(robots)]
    return tuple(
        Acknowledgement(robot, latest[0].incarnation, latest[0].latch) for robot, latest in newest if latest is not None
    )


def send_command(
    publisher: Publisher,
    action: str,
    target: int = ALL_ROBOTS,
    acknowledges: tuple[Acknowledgement, ...] = (),
    pose: tuple[float, float, float] | None = None,
) -> Command:
    """Publish an operator command for ``target`` (a robot id, or all robots); a resume names
    the stops it ``acknowledges`` (:func:`acknowledgements`).

    The same message (one seq, one stamp) goes out three times, 20 ms apart: robots act on a
    seq once, so the repeats only cover a lost sample. The publisher's incarnation is new for
    every run of the tool, so robots never drop its seq as old.
    """
    message = publisher.message(action=action, target=target, acknowledges=acknowledges, pose=pose)
    for _ in range(3):
        publisher.resend(message)
        time.sleep(0.02)
    return message


def confirmed(action: str, state: RobotState) -> bool:
    """Whether a robot's state shows that it acted on ``action``."""
    if action == "resume":
        return state.safety_state != STOPPED
    return state.safety_state == STOPPED


def command_command(session, station: StationConfig, args) -> int:
    """Send the command, then wait for each addressed robot's state to show it acted.

    The command is always sent (an emergency stop must not wait for a confirmation channel):
    first up to 1 s for the link to show any robot, then at once. For all robots, every robot
    heard while waiting counts as addressed.
    """
    action = ACTIONS[args.command]
    identity = Identity.new(station.fleet, station.operator_id)
    clock = FleetClock()
    if action != "emergency_stop":  # stop and resume carry fleet-clock stamps; an emergency stop does not wait
        try:
            clock = synchronized_clock(session, identity, station.network, timeout=max(1.0, min(args.wait, 3.0)))
        except ClockSyncError as exc:
            print(f"omni-fleet: {action} not sent: {exc}", file=sys.stderr)
            return 1
    states = Receiver(session, topics.robot_state(station.fleet), RobotState, station.fleet)
    publisher = command_publisher(session, identity, action, clock.time)
    if action != "emergency_stop" and station.operator_id not in station.network.operators:
        # Sent all the same: the robots' check is the one that counts, and this says why it fails.
        print(
            f"omni-fleet: sender id {station.operator_id} is not among the fleet's [network] operators "
            f"{list(station.network.operators)}: the robots will refuse this {action}",
            file=sys.stderr,
        )
    try:
        if action == "emergency_stop":
            send_command(publisher, action, args.robot)  # at once, and again once the link shows robots
        link = time.monotonic() + min(args.wait, 1.0)
        while time.monotonic() < link and not _seen(states, args.robot):
            time.sleep(0.02)
        acknowledges: tuple[Acknowledgement, ...] = ()
        if action == "resume":  # it clears only the stops this station has seen: every robot's newest state
            if args.robot == ALL_ROBOTS:
                time.sleep(0.3)  # robots publish at 10 Hz: a moment to hear every one
            acknowledges = acknowledgements(states, args.robot)
        sent = time.monotonic()
        send_command(publisher, action, args.robot, acknowledges)
        done: set[int] = set()
        expected: set[int] = set()
        deadline = sent + args.wait
        while time.monotonic() < deadline:
            expected = {args.robot} if args.robot != ALL_ROBOTS else set(states.senders())
            for robot in sorted(expected - done):
                latest = states.latest(robot)
                if latest is not None and latest[1] > sent and confirmed(action, latest[0]):
                    print(f"robot {robot}: {latest[0].safety_state} after {(latest[1] - sent) * 1e3:.0f} ms")
                    done.add(robot)
            # all robots: a moment for the last to be heard, as they publish every cycle
            if expected and expected <= done and (args.robot != ALL_ROBOTS or time.monotonic() - sent > 0.3):
                break
            time.sleep(0.01)
        if not expected:
            print(
                f"omni-fleet: {action} sent, but no robot of fleet {station.fleet!r} was heard within {args.wait:g} s",
                file=sys.stderr,
            )
            return 1
        for robot in sorted(expected - done):
            print(f"omni-fleet: robot {robot} did not confirm {action} within {args.wait:g} s", file=sys.stderr)
        return 1 if expected - done else 0
    finally:
        publisher.close()
        states.close()


def _operator_link(session, station: StationConfig, action: str, wait: float, refusal: str):
    """(the robots' states, a publisher of ``action`` stamped on a fleet clock synchronized with
    the leader), or None when the clock cannot be synchronized (said in one line after
    ``refusal``)."""
    identity = Identity.new(station.fleet, station.operator_id)
    try:
        clock = synchronized_clock(session, identity, station.network, timeout=max(1.0, min(wait, 3.0)))
    except ClockSyncError as exc:
        print(f"omni-fleet: {refusal}: {exc}", file=sys.stderr)
        return None
    states = Receiver(session, topics.robot_state(station.fleet), RobotState, station.fleet)
    return states, command_publisher(session, identity, action, clock.time)


def newest_states(states: Receiver) -> dict[int, tuple[RobotState, float]]:
    """Each robot's newest state and its age [s]."""
    now = time.monotonic()
    return {robot: (latest[0], now - latest[1]) for robot in states.senders() if (latest := states.latest(robot))}


def hear_robots(states: Receiver, robots: Iterable[int], wait: float) -> dict[int, tuple[RobotState, float]]:
    """Listen until every robot of ``robots`` was heard (a held robot publishes its state at
    1 Hz or more; between 1 and 3 s, ``wait`` within them), then a moment more for each robot's
    newest state, not its first: :func:`newest_states`."""
    listen = time.monotonic() + max(1.0, min(wait, 3.0))
    while time.monotonic() < listen and not set(robots) <= set(states.senders()):
        time.sleep(0.05)
    time.sleep(0.2)
    return newest_states(states)


def start_command(session, station: StationConfig, args) -> int:
    """``start``: the go/no-go over the whole formation, then one resume for all (see the module
    docstring); 1 with one line per robot that is not ready, or that did not confirm."""
    fleet = station.fleet_config
    tolerance = StartTolerance(
        args.tolerance, math.radians(args.heading_tolerance), args.min_confidence, args.max_state_age
    )
    formation = (LEADER, *fleet.formation.followers)
    robots = tuple(sorted(set(args.robot))) if args.robot else formation
    strangers = [robot for robot in robots if robot not in formation]
    if strangers:
        print(f"omni-fleet: --robot {strangers[0]}: the formation has robots {list(formation)}", file=sys.stderr)
        return 2
    link = _operator_link(session, station, "resume", args.wait, "start refused")
    if link is None:
        return 1
    states, publisher = link
    try:
        newest = hear_robots(states, robots, args.wait)
        problems = go_no_go(robots, newest, start_poses(fleet.path, fleet.formation), tolerance)
        if problems:
            for robot, problem in problems.items():
                print(f"omni-fleet: robot {robot}: {printable(problem)}", file=sys.stderr)
            print(f"omni-fleet: start refused: {len(problems)} of {len(robots)} robots not ready", file=sys.stderr)
            return 1
        sent = time.monotonic()
        target = robots[0] if len(robots) == 1 else ALL_ROBOTS
        # A resume for all acknowledges only the robots started: any other stays held.
        acknowledged = tuple(ack for ack in acknowledgements(states, ALL_ROBOTS) if ack.robot in robots)
        send_command(publisher, "resume", target, acknowledged)
        late = _confirmations(states, "resume", set(robots), sent, args.wait)
        for robot in sorted(late):
            print(f"omni-fleet: robot {robot} did not confirm the start within {args.wait:g} s", file=sys.stderr)
        return 1 if late else 0
    finally:
        publisher.close()
        states.close()


PLACED_M = 0.05  # a placed robot's estimate within this of the pose it was given confirms the place [m]


def place_command(session, station: StationConfig, args) -> int:
    """``place ROBOT X,Y,THETA``: sent, then confirmed by the robot's estimate moving there."""
    link = _operator_link(session, station, "place", args.wait, "place not sent")
    if link is None:
        return 1
    states, publisher = link
    x, y, _ = args.pose
    try:
        sent = time.monotonic()
        send_command(publisher, "place", args.robot, pose=args.pose)
        while time.monotonic() < sent + args.wait:
            latest = states.latest(args.robot)
            if latest is not None and latest[1] > sent:
                px, py, _ = latest[0].pose
                if math.hypot(px - x, py - y) <= PLACED_M:
                    print(f"robot {args.robot}: placed at ({px:.3f}, {py:.3f}) m")
                    return 0
            time.sleep(0.02)
        latest = states.latest(args.robot)
        why = "it was not heard" if latest is None else f"it is {latest[0].safety_state} (only a held robot is placed)"
        print(f"omni-fleet: robot {args.robot} did not take the place within {args.wait:g} s: {why}", file=sys.stderr)
        return 1
    finally:
        publisher.close()
        states.close()


def _confirmations(states: Receiver, action: str, expected: set[int], sent: float, wait: float) -> set[int]:
    """Wait up to ``wait`` seconds after ``sent`` for each robot of ``expected`` to show in a
    newer state that it acted on ``action`` (printing one line each); those that did not."""
    done: set[int] = set()
    while time.monotonic() < sent + wait and expected - done:
        for robot in sorted(expected - done):
            latest = states.latest(robot)
            if latest is not None and latest[1] > sent and confirmed(action, latest[0]):
                print(f"robot {robot}: {latest[0].safety_state} after {(latest[1] - sent) * 1e3:.0f} ms")
                done.add(robot)
        time.sleep(0.01)
    return expected - done


def _seen(states: Receiver, robot: int) -> set[int]:
    senders = set(states.senders())
    return senders if robot == ALL_ROBOTS else senders & {robot}


def print_access_control(file: FilePath) -> int:
    """The fleet's access_control table, from a fleet file or the fleet file a robot or station
    file names (its certificates need not be on this machine)."""
    try:
        data = read_toml(file)
        if "path" not in data and not isinstance(data.get("fleet"), str):
            raise ConfigError(file, "fleet", "missing: expected a fleet file, or a robot or station file naming one")
        fleet = load_fleet_config(file if "path" in data else Place(file).file_path(data["fleet"]))
    except ConfigError as exc:
        print(f"omni-fleet: {exc}", file=sys.stderr)
        return 2
    network = fleet.network
    if not network.robot_names:
        print(f"omni-fleet: {fleet.file}: no [network.members] robots (certificate common names)", file=sys.stderr)
        return 2
    print(json.dumps(fleet_access_control(fleet.name, network.robot_names, network.station_names), indent=2))
    return 0


def default_config(environ: Mapping[str, str], installed: Sequence[FilePath] = DEFAULT_CONFIGS) -> FilePath | None:
    """The configuration without --config: ``$OMNIFORMATION_CONFIG`` (whether it exists or not:
    the error then names it), else the first of the ``installed`` files there is (the robot
    file, else the station file)."""
    if environ.get(CONFIG_VARIABLE):
        return FilePath(environ[CONFIG_VARIABLE])
    return next((file for file in installed if file.exists()), None)


@guarded("omni-fleet")
def main(argv: list[str] | None = None) -> int:
    given = sys.argv[1:] if argv is None else list(argv)
    args = parse_command_line(build_parser(), negative_positionals(given))
    if isinstance(args, int):
        return args
    if getattr(args, "wait", 0.0) < 0 or getattr(args, "wait", 0.0) > 600:
        print("omni-fleet: --wait is in [0, 600] s", file=sys.stderr)
        return 2
    if args.command == "schema":
        return schema.run(args, "omni-fleet schema")
    config = getattr(args, "config", None) or default_config(os.environ)
    if config is None:
        print(
            f"omni-fleet: no configuration: give --config FILE, set ${CONFIG_VARIABLE}, or install "
            f"{_DEFAULTS_TEXT} (deploy/install.sh)",
            file=sys.stderr,
        )
        return 2
    if args.command == "access-control":
        return print_access_control(config)
    try:
        station = load_station_config(config)
    except ConfigError as exc:
        print(f"omni-fleet: {exc}", file=sys.stderr)
        return 2
    try:
        session = open_session(station.comms)
    except SessionError as exc:
        print(f"omni-fleet: {exc}", file=sys.stderr)
        return 1
    try:
        if args.command == "status":
            return status_command(session, station, args)
        if args.command == "live":
            return live_command(session, station, args)
        if args.command == "start":
            return start_command(session, station, args)
        if args.command == "place":
            return place_command(session, station, args)
        if args.command in ("home", "drive"):
            from tools import fleet_motion  # it builds on this module's helpers

            return (fleet_motion.home_command if args.command == "home" else fleet_motion.drive_command)(
                session, station, args
            )
        return command_command(session, station, args)
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
