"""The fleet's start: every agent comes up held, and ``omni-fleet start`` is a go/no-go over the
whole formation (tools/readiness.py) that names each robot that is not ready; ``omni-fleet
place`` tells a held robot where it stands. Pure checks first, then three simulated agents on
loopback with a station beside them."""

from __future__ import annotations

import json
import math
import tomllib

import pytest
from agent_helpers import EXAMPLES, kill_all, read_until, sim_agent
from test_comms_messages import state
from test_fleet_tool import omni_fleet

from tools.readiness import StartTolerance, go_no_go, not_ready, start_poses
from tools.sim import write_configs

TOLERANCE = StartTolerance()
START = (1.0, 2.0, 0.5)


def held(**changes):
    fields = dict(safety_state="stopped_by_command", held_for="waiting for the start command", pose=START)
    return state(**{**fields, **changes})


@pytest.mark.parametrize(
    ("robot_state", "age", "says"),
    [
        (None, math.inf, "not heard from"),
        (held(), 5.0, "silent for 5.0 s"),
        (held(safety_state="fault"), 0.1, "fault: its agent stopped"),
        (held(safety_state="running", held_for=""), 0.1, "running, not held for the start: stop the fleet first"),
        (held(held_for="emergency stop"), 0.1, "emergency stop latched: see to its cause"),
        (held(clock_synchronized=False), 0.1, "fleet clock not synchronized"),
        (held(confidence=0.3), 0.1, "localization confidence 0.30 (at least 0.5)"),
        (held(pose=(2.0, 2.0, 0.5)), 0.1, "1.00 m and 0° from its start pose (1.00, 2.00) m, 29°"),
        (held(pose=(1.0, 2.0, 0.5 + math.radians(20))), 0.1, "0.00 m and 20° from its start pose"),
    ],
)
def test_each_reason_not_to_start_is_named(robot_state, age, says):
    assert says in not_ready(robot_state, age, START, TOLERANCE)


def test_a_ready_robot_and_the_whole_formation():
    assert not_ready(held(pose=(1.05, 2.05, 0.5 - math.radians(8))), 0.1, START, TOLERANCE) is None
    # A heading just across ±π is a small difference.
    assert not_ready(held(pose=(1.0, 2.0, math.pi - 0.01)), 0.1, (1.0, 2.0, -math.pi + 0.01), TOLERANCE) is None
    starts = {0: START, 1: START, 2: START}
    problems = go_no_go((0, 1, 2), {0: (held(), 0.1), 2: (held(confidence=0.1), 0.1)}, starts, TOLERANCE)
    assert sorted(problems) == [1, 2] and "not heard from" in problems[1]


def test_the_start_poses_are_the_formations_at_s_0():
    from robot_agent.config.robot import load_fleet_config

    fleet = load_fleet_config(EXAMPLES / "fleet.toml")
    poses = start_poses(fleet.path, fleet.formation)
    assert sorted(poses) == [0, *fleet.formation.followers]
    assert poses[0] == pytest.approx(fleet.path.frame_at(0.0)[:3])


@pytest.mark.timeout(240)
def test_the_fleet_starts_only_on_a_go_from_every_robot(tmp_path):
    """Three agents held for the start; follower 2 told a wrong place (1 m off, as an operator's
    slip would): the start is refused, naming robot 2 alone, and nobody moves; told the right
    place, the fleet starts together."""
    fleet_table = tomllib.loads((EXAMPLES / "fleet.toml").read_text())
    fleet_table["path"] = {"builtin": "lemniscate"}
    fleet_table["formation"] = {"builtin": "paper"}
    files = write_configs(tmp_path, [0, 1, 2], fleet_table)
    listens = [tomllib.loads(files[robot].read_text())["comms"]["listen"][0] for robot in (0, 1, 2)]
    station = tmp_path / "station.toml"
    station.write_text(f'fleet = "fleet.toml"\noperator_id = 200\n[comms]\nconnect = {json.dumps(listens)}\n')
    agents = {
        robot: sim_agent("leader" if robot == 0 else "follower", robot, files[robot], "--start-stopped",
                         "--duration", "150")
        for robot in (0, 1, 2)
    }  # fmt: skip
    seen: list[str] = []
    try:
        for agent in agents.values():
            read_until(agent, "-> stopped_by_command (waiting for the start command)", seen)
        from robot_agent.config.robot import load_fleet_config

        fleet = load_fleet_config(tmp_path / "fleet.toml")
        x, y, theta = start_poses(fleet.path, fleet.formation)[2]
        wrong = omni_fleet(station, "place", "2", f"{x + 1.0:.4f},{y:.4f},{theta:.4f}", "--wait", "10")
        assert wrong.returncode == 0, wrong.stdout + wrong.stderr
        assert wrong.stdout.startswith("robot 2: placed at")

        refused = omni_fleet(station, "start", "--wait", "5")
        assert refused.returncode == 1, refused.stdout + refused.stderr
        lines = refused.stderr.strip().splitlines()
        assert lines[-1] == "omni-fleet: start refused: 1 of 3 robots not ready", refused.stderr
        assert len(lines) == 2 and lines[0].startswith("omni-fleet: robot 2: "), refused.stderr
        status = json.loads(omni_fleet(station, "status", "--json", "--wait", "1").stdout)
        assert {robot["state"]["safety_state"] for robot in status["robots"]} == {"stopped_by_command"}

        right = omni_fleet(station, "place", "2", f"{x:.4f},{y:.4f},{theta:.4f}", "--wait", "10")
        assert right.returncode == 0, right.stdout + right.stderr
        started = omni_fleet(station, "start", "--wait", "10")
        assert started.returncode == 0, started.stdout + started.stderr
        assert {line.split(":")[0] for line in started.stdout.splitlines()} == {"robot 0", "robot 1", "robot 2"}
        read_until(agents[2], "-> running", seen)
    finally:
        kill_all(agents.values())


def test_a_pose_at_negative_x_is_a_value_wherever_it_stands():
    from robot_agent.negative_values import negative_positionals
    from tools import fleet

    args = fleet.build_parser().parse_args(negative_positionals(["place", "2", "-1.2,0.5,-0.3", "--wait", "1"]))
    assert (args.robot, args.pose, args.wait) == (2, (-1.2, 0.5, -0.3), 1.0)
    assert negative_positionals(["--wait", "-1"]) == ["--wait", "-1"]  # a plain number argparse reads itself
