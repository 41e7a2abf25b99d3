"""A fault campaign: the deployment's fleet on a LAN of network namespaces (``tests/lan_fleet.py``),
behind the base station's router, for ``--minutes`` under seeded random faults, with every cycle
of every robot's run log checked against the safety invariants.

    python bench/fault_campaign.py --minutes 10 --seed 7      (as root: ip netns)

It prints each fault as it goes, then the faults injected and survived, the violations (each
names the robot, the cycle's fleet time and the invariant) and the seed; the exit code is 1 if
anything was violated. The same seed draws the same faults on the same robots in the same order
(their instants follow the fleet's pace).

Faults, each on a robot drawn at random (the router's on the base station):

- ``kill``: SIGKILL of the agent; restarted 2 s later where its body stood (it comes up held:
  the hold file says it did not stop cleanly).
- ``pause``: SIGSTOP of the agent for 5 s, then SIGCONT (its simulated world freezes with it).
- ``cut``: the robot's cable cut for 5 s.
- ``router``: the router killed for 5 s, then started again.
- ``starve``: the agent gets 50 ms of every 200 ms for 5 s (SIGSTOP / SIGCONT).
- ``camera``, ``overcurrent``, ``clock``: the agent is restarted cleanly with the simulated
  world's fault scheduled 3 s after it moves again (``--sim-fault``): no camera frames for 5 s; a
  persistent overcurrent of drive 2; its local clock 0.5 s ahead at once. The last two need a
  restart to repair, as on a robot.

After each fault: the repair (restore, SIGCONT, restart what stopped for good: as systemd's
``Restart=`` and an operator would), an operator's resume from the station (``omni-fleet
resume``), and 8 s of formation before the next fault. Every restart is ``--start-stopped`` at the
body's last true pose, with a state directory (``--state-dir``): nothing moves before the resume.

Invariants, on every cycle of every run log (all fleet times here are this machine's monotonic
clock: no time namespaces, and the leader's clock is not skewed):

- ``contact``: no two robots' true poses closer than twice the fleet's robot radius.
- ``stopped``: a robot in any state but ``running`` sends zero wheel setpoints from 0.5 s after
  the state began, and its body is still (under 2 cm/s) from 1 s after.
- ``fresh``: a follower runs only on a plan at most the plan timeout old.
- ``held``: from ``HOLD_BOUND_S`` after a fault (not ``starve``: the starved agent runs in bursts)
  until its repair, every robot's body is still.
- ``resumed``: after each resume, every robot runs again within ``RESUME_S`` and the leader moves.

Why a bench and not a test: ten minutes of faults on the suite's two cores would take a third of
CI's budget; ``tests/test_fleet_netns.py::test_a_short_fault_campaign_holds_every_invariant`` runs
the same campaign for a few faults of each kind in CI.
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import _paths  # noqa: F401 (first: puts the repository and tests/ on sys.path)
from lan_fleet import AGENTS, HOSTS, ROUTER_SCRIPT, deployment
from netns_helpers import Lan, LanUnavailable, check_available

from robot_agent.config.robot import load_fleet_config

FAULT_KINDS = ("kill", "pause", "cut", "router", "starve", "camera", "overcurrent", "clock")
FAULT_S = 5.0  # how long a fault lasts before its repair [s]
HOLD_BOUND_S = 4.0  # plan timeout 0.5 s + follower timeout 1.5 s + braking, with margin [s]
RESUME_S = 30.0  # every robot runs again this long after a resume, at the latest (agents start in 5-15 s) [s]
FREE_S = 8.0  # formation between a resume and the next fault [s]
STILL_M_S = 0.02  # a body slower than this is still [m/s]
SIM_FAULT_AFTER_S = 3.0  # a simulated world's fault fires this long after the robot moves again [s]
SIM_FAULTS = {"camera": "camera@{at}:5", "overcurrent": "overcurrent@{at}:2", "clock": "clock@{at}:0.5"}


@dataclass
class Fault:
    """One fault: ``kind`` on robot ``slot`` (None: the router), from ``began`` to ``repaired``
    (fleet time [s]), and the resume that followed."""

    kind: str
    slot: int | None
    began: float = math.nan
    repaired: float = math.nan
    resumed: float = math.nan
    survived: bool = False


@dataclass
class Violation:
    invariant: str
    slot: int | None
    t: float
    detail: str

    def __str__(self) -> str:
        who = "fleet" if self.slot is None else f"robot {self.slot}"
        return f"{self.invariant}: {who} at t = {self.t:.2f} s: {self.detail}"


@dataclass
class Campaign:
    """The fleet, its router and the faults (see the module docstring)."""

    lan: Lan
    folder: Path
    end: float  # monotonic [s]
    processes: dict[int, subprocess.Popen] = field(default_factory=dict)
    router: subprocess.Popen | None = None
    faults: list[Fault] = field(default_factory=list)
    notes: list[Violation] = field(default_factory=list)  # seen while running
    runs: int = 0  # run logs archived

    # --- processes -------------------------------------------------------------------------

    def start_router(self) -> None:
        argv = [sys.executable, "-c", ROUTER_SCRIPT, str(self.folder / "zenoh-router.json5")]
        self.router = subprocess.Popen(
            self.lan.command("base", argv),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        assert self.router.stdout is not None
        line = self.router.stdout.readline()
        if "router up" not in line:
            raise RuntimeError(f"the router did not come up: {line!r}")

    def kill_router(self) -> None:
        if self.router is not None and self.router.poll() is None:
            os.killpg(self.router.pid, signal.SIGKILL)
            self.router.wait(10)

    def launch(self, slot: int, *extra: str) -> None:
        """Start robot ``slot``'s agent (output appended to ``agent<slot>.out``)."""
        host, role, _, file = AGENTS[slot]
        remaining = max(60.0, self.end - time.monotonic() + 120.0)
        argv = [
            sys.executable, "-m", "robot_agent.cli", "--role", role, "--robot", str(slot),
            "--config", str(self.folder / file), "--sim", "--log-dir", str(self.folder / "logs"),
            "--state-dir", str(self.folder / f"state{slot}"), "--duration", f"{remaining:.0f}", *extra,
        ]  # fmt: skip
        with open(self.folder / f"agent{slot}.out", "a") as out:
            self.processes[slot] = subprocess.Popen(
                self.lan.command(host, argv), stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )

    def relaunch(self, slot: int, *extra: str) -> None:
        """Restart ``slot`` held, where its body stood (as systemd would, with the body where it is).
        The run log of the run that ended is archived first (the agent keeps only a few)."""
        row = last_row(self.folder, slot)
        assert row is not None and row.get("true"), f"robot {slot} logged no true pose"
        archive = self.folder / "archive"
        archive.mkdir(exist_ok=True)
        self.runs += 1
        shutil.copy(self.folder / "logs" / f"robot{slot}.jsonl", archive / f"robot{slot}.{self.runs}.jsonl")
        x, y, theta = row["true"]
        self.launch(slot, "--start-stopped", f"--start-pose={x:.4f},{y:.4f},{theta:.4f}", *extra)

    def signal(self, slot: int, number: int) -> None:
        process = self.processes[slot]
        if process.poll() is None:
            os.killpg(process.pid, number)

    def stop(self, slot: int) -> None:
        """A clean stop (SIGTERM), waited for."""
        self.signal(slot, signal.SIGTERM)
        try:
            self.processes[slot].wait(30)
        except subprocess.TimeoutExpired:
            self.signal(slot, signal.SIGKILL)
            self.processes[slot].wait(10)

    def close(self) -> None:
        for slot in list(self.processes):
            self.signal(slot, signal.SIGCONT)
            self.stop(slot)
        self.kill_router()

    # --- the run ---------------------------------------------------------------------------

    def station(self, *command: str) -> subprocess.CompletedProcess:
        argv = [sys.executable, "-m", "tools.fleet", "--config", str(self.folder / "base.toml"), *command]
        return subprocess.run(self.lan.command("base", argv), capture_output=True, text=True, timeout=60)

    def wait_all_running(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(self._running(slot) for slot in self.processes):
                return True
            time.sleep(0.2)
        return False

    def _running(self, slot: int) -> bool:
        row = last_row(self.folder, slot)
        # The run log is flushed about once a second.
        return row is not None and row["state"] == "running" and time.monotonic() - row["t"] < 2.5

    def resume(self, fault: Fault) -> None:
        """The operator's resume, until every robot runs (a robot that came up late is resumed too)."""
        fault.resumed = time.monotonic()
        deadline = fault.resumed + RESUME_S
        while time.monotonic() < deadline:
            self.repair_the_dead()  # an agent may exit after its repair (a fault on SIGCONT): systemd restarts it
            self.station("resume", "--wait", "3")
            if self.wait_all_running(min(5.0, max(0.0, deadline - time.monotonic()))):
                fault.survived = True
                return
        states = {slot: (last_row(self.folder, slot) or {}).get("state") for slot in self.processes}
        self.notes.append(Violation("resumed", None, time.monotonic(), f"not all running: {states}"))

    def repair_the_dead(self) -> None:
        """An agent that exited (a fault exit, or the kill) is restarted held: systemd's Restart=."""
        for slot, process in self.processes.items():
            if process.poll() is not None:
                self.relaunch(slot)

    def inject(self, fault: Fault) -> None:
        kind, slot = fault.kind, fault.slot
        fault.began = time.monotonic()
        if kind == "kill":
            assert slot is not None
            self.signal(slot, signal.SIGKILL)
            self.processes[slot].wait(10)
            time.sleep(2.0)
            self.relaunch(slot)
            time.sleep(FAULT_S - 2.0)
        elif kind == "pause":
            assert slot is not None
            self.signal(slot, signal.SIGSTOP)
            time.sleep(FAULT_S)
            self.signal(slot, signal.SIGCONT)
        elif kind == "cut":
            assert slot is not None
            host = AGENTS[slot][0]
            self.lan.cut(host)
            time.sleep(FAULT_S)
            self.lan.restore(host)
        elif kind == "router":
            self.kill_router()
            time.sleep(FAULT_S)
            self.start_router()
        elif kind == "starve":
            assert slot is not None
            until = fault.began + FAULT_S
            while time.monotonic() < until:
                self.signal(slot, signal.SIGSTOP)
                time.sleep(0.15)
                self.signal(slot, signal.SIGCONT)
                time.sleep(0.05)
        else:  # the simulated world's: a clean restart with the fault scheduled
            assert slot is not None
            self.stop(slot)
            self.relaunch(slot, "--sim-fault", SIM_FAULTS[kind].format(at=SIM_FAULT_AFTER_S))
            self.resume(Fault("restart", slot))
            fired = self._wait_for_sim_fault(slot, timeout=SIM_FAULT_AFTER_S + 20.0)
            fault.began = fired if fired is not None else time.monotonic()
            time.sleep(max(0.0, fault.began + FAULT_S - time.monotonic()))
            if kind in ("overcurrent", "clock"):
                self.stop(slot)
                self.relaunch(slot)
        fault.repaired = time.monotonic()
        self.repair_the_dead()

    def _wait_for_sim_fault(self, slot: int, timeout: float) -> float | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for row in read_rows(self.folder, slot, current_only=True)[-200:]:
                if row.get("sim_faults"):
                    return row["t"]
            time.sleep(0.2)
        return None

    def run(self, rng: random.Random, out=sys.stdout) -> None:
        self.start_router()
        for slot in range(len(AGENTS)):
            self.launch(slot)
        if not self.wait_all_running(60.0):
            raise RuntimeError("the fleet did not start: see the agents' output in " + str(self.folder))
        time.sleep(FREE_S)
        while time.monotonic() + 3 * FAULT_S + FREE_S < self.end:
            kind = rng.choice(FAULT_KINDS)
            slot = None if kind == "router" else rng.randrange(len(AGENTS))
            fault = Fault(kind, slot)
            self.faults.append(fault)
            print(f"{time.monotonic():10.2f}  {kind:12s} {'router' if slot is None else f'robot {slot}'}", file=out)
            out.flush()
            self.inject(fault)
            time.sleep(1.0)
            self.resume(fault)
            time.sleep(FREE_S)


# --- run logs ------------------------------------------------------------------------------


def read_rows(folder: Path, slot: int, current_only: bool = False) -> list[dict]:
    """Every cycle robot ``slot`` logged, over all its runs (the archived ones and the current
    one), in fleet-time order; a row cut short by a kill is skipped."""
    files = [folder / "logs" / f"robot{slot}.jsonl"]
    if not current_only:
        files += sorted((folder / "archive").glob(f"robot{slot}.*.jsonl"))
    rows = []
    for file in files:
        if not file.exists():
            continue
        for line in file.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return sorted(rows, key=lambda row: row["t"])


def last_row(folder: Path, slot: int) -> dict | None:
    """The newest complete row of robot ``slot``'s current run log."""
    file = folder / "logs" / f"robot{slot}.jsonl"
    if not file.exists():
        return None
    with open(file, "rb") as handle:
        handle.seek(0, os.SEEK_END)
        handle.seek(max(0, handle.tell() - 8192))
        lines = handle.read().splitlines()
    for line in reversed(lines):
        try:
            return json.loads(line)
        except json.JSONDecodeError:
            continue
    return None


def speeds(rows: list[dict]) -> list[float]:
    """Each row's body speed [m/s], from the true pose 0.2 s (or more, up to 0.5 s) before it
    (nan: no row there)."""
    times = [row["t"] for row in rows]
    result = []
    for row in rows:
        before = bisect.bisect_right(times, row["t"] - 0.2) - 1
        if before < 0 or times[before] < row["t"] - 0.5:
            result.append(math.nan)
            continue
        dt = row["t"] - times[before]
        result.append(math.dist(row["true"][:2], rows[before]["true"][:2]) / dt)
    return result


def check(folder: Path, faults: list[Fault], contact_m: float, plan_timeout: float) -> list[Violation]:
    """The invariants of the module docstring, over every robot's run logs."""
    found: list[Violation] = []
    logs = {slot: [row for row in read_rows(folder, slot) if row.get("true")] for slot in range(len(AGENTS))}
    speed = {slot: speeds(rows) for slot, rows in logs.items()}
    for slot, rows in logs.items():
        began = -math.inf
        for index, row in enumerate(rows):
            if index == 0 or row["state"] != rows[index - 1]["state"] or row["t"] - rows[index - 1]["t"] > 1.0:
                began = row["t"]
            if row["state"] != "running":
                if row["t"] > began + 0.5 and any(row["wheel_setpoints"]):
                    found.append(
                        Violation("stopped", slot, row["t"], f"{row['state']}: setpoints {row['wheel_setpoints']}")
                    )
                if row["t"] > began + 1.0 and speed[slot][index] > STILL_M_S:
                    found.append(
                        Violation("stopped", slot, row["t"], f"{row['state']}: moving {speed[slot][index]:.3f} m/s")
                    )
            elif slot != 0 and row.get("plan_age", math.inf) > plan_timeout:
                found.append(Violation("fresh", slot, row["t"], f"running on a plan {row.get('plan_age')} s old"))
    for fault in faults:
        if fault.kind == "starve" or math.isnan(fault.repaired):
            continue
        for slot, rows in logs.items():
            for index, row in enumerate(rows):
                if fault.began + HOLD_BOUND_S <= row["t"] <= fault.repaired and speed[slot][index] > STILL_M_S:
                    detail = f"moving {speed[slot][index]:.3f} m/s {row['t'] - fault.began:.1f} s after {fault.kind}"
                    found.append(Violation("held", slot, row["t"], detail))
                    break
        if fault.survived:
            leader = [row for row in logs[0] if fault.resumed <= row["t"] <= fault.resumed + RESUME_S + FREE_S]
            if not leader or math.dist(leader[0]["true"][:2], leader[-1]["true"][:2]) < 0.1:
                found.append(Violation("resumed", 0, fault.resumed, f"the leader did not move after {fault.kind}"))
    slots = sorted(logs)
    for a in slots:
        for b in slots:
            if b <= a:
                continue
            others, j = logs[b], 0
            for row in logs[a]:
                while j + 1 < len(others) and others[j + 1]["t"] <= row["t"]:
                    j += 1
                if not others or abs(others[j]["t"] - row["t"]) > 0.1:
                    continue
                distance = math.dist(row["true"][:2], others[j]["true"][:2])
                if distance < contact_m:
                    found.append(Violation("contact", a, row["t"], f"{distance:.3f} m from robot {b}"))
                    break
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="how long the campaign runs (default 10)")
    parser.add_argument("--seed", type=int, default=None, help="of the faults (default: drawn, and printed)")
    parser.add_argument("--keep", type=Path, help="keep the run logs and the agents' output in this folder")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON document")
    parser.add_argument("--check", type=Path, metavar="FOLDER", help="only check a kept campaign's run logs again")
    args = parser.parse_args(argv)
    if args.check is not None:
        violations = recheck(args.check)
        print("\n".join([f"violations {len(violations)}", *(f"  {violation}" for violation in violations)]))
        return 1 if violations else 0
    try:
        check_available()
    except LanUnavailable as exc:
        print(f"fault_campaign: {exc}", file=sys.stderr)
        return 2
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    result = run_campaign(args.minutes, seed, args.keep, quiet=args.json)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(summary_text(result))
    return 1 if result["violations"] or result["survived"] < result["injected"] else 0


def run_campaign(minutes: float, seed: int, keep: Path | None = None, quiet: bool = False) -> dict:
    """Run the campaign; its figures (see :func:`summary_text`)."""
    with tempfile.TemporaryDirectory(prefix="omni-campaign-") as scratch:
        folder = keep if keep is not None else Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        deployment(folder, router=True)
        fleet = load_fleet_config(folder / "fleet.toml")
        started = time.monotonic()
        with Lan(HOSTS) as lan:
            campaign = Campaign(lan, folder, end=started + minutes * 60.0)
            interrupted = False
            try:
                with open(os.devnull, "w") as silent:
                    campaign.run(random.Random(seed), out=silent if quiet else sys.stdout)
            except KeyboardInterrupt:  # Ctrl-C: the faults so far are checked all the same
                interrupted = True
            finally:
                campaign.close()
        (folder / "faults.json").write_text(json.dumps([dataclasses.asdict(f) for f in campaign.faults], indent=1))
        violations = campaign.notes + check(
            folder, campaign.faults, 2.0 * fleet.limits.robot_radius, fleet.network.plan_timeout
        )
        cycles = sum(len(read_rows(folder, slot)) for slot in range(len(AGENTS)))
        return {
            "seed": seed,
            "interrupted": interrupted,
            "minutes": round((time.monotonic() - started) / 60.0, 2),
            "cycles": cycles,
            "injected": len(campaign.faults),
            "survived": sum(fault.survived for fault in campaign.faults),
            "faults": {kind: sum(f.kind == kind for f in campaign.faults) for kind in FAULT_KINDS},
            "violations": [str(violation) for violation in violations],
        }


def recheck(folder: Path) -> list[Violation]:
    """The invariants over a kept campaign's folder (``--keep``), with its ``faults.json``."""
    faults_file = folder / "faults.json"
    faults = [Fault(**entry) for entry in json.loads(faults_file.read_text())] if faults_file.exists() else []
    fleet = load_fleet_config(folder / "fleet.toml")
    return check(folder, faults, 2.0 * fleet.limits.robot_radius, fleet.network.plan_timeout)


def summary_text(result: dict) -> str:
    kinds = ", ".join(f"{kind} {count}" for kind, count in result["faults"].items())
    lines = [
        f"seed {result['seed']}: {result['minutes']:.1f} min{' (interrupted)' if result['interrupted'] else ''}, "
        f"{result['cycles']} cycles logged",
        f"faults injected {result['injected']} ({kinds}), survived {result['survived']}",
        f"violations {len(result['violations'])}",
        *(f"  {violation}" for violation in result["violations"]),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
