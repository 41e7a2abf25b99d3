"""An operator moves a held robot: the dead-man of a drive, the line home, who may, and in which
order the robots go home (pure: robot_agent.control.manual, the command latch, the supervisor,
tools/homing.py)."""

from __future__ import annotations

import math
import time

import pytest

from comms.messages import SCHEMA_VERSION, Command, RobotState
from robot_agent.control.manual import ManualLimits, ManualMotion, bounded_velocity, toward
from robot_agent.safety.commands import CommandLatch, CommandPolicy
from robot_agent.safety.supervisor import Inputs, State, Supervisor
from tools.fleet_motion import _drive_wave
from tools.homing import NoSafeOrder, plan_home

LIMITS = ManualLimits()


def test_a_drive_moves_for_the_dead_man_time_after_its_command_only():
    motion = ManualMotion()
    motion.drive((0.1, 0.0, 0.2), now=10.0)
    assert motion.command((0.0, 0.0, 0.0), 10.29) == (0.1, 0.0, 0.2)
    assert motion.command((0.0, 0.0, 0.0), 10.31) is None  # no new key within 0.3 s: it stands
    assert motion.kind is None and motion.command((0.0, 0.0, 0.0), 10.32) is None


def test_a_drive_is_bounded_in_speed_and_turn_rate_keeping_its_direction():
    u, v, omega = bounded_velocity((3.0, 4.0, -9.0), LIMITS)
    assert math.hypot(u, v) == pytest.approx(LIMITS.max_speed) and u / v == pytest.approx(0.75)
    assert omega == -LIMITS.max_yaw_rate


def test_home_drives_a_straight_line_in_the_body_frame_and_arrives():
    # Facing +y, the goal 1 m along +x: in the body frame that is to the right (-v).
    u, v, omega = toward((0.0, 0.0, math.pi / 2), (1.0, 0.0, math.pi / 2), LIMITS)
    assert u == pytest.approx(0.0, abs=1e-12) and v == pytest.approx(-LIMITS.home_speed) and omega == 0.0
    assert toward((0.995, 0.0, 0.01), (1.0, 0.0, 0.0), LIMITS) is None
    pose, motion = (0.0, 0.0, 0.0), ManualMotion()
    motion.home((1.0, 0.5, 1.0))
    for _ in range(2000):  # 20 s in 10 ms steps
        velocity = motion.command(pose, 0.0)
        if velocity is None:
            break
        x, y, theta = pose
        u, v, omega = velocity
        pose = (
            x + 0.01 * (u * math.cos(theta) - v * math.sin(theta)),
            y + 0.01 * (u * math.sin(theta) + v * math.cos(theta)),
            theta + 0.01 * omega,
        )
    assert motion.arrived and math.dist(pose[:2], (1.0, 0.5)) <= LIMITS.arrive_m


def command(action: str, stamp: float = 10.0, sender: int = 200, **fields) -> Command:
    return Command(SCHEMA_VERSION, "lab", sender, 1, 1, stamp, action, 0, **fields)


def test_only_a_held_robot_without_an_emergency_stop_takes_a_fresh_drive():
    latch = CommandLatch(CommandPolicy.of([200]), robot=0, incarnation=7)
    drive = command("drive", velocity=(0.1, 0.0, 0.0))
    latch.cycle([(drive, 10.0)])
    assert latch.moved is None and latch.refused["drive while not held"] == 1
    latch = CommandLatch(CommandPolicy.of([200]), robot=0, incarnation=7, start_stopped=True)
    latch.cycle([(drive, 10.05)])
    assert latch.moved == drive
    latch.cycle([(drive, 10.5)])  # it waited 0.5 s somewhere: not driven on
    assert latch.moved is None and latch.refused["drive too old"] == 1
    latch.cycle([(command("home"), 11.0)])
    assert latch.moved is not None and latch.moved.action == "home"
    latch.cycle([(command("emergency_stop", sender=5), 12.0), (command("home", stamp=12.0), 12.0)])
    assert latch.moved is None and latch.refused["home under an emergency stop"] == 1


def test_a_stop_in_the_same_cycle_ends_the_motion():
    latch = CommandLatch(CommandPolicy.of([200]), robot=0, incarnation=7, start_stopped=True)
    latch.cycle([(command("home"), 10.0), (command("stop"), 10.0)])
    assert latch.changed and latch.moved is None


def test_the_supervisor_runs_a_motion_only_while_held_and_home_only_localized():
    held = Inputs(commanded_stop="waiting for the start command")
    supervisor = Supervisor(is_follower=False)
    assert supervisor.update(Inputs(commanded_stop="stop command", operator_motion="drive")).state is State.MANUAL
    decision = supervisor.update(Inputs(commanded_stop="emergency stop", operator_motion="drive"))
    assert decision.state is State.STOPPED_BY_COMMAND and not decision.may_move
    lost = Inputs(commanded_stop=held.commanded_stop, operator_motion="home", localization_confident=False)
    assert supervisor.update(lost).state is State.STOPPED_BY_COMMAND
    driven_lost = Inputs(commanded_stop=held.commanded_stop, operator_motion="drive", localization_confident=False)
    assert supervisor.update(driven_lost).state is State.MANUAL
    slow = Inputs(commanded_stop=held.commanded_stop, operator_motion="drive", cycle_gap_s=1.0)
    assert supervisor.update(slow).state is State.STOPPED_BY_COMMAND
    assert not supervisor.update(Inputs(commanded_stop="stop", operator_motion="home")).may_move  # never the NMPC's


def test_a_motion_paused_by_its_loop_says_so_and_goes_on_when_the_loop_keeps_its_pace():
    supervisor = Supervisor(is_follower=False)
    held = "waiting for the start command"
    assert supervisor.update(Inputs(commanded_stop=held, operator_motion="home")).state is State.MANUAL
    decision = supervisor.update(Inputs(commanded_stop=held, operator_motion="home", cycle_gap_s=0.6))
    assert decision.state is State.STOPPED_BY_COMMAND and not decision.may_move
    assert decision.reason == "home paused: slow loop (waiting for the start command)"
    assert decision.transition is not None  # the journal says why the robot stands
    assert supervisor.update(Inputs(commanded_stop=held, operator_motion="home", cycle_gap_s=0.6)).transition is None
    assert supervisor.update(Inputs(commanded_stop=held, operator_motion="home")).state is State.MANUAL
    estop = supervisor.update(Inputs(commanded_stop="emergency stop", operator_motion="home"))
    assert estop.reason == "emergency stop"  # not a pause: the motion ends


def test_robots_go_home_in_waves_that_keep_their_distance():
    # Robot 1 stands on robot 0's start pose; robot 0 must wait until robot 1 has left.
    goals = {0: (0.0, 0.0, 0.0), 1: (2.0, 0.0, 0.0), 2: (0.0, 3.0, 0.0)}
    poses = {0: (-3.0, 0.0, 0.0), 1: (0.0, 0.0, 0.0), 2: (0.0, 4.0, 0.0)}
    plan = plan_home(poses, goals, distance_m=0.6, speed=0.2)
    assert plan.waves[0] == (1, 2) and plan.waves[1] == (0,)
    assert plan.duration(poses, goals, 0.2) == pytest.approx(10.0 + 15.0)


def test_robots_already_home_stay_and_a_swap_is_refused():
    goals = {0: (0.0, 0.0, 0.0), 1: (2.0, 0.0, 0.0)}
    assert plan_home(goals, goals, 0.6, 0.2).waves == ()
    with pytest.raises(NoSafeOrder, match="robots 0, 1"):
        plan_home({0: (2.0, 0.0, 0.0), 1: (0.0, 0.0, 0.0)}, goals, 0.6, 0.2)


def test_two_robots_crossing_at_once_are_sent_one_after_the_other():
    goals = {0: (2.0, 0.0, 0.0), 1: (0.0, 2.0, 0.0)}
    poses = {0: (-2.0, 0.0, 0.0), 1: (0.0, -2.0, 0.0)}  # both lines through the origin, at the same time
    plan = plan_home(poses, goals, 0.6, 0.2)
    assert len(plan.waves) == 2


def test_a_robot_whose_line_home_passes_another_goes_by_a_waypoint_on_the_field():
    goals = {0: (0.0, 0.0, 0.0), 1: (2.0, 0.0, 0.0)}
    poses = {0: (4.0, 0.0, 0.0), 1: (2.0, 0.0, 0.0)}  # robot 1 home already, on robot 0's line
    plan = plan_home(poses, goals, 0.6, 0.2)
    assert plan.waves == ((0,),) and plan.at_home == (1,)
    x, y = plan.via[0]
    assert x == pytest.approx(2.0) and abs(y) == pytest.approx(0.8)
    with pytest.raises(NoSafeOrder):  # a field too narrow for any waypoint
        plan_home(poses, goals, 0.6, 0.2, bounds=(5.0, 0.5))


class ScriptedStates:
    """A receiver whose robot 1 goes through ``script`` (one state per look, the last one kept),
    each heard just now."""

    def __init__(self, script: list[RobotState]) -> None:
        self.script = script

    def latest(self, robot: int):
        state = self.script.pop(0) if len(self.script) > 1 else self.script[0]
        return state, time.monotonic() + 1.0


class Publisher:
    def __init__(self) -> None:
        self.sent: list[dict] = []

    def message(self, **fields):
        return fields

    def resend(self, message) -> None:
        self.sent.append(message)


def robot_state(safety_state: str, x: float, motion: str = "") -> RobotState:
    return RobotState(
        version=SCHEMA_VERSION, fleet="lab", sender=1, incarnation=3, seq=1, stamp=1.0, role="follower",
        pose=(x, 0.0, 0.0), reference=(0.0, 0.0, 0.0), errors=(0.0, 0.0, 0.0), confidence=0.9, cycle_ms=1.0,
        solve_ms=0.0, solver_status="idle", fallbacks=0, safety_state=safety_state, held_for="stop command",
        motion=motion,
    )  # fmt: skip


def test_home_waits_for_a_robot_paused_on_its_way_and_says_so(capsys):
    goal = {1: (0.0, 0.0, 0.0)}
    script = [
        robot_state("manual", 2.0, "home"),
        robot_state("stopped_by_command", 1.5, "home"),  # its loop stalled: paused, the home goes on
        robot_state("manual", 1.4, "home"),
        robot_state("stopped_by_command", 0.01),  # arrived: the motion has ended
    ]
    publisher = Publisher()
    assert _drive_wave(ScriptedStates(script), publisher, (1,), goal, timeout=5.0) == {}
    assert [m["action"] for m in publisher.sent] == ["home"] * 3
    printed = capsys.readouterr().out
    assert "robot 1: paused on its way home (stopped_by_command), waiting for it to go on" in printed, printed
    assert "robot 1: home after" in printed, printed


def test_home_stops_for_a_robot_whose_motion_ended_away_from_its_goal():
    script = [robot_state("manual", 2.0, "home"), robot_state("stopped_by_command", 1.5)]  # a stop ended it
    late = _drive_wave(ScriptedStates(script), Publisher(), (1,), {1: (0.0, 0.0, 0.0)}, timeout=5.0)
    assert late == {1: "stopped 1.50 m from its start pose (stop command)"}


def test_a_paused_home_that_does_not_go_on_runs_out_of_time_as_paused():
    script = [robot_state("manual", 2.0, "home"), robot_state("stopped_by_command", 1.5, "home")]
    late = _drive_wave(ScriptedStates(script), Publisher(), (1,), {1: (0.0, 0.0, 0.0)}, timeout=0.3)
    assert late == {1: "not home within 0 s (paused on its way)"}
