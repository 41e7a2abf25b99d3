"""omni-sim end to end: three omni-agent processes on loopback Zenoh and simulated hardware."""

from __future__ import annotations

import json
from pathlib import Path as FilePath

import numpy as np
import pytest
from foxglove_helpers import BackgroundClient, fleet_topics
from zenoh_helpers import free_port

from tools import sim
from tools.sim_robots import kinematics_table


def mcap_topics(file: FilePath) -> dict[str, tuple[str, int]]:
    """(schema name, message count) by topic of an MCAP file."""
    from mcap.reader import make_reader

    with open(file, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        counts = summary.statistics.channel_message_counts
        return {
            channel.topic: (summary.schemas[channel.schema_id].name, counts[channel.id])
            for channel in summary.channels.values()
        }


def summary_of(out: FilePath) -> dict:
    return json.loads((out / "summary.json").read_text())


def rows(out: FilePath, robot: int) -> list[dict]:
    return [json.loads(line) for line in (out / "logs" / f"robot{robot}.jsonl").read_text().splitlines()]


def test_a_short_paper_run_keeps_the_formation_and_every_agent_exits_0(tmp_path, capsys):
    """The main job, with its live view on (omni-sim --live): a Foxglove client watching it."""
    out = tmp_path / "run"
    port = free_port()
    wanted = fleet_topics((0, 1, 2))
    watcher = BackgroundClient(f"ws://127.0.0.1:{port}", wanted)
    assert sim.main(["--duration", "15", "--out", str(out), "--live", "--live-port", str(port)]) == 0
    watcher.join()
    assert watcher.error is None, watcher.error
    assert set(watcher.channels) == wanted  # every robot's channels, advertised at once
    assert set(watcher.messages) == wanted, sorted(watcher.messages)
    for robot in (0, 1, 2):
        assert watcher.messages[f"/robot{robot}/true"][-1][1]["frame_id"] == "field"
        assert "state" in watcher.messages[f"/robot{robot}/telemetry"][-1][1]
    summary = summary_of(out)
    assert [robot["exit_code"] for robot in summary["robots"]] == [0, 0, 0]
    assert [robot["role"] for robot in summary["robots"]] == ["leader", "follower", "follower"]
    # The acceptance bounds (paper scenario, noise and clock offsets on).
    assert summary["formation_error_rms_m"] <= 0.05 and summary["formation_error_max_m"] <= 0.15
    assert summary["min_robot_distance_m"] >= 0.5
    assert abs(summary["leader_speed_mean_mps"] - 0.4) <= 0.02
    leader = summary["robots"][0]
    assert leader["tracking_error_rms_m"] <= 0.03
    for robot in summary["robots"]:
        assert robot["localization_error_rms_m"] <= 0.03
        assert robot["plans_received"] > 100
        assert 0 <= robot["overruns"] <= robot["cycles"] and robot["cycles"] > 100
        # CPU over the loop, the agent's threads apart from the simulated hardware's (no bound:
        # a figure, measured by bench/agent.py; here only that every agent reported it)
        assert robot["agent_cpu_percent"] > 0.0 and robot["simulation_cpu_percent"] > 0.0
    # The fleet's figures: the overrun share of all cycles, the mean robot's CPU, as printed.
    cycles, overruns = (sum(robot[key] for robot in summary["robots"]) for key in ("cycles", "overruns"))
    assert summary["overruns_percent"] == pytest.approx(100.0 * overruns / cycles)
    robot_cpu = [robot["agent_cpu_percent"] + robot["simulation_cpu_percent"] for robot in summary["robots"]]
    assert summary["robot_cpu_percent"] == pytest.approx(float(np.mean(robot_cpu)))
    assert summary["agent_cpu_percent"] < summary["robot_cpu_percent"]
    # Beside them, the machine's pace in the same run (tools/machine_pace.py): its phase shows.
    pace = summary["machine_baseline_ms"]
    assert len(pace) == 4 and all(value > 0.0 for value in pace.values())
    for figure in ("fig6_snapshots.png", "fig7_pose_errors.png", "fig8_velocities.png"):
        assert (out / figure).stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert f"overruns {summary['overruns_percent']:.2f} % of cycles, CPU per robot" in printed
    assert "machine baseline: fixed work" in printed
    assert "formation error RMS" in printed and f"live view on ws://127.0.0.1:{port}" in printed
    for robot in (0, 1, 2):  # a full collection would walk them all in the loop: 150 ms
        assert "start-up objects frozen" in (out / "logs" / f"robot{robot}.log").read_text()
    # All robots start together at t = 0 (the start command): until then, nobody moved.
    logs = {robot: rows(out, robot) for robot in (0, 1, 2)}
    t0 = next(row["t"] for row in logs[0] if row["state"] == "running")
    for robot, log in logs.items():
        before = [row for row in log if row["t"] < t0]
        assert before, f"robot {robot} was not running before the start"
        moved = np.hypot(*(np.array(before[-1]["true"][:2]) - np.array(before[0]["true"][:2])))
        assert moved < 0.01, robot
    # Each held for the start, as on a robot, until omni-sim's go/no-go started them all (a
    # follower may take the start a cycle before the leader: then it waits for its plan).
    for robot, log in logs.items():
        states = [row["state"] for row in log if row["t"] < t0]
        assert "stopped_by_command" in states and "running" not in states, (robot, states[-5:])
    # The run log for Foxglove: every robot's poses and telemetry, and the path.
    topics = mcap_topics(out / "run.mcap")
    assert topics["/path"] == ("foxglove.PosesInFrame", 1)
    for robot in (0, 1, 2):
        assert topics[f"/robot{robot}/true"][0] == "foxglove.PoseInFrame"
        assert topics[f"/robot{robot}/telemetry"][1] > 500


def test_six_robots_start_together_and_keep_their_formation(tmp_path):
    """The built-in six-robot scenario, shortened: six agents on this machine, all exit 0."""
    out = tmp_path / "run"
    assert sim.main(["--scenario", "six", "--duration", "12", "--out", str(out)]) == 0
    summary = summary_of(out)
    assert [robot["exit_code"] for robot in summary["robots"]] == [0] * 6
    assert summary["formation_error_rms_m"] <= 0.05 and summary["min_robot_distance_m"] >= 0.5
    for robot in summary["robots"][1:]:
        assert robot["plans_received"] > 100 and robot["localization_error_rms_m"] <= 0.05


def test_a_run_then_home_then_a_second_run_from_the_start_poses(tmp_path, capsys):
    """``--runs 2``: after the first run the fleet is stopped, driven home and started again;
    the second run keeps the formation as the first (its followers refused the leader's new
    run from s = 0 as a jump, before a jump after a pause and a resume was taken)."""
    out = tmp_path / "run"
    assert sim.main(["--runs", "2", "--duration", "12", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "home: all 3 robots at their start poses" in printed
    runs = summary_of(out)["runs"]
    assert len(runs) == 2
    for run in runs:
        assert run["formation_error_rms_m"] <= 0.03 and run["min_robot_distance_m"] >= 0.5
        assert run["leader_speed_mean_mps"] >= 0.3
    leader = rows(out, 0)
    homed = max(i for i, row in enumerate(leader) if row["state"] == "manual")
    second = next(row for row in leader[homed:] if row["state"] == "running")
    assert abs(second["s"]) < 0.1  # the leader's virtual vehicle starts again at s = 0


def test_a_killed_leader_makes_the_followers_hold_and_omni_sim_fail(tmp_path, capsys):
    """Over a bad link (20 % plan loss, 50 ms latency) the leader is killed after 6 s."""
    out = tmp_path / "run"
    argv = [
        "--duration",
        "10",
        "--kill-leader-at",
        "6",
        "--plan-loss",
        "0.2",
        "--plan-latency",
        "50",
        "--out",
        str(out),
    ]
    assert sim.main(argv) == 1
    err = capsys.readouterr().err
    assert "killed agent 0 at 6" in err and "agents [0] did not stop cleanly" in err
    summary = summary_of(out)
    codes = {robot["id"]: robot["exit_code"] for robot in summary["robots"]}
    assert codes[0] != 0 and codes[1] == 0 and codes[2] == 0
    for robot in summary["robots"][1:]:
        lost = robot["plans_lost"] / (robot["plans_lost"] + robot["plans_received"])
        assert 0.1 < lost < 0.3, robot  # about the injected 20 %
    for follower in (1, 2):
        log = rows(out, follower)
        received = max(row["plans"] for row in log)
        last_plan = min(row["t"] for row in log if row["plans"] == received)  # when the last plan came
        holding = [row["t"] for row in log if row["state"] == "waiting_for_leader" and row["t"] > last_plan]
        # The plan timeout is 0.5 s; one cycle more to notice.
        assert holding and holding[0] - last_plan < 0.6
        assert all(row["state"] != "running" for row in log if row["t"] > holding[0])


SCENARIO = """
name = "two"
duration_s = 8.0
clock_offset_s = 0.1

[fleet]
name = "lab"
speed_m_s = 0.3
[fleet.path]
builtin = "lemniscate"
[fleet.formation]
builtin = "paper"

[robots]
count = 2
[[robots.start]]
id = 1
pose = [1.7, -0.6, 1.2]

[[faults]]
robot = 1
at_s = 4.0
kind = "overcurrent"
node = 3
"""


def test_a_scenario_file_sets_robots_start_poses_and_faults(tmp_path, capsys):
    (tmp_path / "two.toml").write_text(SCENARIO)
    out = tmp_path / "run"
    # The injected overcurrent must bring follower 1 down, and only it: then the run passes.
    argv = ["--scenario", str(tmp_path / "two.toml"), "--out", str(out), "--expect-failure", "1", "--quiet"]
    assert sim.main(argv) == 0
    err = capsys.readouterr().err
    assert "/ 8 s" not in err  # --quiet: no progress
    assert "agents [1] failed, as expected (exit codes [1])" in err
    summary = summary_of(out)
    assert summary["scenario"] == "two" and [robot["id"] for robot in summary["robots"]] == [0, 1]
    assert summary["robots"][0]["exit_code"] == 0
    follower = rows(out, 1)
    assert np.allclose(follower[0]["true"], [1.7, -0.6, 1.2], atol=1e-3)
    assert any("EMCY 0x2310" in line for line in (out / "logs/robot1.log").read_text().splitlines())
    # The faulted follower stops the fleet: the leader waits for it (robot_agent.formation.followers).
    leader_log = (out / "logs/robot0.log").read_text()
    assert "waiting for follower 1 fault" in leader_log or "waiting for follower 1 silent" in leader_log
    assert abs(summary["leader_speed_mean_mps"]) < 0.02


@pytest.mark.parametrize(
    "text, argv, message",
    [
        (SCENARIO.replace("count = 2", "count = 4"), [], "robots.count: 4 robots need followers 1..3"),
        (SCENARIO.replace('kind = "overcurrent"', 'kind = "meltdown"'), [], "faults[0].kind"),
        (SCENARIO.replace("count = 2", 'count = 2\nbuild = "tricycle"'), [], "robots.build: unknown value"),
        (
            SCENARIO.replace("count = 2", 'count = 2\n[[robots.build_of]]\nid = 5\nbuild = "four-x"'),
            [],
            "robots.build_of: robot 5 does not run",
        ),
        (SCENARIO.replace("duration_s = 8.0", "duration_s = 8.0\ncolour = 1"), [], "colour: unknown key"),
        (SCENARIO, ["--robots", "6"], "robots.count: 6 robots need followers 1..5"),
        (SCENARIO.replace("at_s = 4.0", "at_s = 9.0"), [], "after the end"),
        (
            SCENARIO.replace("clock_offset_s = 0.1", "clock_drift = 0.0008"),
            [],
            "clock_drift: 0.0008 is beyond the fleet's clock_max_drift_ppm = 500",
        ),
    ],
)
def test_bad_scenarios_exit_2_with_one_line(tmp_path, capsys, text, argv, message):
    (tmp_path / "bad.toml").write_text(text)
    assert sim.main(["--scenario", str(tmp_path / "bad.toml"), *argv, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


def test_the_built_in_scenarios_and_a_formation_for_six():
    from robot_agent.config.formation_file import BUILTIN_FORMATIONS
    from tools.scenario import load_scenario

    paper, six, ten = load_scenario("paper"), load_scenario("six"), load_scenario("ten")
    # Ten at the default least δ (the robot file's 0.02 s), the formation checked on the path.
    assert ten.robots == tuple(range(10)) and ten.fleet.formation.followers == list(range(1, 10))
    assert ten.min_period_s is None and ten.fleet.formation.name == "ten"
    assert [entry.shape for entry in ten.fleet.formation.schedule] == ["open", "closed", "open"]
    # Twenty on an ellipse (the lemniscate is too short for them: its crossing), at the same δ.
    twenty = load_scenario("twenty")
    assert twenty.robots == tuple(range(20)) and twenty.fleet.formation.followers == list(range(1, 20))
    assert twenty.min_period_s is None and twenty.fleet.formation.name == "twenty"
    assert paper.robots == (0, 1, 2) and paper.fleet.formation.name == "paper" and paper.duration == 45.0
    assert (paper.clock_offset, paper.clock_drift, paper.fleet.speed) == (0.3, 1e-4, 0.4)
    assert six.robots == tuple(range(6)) and six.fleet.formation.followers == [1, 2, 3, 4, 5]
    assert six.min_period_s == 0.05
    # The paper's experiment on four-wheel X robots: the same in everything but the robots.
    four_wheel = load_scenario("four-wheel")
    assert four_wheel.builds == {0: "four-x", 1: "four-x", 2: "four-x"} and paper.builds == {
        0: "paper",
        1: "paper",
        2: "paper",
    }
    same = ("duration", "seed", "clock_offset", "clock_drift", "start_spread_m", "start_spread_rad", "fleet_table")
    assert all(getattr(four_wheel, name) == getattr(paper, name) for name in same)
    args = sim.build_parser().parse_args(["--robots", "4", "--formation", str(BUILTIN_FORMATIONS["six"])])
    four = sim.scenario_from_arguments(args)
    assert four.robots == (0, 1, 2, 3) and four.fleet.formation.name == "six"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--duration", "0"], "--duration: must be > 0 s"),
        (["--duration", "-3"], "--duration: must be > 0 s"),
        (["--plan-loss", "1.5"], "--plan-loss is in [0, 1)"),
        (["--latency", "-5"], "--plan-latency in [0, 5000] ms"),
        (
            ["--scenario", "marathon"],
            "expected a built-in scenario (four-wheel, paper, six, ten, twenty) or a .toml file",
        ),
        (["--scenario", "missing.toml"], "missing.toml: file not found"),
        (["--robots", "0"], "--robots: from 1 to 32 robots"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    assert sim.main(argv) == 2
    assert message in capsys.readouterr().err


def test_a_scenario_with_a_waypoint_track_beside_it(tmp_path):
    """Files named in the scenario's [fleet] are relative to the scenario, wherever the agents run."""
    import math

    from robot_agent.config.robot import load_fleet_config
    from tools.scenario import load_scenario

    folder = tmp_path / "scenarios"
    folder.mkdir()
    corners = [(3.0 * math.cos(a), 2.0 * math.sin(a)) for a in [2 * math.pi * k / 24 for k in range(25)]]
    (folder / "track.csv").write_text("x,y\n" + "\n".join(f"{x:.4f},{y:.4f}" for x, y in corners) + "\n")
    text = SCENARIO.replace('builtin = "lemniscate"', 'file = "track.csv"').replace("[[faults]]", "[[unused]]")
    text = text.split("[[unused]]")[0]
    (folder / "oval.toml").write_text(text)
    scenario = load_scenario(folder / "oval.toml")
    assert scenario.fleet_table["path"] == {"file": str(folder / "track.csv")}
    assert scenario.fleet.path.length == pytest.approx(15.87, abs=0.05)  # the 3 m x 2 m ellipse
    # The fleet file the agents get (elsewhere) loads the same path.
    files = sim.write_configs(tmp_path / "config", [0, 1], scenario.fleet_table)
    fleet = load_fleet_config(files[0].parent / "fleet.toml")
    assert fleet.path.length == pytest.approx(scenario.fleet.path.length)


def test_the_simulated_robot_is_the_example_robot():
    """omni-sim writes its robot files from tables (it must work without the checkout's examples/),
    so this is what keeps its geometry and drive train those of examples/robot.toml."""
    import tomllib

    example = tomllib.loads((FilePath(__file__).resolve().parent.parent / "examples/robot.toml").read_text())
    assert example["kinematics"] == kinematics_table("paper")
    assert sim.robot_table(1, 7447)["drives"]["node_ids"] == example["drives"]["node_ids"]


def test_the_agents_accept_the_command_lines_omni_sim_gives_them_negative_numbers_included(tmp_path):
    """A scenario on one's own part of the field: start poses and clock drifts that are negative
    (or written with an exponent) must reach the agents as numbers, not as unknown options
    (``--start-pose -1.2,...`` is an option to argparse; ``--start-pose=-1.2,...`` is not)."""
    from robot_agent import cli
    from tools.scenario import load_scenario

    text = SCENARIO.replace("clock_offset_s = 0.1", "clock_offset_s = 0.1\nclock_drift = 0.00001")
    text = text.replace("pose = [1.7, -0.6, 1.2]", "pose = [-1.7, -0.6, -1.2]")
    (tmp_path / "mine.toml").write_text(text)
    scenario = load_scenario(tmp_path / "mine.toml")
    for index, robot in enumerate(scenario.robots):
        pose = (-1.7, -0.6, -1.2) if robot == 1 else (-2.3, 0.0, -0.5)
        command = sim.agent_command(scenario, robot, index, tmp_path / "robot.toml", tmp_path, pose)
        args = cli.build_parser().parse_args(command[3:])  # after "python -m robot_agent.cli"
        assert args.start_pose == pytest.approx(pose)
        if robot != 0:
            assert abs(args.clock_drift) == pytest.approx(1e-5) and abs(args.clock_offset) == pytest.approx(0.1)


def test_omni_sim_runs_a_scenario_on_ones_own_track_and_formation(tmp_path, capsys):
    """As a new user would: a waypoint file, a formation file and a scenario next to them, a
    follower starting at negative x (its command line used to be refused: exit 1 at the start)."""
    from tools.scenario import load_scenario

    for name in ("mine.toml", "track.csv", "abreast.toml"):
        (tmp_path / name).write_text((FilePath(__file__).parent / "data" / "own_track" / name).read_text())
    out = tmp_path / "run"
    argv = ["--scenario", str(tmp_path / "mine.toml"), "--out", str(out), "--format", "png,svg"]
    assert sim.main(argv) == 0, capsys.readouterr().err
    printed = capsys.readouterr()
    assert "omni-sim:   0.0 / 9 s" in printed.err and "/ 9 s" not in printed.out  # progress: stderr
    assert "formation error RMS" in printed.out
    summary = summary_of(out)
    assert summary["scenario"] == "mine" and all(robot["exit_code"] == 0 for robot in summary["robots"])
    assert np.allclose(rows(out, 1)[0]["true"], [-0.3, -0.3, 1.5708], atol=1e-3)
    assert summary["formation_error_rms_m"] < 0.03
    # Fig. 6 at t = 0 and where the change from abreast to behind begins and ends (0.2, 2.5 m of s_c).
    scenario = load_scenario(tmp_path / "mine.toml")
    assert scenario.snapshot_times == (0.0, 0.67, 8.33)
    (change,) = scenario.formation_changes_s  # shaded in Figs. 7 and 8
    assert change == pytest.approx((0.2 / 0.3, 2.5 / 0.3))
    for name in ("fig6_snapshots", "fig7_pose_errors", "fig8_velocities"):
        assert (out / f"{name}.png").stat().st_size > 0 and (out / f"{name}.svg").read_text().startswith("<?xml")
    assert "fig7_pose_errors.{png,svg}" in printed.out


def test_the_verdict_of_a_run_with_and_without_expected_failures():
    assert sim.verdict({0: 0, 1: 0}, [], True) == (0, None)
    assert sim.verdict({0: 0, 1: 1}, [], True) == (1, "agents [1] did not stop cleanly (exit codes [1])")
    assert sim.verdict({0: -9, 1: 1}, [0, 1], True) == (0, "agents [0, 1] failed, as expected (exit codes [-9, 1])")
    assert sim.verdict({0: -9, 1: 1}, [0], True) == (1, "agents [1] did not stop cleanly (exit codes [1])")
    expected_but_clean = "agents [1] were expected to fail (--expect-failure) and stopped cleanly"
    assert sim.verdict({0: 0, 1: 0}, [1], True) == (1, expected_but_clean)
    assert sim.verdict({0: 0, 1: 0}, [], False) == (1, "the run did not start")


def test_an_expected_failure_of_a_robot_that_does_not_run_is_a_bad_argument(capsys):
    assert sim.main(["--expect-failure", "7", "--out", "/nonexistent/never"]) == 2
    assert "--expect-failure: robot 7 does not run (robots [0, 1, 2])" in capsys.readouterr().err


def test_an_unknown_figure_format_is_refused_before_anything_runs(tmp_path, capsys):
    assert sim.main(["--format", "png,gif", "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith("--format: expected some of png, svg, pdf, got 'png,gif'")
    assert not (tmp_path / "run").exists()


def test_a_scenario_sets_every_robots_camera_rate(tmp_path):
    """``[robots] camera_rate_hz``: each robot file of the run asks its camera for that rate (the
    agents' frames are about half the CPU of a simulated robot); without it, the robot file's."""
    from robot_agent.config.robot import load_robot_config
    from tools.scenario import load_scenario

    text = (FilePath(sim.__file__).parent / "data" / "scenarios" / "ten.toml").read_text()
    (tmp_path / "slow.toml").write_text(text.replace("count = 10", "count = 10\ncamera_rate_hz = 15.0"))
    scenario = load_scenario(str(tmp_path / "slow.toml"))
    assert scenario.camera_rate_hz == 15.0 and load_scenario("ten").camera_rate_hz is None
    slow = sim.write_configs(tmp_path / "slow", [0, 1], scenario.fleet_table, camera_rate=scenario.camera_rate_hz)
    plain = sim.write_configs(tmp_path / "plain", [0, 1], scenario.fleet_table)
    assert [load_robot_config(slow[robot]).camera.rate_hz for robot in (0, 1)] == [15.0, 15.0]
    assert load_robot_config(plain[0]).camera.rate_hz == 30.0
