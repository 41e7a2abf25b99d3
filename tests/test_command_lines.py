"""Every omni-* command as a person meets it: ``--version``, ``--help``, and a table of the bad
invocations a user can cause, each ending in one line on standard error (never a traceback) and
the right exit code."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from robot_agent.version import version

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
BIN = Path(sys.executable).parent
SCRIPTS = sorted(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"])


def run(*command: str, stdin=subprocess.DEVNULL, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BIN / command[0]), *command[1:]], stdin=stdin, capture_output=True, text=True, timeout=timeout,
        cwd=ROOT, start_new_session=True,
    )  # fmt: skip


def test_every_command_is_listed():
    assert SCRIPTS == [
        "omni-agent", "omni-calibrate", "omni-doctor", "omni-fleet", "omni-inventory", "omni-log", "omni-sim",
    ]  # fmt: skip


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_command_says_its_version_and_helps(script):
    said = run(script, "--version")
    assert (said.returncode, said.stdout, said.stderr) == (0, f"{script} {version()}\n", "")
    helped = run(script, "--help")
    assert helped.returncode == 0 and helped.stdout.startswith(f"usage: {script}") and not helped.stderr


def one_line(result: subprocess.CompletedProcess, code: int, start: str) -> None:
    """``result`` ended with exit ``code`` and exactly one line on stderr, starting ``start``."""
    lines = result.stderr.strip().splitlines()
    assert "Traceback" not in result.stderr, result.stderr
    assert result.returncode == code and len(lines) == 1 and lines[0].startswith(start), (
        result.returncode,
        result.stderr,
    )


BAD = [
    # (command line, exit code, the line's start)
    (
        ["omni-calibrate", "wheels", "--config", "examples/robot.toml", "--can", "socketcan:nocan0"],
        1,
        "omni-calibrate wheels: CAN bus socketcan:nocan0: cannot open",
    ),
    (
        ["omni-calibrate", "wheels", "--config", "examples/robot.toml", "--sim"],
        1,
        "omni-calibrate wheels: no answer (no terminal): give --yes to go on without one",
    ),
    (["omni-log", "/nonexistent/logs"], 2, "omni-log: /nonexistent/logs: no such folder"),
    (["omni-log", "examples", "--format", "bag"], 2, "usage: omni-log"),
    (["omni-sim", "--robots", "0"], 2, "omni-sim: --robots: from 1 to 32 robots"),
    (["omni-agent", "--config", "/nonexistent/robot.toml"], 2, "omni-agent: "),
    (["omni-fleet", "--config", "/nonexistent/station.toml", "status"], 2, "omni-fleet: "),
]


@pytest.mark.parametrize("command, code, start", BAD, ids=[" ".join(c[0][:2]) + f" #{i}" for i, c in enumerate(BAD)])
def test_a_bad_invocation_is_one_line_and_its_exit_code(command, code, start):
    result = run(*command)
    if start.startswith("usage:"):  # argparse's own: usage, then the error
        assert result.returncode == code and result.stderr.startswith(start) and "Traceback" not in result.stderr
        assert result.stderr.strip().splitlines()[-1].startswith(f"{command[0]}: error: "), result.stderr
        return
    one_line(result, code, start)


def test_a_closed_pipe_ends_a_command_quietly():
    """``omni-inventory ... | head -1``: the reader closes the pipe after its line."""
    inventory = ROOT / "deploy" / "inventory.toml"
    reader, writer = os.pipe()
    process = subprocess.Popen(
        [str(BIN / "omni-inventory"), "--inventory", str(inventory), "members"],
        stdout=writer, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    os.close(writer)
    os.close(reader)  # before it writes: its first write finds the pipe closed
    _, errors = process.communicate(timeout=60)
    assert process.returncode == 141 and errors == "", errors


def test_the_doctors_report_of_a_missing_file_is_one_line():
    result = run("omni-doctor", "--config", "/nonexistent/robot.toml")
    assert result.returncode == 2 and not result.stderr
    assert result.stdout == "FAIL  configuration: /nonexistent/robot.toml: file not found\n"


def test_ctrl_c_is_one_line():
    """Ctrl-C while omni-fleet home waits to hear the robots (none here). (Ctrl-C is how a
    watch, ``omni-fleet status`` without ``--once``, ends: exit 0 there.)"""
    process = subprocess.Popen(
        [str(BIN / "omni-fleet"), "--config", str(EXAMPLES / "robot.toml"), "home", "--wait", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, cwd=ROOT,
    )  # fmt: skip
    try:
        time.sleep(3.0)  # it waits for states
        process.send_signal(signal.SIGINT)
        _, errors = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(5)
    assert process.returncode == 130 and errors.strip() == "omni-fleet: interrupted", errors
