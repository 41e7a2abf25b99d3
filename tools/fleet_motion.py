"""``omni-fleet home`` and ``omni-fleet drive``: an operator moves held robots.

``home`` drives every held robot of the formation to its formation start pose: the robots go in
waves that keep ``2 r + clearance`` (the fleet file's ``[safety]``) between any two
(:mod:`tools.homing`), each robot drives its own straight line at the agent's home speed
(:mod:`robot_agent.control.manual`), and each wave is confirmed, robot by robot, at its start pose
before the next goes. It ends with every robot held, ready for ``omni-fleet start``; the leader's
next run starts from the path's start.

``drive ROBOT`` moves one held robot from the keyboard: w / s forward and back (u), a / d left
and right (v), q / e turn left and right (ω), space stops, x (or Ctrl-C, or the end of the input)
ends. Each key moves the robot for 0.3 s; held down, the terminal repeats it. No key for 0.3 s
and the tool sends nothing, and the robot stands by itself (its dead-man): a dropped link stops
it the same way. Speeds are bounded by ``--speed``/``--yaw-rate`` here and by the robot's own
limits. An emergency stop (``omni-fleet estop``, from any terminal) stops the motion and refuses
drive commands until a resume. Without a terminal the keys are read from standard input as they
come (scripts, tests).
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import sys
import time
from collections.abc import Iterator

from comms.messages import RobotState
from comms.receiver import Receiver
from robot_agent.config.robot import FleetConfig
from robot_agent.control.manual import ManualLimits
from robot_agent.geometry import LEADER
from tools.fleet import StationConfig, _operator_link, hear_robots, newest_states, printable, send_command
from tools.homing import NoSafeOrder, plan_home
from tools.readiness import HELD, start_poses

MANUAL = "manual"
HOME_ARRIVED_M = 0.05  # a robot back held this close to its start pose is home [m]
HOME_MARGIN_S = 15.0  # each wave's time beyond its longest line at the home speed [s]
KEYS = {  # key: (u, v, ω) as fractions of --speed and --yaw-rate
    "w": (1.0, 0.0, 0.0),
    "s": (-1.0, 0.0, 0.0),
    "a": (0.0, 1.0, 0.0),
    "d": (0.0, -1.0, 0.0),
    "q": (0.0, 0.0, 1.0),
    "e": (0.0, 0.0, -1.0),
    " ": (0.0, 0.0, 0.0),
}
QUIT = {"x", "\x03", "\x04"}
SEND_PERIOD_S = 0.05  # drive commands go out at 20 Hz while a key is held


def _held_problem(state: RobotState | None, age: float) -> str | None:
    """Why a robot cannot be moved by an operator now (None: it can)."""
    if state is None:
        return "not heard from"
    if age > 2.0:
        return f"silent for {age:.1f} s"
    if state.held_for == "emergency stop":
        return "emergency stop latched: resume it first"
    if state.safety_state not in (HELD, MANUAL):
        return f"{state.safety_state}, not held: stop it first (omni-fleet stop)"
    return None


def home_command(session, station: StationConfig, args) -> int:
    """``home``: plan the waves, then drive them one after the other (see the module docstring)."""
    fleet = station.fleet_config
    robots = (LEADER, *fleet.formation.followers)
    link = _operator_link(session, station, "home", args.wait, "home not sent")
    if link is None:
        return 1
    states, publisher = link
    try:
        hear_robots(states, robots, args.wait)
        return home_fleet(states, publisher, fleet)
    finally:
        publisher.close()
        states.close()


def home_fleet(states: Receiver, publisher, fleet: FleetConfig) -> int:
    """Every robot of ``fleet``'s formation home, from the states heard on ``states``, with
    commands on ``publisher`` (an operator's, on the fleet clock); 0 when all are home, else 1
    with one line per robot that is not (``omni-fleet home``, and ``omni-sim`` between runs)."""
    robots = (LEADER, *fleet.formation.followers)
    newest = newest_states(states)
    problems = {r: p for r in robots if (p := _held_problem(*newest.get(r, (None, math.inf))))}
    for robot, problem in problems.items():
        print(f"omni-fleet: robot {robot}: {printable(problem)}", file=sys.stderr)
    if problems:
        print(f"omni-fleet: home refused: {len(problems)} of {len(robots)} robots cannot move", file=sys.stderr)
        return 1
    goals = start_poses(fleet.path, fleet.formation)
    poses = {robot: newest[robot][0].pose for robot in robots}
    limits = fleet.limits
    distance = 2.0 * limits.robot_radius + limits.clearance
    speed = ManualLimits().home_speed
    field = fleet.field_map.dimensions
    bounds = (field.length / 2.0 - limits.robot_radius, field.width / 2.0 - limits.robot_radius)
    try:
        plan = plan_home(poses, goals, distance, speed, bounds=bounds)
    except NoSafeOrder as exc:
        print(f"omni-fleet: home refused: {exc}", file=sys.stderr)
        return 1
    for robot in plan.at_home:
        print(f"robot {robot}: at its start pose already")
    for wave in plan.waves:
        late: dict[int, str] = {}
        if len(wave) == 1 and wave[0] in plan.via:  # by its waypoint, alone
            robot = wave[0]
            waypoint = (*plan.via[robot], goals[robot][2])
            print(f"robot {robot}: by the waypoint ({waypoint[0]:.2f}, {waypoint[1]:.2f}) m, clear of the others")
            timeout = math.dist(poses[robot][:2], waypoint[:2]) / speed + HOME_MARGIN_S
            late = _drive_wave(states, publisher, wave, {robot: waypoint}, timeout, waypoint=True)
            poses = {**poses, robot: waypoint}
        if not late:
            longest = max(math.dist(poses[r][:2], goals[r][:2]) for r in wave)
            late = _drive_wave(states, publisher, wave, goals, longest / speed + HOME_MARGIN_S)
        if late:
            for robot, why in late.items():
                print(f"omni-fleet: robot {robot}: {printable(why)}", file=sys.stderr)
            print("omni-fleet: home stopped: the robots stand where they are, held", file=sys.stderr)
            return 1
    print(f"home: all {len(robots)} robots at their start poses, held for omni-fleet start")
    return 0


def _drive_wave(
    states: Receiver, publisher, wave: tuple[int, ...], goals, timeout: float, waypoint: bool = False
) -> dict[int, str]:
    """Send the robots of ``wave`` home (``waypoint``: to their ``goals`` as waypoints) and wait
    for each to be back held there; the robots that were not, with why."""
    sent = time.monotonic()
    for robot in wave:
        send_command(publisher, "home", robot, pose=goals[robot] if waypoint else None)
    moved: set[int] = set()
    paused: set[int] = set()  # on its way, standing until its loop keeps its pace (RobotState.motion)
    done: dict[int, float] = {}
    while time.monotonic() < sent + timeout and set(wave) - set(done):
        for robot in sorted(set(wave) - set(done)):
            latest = states.latest(robot)
            if latest is None or latest[1] <= sent:
                continue
            state = latest[0]
            gap = math.dist(state.pose[:2], goals[robot][:2])
            if state.safety_state == MANUAL:
                moved.add(robot)
                paused.discard(robot)
            elif state.safety_state == HELD and state.motion == "home":
                if robot not in paused:
                    print(f"robot {robot}: paused on its way home ({state.safety_state}), waiting for it to go on")
                paused.add(robot)
            elif state.safety_state == HELD and (robot in moved or gap <= HOME_ARRIVED_M):
                if gap <= HOME_ARRIVED_M:
                    done[robot] = latest[1] - sent
                    if not waypoint:
                        print(f"robot {robot}: home after {done[robot]:.1f} s ({gap * 100:.1f} cm from its start pose)")
                elif state.held_for == "emergency stop" or robot in moved:
                    return {robot: f"stopped {gap:.2f} m from its start pose ({state.held_for or state.safety_state})"}
            elif state.safety_state != HELD:
                return {robot: f"{state.safety_state} on its way home"}
        time.sleep(0.02)
    how = {
        robot: "paused on its way" if robot in paused else "moving" if robot in moved else "it did not set off"
        for robot in wave
    }
    return {robot: f"not home within {timeout:.0f} s ({how[robot]})" for robot in wave if robot not in done}


@contextlib.contextmanager
def _keys() -> Iterator[int]:
    """The keyboard, one key at a time without Enter (a terminal), or standard input as it is."""
    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        yield fd
        return
    import termios
    import tty

    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    try:
        yield fd
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def drive_command(session, station: StationConfig, args) -> int:
    """``drive ROBOT``: keys → drive commands while a key is fresh (see the module docstring)."""
    if not (0.0 < args.speed <= 1.0 and 0.0 < args.yaw_rate <= 3.0):
        print("omni-fleet: --speed is in (0, 1] m/s and --yaw-rate in (0, 3] rad/s", file=sys.stderr)
        return 2
    link = _operator_link(session, station, "drive", args.wait, "drive not started")
    if link is None:
        return 1
    states, publisher = link
    dead_man = ManualLimits().dead_man_s
    try:
        latest = hear_robots(states, (args.robot,), args.wait).get(args.robot, (None, math.inf))
        problem = _held_problem(*latest)
        if problem is not None:
            print(f"omni-fleet: robot {args.robot}: {printable(problem)}", file=sys.stderr)
            return 1
        print(f"driving robot {args.robot}: w/s forward/back, a/d left/right, q/e turn, space stop, x quit", flush=True)
        velocity, pressed, shown = (0.0, 0.0, 0.0), -math.inf, ""  # shown: the robot's state, as last printed
        with _keys() as fd:
            while True:
                ready, _, _ = select.select([fd], [], [], SEND_PERIOD_S)
                if ready:
                    data = os.read(fd, 64).decode(errors="replace")
                    if not data or QUIT & set(data):
                        break
                    for key in data.lower():
                        if key in KEYS:
                            fu, fv, fw = KEYS[key]
                            velocity, pressed = (fu * args.speed, fv * args.speed, fw * args.yaw_rate), time.monotonic()
                if time.monotonic() - pressed <= dead_man and any(velocity):
                    publisher.put(action="drive", target=args.robot, velocity=velocity)
                newest = states.latest(args.robot)
                if newest is not None:
                    state = newest[0]
                    held = f" ({state.held_for})" if state.held_for else ""
                    line = f"robot {args.robot}: {state.safety_state}{held}"
                    if line != shown:
                        print(printable(line), flush=True)
                        shown = line
        print(f"robot {args.robot}: drive ended, the robot stays held")
        return 0
    except KeyboardInterrupt:
        print(f"robot {args.robot}: drive ended, the robot stays held")
        return 0
    finally:
        publisher.close()
        states.close()
