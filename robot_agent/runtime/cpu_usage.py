"""CPU time of the agent's threads over its control loop, apart from the simulated hardware's.

On a robot every thread of the process is the agent's (the loop, the CAN notifier, the camera
capture, Zenoh's own threads). Under ``--sim`` the simulated drives, their heartbeats and the
simulated camera run in the same process; :class:`CpuUsage` keeps their share apart, so the
agent's own figure means what it would on a robot. The agent's own work on a simulated thread
(the line extraction, on the simulated camera's thread) is measured where it runs and counted
as the agent's; the simulation's own work on the agent's loop (stepping the simulated body to
the instant the run log stamps its true pose) is measured there and counted as the
simulation's. Per-thread times come from each thread's
CPU clock (``pthread_getcpuclockid``), the process's from ``time.process_time`` (which also
counts threads Python did not start: Zenoh's).
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


def _thread_seconds() -> dict[threading.Thread, float]:
    """CPU seconds of every live Python thread (a thread that ends meanwhile is left out)."""
    seconds = {}
    for thread in threading.enumerate():
        if thread.ident is None:
            continue
        try:
            seconds[thread] = time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
        except (OSError, ProcessLookupError):
            continue
    return seconds


@dataclass(frozen=True)
class CpuUsage:
    """CPU seconds over ``wall_s`` seconds of wall time."""

    wall_s: float
    process_s: float  # every thread of the process
    loop_s: float  # the control loop's thread
    simulation_s: float  # the simulated hardware's threads (0 on a robot)
    threads: dict[str, float]  # "name (native id)" → seconds, every Python thread
    frames_s: float = 0.0  # the agent's frame work on a simulated camera's thread (in agent_s)
    body_s: float = 0.0  # the simulated body stepped on the loop's thread (in simulation_s)

    @property
    def agent_s(self) -> float:
        """The agent's own threads: the process without the simulated hardware."""
        return self.process_s - self.simulation_s

    def parts(self, camera_thread: str) -> dict[str, float]:
        """The process's CPU seconds by part: the agent's loop, its frames' work and its other
        threads (CAN notifier, Zenoh, supply monitor), and the simulated hardware's camera
        (rendering, on the thread named ``camera_thread``), drives (bus, motors, heartbeats) and
        body (stepped on the loop). The parts sum to ``process_s``; on a robot the simulated
        ones are 0 and the frames' work is in "agent: other threads" (the camera's own thread)."""
        camera = sum(s for name, s in self.threads.items() if name.rsplit(" (", 1)[0] == camera_thread)
        camera = max(camera - self.frames_s, 0.0)
        loop = self.loop_s - self.body_s
        return {
            "agent: control loop": loop,
            "agent: frames (extraction, MCL)": self.frames_s,
            "agent: other threads": self.agent_s - loop - self.frames_s,
            "simulated camera": camera,
            "simulated drives": self.simulation_s - camera - self.body_s,
            "simulated body": self.body_s,
        }

    def percent(self, seconds: float) -> float:
        """``seconds`` as a percentage of one core over the wall time."""
        return 100.0 * seconds / self.wall_s if self.wall_s > 0 else 0.0

    def summary(self) -> str:
        return (
            f"CPU over {self.wall_s:.1f} s: agent {self.percent(self.agent_s):.1f} % of a core "
            f"(loop {self.percent(self.loop_s):.1f} %), simulated hardware {self.percent(self.simulation_s):.1f} %"
        )

    def as_dict(self) -> dict:
        """The fields, and ``agent_s`` for readers of the file (``robot<N>.cpu.json``)."""
        return {**dataclasses.asdict(self), "agent_s": self.agent_s}

    @classmethod
    def read(cls, path: Path) -> CpuUsage:
        """What :meth:`as_dict` wrote to ``path`` (OSError, ValueError, KeyError, TypeError if not)."""
        data = json.loads(path.read_text())
        fields = dataclasses.fields(cls)
        return cls(**{f.name: data[f.name] for f in fields if f.name in data or f.default is dataclasses.MISSING})


class CpuMeter:
    """Started at the loop's start; :meth:`usage` measures from there (threads started later
    count from zero). ``is_simulation(thread)`` says which threads are the simulated hardware's;
    ``agent_on_simulation()``, the CPU seconds so far of the agent's own work on those threads
    (the line extraction on the simulated camera's thread), which count as the agent's;
    ``simulation_on_agent()``, the CPU seconds so far of the simulation's work on the agent's
    threads (the simulated body stepped for the run log's true pose), which count as the
    simulation's."""

    def __init__(
        self,
        is_simulation: Callable[[threading.Thread], bool],
        agent_on_simulation: Callable[[], float] = lambda: 0.0,
        simulation_on_agent: Callable[[], float] = lambda: 0.0,
    ) -> None:
        self._is_simulation = is_simulation
        self._agent_on_simulation = agent_on_simulation
        self._agent_on_simulation_start = agent_on_simulation()
        self._simulation_on_agent = simulation_on_agent
        self._simulation_on_agent_start = simulation_on_agent()
        self._wall = time.monotonic()
        self._process = time.process_time()
        self._threads = _thread_seconds()
        self._loop = threading.current_thread()

    def usage(self) -> CpuUsage:
        threads = {t: s - self._threads.get(t, 0.0) for t, s in _thread_seconds().items()}
        frames = self._agent_on_simulation() - self._agent_on_simulation_start
        body = self._simulation_on_agent() - self._simulation_on_agent_start
        return CpuUsage(
            wall_s=time.monotonic() - self._wall,
            process_s=time.process_time() - self._process,
            loop_s=threads.get(self._loop, 0.0),
            simulation_s=sum(s for t, s in threads.items() if self._is_simulation(t)) - frames + body,
            threads={f"{t.name} ({t.native_id})": round(s, 4) for t, s in threads.items()},
            frames_s=frames,
            body_s=body,
        )
