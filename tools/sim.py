"""``omni-sim``: the paper's three-robot experiment on simulated hardware, with figures and a summary.

    omni-sim [--duration 45] [--out DIR] [--seed N] [--clock-offset S]

Starts one ``omni-agent --sim`` process per robot (the leader first, as the fleet's time
master) on a free loopback port with multicast off, each with its own process group; the
followers' clocks get offsets and drift injected. It waits for them, shows a progress bar,
stops them all at the end or on Ctrl-C (nothing is left running, even when an agent crashes),
and writes into ``--out`` (default ``runs/<timestamp>/``):

* ``fig6_snapshots.png``: the path, the true trajectories and the formation at t = 0, 15.4,
  23.1 and 39.5 s (the paper's Fig. 6);
* ``fig7_pose_errors.png``: each robot's x_e, y_e, θ_e over time (Fig. 7);
* ``fig8_velocities.png``: each robot's commanded u, v, ω against its reference (Fig. 8);
* ``logs/``: each agent's log and JSON-lines run log; ``config/``: the files they ran with;
* ``summary.json`` (keys documented in the README).

Exit code 0 when every agent stopped cleanly (exit 0), 1 naming the agents that did not.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path as FilePath

import numpy as np

from robot_agent.geometry import LEADER, Formation, Path, follower_reference

EXAMPLES = FilePath(__file__).resolve().parent.parent / "examples"
SNAPSHOTS_S = (0.0, 15.4, 23.1, 39.5)
SETTLE_S = 5.0  # errors are taken after this
SPEED = 0.4


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


# Several robots share this machine's CPU, which real robots do not: a host heartbeat can be a
# few hundred milliseconds late without anything being wrong, so the simulated drives wait 1 s.
SIM_HEARTBEAT_TIMEOUT_MS = 1000


def edit(text: str, old: str, new: str) -> str:
    """``text`` with ``old`` replaced once; an error if the example file no longer has ``old``."""
    if old not in text:
        raise RuntimeError(f"examples/robot.toml no longer contains {old!r}; update tools/sim.py")
    return text.replace(old, new, 1)


def robot_file_text(robot: int, port: int) -> str:
    """``examples/robot.toml`` made into robot ``robot``'s file for a fleet on this one machine.

    The leader (robot 0) listens on ``tcp/127.0.0.1:port`` and a follower connects to it
    (loopback only, multicast stays off); Table I weights by role; the simulated drives wait
    ``SIM_HEARTBEAT_TIMEOUT_MS`` for the host's heartbeat. The fleet file beside it is the example's.
    """
    table_i = "leader" if robot == LEADER else f"follower{robot}"
    listen = [f"tcp/127.0.0.1:{port}"] if robot == LEADER else []
    connect = [] if robot == LEADER else [f"tcp/127.0.0.1:{port}"]
    text = edit((EXAMPLES / "robot.toml").read_text(), "id = 1", f"id = {robot}")
    text = edit(text, 'name = "omni-1"', f'name = "omni-{robot}"')
    text = edit(text, 'table_i = "follower1"', f'table_i = "{table_i}"')
    text = edit(text, "heartbeat_timeout_ms = 250", f"heartbeat_timeout_ms = {SIM_HEARTBEAT_TIMEOUT_MS}")
    text = edit(text, 'listen = ["tcp/127.0.0.1:7448"]', f"listen = {json.dumps(listen)}")
    return edit(text, 'connect = ["tcp/127.0.0.1:7447"]', f"connect = {json.dumps(connect)}")


def write_configs(folder: FilePath, followers: list[int]) -> dict[int, FilePath]:
    """A fleet file and one robot file per robot: the leader listens on a free loopback port."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "fleet.toml").write_text((EXAMPLES / "fleet.toml").read_text())
    port = free_port()
    files = {}
    for robot in [LEADER, *followers]:
        files[robot] = folder / f"robot{robot}.toml"
        files[robot].write_text(robot_file_text(robot, port))
    return files


def start_pose(path: Path, formation: Formation, robot: int, rng: np.random.Generator) -> str:
    """Near the robot's formation place at s_c = 0, but off it (as in the paper)."""
    reference = follower_reference(path, formation, robot, 0.0, 0.0)
    dx, dy = rng.uniform(-0.12, 0.12, 2)
    dtheta = rng.uniform(-0.25, 0.25)
    return f"{reference.x + dx:.4f},{reference.y + dy:.4f},{reference.theta + dtheta:.4f}"


def run_agents(args, out: FilePath) -> dict[int, int]:
    """Start, watch and stop the agents; their exit codes by robot id."""
    path, formation = Path.lemniscate(), Formation.paper()
    followers = formation.followers
    files = write_configs(out / "config", followers)
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    processes: dict[int, subprocess.Popen] = {}
    outputs = {}
    try:
        for index, robot in enumerate([LEADER, *followers]):
            role = "leader" if robot == LEADER else "follower"
            command = [sys.executable, "-m", "robot_agent.cli", "--role", role, "--id", str(robot),
                       "--config", str(files[robot]), "--sim", "--log-dir", str(logs),
                       "--start-pose", start_pose(path, formation, robot, rng)]  # fmt: skip
            if robot == LEADER:
                command += ["--duration", str(args.duration + 3.0)]
            else:
                offset = args.clock_offset * (1 if index % 2 else -1)
                command += [
                    "--duration",
                    str(args.duration),
                    "--clock-offset",
                    str(offset),
                    "--clock-drift",
                    str(100e-6 * (1 if index % 2 else -1)),
                ]
                if args.loss or args.latency:
                    command += ["--plan-loss", str(args.loss), "--plan-latency", str(args.latency)]
            outputs[robot] = open(logs / f"robot{robot}.log", "w")  # noqa: SIM115
            processes[robot] = subprocess.Popen(
                command, stdout=outputs[robot], stderr=subprocess.STDOUT, start_new_session=True
            )
            if robot == LEADER:
                time.sleep(1.5)  # the time master first
        started = time.monotonic()
        total = args.duration + 3.0
        shown = -math.inf
        while any(process.poll() is None for process in processes.values()):
            elapsed = time.monotonic() - started
            if args.kill_leader_at is not None and elapsed >= args.kill_leader_at and processes[LEADER].poll() is None:
                os.killpg(processes[LEADER].pid, signal.SIGKILL)  # fault injection: the leader dies
                print(f"\nomni-sim: killed the leader at {elapsed:.1f} s (--kill-leader-at)", file=sys.stderr)
            if sys.stdout.isatty():
                bar = "#" * int(40 * min(1.0, elapsed / total))
                sys.stdout.write(f"\romni-sim [{bar:<40s}] {elapsed:5.1f} / {total:.0f} s")
                sys.stdout.flush()
            elif elapsed - shown >= 10.0:
                shown = elapsed
                print(f"omni-sim: {elapsed:5.1f} / {total:.0f} s", flush=True)
            if elapsed > total + 30.0:
                print("\nomni-sim: agents did not stop in time; stopping them", file=sys.stderr)
                break
            time.sleep(0.5)
        print()
    except KeyboardInterrupt:
        print("\nomni-sim: interrupted; stopping the agents", file=sys.stderr)
    finally:
        for process in processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        deadline = time.monotonic() + 10.0
        for process in processes.values():
            try:
                process.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(5)
        for stream in outputs.values():
            stream.close()
    return {robot: process.returncode for robot, process in processes.items()}


# -- analysis ----------------------------------------------------------------------------------
def load(logs: FilePath, robot: int) -> list[dict]:
    file = logs / f"robot{robot}.jsonl"
    if not file.exists():
        return []
    return [json.loads(line) for line in file.read_text().splitlines() if line.strip()]


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def plan_counts(rows: list[dict], leader: list[dict]) -> tuple[int, int]:
    """(plans received, plans lost) of a follower, counted over the time it was listening.

    The leader logs how many plans it has published, a follower how many it has received; both
    stamp rows with fleet time (the follower's clock is synchronized to the leader's), so the
    leader's count over the follower's listening window is what the follower should have
    received (give or take one in flight).
    For the leader itself: (plans published, 0).
    """
    if rows is leader:
        return int(max((row.get("plans", 0) for row in leader), default=0)), 0
    heard = [row for row in rows if row.get("plans", 0) > 0]
    if not heard:
        return 0, int(max((row.get("plans", 0) for row in leader), default=0))
    first, last = heard[0], heard[-1]
    received = last["plans"] - first["plans"] + 1
    published = [row["plans"] for row in leader if "plans" in row and first["t"] <= row["t"] <= last["t"]]
    expected = published[-1] - published[0] + 1 if published else received
    return int(received), int(max(0, expected - received))


def analyse(out: FilePath, codes: dict[int, int], duration: float, wall: float) -> dict:
    path, formation = Path.lemniscate(), Formation.paper()
    logs = out / "logs"
    data = {robot: load(logs, robot) for robot in codes}
    leader = data[LEADER]
    if not leader:
        return {"scenario": "paper", "duration_s": duration, "wall_s": wall, "error": "no leader log", "robots": []}
    t0 = leader[0]["t"]
    # The leader's true arc length over time (local projection, continuous over laps).
    s_true, s = [], 0.0
    for row in leader:
        s = path.project(row["true"][:2], s, 0.5).s
        s_true.append(s)
    leader_t = np.array([row["t"] for row in leader])
    s_true = np.array(s_true)
    summary_robots, formation_errors = [], []
    positions = {}
    for robot, rows in data.items():
        if not rows:
            summary_robots.append(
                {"id": robot, "role": "leader" if robot == LEADER else "follower", "exit_code": codes[robot]}
            )
            continue
        t = np.array([row["t"] for row in rows])
        true = np.array([row["true"] for row in rows])
        estimate = np.array([row["estimate"] for row in rows])
        positions[robot] = (t, true)
        settled = (t - t0) > SETTLE_S
        localization = np.hypot(*(true[:, :2] - estimate[:, :2]).T)
        heading_loc = np.abs(wrap(true[:, 2] - estimate[:, 2]))
        if robot == LEADER:
            frame = path.frame(s_true)
            tracking = np.hypot(true[:, 0] - frame.x, true[:, 1] - frame.y)
            heading = np.abs(wrap(true[:, 2] - frame.theta))
        else:
            s_c = np.interp(t, leader_t, s_true)
            reference = follower_reference(path, formation, robot, s_c, SPEED)
            formation_error = np.hypot(true[:, 0] - reference.x, true[:, 1] - reference.y)
            formation_errors.append(formation_error[settled])
            planned = np.array([row.get("reference", [np.nan] * 3) for row in rows])
            tracking = np.hypot(true[:, 0] - planned[:, 0], true[:, 1] - planned[:, 1])
            heading = np.abs(wrap(true[:, 2] - planned[:, 2]))
        solve = np.array([row["solve_ms"] for row in rows if row["solve_ms"] > 0] or [np.nan])
        cycle = np.array([row["cycle_ms"] for row in rows])
        overruns = int(sum(1 for row in rows if row["cycle_ms"] > row["dt"] * 1e3))
        plans, lost = plan_counts(rows, leader)
        clock = np.array([abs(row.get("clock_error_ms", 0.0)) for row in rows])

        def rms(values):
            values = values[np.isfinite(values)]
            return float(np.sqrt(np.mean(values**2))) if values.size else math.nan

        summary_robots.append(
            {
                "id": robot,
                "role": "leader" if robot == LEADER else "follower",
                "exit_code": codes[robot],
                "tracking_error_rms_m": rms(tracking[settled]),
                "tracking_error_max_m": float(np.nanmax(tracking[settled])) if settled.any() else math.nan,
                "heading_error_rms_rad": rms(heading[settled]),
                "localization_error_rms_m": rms(localization[settled]),
                "localization_heading_error_rms_rad": rms(heading_loc[settled]),
                "solve_ms_median": float(np.nanmedian(solve)),
                "solve_ms_p95": float(np.nanpercentile(solve, 95)),
                "cycle_ms_median": float(np.median(cycle)),
                "cycle_ms_p95": float(np.percentile(cycle, 95)),
                "overruns": overruns,
                "plans_received": plans,
                "plans_lost": lost,
                "clock_offset_error_ms": float(np.median(clock[settled])) if settled.any() else math.nan,
            }
        )
    errors = np.concatenate(formation_errors) if formation_errors else np.array([math.nan])
    # Closest approach of any two robots (true positions, on the leader's time grid).
    grid = leader_t[(leader_t - t0) > 1.0]
    closest = math.inf
    robots = sorted(positions)
    for i, a in enumerate(robots):
        for b in robots[i + 1 :]:
            ta, pa = positions[a]
            tb, pb = positions[b]
            common = grid[(grid >= max(ta[0], tb[0])) & (grid <= min(ta[-1], tb[-1]))]
            if common.size:
                dx = np.interp(common, ta, pa[:, 0]) - np.interp(common, tb, pb[:, 0])
                dy = np.interp(common, ta, pa[:, 1]) - np.interp(common, tb, pb[:, 1])
                closest = min(closest, float(np.min(np.hypot(dx, dy))))
    settled = (leader_t - t0) > SETTLE_S
    speed = (
        float((s_true[settled][-1] - s_true[settled][0]) / (leader_t[settled][-1] - leader_t[settled][0]))
        if settled.sum() > 2
        else math.nan
    )
    return {
        "scenario": "paper",
        "duration_s": duration,
        "wall_s": wall,
        "formation_error_rms_m": float(np.sqrt(np.nanmean(errors**2))),
        "formation_error_max_m": float(np.nanmax(errors)),
        "min_robot_distance_m": closest,
        "leader_speed_mean_mps": speed,
        "robots": summary_robots,
    }


def figures(out: FilePath) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path, formation = Path.lemniscate(), Formation.paper()
    logs = out / "logs"
    robots = [LEADER, *formation.followers]
    data = {robot: load(logs, robot) for robot in robots}
    if not data[LEADER]:
        return
    t0 = data[LEADER][0]["t"]
    names = {LEADER: "L", **{f: f"F{f}" for f in formation.followers}}
    # Fig. 6
    fig, ax = plt.subplots(figsize=(9, 5.5), layout="constrained")
    ring = path.sample(0.01)
    ax.plot(ring.x, ring.y, color="0.8", lw=5, zorder=0, label="path")
    for index, robot in enumerate(robots):
        rows = data[robot]
        if not rows:
            continue
        true = np.array([row["true"] for row in rows])
        ax.plot(true[:, 0], true[:, 1], color=f"C{index}", lw=1, label=f"{names[robot]} (true)")
        ax.plot(true[0, 0], true[0, 1], "x", color=f"C{index}", ms=8)
    for number, moment in enumerate(SNAPSHOTS_S):
        corners = []
        for robot in robots:
            rows = data[robot]
            if rows:
                t = np.array([row["t"] for row in rows]) - t0
                if t[0] <= moment <= t[-1]:
                    true = np.array([row["true"] for row in rows])
                    corners.append((np.interp(moment, t, true[:, 0]), np.interp(moment, t, true[:, 1])))
        if len(corners) >= 2:
            xs, ys = zip(*[*corners, corners[0]], strict=True)
            ax.plot(xs, ys, "k-", lw=2.0 if number % 2 else 0.8)
            ax.annotate(f"{moment:g} s", corners[0], textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Fig. 6: formation snapshots (true poses)")
    ax.legend(fontsize=8, loc="upper right")
    fig.savefig(out / "fig6_snapshots.png", dpi=100)
    plt.close(fig)
    # Figs. 7 and 8
    for name, keys, labels, title in (
        ("fig7_pose_errors.png", "errors", ("x_e [m]", "y_e [m]", "θ_e [rad]"), "Fig. 7: pose errors"),
        ("fig8_velocities.png", "command", ("u [m/s]", "v [m/s]", "ω [rad/s]"), "Fig. 8: velocities and references"),
    ):
        fig, axes = plt.subplots(3, len(robots), figsize=(12, 7), sharex=True, layout="constrained", squeeze=False)
        for column, robot in enumerate(robots):
            rows = [row for row in data[robot] if keys in row]
            if not rows:
                continue
            t = np.array([row["t"] for row in rows]) - t0
            values = np.array([row[keys] for row in rows])
            for line in range(3):
                axis = axes[line][column]
                axis.plot(t, values[:, line], lw=0.8, label="measured" if keys == "command" else None)
                if keys == "command":
                    reference = np.array([row["reference_velocity"] for row in rows])
                    if line == 0:
                        axis.plot(t, reference[:, 0], "--", lw=0.8, label="reference u_r")
                    if line == 2:
                        axis.plot(t, reference[:, 1], "--", lw=0.8, label="reference ω_r")
                    axis.legend(fontsize=7)
                axis.set_ylabel(labels[line])
                axis.grid(alpha=0.3)
            axes[0][column].set_title(names[robot])
            axes[-1][column].set_xlabel("t [s]")
        fig.suptitle(title)
        fig.savefig(out / name, dpi=100)
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="omni-sim", description="The paper's three-robot experiment on simulated hardware."
    )
    parser.add_argument("--duration", type=float, default=45.0, help="simulated (= real) seconds (default 45)")
    parser.add_argument("--out", type=FilePath, help="results folder (default runs/<timestamp>)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start poses")
    parser.add_argument("--clock-offset", type=float, default=0.3, help="followers' injected clock offsets ±S [s]")
    parser.add_argument("--loss", type=float, default=0.0, metavar="P", help="followers drop leader plans with prob. P")
    parser.add_argument("--latency", type=float, default=0.0, metavar="MS", help="leader plans arrive MS ms late")
    parser.add_argument(
        "--kill-leader-at", type=float, metavar="S", help="fault injection: SIGKILL the leader after S seconds"
    )
    args = parser.parse_args(argv)
    if not args.duration > 0:
        print("omni-sim: --duration must be > 0 s", file=sys.stderr)
        return 2
    if not 0.0 <= args.loss < 1.0 or not 0.0 <= args.latency <= 5000.0:
        print("omni-sim: --loss is in [0, 1) and --latency in [0, 5000] ms", file=sys.stderr)
        return 2
    out = args.out or FilePath("runs") / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    codes = run_agents(args, out)
    wall = time.monotonic() - started
    summary = analyse(out, codes, args.duration, wall)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    figures(out)
    failed = [robot for robot, code in codes.items() if code != 0]
    print(f"results in {out}/ (summary.json, fig6_snapshots.png, fig7_pose_errors.png, fig8_velocities.png, logs/)")
    if "formation_error_rms_m" in summary:
        rms, worst = summary["formation_error_rms_m"] * 100, summary["formation_error_max_m"] * 100
        print(
            f"formation error RMS {rms:.1f} cm (max {worst:.1f} cm), "
            f"closest robots {summary['min_robot_distance_m']:.2f} m, "
            f"leader speed {summary['leader_speed_mean_mps']:.3f} m/s"
        )
    if failed:
        exits = [codes[robot] for robot in failed]
        print(
            f"omni-sim: agents {failed} did not stop cleanly (exit codes {exits}); see {out / 'logs'}", file=sys.stderr
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
