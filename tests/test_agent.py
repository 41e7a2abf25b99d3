"""omni-agent end to end on simulated hardware, as separate processes on loopback Zenoh."""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path as FilePath

import numpy as np
import pytest
from agent_helpers import configs, finish, kill_all, listen_port, read_until, rows, sim_agent

from robot_agent import cli
from robot_agent.geometry import Path


def test_a_leader_alone_follows_the_path(tmp_path):
    leader, _ = configs(tmp_path)
    code, output = finish(sim_agent("leader", 0, leader, "--duration", "6", "--log-dir", str(tmp_path)))
    assert code == 0, output
    assert "drives quick-stopped and disabled" in output
    log = rows(tmp_path, 0)
    path, s, lateral = Path.lemniscate(), 0.0, []
    start_time = log[0]["t"]
    for row in log:
        projection = path.project(row["true"][:2], s, 0.5)
        s = projection.s
        if row["t"] - start_time > 3.0:  # after the start transient (its maximum was 1.2-2.0 cm at 2 s)
            lateral.append(abs(projection.lateral))
    assert max(lateral) < 0.02
    assert s == pytest.approx(0.4 * (log[-1]["t"] - start_time), rel=0.15)  # about 0.4 m/s


def test_sigterm_during_motion_stops_the_wheels_and_exits_0_within_2_s(tmp_path):
    leader, _ = configs(tmp_path)
    process = sim_agent("leader", 0, leader)
    try:
        deadline = time.monotonic() + 20.0
        for line in process.stdout:
            if "-> running" in line or time.monotonic() > deadline:
                break
        time.sleep(1.0)
        sent = time.monotonic()
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=5.0)
        assert time.monotonic() - sent < 2.0
        output = process.stdout.read()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(5)
    assert process.returncode == 0
    assert "running -> stopping (shutdown requested)" in output and "drives quick-stopped and disabled" in output


def test_a_follower_tracks_and_stops_when_its_leader_disappears(tmp_path):
    leader, follower = configs(tmp_path)
    lead = sim_agent("leader", 0, leader, "--duration", "7", "--log-dir", str(tmp_path))
    time.sleep(1.0)
    extra = ("--duration", "12", "--log-dir", str(tmp_path), "--clock-offset", "0.3")
    follow = sim_agent("follower", 1, follower, *extra)
    lead_code, lead_output = finish(lead)
    follow_code, follow_output = finish(follow)
    assert lead_code == 0, lead_output
    assert follow_code == 0, follow_output
    log = rows(tmp_path, 1)
    running = [row for row in log if row["state"] == "running" and "reference" in row]
    errors = np.array([np.hypot(r["true"][0] - r["reference"][0], r["true"][1] - r["reference"][1]) for r in running])
    assert len(running) > 100 and np.sqrt(np.mean(errors[len(errors) // 3 :] ** 2)) < 0.05
    # After the leader's last plan the follower holds within the plan timeout (0.5 s) and a cycle.
    last_running = max(row["t"] for row in running)
    holding = [row["t"] for row in log if row["state"] == "waiting_for_leader" and row["t"] > last_running]
    assert holding and holding[0] - last_running < 0.6
    assert "no fresh leader plan" in follow_output


def test_help_and_bad_input_exit_codes(tmp_path, capsys):
    assert cli.main(["--help"]) == 0
    assert cli.main(["--role", "boss", "--robot", "0", "--config", "x.toml"]) == 2
    broken = tmp_path / "robot.toml"
    broken.write_text("[robot]\nid = 1\n")
    assert cli.main(["--role", "leader", "--robot", "0", "--config", str(broken)]) == 2
    assert "fleet: missing" in capsys.readouterr().err
    leader, _ = configs(tmp_path)
    assert cli.main(["--role", "follower", "--robot", "7", "--config", str(leader), "--sim"]) == 2
    assert "followers [1, 2]" in capsys.readouterr().err
    assert cli.main(["--role", "leader", "--robot", "0", "--config", str(leader), "--plan-loss", "0.2"]) == 2
    assert "they need --sim" in capsys.readouterr().err


def test_a_drive_fault_stops_the_robot_and_exits_1(tmp_path):
    leader, _ = configs(tmp_path)
    code, output = finish(sim_agent("leader", 0, leader, "--duration", "10", "--sim-fault", "overcurrent@3:2"))
    assert code == 1, output
    assert "running -> fault (drive fault: EPOS node 2: EMCY 0x2310 overcurrent error" in output
    assert "drives quick-stopped and disabled" in output and "omni-agent: stopped by a fault" in output


@contextlib.contextmanager
def running_leader_and_station(tmp_path, seconds: float):
    """A leader (``--duration seconds``, run log in tmp_path) once it runs, and an operator
    station (sender 200) connected to it on the fleet clock: (process, session, identity, clock).
    Both are closed, and the process group killed if still running, on the way out."""
    from comms.publisher import Identity
    from comms.session import SessionSettings, open_session
    from robot_agent.config.robot import FleetNetwork
    from tools.fleet import synchronized_clock

    leader, _ = configs(tmp_path)
    process = sim_agent("leader", 0, leader, "--duration", str(seconds), "--log-dir", str(tmp_path))
    session = None
    try:
        for line in process.stdout:
            if "-> running" in line:
                break
        session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{listen_port(leader)}",)))
        identity = Identity.new("lab", 200)
        yield process, session, identity, synchronized_clock(session, identity, FleetNetwork(), timeout=5.0)
    finally:
        if session is not None:
            session.close()
        kill_all([process])


def test_an_emergency_stop_holds_until_resumed(tmp_path):
    from comms import topics
    from comms.messages import RobotState
    from comms.receiver import Receiver
    from tools.fleet import acknowledgements, command_publisher

    with running_leader_and_station(tmp_path, 9) as (process, operator, identity, clock):
        states = Receiver(operator, topics.robot_state("lab", 0), RobotState, "lab")
        estop = command_publisher(operator, identity, "emergency_stop", clock.time)
        commands = command_publisher(operator, identity, "resume", clock.time)
        time.sleep(1.0)
        estop.put(action="emergency_stop", target=-1)
        time.sleep(2.0)
        commands.put(action="resume", target=0, acknowledges=acknowledgements(states, 0))
        code, output = finish(process)
        states.close()
    assert code == 0, output
    log = rows(tmp_path, 0)
    states = [row["state"] for row in log]
    # A command arriving during cycle k is acted on in cycle k + 1: that cycle already sends zero
    # wheel speeds (within 2 cycles of its arrival), and the cycle before was still moving.
    acted = [i for i, row in enumerate(log) if row.get("operator_command") == "emergency_stop"]
    assert len(acted) == 1
    assert states[acted[0]] == "stopped_by_command" and log[acted[0]]["wheel_setpoints"] == [0.0, 0.0, 0.0]
    assert states[acted[0] - 1] == "running" and any(log[acted[0] - 1]["wheel_setpoints"])
    stopped = [i for i, state in enumerate(states) if state == "stopped_by_command"]
    assert len(stopped) > 20  # about 2 s of cycles, stopped although every check passed
    assert states[stopped[-1] + 1] == "running"  # and running again only after the resume


def test_the_state_goes_out_at_its_rate_and_at_once_on_a_change_of_safety_state(tmp_path):
    """Telemetry at the fleet's state rate (10 Hz), not every cycle (50 Hz): a leader of ten
    robots would decode 450 states a second. But a change of safety state (a follower stopping,
    holding, faulting: the leader waits for it) must go out in the cycle that made it."""
    from comms import topics
    from comms.messages import RobotState
    from comms.receiver import Receiver
    from tools.fleet import acknowledgements, command_publisher

    heard: list[RobotState] = []
    with running_leader_and_station(tmp_path, 7) as (process, operator, identity, clock):
        states = Receiver(operator, topics.robot_state("lab", 0), RobotState, "lab", on_message=heard.append)
        commands = command_publisher(operator, identity, "stop", clock.time)
        time.sleep(1.5)
        commands.put(action="stop", target=0)
        time.sleep(1.5)
        commands.put(action="resume", target=0, acknowledges=acknowledgements(states, 0))
        code, output = finish(process)
        states.close()
    assert code == 0, output
    log = rows(tmp_path, 0)
    heard_after = [state for state in heard if state.stamp >= log[0]["t"]]
    window = [row for row in log if heard_after[0].stamp <= row["t"] <= heard_after[-1].stamp]
    # At most one state in three cycles (10 Hz at δ = 20 ms is one in five), and at least one
    # in eight (none lost on loopback; δ grows only on an overrun).
    assert len(window) / 8 <= len(heard_after) <= len(window) / 3, (len(heard_after), len(window))
    # Every change of safety state in the run log went out in its own cycle: a state message
    # stamped with that cycle's time, carrying the new state.
    published = {state.stamp: state.safety_state for state in heard_after}
    changes = [row for previous, row in itertools.pairwise(window) if row["state"] != previous["state"]]
    assert [row["state"] for row in changes] == ["stopped_by_command", "running"]
    for row in changes:
        assert published.get(row["t"]) == row["state"], row


def test_without_hardware_the_real_paths_fail_in_one_line(tmp_path, capsys):
    """No CAN interface and no camera on this machine: the real assembly says so and moves nothing."""
    leader, _ = configs(tmp_path)
    assert cli.main(["--role", "leader", "--robot", "0", "--config", str(leader)]) == 1
    error = capsys.readouterr().err.strip()
    assert error.startswith("omni-agent: cannot start:") and len(error.splitlines()) == 1
    assert "socketcan:can0" in error or "camera /dev/video0" in error


def test_a_follower_up_long_before_its_leader_waits_for_it_then_follows(tmp_path):
    """Any boot order: a follower powered before its leader waits, held and synchronizing, for as
    long as the leader is late (here longer than the 10 s after which it used to exit 1, which
    under systemd's start limit left it failed), then follows once the leader is up."""
    leader, follower = configs(tmp_path)
    seen: list[str] = []
    waiting = sim_agent("follower", 1, follower, "--duration", "90")
    lead = None
    try:
        read_until(waiting, "-> synchronizing (fleet clock not synchronized)", seen)
        time.sleep(12.0)
        assert waiting.poll() is None, "".join(seen) + waiting.stdout.read()
        lead = sim_agent("leader", 0, leader, "--duration", "60")
        read_until(waiting, "-> running", seen)
        waiting.send_signal(signal.SIGTERM)
        code, output = finish(waiting)
        assert code == 0, "".join(seen) + output
    finally:
        kill_all([process for process in (waiting, lead) if process is not None])


def test_a_port_in_use_is_one_line(tmp_path):
    leader, _ = configs(tmp_path)
    first = sim_agent("leader", 0, leader, "--duration", "6")
    try:
        for line in first.stdout:
            if "-> running" in line:
                break
        code, output = finish(sim_agent("leader", 0, leader, "--duration", "2"))
        assert code == 1 and "omni-agent: cannot start: zenoh session (listen tcp/127.0.0.1:" in output
        assert "Address already in use" in output
    finally:
        finish(first)


def test_one_robot_has_one_id_and_its_role_follows_from_it(tmp_path, capsys):
    leader, follower = configs(tmp_path)
    # The file says which robot it is; --robot and --role are not needed.
    assert cli.main(["--config", str(follower), "--check"]) == 0
    assert "(robot id 1) as follower" in capsys.readouterr().out
    assert cli.main(["--config", str(leader), "--check"]) == 0
    assert "(robot id 0) as leader" in capsys.readouterr().out
    # On hardware, a --robot that is not the file's is refused: it would give one robot two numbers
    # (another's certificate name, clock-sync id and formation slot).
    assert cli.main(["--robot", "0", "--config", str(follower), "--check"]) == 2
    error = capsys.readouterr().err.strip()
    assert error == (
        "omni-agent: --robot 0, but the robot file says [robot] id = 1: one robot has one id (leave out --robot, or"
        " correct the file; only --sim runs one file as another robot)"
    )
    assert cli.main(["--robot", "0", "--config", str(follower), "--hil", "--check"]) == 2
    assert cli.main(["--robot", "2", "--config", str(follower), "--sim", "--check"]) == 0  # the simulation's fleets
    assert "(robot id 2) as follower" in capsys.readouterr().out
    assert cli.main(["--role", "leader", "--config", str(follower), "--check"]) == 2
    assert "the leader is robot 0" in capsys.readouterr().err


def test_on_hardware_a_robot_always_comes_up_held_for_the_start_command(tmp_path, capsys):
    """Only an operator's start moves a robot on its hardware (and a bench's, --hil), whatever
    the last run left behind; --start-running is for benches and the simulation only."""
    leader, _ = configs(tmp_path)
    for extra, held in (([], True), (["--hil"], True), (["--hil", "--start-running"], False), (["--sim"], False),
                        (["--sim", "--start-stopped"], True)):  # fmt: skip
        assert cli.main(["--config", str(leader), *extra, "--check"]) == 0, extra
        out = capsys.readouterr().out
        assert ("held until the start command" if held else "running from the start") in out, (extra, out)
    assert cli.main(["--config", str(leader), "--start-running", "--check"]) == 2
    assert "--start-running needs --sim or --hil" in capsys.readouterr().err
    assert cli.main(["--config", str(leader), "--start-running", "--start-stopped", "--sim", "--check"]) == 2


def test_systemd_is_told_ready_watchdog_and_status(tmp_path):
    import socket

    leader, _ = configs(tmp_path)
    (tmp_path / "robot0.jsonl").write_text("an earlier run\n")
    address = str(tmp_path / "notify.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(address)
    listener.settimeout(10.0)
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "robot_agent.cli",
            "--role",
            "leader",
            "--robot",
            "0",
            "--config",
            str(leader),
            "--sim",
            "--duration",
            "3",
            "--lock-memory",
            "--log-dir",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        env={**os.environ, "NOTIFY_SOCKET": address},
    )
    messages = []
    try:
        while not any("STATUS=stopped" in m for m in messages):
            messages.append(listener.recv(4096).decode())
    finally:
        listener.close()
        finish(process)
    assert "STATUS=running" in messages
    # READY once, with the first watchdog ping (the loop runs); then a ping every cycle.
    ready = [i for i, m in enumerate(messages) if "READY=1" in m]
    pings = [i for i, m in enumerate(messages) if "WATCHDOG=1" in m]
    assert len(ready) == 1 and ready[0] == pings[0] and len(pings) > 20
    # Once the loop has ended, the shutdown (drives quick-stopped and disabled, camera, network
    # and buses closed) is no hung loop: systemd is told it stops, and each step that completes
    # feeds the watchdog (a 3.45 s stop in the systemd guest, past WatchdogSec=2s, was killed
    # by the watchdog with SIGABRT: Result "watchdog").
    stopping = [i for i, m in enumerate(messages) if "STOPPING=1" in m]
    assert len(stopping) == 1
    # One step of a stop may itself outlast WatchdogSec on a loaded machine (in the systemd
    # guest, a stop whose every step pinged still ended in Result "watchdog"): the stop
    # lengthens the watchdog to the unit's TimeoutStopSec, which then bounds a stop that hangs.
    unit = (FilePath(__file__).resolve().parent.parent / "deploy" / "systemd" / "omni-agent.service").read_text()
    timeout_stop = re.search(r"^TimeoutStopSec=(\d+)s$", unit, re.M)
    assert timeout_stop is not None
    assert f"WATCHDOG_USEC={int(timeout_stop.group(1)) * 1_000_000}" in messages[stopping[0]].split("\n")
    assert len([i for i in pings if i > stopping[0]]) >= 2  # the drives, then each closer
    # The run before this one is kept, under its end time.
    from robot_agent.runtime.run_log import RunLog

    [earlier] = RunLog.earlier(tmp_path, 0)
    assert earlier.read_text() == "an earlier run\n"
    assert (tmp_path / "robot0.jsonl").read_text().startswith("{")


def fresh_python(script: str) -> str:
    """What ``script`` prints, run in a Python process of its own (its memory and collector
    untouched by this test session)."""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_lock_memory_locks_or_says_why():
    """mlockall either succeeds (the process then has locked memory) or returns one line."""
    script = (
        "from robot_agent.runtime.memory_lock import lock_memory\n"
        "problem = lock_memory()\n"
        "locked = [l for l in open('/proc/self/status') if l.startswith('VmLck')][0].split()[1]\n"
        "print(repr(problem), locked)\n"
    )
    problem, locked = fresh_python(script).rsplit(" ", 1)
    if problem == "None":
        assert int(locked) > 0
    else:
        assert problem.startswith("'mlockall: ") and int(locked) == 0


def test_start_up_objects_are_frozen_and_the_loops_garbage_is_still_collected():
    """A full collection walked every start-up object (CasADi, Zenoh, numpy: about 60,000 in an
    agent, 80-130 ms) and held a leader's loop for 150 ms in every omni-sim run. After
    freeze_start_up_objects, a collection walks only what came later."""
    script = (
        "import gc, weakref\n"
        "import robot_agent.agent\n"
        "from robot_agent.runtime.memory_lock import freeze_start_up_objects\n"
        "class Node: pass\n"
        "def cycle():\n"
        "    a, b = Node(), Node(); a.b, b.a = b, a\n"
        "    return weakref.ref(a)\n"
        "before = cycle()\n"
        "frozen, seconds = freeze_start_up_objects()\n"
        "after = cycle()\n"
        "gc.collect()\n"
        "print(frozen, seconds, before() is None, after() is None, gc.get_freeze_count() == frozen)\n"
    )
    frozen, seconds, before_freed, after_freed, unchanged = fresh_python(script).split()
    assert int(frozen) > 10_000 and float(seconds) > 0.0
    assert before_freed == after_freed == unchanged == "True"


def test_the_loops_garbage_is_collected_in_its_idle_time_on_a_schedule():
    """Inside the loop automatic collection is off: nothing is collected where an allocation
    crosses the threshold (between sensing and acting), the young generation at each cycle's
    end, the middle one every 10th cycle, all every 100th; leaving restores automatic collection."""
    script = (
        "import gc, weakref\n"
        "from robot_agent.runtime.memory_lock import IdleCollector\n"
        "class Node: pass\n"
        "def garbage():\n"
        "    a, b = Node(), Node(); a.b, b.a = b, a\n"
        "    return weakref.ref(a)\n"
        "with IdleCollector() as collector:\n"
        "    inside = gc.isenabled()\n"
        "    ref = garbage()\n"
        "    for _ in range(2000):\n"
        "        [[] for _ in range(5)]  # allocations far past the young threshold\n"
        "    kept = ref() is not None\n"
        "    generations = [collector.collect() for _ in range(100)]\n"
        "    freed = ref() is None\n"
        "print(inside, kept, freed, generations.count(0), generations.count(1), generations[-1], gc.isenabled())\n"
    )
    inside, kept, freed, young, middle, last, after = fresh_python(script).split()
    assert inside == "False" and kept == "True" and freed == "True"
    assert (young, middle, last) == ("90", "9", "2")
    assert after == "True"


def test_a_swapped_drive_refuses_the_start_in_one_line_and_nothing_moves(tmp_path):
    leader, _ = configs(tmp_path)
    # The simulated drives answer 0x29001301..03 at nodes 1..3; this robot file has 1 and 3 swapped.
    text = leader.read_text().replace("[drives]\n", "[drives]\nserial_numbers = [687870723, 687870722, 687870721]\n")
    leader.write_text(text)
    code, output = finish(sim_agent("leader", 0, leader, "--duration", "5"))
    assert code == 1, output
    errors = [line for line in output.splitlines() if line.startswith("omni-agent: cannot start the drives")]
    assert errors == [
        "omni-agent: cannot start the drives: EPOS node 1: serial number 687870721, the robot file's serial_numbers "
        "expect 687870723 at this node (a swapped cable, a wrong node id or a replaced drive?); refusing to start"
    ]
    assert "Traceback" not in output and "state starting -> running" not in output


def test_a_start_pose_at_negative_x_is_a_pose_not_an_option():
    """``omni-agent --start-pose -1.2,0.5,0`` as typed: argparse alone takes "-1.2,0.5,0" for an
    unknown option and refuses the command line."""
    from robot_agent.cli import NEGATIVE_VALUED, build_parser
    from robot_agent.negative_values import join_negative_values

    argv = ["--role", "leader", "--robot", "0", "--config", "robot.toml", "--start-pose", "-1.2,0.5,-3"]
    argv += ["--clock-drift", "-1e-05", "--sim"]
    args = build_parser().parse_args(join_negative_values(argv, NEGATIVE_VALUED))
    assert args.start_pose == pytest.approx((-1.2, 0.5, -3.0)) and args.clock_drift == pytest.approx(-1e-5)
    assert join_negative_values(["--start-pose", "--sim"], ("--start-pose",)) == ["--start-pose", "--sim"]
    assert join_negative_values(["--start-pose", "-.5,0,0"], ("--start-pose",)) == ["--start-pose=-.5,0,0"]


def test_a_flat_battery_holds_the_robot_and_it_stays_held_when_the_voltage_recovers(tmp_path):
    """The pack goes to 21.6 V open circuit 2 s into the run: under load it sags below the hold
    level (21.5 V), at rest it is back above it. The robot holds, and stays held: a battery that
    recovers once the wheels stop must not set the robot off again by itself."""
    leader, _ = configs(tmp_path)
    process = sim_agent(
        "leader", 0, leader, "--duration", "9", "--log-dir", str(tmp_path), "--sim-fault", "supply@2:21.6"
    )
    code, output = finish(process)
    assert code == 0, output
    assert "below the warning level 22.5 V" in output
    assert re.search(r"supply 2\d\.\d V below 21\.5 V: charge or swap the battery \(stop 1\)", output), output
    log = rows(tmp_path, 0)
    running = [row for row in log if row["state"] == "running"]
    assert running and all(row["supply_v"] is None or row["supply_v"] > 22.5 for row in running[:50])
    held = next(i for i, row in enumerate(log) if row["state"] == "stopped_by_command")
    assert all(row["state"] == "stopped_by_command" for row in log[held:])
    assert all(row["wheel_setpoints"] == [0.0, 0.0, 0.0] for row in log[held + 2 :])
    assert log[-1]["supply_v"] > 21.5  # recovered at rest, and still held


def test_a_robot_not_told_where_it_stands_finds_itself_about_its_formation_place(tmp_path):
    """Put down 0.5 m and 20° off its formation place and not told (``--localize search``, the
    default on a robot's hardware; the simulated body stands at ``--start-pose``), the leader's
    estimate comes to where it stands, confident, while it waits for the start."""
    from test_fleet_tool import omni_fleet

    from robot_agent.config.robot import load_robot_config
    from robot_agent.geometry import LEADER, start_pose

    leader, _ = configs(tmp_path)
    fleet = load_robot_config(leader).fleet
    x, y, theta = start_pose(fleet.path, fleet.formation, LEADER)
    truth = (x - 0.4, y + 0.3, theta + math.radians(20))
    station = tmp_path / "station.toml"
    station.write_text(
        f'fleet = "fleet.toml"\noperator_id = 200\n[comms]\nconnect = ["tcp/127.0.0.1:{listen_port(leader)}"]\n'
    )
    pose = ",".join(f"{v:.4f}" for v in truth)
    process = sim_agent(
        "leader", 0, leader, "--start-stopped", "--duration", "30", "--start-pose", pose, "--localize", "search"
    )
    seen: list[str] = []
    try:
        read_until(process, "-> stopped_by_command", seen)
        time.sleep(6.0)
        status = json.loads(omni_fleet(station, "status", "--json", "--wait", "1").stdout)
    finally:
        kill_all([process])
    assert any("localization: searching 1.5 m about the formation place" in line for line in seen)
    state = status["robots"][0]["state"]
    assert state["confidence"] >= 0.5, state
    assert math.hypot(state["pose"][0] - truth[0], state["pose"][1] - truth[1]) < 0.1, (state["pose"], truth)


def test_only_a_robot_on_its_hardware_that_was_not_told_searches():
    parser = cli.build_parser()
    assert cli.searches(parser.parse_args(["--config", "r.toml"]))
    assert not cli.searches(parser.parse_args(["--config", "r.toml", "--start-pose", "1,2,0"]))
    assert not cli.searches(parser.parse_args(["--config", "r.toml", "--sim"]))
    assert cli.searches(parser.parse_args(["--config", "r.toml", "--sim", "--localize", "search"]))
