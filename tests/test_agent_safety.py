"""Fleet-level safety of omni-agent: each test shows a hazard of the world that the
agent must survive, end to end on simulated hardware."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

from agent_helpers import configs, finish, kill_all, listen_port, operator_command, read_until, rows, sim_agent

from robot_agent.runtime.run_log import RunLog


def test_a_full_disk_never_stops_the_robot(tmp_path):
    """The run log hits the file size limit (as a full disk would stop it): before, the write
    error escaped the loop and the agent stopped as faulted (exit 1) in mid-run. Now the failure
    is reported once, the rows stop, and the robot runs on to its clean stop."""
    leader, _ = configs(tmp_path)
    limit = 40 * 1024
    process = sim_agent("leader", 0, leader, "--duration", "8", "--log-dir", str(tmp_path), file_size_limit=limit)
    code, output = finish(process, timeout=60)
    assert code == 0, (code, signal.Signals(-code).name if code < 0 else "", output)
    assert output.count("run log: ") == 1, output
    assert "File too large" in output
    assert "running -> stopping (shutdown requested)" in output
    assert "drives quick-stopped and disabled" in output
    written = (tmp_path / "robot0.jsonl").stat().st_size
    assert 0 < written <= limit


def test_run_log_rows_are_json_with_nan_as_null_and_earlier_runs_rotate(tmp_path):
    now = [0.0]
    for run in range(7):
        run_log = RunLog(tmp_path, 3, keep=4, clock=lambda: now[0])
        run_log.write({"run": run, "value": math.nan, "pose": (1.0, math.inf, -2.0)})
        run_log.close()
        (tmp_path / "robot3.jsonl").touch()  # each run ends at a different time
        stamp = 1_700_000_000 + 60 * run
        os.utime(tmp_path / "robot3.jsonl", (stamp, stamp))
    assert (tmp_path / "robot3.jsonl").read_text() == '{"run":6,"value":null,"pose":[1.0,null,-2.0]}\n'
    earlier = RunLog.earlier(tmp_path, 3)
    assert len(earlier) == 4  # the newest four of the six earlier runs
    assert [file.read_text().split(",")[0] for file in earlier] == ['{"run":2', '{"run":3', '{"run":4', '{"run":5']
    assert rows(tmp_path, 3)[0]["value"] is None


def test_a_dead_camera_means_not_localized(tmp_path):
    """The camera stops delivering frames 2 s into the run: before, the robot drove on for as
    long as odometry alone carried it (the filter's confidence does not fall without frames).
    Now it holds within the camera timeout (0.3 s) plus a cycle, and stays held."""
    leader, _ = configs(tmp_path)
    process = sim_agent("leader", 0, leader, "--duration", "6", "--log-dir", str(tmp_path), "--sim-fault", "camera@2:0")
    code, output = finish(process, timeout=60)
    assert code == 0, output
    assert "running -> holding (not localized: no new camera frame" in output, output
    log = rows(tmp_path, 0)
    running = [row["t"] for row in log if row["state"] == "running"]
    held = next(i for i, row in enumerate(log) if row["state"] == "holding")
    assert log[held]["t"] - running[0] > 1.9  # it ran until the fault
    assert all(row["state"] == "holding" for row in log[held:])
    assert all(row["wheel_setpoints"] == [0.0, 0.0, 0.0] for row in log[held:])


def test_an_emergency_stop_survives_a_kill_and_a_restart(tmp_path):
    """E-stopped, then killed (a crash, the watchdog): before, the restarted agent drove off at
    once. Now it comes up still e-stopped, and only an operator's resume moves it."""
    leader, _ = configs(tmp_path)
    state = tmp_path / "state"
    port = listen_port(leader)
    seen: list[str] = []
    first = sim_agent("leader", 0, leader, "--state-dir", str(state))
    try:
        read_until(first, "-> running", seen)
        operator_command((port,), "emergency_stop")
        read_until(first, "-> stopped_by_command", seen)
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(10)
    second = sim_agent("leader", 0, leader, "--state-dir", str(state), "--duration", "7", "--log-dir", str(tmp_path))
    try:
        line = read_until(second, "-> stopped_by_command", seen)
        assert "held over a restart: emergency stop" in line, line
        time.sleep(1.5)
        operator_command((port,), "resume")
        read_until(second, "stopped_by_command -> running", seen)
        code, output = finish(second, timeout=30)
    finally:
        if second.poll() is None:
            os.killpg(second.pid, signal.SIGKILL)
            second.wait(10)
    assert code == 0, "".join(seen) + output
    log = rows(tmp_path, 0)
    held = [row for row in log if row["state"] == "stopped_by_command"]
    assert len(held) > 20 and all(row["wheel_setpoints"] == [0.0, 0.0, 0.0] for row in held)
    assert log[0]["state"] != "running"  # never a cycle of motion before the resume
    assert not (state / "hold.json").exists()  # resumed, then a clean stop: the next start runs


def test_a_crash_holds_the_next_start_and_a_clean_stop_does_not(tmp_path):
    leader, _ = configs(tmp_path)
    state = tmp_path / "state"
    seen: list[str] = []
    code, output = finish(sim_agent("leader", 0, leader, "--state-dir", str(state), "--duration", "3"), timeout=30)
    assert code == 0, output
    assert not (state / "hold.json").exists()
    crashing = sim_agent("leader", 0, leader, "--state-dir", str(state))
    try:
        read_until(crashing, "-> running", seen)
        time.sleep(0.5)
    finally:
        os.killpg(crashing.pid, signal.SIGKILL)
        crashing.wait(10)
    code, output = finish(sim_agent("leader", 0, leader, "--state-dir", str(state), "--duration", "3"), timeout=30)
    assert code == 0, output
    assert "-> stopped_by_command (held over a restart: the agent did not stop cleanly" in output, output
    assert "-> running" not in output
    assert (state / "hold.json").exists()  # still held: the next start is held too


def test_an_agent_the_watchdog_kills_says_where_its_loop_was(tmp_path):
    """systemd's watchdog ends a loop that stopped pinging with SIGABRT. Before, the agent died
    without a word (the systemd guest: a cycle past WatchdogSec=2s, and the journal said nothing
    of where the loop was). Now the control loop's stack goes to standard error (the journal),
    and the process still dies of SIGABRT (systemd's Result "watchdog", then its restart). A dump
    of every thread crashed half-way in one of ten runs beside a busy CPU (SIGSEGV, exit -11, the
    stacks cut off): the loop's own thread is the one dumped."""
    leader, _ = configs(tmp_path)
    seen: list[str] = []
    agent = sim_agent("leader", 0, leader, "--duration", "60")
    try:
        read_until(agent, "-> running", seen)
        agent.send_signal(signal.SIGABRT)
        code, output = finish(agent, timeout=30)
    finally:
        kill_all([agent])
    assert code == -signal.SIGABRT, "".join(seen) + output
    assert "Fatal Python error: Aborted" in output, output
    stacks = output[output.index("Fatal Python error: Aborted") :]
    assert "Segmentation fault" not in stacks, stacks
    assert "robot_agent/agent.py" in stacks and "in _loop" in stacks, stacks  # where the control loop was
    assert "robot_agent/cli.py" in stacks, stacks  # the main thread's stack, whole down to main()


def test_an_agent_started_with_standard_error_closed_runs(tmp_path):
    """With no standard error (``2>&-``: Python's ``sys.stderr`` is None) there is nowhere to
    write the stacks of a fatal signal; the agent runs all the same (it stopped with a traceback
    of faulthandler's RuntimeError before its loop)."""
    leader, _ = configs(tmp_path)
    command = [sys.executable, "-m", "robot_agent.cli", "--role", "leader", "--robot", "0"]
    command += ["--config", str(leader), "--sim", "--duration", "2"]
    agent = subprocess.Popen(
        ["sh", "-c", 'exec "$@" 2>&-', "sh", *command],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        code, output = finish(agent, timeout=60)
    finally:
        kill_all([agent])
    assert code == 0, output
    assert "-> running" in output, output


def leader_and_follower(tmp_path, duration: float, follower_faults: tuple[str, ...] = ()):
    leader, follower = configs(tmp_path)
    lead = sim_agent("leader", 0, leader, "--duration", str(duration), "--log-dir", str(tmp_path))
    follow = sim_agent(
        "follower", 1, follower, "--duration", str(duration), "--log-dir", str(tmp_path), *follower_faults
    )  # fmt: skip
    return lead, follow


def test_the_leader_stops_when_a_follower_dies(tmp_path):
    """A follower is SIGKILLed in mid-run: before, the leader drove on along the path alone (the
    formation gone, the dead robot standing in the path). Now the leader's s stops advancing
    within 1.5 s of the follower's last state."""
    lead, follow = leader_and_follower(tmp_path, 14.0)
    seen: list[str] = []
    try:
        read_until(follow, "-> running", seen)
        time.sleep(4.0)
        os.killpg(follow.pid, signal.SIGKILL)
        killed = time.monotonic()
        follow.wait(10)
        code, output = finish(lead, timeout=40)
    finally:
        kill_all((lead, follow))
    assert code == 0, output
    assert "waiting for follower 1 silent" in output, output
    log = rows(tmp_path, 0)
    last_follower_row = rows(tmp_path, 1)[-1]["t"]  # fleet time, as the leader's rows
    assert time.monotonic() - killed > 3.0  # the leader ran on for a while after the kill
    moving = [row for row in log if row["t"] <= last_follower_row]
    assert moving[-1]["s"] - moving[0]["s"] > 1.0  # it had been moving with the follower
    later = [row["s"] for row in log if row["t"] > last_follower_row + 1.5 and "s" in row]
    assert len(later) > 20 and max(later) - min(later) < 0.01, (min(later), max(later))


def run_with_a_follower_fault(tmp_path, duration: float, fault: str) -> tuple[str, str]:
    """A leader and a follower with the simulated ``fault``, to their end (both exit 0); their outputs."""
    lead, follow = leader_and_follower(tmp_path, duration, ("--sim-fault", fault))
    try:
        code, output = finish(lead, timeout=60)
        follower_code, follower_output = finish(follow, timeout=30)
    finally:
        kill_all((lead, follow))
    assert code == 0 and follower_code == 0, output + follower_output
    return output, follower_output


def leader_waits_while_the_follower_stops(tmp_path, fault: str, state: str, least_s: float) -> None:
    """A follower stopped by ``fault`` for at least ``least_s`` in ``state`` (after it first ran):
    the leader brings its virtual vehicle to a stop while it is so, and both run again after it."""
    output, _ = run_with_a_follower_fault(tmp_path, 16.0, fault)
    assert f"waiting for follower 1 {state}" in output, output
    follower_log = rows(tmp_path, 1)
    ran = next(i for i, row in enumerate(follower_log) if row["state"] == "running")
    # The first stretch in ``state`` after it ran: the follower's run may end after the leader's,
    # waiting for it again in its last rows, which belong to no fault.
    start = next(i for i in range(ran, len(follower_log)) if follower_log[i]["state"] == state)
    end = next((i for i in range(start, len(follower_log)) if follower_log[i]["state"] != state), len(follower_log))
    stopped = [row["t"] for row in follower_log[start:end]]
    assert stopped and stopped[-1] - stopped[0] > least_s, stopped
    log = rows(tmp_path, 0)
    during = [row for row in log if stopped[0] + 1.0 <= row["t"] <= stopped[-1]]
    assert during and all(row["desired_speed"] == 0.0 for row in during[-5:])
    assert max(row["s"] for row in during) - min(row["s"] for row in during) < 0.2  # braking, then still
    after = [row for row in log if row["t"] > stopped[-1] + 3.0]
    assert after and after[-1]["desired_speed"] > 0.3  # on again together
    # The follower runs again too (its very last rows may wait: the leader's run ends first).
    resumed = [row for row in follower_log if row["t"] > stopped[-1] + 1.0]
    assert sum(row["state"] == "running" for row in resumed) > 40


def test_a_held_follower_makes_the_leader_wait_and_the_fleet_resumes_together(tmp_path):
    """The follower's camera is out for 2.5 s: it holds, not localized."""
    leader_waits_while_the_follower_stops(tmp_path, "camera@4:2.5", "holding", 2.0)


def test_a_follower_that_ran_and_then_lost_its_plans_stops_the_leader_until_it_runs_again(tmp_path):
    """The follower's plans are cut for 2.5 s after it ran for 4 s: it stops, waiting for the
    leader, where it stands on the path. Before, the leader drove on at full speed (a follower
    waiting for plans was no reason), and the robots behind followed their references through
    the stopped one."""
    leader_waits_while_the_follower_stops(tmp_path, "plans@4:2.5", "waiting_for_leader", 1.5)


def test_a_follower_whose_clock_jumps_holds_and_the_leader_waits_for_it(tmp_path):
    """The follower's local clock jumps 0.5 s ahead after it ran for 4 s (a simulated fault: a
    robot's monotonic clock does not jump). Its plans look 0.5 s old at once, and its clock
    synchronizer holds it: a jump of the time master's answers is no new time base. The leader
    waits for it; it stays held (only a restart synchronizes it from scratch)."""
    _, follower_output = run_with_a_follower_fault(tmp_path, 13.0, "clock@4:0.5")
    follower_log = rows(tmp_path, 1)
    (jumped,) = [row["t"] for row in follower_log if row.get("sim_faults") == ["clock"]]
    running = [row for row in follower_log if row["state"] == "running"]
    assert running and all(row["plan_age"] <= 0.5 for row in running)  # never on a stale plan
    assert all(row["t"] < jumped + 0.05 for row in running)  # held from the jump on
    assert follower_log[-1]["state"] == "synchronizing", follower_log[-1]
    assert "unsynchronized, the robot holds" in follower_output
    log = rows(tmp_path, 0)
    late = [row for row in log if row["t"] > jumped + 3.0]
    assert late and all(row["desired_speed"] == 0.0 for row in late[-5:])


COLUMN = """
name = "column"
version = 1
[shapes.column]            # the paper's column (Fig. 2(b)), from the start
1 = [-0.7, 0.0]
2 = [-1.4, 0.0]
[[schedule]]
shape = "column"
"""


def test_the_robot_behind_a_killed_follower_keeps_clear_of_it(tmp_path):
    """The paper's column, 0.7 m apart at 0.4 m/s; follower 1 is SIGKILLed. Follower 2 went on
    following its own reference into it until the leader's stop reached it (it came within
    0.334 m; contact is at 0.5 m, twice the robot radius). Now a robot that stands is an
    obstacle to the others (robot_agent.safety.proximity): follower 2 holds short of it."""
    from tools.scenario import load_scenario
    from tools.sim import write_configs

    (tmp_path / "column.toml").write_text(COLUMN)
    table = {**load_scenario("paper").fleet_table, "formation": {"file": str(tmp_path / "column.toml")}}
    files = write_configs(tmp_path / "config", [0, 1, 2], table)
    logs = str(tmp_path / "logs")
    lead = sim_agent("leader", 0, files[0], "--duration", "16", "--log-dir", logs)
    first = sim_agent("follower", 1, files[1], "--duration", "16", "--log-dir", logs)
    second = sim_agent("follower", 2, files[2], "--duration", "16", "--log-dir", logs)
    seen: list[str] = []
    try:
        read_until(second, "-> running", seen)
        read_until(first, "-> running", [])
        time.sleep(5.0)
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(10)
        code, output = finish(second, timeout=60)
        leader_code, leader_output = finish(lead, timeout=30)
    finally:
        kill_all((lead, first, second))
    assert code == 0 and leader_code == 0, output + leader_output
    assert "too close to robot 1, which stands" in output, output
    stood = rows(tmp_path / "logs", 1)[-1]
    x1, y1 = stood["true"][:2]
    behind = rows(tmp_path / "logs", 2)
    after = [row for row in behind if row["t"] >= stood["t"]]
    closest = min(math.hypot(row["true"][0] - x1, row["true"][1] - y1) for row in after)
    # Contact is at 0.5 m; a killed robot is an obstacle once silent for 0.25 s (its states come
    # at 10 Hz), so the robot behind comes 0.15-0.2 m closer than the formation's 0.7 m.
    assert closest >= 0.5, f"follower 2 came within {closest:.3f} m of the stopped follower 1"
    moved = [row for row in behind if row["t"] < stood["t"]]
    assert math.dist(moved[0]["true"][:2], moved[-1]["true"][:2]) > 1.0  # they ran in the column first
