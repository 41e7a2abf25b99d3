"""The fleet network against hostile and broken peers: each in its own process and Zenoh session.

A follower (``omni-agent --sim``) runs against a stand-in leader (``tests/peers/leader_peer.py``:
the time master and its plans) on loopback; the follower also listens on a port of its own, where
a hostile peer (``tests/peers/hostile_peer.py``) connects. Each test checks, from the follower's
log and run log, that the attack changed nothing it must not change.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from agent_helpers import configs, finish, operator_command, rows, sim_agent
from zenoh_helpers import free_port

from comms import topics
from comms.session import SessionSettings, open_session

PEERS = Path(__file__).resolve().parent / "peers"
LEADER_OFFSET = 0.3  # the stand-in leader's clock, against this machine's


def peer(script: str, *arguments: str) -> subprocess.Popen:
    process = subprocess.Popen(
        [sys.executable, str(PEERS / script), *arguments],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    line = process.stdout.readline()
    assert line.strip() == "READY", line + process.stdout.read()
    return process


def stop(process: subprocess.Popen) -> str:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)
    output, _ = process.communicate(timeout=10)
    return output or ""


class Rig:
    """A stand-in leader listening on ``leader_port`` and a follower agent that connects to it and
    listens on ``follower_port``; the follower's log lines are collected as they come."""

    def __init__(self, tmp_path: Path, duration: float, leader_args: tuple[str, ...] = ()) -> None:
        _, follower = configs(tmp_path)
        (leader,) = tomllib.loads(follower.read_text())["comms"]["connect"]
        self.leader_port = int(leader.rsplit(":", 1)[1])
        self.follower_port = free_port()
        follower.write_text(
            follower.read_text().replace("listen = []", f'listen = ["tcp/127.0.0.1:{self.follower_port}"]')
        )
        self.logs = tmp_path
        self.leader_args = leader_args
        self.leader = self.start_leader()
        self.follower = sim_agent("follower", 1, follower, "--duration", str(duration), "--log-dir", str(tmp_path))
        self.lines: list[str] = []

    def start_leader(self, offset: float = LEADER_OFFSET) -> subprocess.Popen:
        return peer("leader_peer.py", str(self.leader_port), "60", str(offset), *self.leader_args)

    def wait_for(self, text: str) -> str:
        """Read the follower's log until a line contains ``text`` (the line), or fail at its end."""
        for line in self.follower.stdout:
            self.lines.append(line)
            if text in line:
                return line
        raise AssertionError(f"the follower never logged {text!r}:\n" + "".join(self.lines))

    def finish(self, after: float | None = None) -> tuple[int, str]:
        """The follower's exit code and log: at the end of its --duration, or ``after`` seconds from
        now, by SIGTERM (a clean stop, exit 0), once a test has seen what it needs."""
        if after is not None:
            time.sleep(after)
            if self.follower.poll() is None:
                self.follower.send_signal(signal.SIGTERM)
        code, rest = finish(self.follower, timeout=60)
        return code, "".join(self.lines) + rest

    def close(self) -> None:
        if self.follower.poll() is None:
            os.killpg(self.follower.pid, signal.SIGKILL)
            self.follower.wait(10)
        stop(self.leader)


@contextlib.contextmanager
def rig(tmp_path: Path, duration: float = 9.0, leader_args: tuple[str, ...] = ()):
    setup = Rig(tmp_path, duration, leader_args)
    try:
        yield setup
    finally:
        setup.close()


def hostile(mode: str, *ports: int, extra: tuple[str, ...] = ()) -> str:
    process = peer("hostile_peer.py", mode, *extra, *(str(port) for port in ports))
    try:
        process.wait(timeout=30)
    finally:
        output = stop(process)
    assert "DONE" in output, output
    return output


def attacked(tmp_path: Path, mode: str, leader_args: tuple[str, ...] = ()) -> tuple[int, str]:
    """A follower running against the stand-in leader, then ``mode`` from a hostile peer
    connected to both; (the follower's exit code, its log)."""
    with rig(tmp_path, leader_args=leader_args) as setup:
        setup.wait_for("-> running")
        hostile(mode, setup.follower_port, setup.leader_port)
        return setup.finish(after=2.0)  # running on for 2 s after the attack


def running_rows(log_dir: Path) -> list[dict]:
    log = rows(log_dir, 1)
    first = next(i for i, row in enumerate(log) if row["state"] == "running")
    return log[first:]


def test_a_future_stamped_plan_from_a_non_leader_or_a_forged_leader_is_refused(tmp_path):
    code, output = attacked(tmp_path, "future-plan", leader_args=("1", "+3"))
    assert code == 0, output
    assert "dropped message (sender not allowed)" in output  # id 5 on the plan topic
    assert "leader plan refused: from the future" in output  # id 0 forged, 100 s ahead
    after = running_rows(tmp_path)
    assert all(row["state"] == "running" for row in after), {row["state"] for row in after}
    # The follower kept taking the real leader's plans (today's hazard: locked onto the forged
    # one, every real plan "stale", the reference at 8 m/s).
    assert after[-1]["plans"] - after[-40]["plans"] >= 10
    assert max(abs(row["reference_velocity"][0]) for row in after if "reference_velocity" in row) < 1.0


def test_absurd_plans_never_crash_the_follower(tmp_path):
    code, output = attacked(tmp_path, "absurd-plan")
    assert code == 0, output
    assert "Traceback" not in output and "dropped message (invalid)" in output
    assert all(row["state"] == "running" for row in running_rows(tmp_path))


def test_a_poisoned_sequence_number_does_not_hide_the_emergency_stop(tmp_path):
    with rig(tmp_path) as setup:
        setup.wait_for("-> running")
        hostile("poison-seq", setup.follower_port)
        operator_command((setup.follower_port, setup.leader_port), "emergency_stop")
        line = setup.wait_for("-> stopped_by_command")
        code, output = setup.finish(after=1.0)
    assert "(emergency stop)" in line, line
    assert code == 0, output
    assert rows(tmp_path, 1)[-1]["state"] == "stopped_by_command"


def test_an_emergency_stop_then_a_resume_in_one_cycle_stays_stopped(tmp_path):
    with rig(tmp_path) as setup:
        setup.wait_for("-> running")
        hostile("stop-then-resume", setup.follower_port, setup.leader_port)
        line = setup.wait_for("-> stopped_by_command")
        code, output = setup.finish()
    assert "(emergency stop)" in line, line
    assert code == 0, output
    assert "refused: resume" in output, output
    log = rows(tmp_path, 1)
    stopped = next(i for i, row in enumerate(log) if row["state"] == "stopped_by_command")
    assert all(row["state"] == "stopped_by_command" for row in log[stopped:])


def test_a_lying_clock_server_cannot_move_the_fleet_clock(tmp_path):
    code, output = attacked(tmp_path, "clock-liar")
    assert code == 0, output
    errors = np.array([row["clock_error_ms"] for row in running_rows(tmp_path)])
    # The leader's clock is 300 ms (and 100 ppm) off this machine's; a lie moves it by 30 s.
    assert np.all(np.abs(errors - LEADER_OFFSET * 1e3) < 20.0), (errors.min(), errors.max())
    assert "time master restarted" not in output and "offset jumps" not in output


def test_a_formation_version_mismatch_holds_the_follower_and_says_so(tmp_path):
    with rig(tmp_path, duration=6.0, leader_args=("2",)) as setup:
        code, output = setup.finish()
    assert code == 0, output
    assert "formation version: the leader uses version 2, this robot version 1: holding until they agree" in output
    assert "-> running" not in output


def test_oversized_payloads_are_dropped_before_they_are_read(tmp_path):
    code, output = attacked(tmp_path, "oversized")
    assert code == 0, output
    assert "dropped message (oversized)" in output and "Traceback" not in output
    assert all(row["state"] == "running" for row in running_rows(tmp_path))


def test_a_rebooted_leader_is_followed_again_and_its_old_plans_are_refused(tmp_path):
    with rig(tmp_path, duration=16.0) as setup:
        setup.wait_for("-> running")
        captured = tmp_path / "old-plan.bin"
        session = open_session(SessionSettings(connect=(f"tcp/127.0.0.1:{setup.leader_port}",)))
        try:
            got = []
            subscriber = session.declare_subscriber(
                topics.leader_plan("lab"), lambda s: got.append(s.payload.to_bytes())
            )
            deadline = time.monotonic() + 5.0
            while not got and time.monotonic() < deadline:
                time.sleep(0.05)
            subscriber.undeclare()
        finally:
            session.close()
        captured.write_bytes(got[-1])
        stop(setup.leader)  # the leader's computer goes down ...
        setup.wait_for("no fresh leader plan")
        # ... and comes back: a new process, its clock 20 s off the old one, and its s 8 m from
        # where the old one stopped: followed only after an operator's resume vouches for it.
        setup.leader = setup.start_leader(offset=LEADER_OFFSET - 20.0)
        restarted = time.monotonic()
        setup.wait_for("waiting for an operator's resume")
        operator_command((setup.leader_port, setup.follower_port), "resume")
        setup.wait_for("-> running")
        followed_after = time.monotonic() - restarted
        hostile("replay", setup.follower_port, setup.leader_port, extra=(str(captured),))
        code, output = setup.finish()
    assert code == 0, output
    assert "the time master restarted" in output and "the leader restarted (a new incarnation)" in output
    assert "leader plan refused: old incarnation" in output
    print(f"followed the rebooted leader {followed_after:.2f} s after it started")
    assert rows(tmp_path, 1)[-1]["state"] == "running"
