"""The tests' own process helpers (tests/agent_helpers.py): a log they read is the whole log.

A test that waits for one line of an agent's log and then takes the rest with ``finish`` must
see every line the agent wrote. ``Popen.communicate`` with a timeout reads the pipe's file
descriptor, not the file object the waiting loop read through, so what that loop had buffered
past its line was lost (a follower's "refused: resume", logged one cycle after its
"-> stopped_by_command", went missing and failed a hazard test that had passed).
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from agent_helpers import finish, read_until

# Three lines in one write (one pipe read takes them all), then one more after a pause.
CHILD = (
    "import sys, time\n"
    "sys.stdout.write('first\\nsecond\\nthird\\n'); sys.stdout.flush()\n"
    "time.sleep(0.3)\n"
    "print('last')"
)


def child() -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", CHILD], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )  # fmt: skip


def test_finish_returns_every_line_after_the_one_read_until_stopped_at():
    process = child()
    seen: list[str] = []
    assert read_until(process, "first", seen) == "first\n"
    code, rest = finish(process, timeout=30)
    assert code == 0
    assert rest == "second\nthird\nlast\n"


def test_finish_of_an_unread_process_returns_its_whole_output():
    code, output = finish(child(), timeout=30)
    assert (code, output) == (0, "first\nsecond\nthird\nlast\n")


def test_finish_kills_a_process_that_outlives_its_timeout():
    process = subprocess.Popen(
        [sys.executable, "-c", "import time\nprint('up', flush=True)\ntime.sleep(60)"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    read_until(process, "up", [])
    with pytest.raises(subprocess.TimeoutExpired):
        finish(process, timeout=0.5)
    assert process.poll() is not None  # killed (its process group), not left behind
