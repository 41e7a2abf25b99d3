"""Log lines under systemd's journal: ``<N>`` priorities, no second timestamp."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import pytest

from robot_agent.runtime.log_setup import JournalFormatter, syslog_priority, writes_to_journal


def record(level: int, message: str) -> logging.LogRecord:
    return logging.LogRecord("omni-agent", level, __file__, 1, message, None, None)


def test_each_level_has_its_syslog_priority():
    levels = (logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, logging.CRITICAL)
    assert [syslog_priority(level) for level in levels] == [7, 6, 4, 3, 2]
    line = JournalFormatter().format(record(logging.WARNING, "camera late\nsecond line"))
    assert line == "<4>omni-agent WARNING camera late\n<4>second line"  # no timestamp: the journal's


def test_the_journal_form_only_where_stdout_is_the_stream_journal_stream_names(tmp_path):
    with open(tmp_path / "out", "w") as stream:
        status = os.fstat(stream.fileno())
        assert writes_to_journal(stream, {"JOURNAL_STREAM": f"{status.st_dev}:{status.st_ino}"})
        assert not writes_to_journal(stream, {"JOURNAL_STREAM": f"{status.st_dev}:{status.st_ino + 1}"})
        assert not writes_to_journal(stream, {"JOURNAL_STREAM": "garbage"})
        assert not writes_to_journal(stream, {})


@pytest.mark.timeout(60)
def test_a_process_writes_priorities_to_the_journal_stream_and_timestamps_elsewhere():
    """As systemd starts the agent: stdout is a stream whose device:inode JOURNAL_STREAM names.
    The same stdout with JOURNAL_STREAM naming another stream keeps the plain form."""
    script = (
        "import logging, os, sys\n"
        "from robot_agent.runtime.log_setup import configure_logging\n"
        "configure_logging('INFO', sys.stdout, os.environ)\n"
        "logging.getLogger('omni-agent').warning('holding')\n"
        "logging.getLogger('omni-agent').debug('not shown')\n"
    )
    read, write = os.pipe()
    status = os.fstat(write)
    for journal in (f"{status.st_dev}:{status.st_ino}", f"{status.st_dev}:{status.st_ino + 1}"):
        child = subprocess.run(
            [sys.executable, "-c", script], stdout=write, env={**os.environ, "JOURNAL_STREAM": journal}, timeout=30
        )
        assert child.returncode == 0
    os.close(write)
    with os.fdopen(read) as pipe:
        lines = pipe.read().splitlines(keepends=True)
    assert lines[0] == "<4>omni-agent WARNING holding\n" and len(lines) == 2
    assert lines[1].endswith(" omni-agent WARNING holding\n") and lines[1][:4].isdigit()  # a timestamp
