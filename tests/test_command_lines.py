"""Every omni-* command as a person meets it: ``--version``, ``--help``, and a table of the bad
invocations a user can cause, each ending in one line on standard error (never a traceback) and
the right exit code."""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from robot_agent.negative_values import join_negative_values, negative_positionals
from robot_agent.version import version

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
BIN = Path(sys.executable).parent
ENTRY_POINTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
SCRIPTS = sorted(ENTRY_POINTS)
OPTIONS_OF_POSES = ("--pose", "--ground", "--start-pose", "--inject-turned-drives", "--clock-offset")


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


def parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    """Every command's parser and every sub-command's, by its command line ("omni-fleet start")."""
    found = []

    def walk(name: str, parser: argparse.ArgumentParser) -> None:
        found.append((name, parser))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for command, sub in action.choices.items():
                    walk(f"{name} {command}", sub)

    for script in SCRIPTS:
        module = importlib.import_module(ENTRY_POINTS[script].split(":")[0])
        walk(script, module.build_parser())
    return found


PARSERS = parsers()


@pytest.mark.parametrize("name, parser", PARSERS, ids=[name for name, _ in PARSERS])
def test_every_help_shows_the_defaults_and_examples_that_work(name, parser):
    """Each option that takes a value says its default (or that it is required); each help ends in
    examples, and each example is a command line the command takes."""
    text = parser.format_help()
    formatter = parser._get_formatter()
    for action in parser._actions:
        if not action.option_strings or action.nargs == 0 or action.required or action.help == argparse.SUPPRESS:
            continue
        said = formatter._get_help_string(action) % {"default": action.default}
        assert "default" in said.lower(), f"{name} {action.option_strings[0]}: {said!r}"
    assert "examples:" in text, name
    script = name.split()[0]
    examples = text.split("examples:\n", 1)[1].splitlines()
    assert any(set(name.split()) <= set(line.split()) for line in examples), (name, examples)
    top = dict(PARSERS)[script]
    for line in examples:
        words = shlex.split(line.split(" > ")[0])
        if not words or words[0] != script:
            continue  # another program's line (deploy/fleet-certificates.sh)
        argv = join_negative_values(negative_positionals(words[1:]), OPTIONS_OF_POSES)
        try:
            top.parse_args(argv)
        except SystemExit as exc:
            pytest.fail(f"{name}: the example {line.strip()!r} does not parse (exit {exc.code})")


@pytest.mark.parametrize(
    "command, old, new",
    [
        (["omni-sim", "--loss", "1.5"], "--loss", "--plan-loss"),
        (["omni-agent", "--id", "7", "--config", "examples/robot.toml", "--sim", "--check"], "--id", "--robot"),
        (["omni-calibrate", "camera", "--from", "/dev/video9", "--pose", "1,1,0", "--out", "c.toml"],
         "--from", "--camera"),
    ],
)  # fmt: skip
def test_an_earlier_name_of_an_option_still_works_and_says_the_current_one(command, old, new):
    result = run(*command)
    lines = result.stderr.strip().splitlines()
    assert lines[0] == f"{command[0]}: {old} is now {new} (the old name still works, for a while)", result.stderr
    assert len(lines) == 2 and "Traceback" not in result.stderr and result.returncode == 2, result.stderr
    assert new in lines[1] or "/dev/video9" in lines[1] or "robot 7" in lines[1] or "--robot 7" in lines[1], lines


def test_lists_are_comma_lists_and_repeats_alike():
    doctor = dict(PARSERS)["omni-doctor"]
    assert (
        doctor.parse_args(["--skip", "can,camera"]).skip
        == doctor.parse_args(["--skip", "can", "--skip", "camera"]).skip
    )
    start = dict(PARSERS)["omni-fleet"]
    assert start.parse_args(["start", "--robot", "1,2"]).robot == [1, 2]
    sim = dict(PARSERS)["omni-sim"]
    assert sim.parse_args(["--expect-failure", "1,2"]).expect_failure == [1, 2]
    assert sim.parse_args(["--format", "png,svg"]).format == ("png", "svg")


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
    (
        ["omni-agent", "--config", "examples/robot.toml", "--camera", "/dev/video9"],
        1,
        "omni-agent: cannot start: camera /dev/video9: cannot open (no V4L2 device there, or no permission)",
    ),
    (
        ["omni-calibrate", "camera", "--camera", "/nonexistent/frame.png", "--pose", "1,1,0", "--out", "/tmp/c.toml"],
        2,
        "omni-calibrate camera: image /nonexistent/frame.png: not found",  # not OpenCV's warning line
    ),
    (
        ["omni-calibrate", "camera", "--views", "/nonexistent/views.txt", "--out", "/tmp/c.toml"],
        2,
        "omni-calibrate camera: views file /nonexistent/views.txt: No such file or directory",
    ),
    (["omni-doctor", "--skip", "can,wheels"], 2, "usage: omni-doctor"),
    (["omni-fleet", "start", "--robot", "1,x"], 2, "usage: omni-fleet"),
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
        last = result.stderr.strip().splitlines()[-1]
        assert last.startswith(command[0]) and ": error: argument " in last, result.stderr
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
