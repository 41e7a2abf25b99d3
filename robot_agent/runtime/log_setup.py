"""The agent's log lines: on a terminal or in a file, with a timestamp; under systemd, as the
journal wants them.

When stdout is the journal's stream (``JOURNAL_STREAM`` holds its ``device:inode``, and stdout's
``fstat`` agrees: output redirected elsewhere keeps the plain form, as systemd.exec(5) advises),
each line starts with its syslog priority, ``<N>`` (sd-daemon(3)), and has no timestamp of its
own (the journal stamps every line): ``journalctl -p warning -u omni-agent`` then shows the
warnings and worse. The priorities: DEBUG 7, INFO 6, WARNING 4, ERROR 3, CRITICAL 2.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from typing import TextIO

PLAIN_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"
JOURNAL_FORMAT = "%(name)s %(levelname)s %(message)s"


def syslog_priority(levelno: int) -> int:
    """The syslog priority of a Python log level (between levels: the next more severe)."""
    for level, priority in ((logging.DEBUG, 7), (logging.INFO, 6), (logging.WARNING, 4), (logging.ERROR, 3)):
        if levelno <= level:
            return priority
    return 2  # CRITICAL and above


class JournalFormatter(logging.Formatter):
    """``<N>`` before the line (and before each line of a traceback, so none of it is taken
    for INFO), no timestamp."""

    def __init__(self) -> None:
        super().__init__(JOURNAL_FORMAT)

    def format(self, record: logging.LogRecord) -> str:
        prefix = f"<{syslog_priority(record.levelno)}>"
        return "\n".join(prefix + line for line in super().format(record).split("\n"))


def writes_to_journal(stream: TextIO, environ: Mapping[str, str]) -> bool:
    """Whether ``stream`` is the journal stream that ``JOURNAL_STREAM`` names."""
    value = environ.get("JOURNAL_STREAM", "")
    device, _, inode = value.partition(":")
    if not (device.isdigit() and inode.isdigit()):
        return False
    try:
        status = os.fstat(stream.fileno())
    except (OSError, ValueError, AttributeError):  # no file descriptor (a test's StringIO)
        return False
    return (status.st_dev, status.st_ino) == (int(device), int(inode))


def configure_logging(level: int | str, stream: TextIO, environ: Mapping[str, str]) -> None:
    """The root logger writes to ``stream`` at ``level``, in the journal's form where it is one.
    As ``logging.basicConfig``: a root logger that has handlers already (a test's) keeps them."""
    root = logging.getLogger()
    root.setLevel(level)
    if root.handlers:
        return
    handler = logging.StreamHandler(stream)
    journal = writes_to_journal(stream, environ)
    handler.setFormatter(JournalFormatter() if journal else logging.Formatter(PLAIN_FORMAT))
    root.addHandler(handler)
