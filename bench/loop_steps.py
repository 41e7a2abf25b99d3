"""Where the control loop's CPU goes: each step of a real ``omni-agent --sim`` cycle, in ms a cycle.

    python bench/loop_steps.py [--seconds 20] [--json]

Runs a leader (alone, as ``bench/agent.py`` does) in this process, with the methods of
:data:`STEPS` wrapped so that each adds up the CPU time of the loop's thread that it takes
(``time.thread_time``, its callees included; calls from other threads pass through untimed).
Each row gives a step's CPU a cycle (its total over the run's cycles) and how often a cycle it
is called; the steps nest (``Agent._act`` holds ``LeaderRole.control``, which holds
``LeaderMPC.solve``), so the rows do not add up. The wrapper costs its own two clock reads a
call. ``SimulatedHardware.true_pose`` is the simulated body's step, on the loop's thread but
not the robot's.

In a slow phase of this machine code run once after the loop's sleep costs many times what it
costs back to back (``bench/cold_steps.py``), and no single step of the cycle is large: this is
the map of where that cost falls, for choosing what to make smaller. The baseline of
:mod:`tools.machine_pace` comes first, measured in the same run.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)

from bench.agent import leader_arguments
from tools.machine_pace import baseline, print_rows

STEPS = (
    "robot_agent.agent:Agent._sense",
    "robot_agent.hardware:SimulatedHardware.true_pose",
    "drivers.cia402_drives:Cia402Bank.read",
    "drivers.odometry:WheelOdometry.update",
    "robot_agent.runtime.concurrent_localizer:ConcurrentLocalizer.predict",
    "robot_agent.agent:Agent._take_states",
    "robot_agent.agent:Agent._decide",
    "robot_agent.agent:Agent._act",
    "robot_agent.formation.roles:LeaderRole.control",
    "robot_agent.control.leader:LeaderMPC.solve",
    "robot_agent.control.mpc:ModelPredictiveController._optimize",
    "robot_agent.control.sqp:CondensedSQP.solve",
    "robot_agent.agent:Agent._blocked",
    "drivers.cia402_drives:Cia402Bank.set_wheel_speeds",
    "robot_agent.formation.roles:LeaderRole.publish",
    "robot_agent.agent:Agent._report",
    "robot_agent.agent:Agent._telemetry",
    "robot_agent.agent:Agent._pace",
    "drivers.cia402_drives:Cia402Bank.sync",
    "robot_agent.runtime.memory_lock:IdleCollector.collect",
)
"""The timed methods, as ``module:Class.method``."""


def _timed(function: Callable, thread: int, totals: Counter, calls: Counter, name: str) -> Callable:
    def timed(*args, **kwargs):
        if threading.get_ident() != thread:
            return function(*args, **kwargs)
        start = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            totals[name] += time.thread_time() - start
            calls[name] += 1

    return timed


def wrap(steps: tuple[str, ...], totals: Counter, calls: Counter) -> Callable[[], None]:
    """Each of ``steps`` timed on this thread into ``totals`` [s] and ``calls``; returns what
    puts the original methods back."""
    thread, undo = threading.get_ident(), []
    for step in steps:
        module, _, qualified = step.partition(":")
        owner_name, _, method = qualified.rpartition(".")
        owner = getattr(importlib.import_module(module), owner_name)
        original = owner.__dict__[method]
        setattr(owner, method, _timed(original, thread, totals, calls, qualified))
        undo.append((owner, method, original))

    def restore() -> None:
        for owner, method, original in undo:
            setattr(owner, method, original)

    return restore


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    from robot_agent import cli

    results = baseline(0.02)
    totals: Counter = Counter()
    calls: Counter = Counter()
    restore = wrap(STEPS, totals, calls)
    try:
        with tempfile.TemporaryDirectory() as folder:
            try:
                code = cli.main(leader_arguments(Path(folder), args.seconds))
            except SystemExit as exit_:
                code = exit_.code
    finally:
        restore()
    if code not in (0, None):
        print(f"loop_steps: the agent exited {code}", file=sys.stderr)
        return 1
    cycles = max(calls["Agent._pace"], 1)
    for step in STEPS:
        name = step.partition(":")[2]
        results.append(
            {
                "measure": f"step: {name}",
                "ms_a_cycle": round(totals[name] / cycles * 1e3, 4),
                "calls_a_cycle": round(calls[name] / cycles, 2),
            }
        )
    results.append({"measure": "cycles", "count": cycles})
    print_rows(results, args.json, width=70)
    return 0


if __name__ == "__main__":
    sys.exit(main())
