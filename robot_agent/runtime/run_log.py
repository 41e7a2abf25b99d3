"""The run log: one JSON object per control cycle in ``<folder>/robot<N>.jsonl``, which never
stops the robot.

* Rows are encoded with msgspec (NaN and ±inf as ``null``, as JSON readers expect).
* The file is flushed about once a second (``flush_period``), not per row: a crash loses at most
  that much of the log, and a slow disk costs the loop one flush a second.
* A failed write (a full disk, the file size limit, an I/O error) is reported once; the log
  stops there, control goes on, and :attr:`RunLog.failure` says why. (Python ignores SIGXFSZ,
  so a write past RLIMIT_FSIZE is an OSError here, not the kernel's kill.)
* The run before is kept under its end time, ``robot<N>.<YYYYmmddTHHMMSSZ>.jsonl``, and only the
  newest ``keep`` of those are kept.
* :meth:`RunLog.close` never raises.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from pathlib import Path as FilePath
from typing import IO, Any

import msgspec
import numpy as np

log = logging.getLogger(__name__)


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as the Python numbers and lists JSON can hold."""
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    raise NotImplementedError(f"cannot write a {type(value).__name__} to the run log")


class RunLog:
    """The run log of robot ``robot_id`` in ``folder`` (see the module docstring)."""

    def __init__(
        self,
        folder: FilePath,
        robot_id: int,
        keep: int = 5,
        flush_period: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = folder / f"robot{robot_id}.jsonl"
        self.keep, self.flush_period, self.clock = keep, flush_period, clock
        self.failure: str | None = None
        self.rows = 0
        self.dropped = 0
        self._encoder = msgspec.json.Encoder(enc_hook=_plain)
        self._file: IO[bytes] | None = None
        self._flushed = clock()
        try:
            folder.mkdir(parents=True, exist_ok=True)
            self._rotate(folder, robot_id)
            self._file = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        except OSError as exc:
            self._fail(exc)

    def _rotate(self, folder: FilePath, robot_id: int) -> None:
        if self.path.exists():
            ended = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(self.path.stat().st_mtime))
            target = folder / f"robot{robot_id}.{ended}.jsonl"
            n = 1
            while target.exists():  # two runs that ended within the same second
                target = folder / f"robot{robot_id}.{ended}-{n}.jsonl"
                n += 1
            self.path.replace(target)
        earlier = self.earlier(folder, robot_id)
        for old in earlier[: max(0, len(earlier) - self.keep)]:
            old.unlink(missing_ok=True)

    @staticmethod
    def earlier(folder: FilePath, robot_id: int) -> list[FilePath]:
        """The kept run logs of earlier runs, oldest first."""
        prefix = f"robot{robot_id}."
        return sorted(
            file for file in folder.glob(f"{prefix}*.jsonl") if file.name[len(prefix) : len(prefix) + 1].isdigit()
        )

    def write(self, row: dict[str, Any]) -> None:
        """Append one row; flush when the last flush is ``flush_period`` old. Never raises."""
        if self._file is None:
            self.dropped += 1
            return
        try:
            self._file.write(self._encoder.encode(row) + b"\n")
            self.rows += 1
            now = self.clock()
            if now - self._flushed >= self.flush_period:
                self._file.flush()
                self._flushed = now
        except (OSError, ValueError, TypeError, NotImplementedError) as exc:
            self.dropped += 1
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        self.failure = f"{self.path}: {exc}"
        log.error("run log: %s; no more rows are written, control goes on", self.failure)
        file, self._file = self._file, None
        if file is not None:
            with contextlib.suppress(OSError):  # what was buffered is lost, the failure reported
                file.close()

    def close(self) -> None:
        """Flush and close; never raises (a failure here is logged like any other)."""
        file, self._file = self._file, None
        if file is None:
            return
        try:
            file.close()
        except OSError as exc:
            self.failure = f"{self.path}: {exc}"
            log.error("run log: %s (at close)", self.failure)
