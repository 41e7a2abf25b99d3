"""Plot a formation along its path: reference points, offsets and reference velocities.

    python -m tools.formation_plot [--fleet FLEET.toml | --path P --formation F] [--out formation.png]

Left: the path, each robot's reference trajectory over the schedule and the formation polygon at
several leader arc lengths (by default the paper's Fig. 6 times at u_c = 0.4 m/s). Right: the
offsets p_i, q_i over s_c (eqs. 1-3), and each robot's reference speed u_i and yaw rate ω_i
(eqs. 4-5) over time. Exit codes: 0 written, 2 bad arguments or configuration.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path as FilePath

import numpy as np

from robot_agent.config.formation_file import BUILTIN_FORMATIONS, read_formation_file
from robot_agent.config.path_file import read_path_file
from robot_agent.config.robot import BUILTIN_PATHS, load_fleet_config
from robot_agent.config.toml_reader import ConfigError
from robot_agent.entry_point import guarded
from robot_agent.geometry import LEADER, Formation, FormationError, Path, SafetyLimits, follower_reference
from robot_agent.version import add_version_option

PAPER_SNAPSHOT_TIMES_S = (0.0, 15.4, 23.1, 39.5)
"""The times of the paper's Fig. 6 snapshots [s]."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m tools.formation_plot",
        description="Plot a formation along its path (reference points, offsets, velocities).",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--fleet", type=FilePath, help="fleet TOML file (path, formation, safety)")
    source.add_argument(
        "--path",
        default="lemniscate",
        help=f"built-in path ({', '.join(BUILTIN_PATHS)}) or a .csv/.toml path file (default: lemniscate)",
    )
    parser.add_argument(
        "--formation",
        default="paper",
        help=f"built-in formation ({', '.join(BUILTIN_FORMATIONS)}) or a TOML file (default: paper)",
    )
    parser.add_argument("--speed", type=float, default=0.4, help="leader reference speed u_c [m/s] (default 0.4)")
    parser.add_argument(
        "--at",
        type=str,
        default=None,
        help="comma-separated times [s] of the formation snapshots (default: Fig. 6's 0,15.4,23.1,39.5)",
    )
    parser.add_argument("--out", type=FilePath, default=FilePath("formation.png"), help="PNG to write")
    add_version_option(parser)
    return parser


def _load(args: argparse.Namespace) -> tuple[Path, Formation]:
    if args.fleet is not None:
        fleet = load_fleet_config(args.fleet)
        return fleet.path, fleet.formation
    path_file = BUILTIN_PATHS.get(args.path, FilePath(args.path))
    path = read_path_file(path_file)
    formation_file = BUILTIN_FORMATIONS.get(args.formation, FilePath(args.formation))
    return path, read_formation_file(formation_file, path, SafetyLimits())


def plot(path: Path, formation: Formation, speed: float, times: list[float], out: FilePath) -> None:
    """Draw the figure described in the module docstring into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robots = [LEADER, *formation.followers]
    names = {LEADER: "L", **{f: f"F{f}" for f in formation.followers}}
    colors = {robot: f"C{index}" for index, robot in enumerate(robots)}
    duration = max(max(times), (formation.schedule_end + 2.0) / speed)
    t = np.linspace(0.0, duration, 2000)
    s_c = speed * t
    refs = {robot: follower_reference(path, formation, robot, s_c, speed) for robot in robots}

    fig = plt.figure(figsize=(13, 7), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=[1.35, 1])
    ax = fig.add_subplot(grid[:, 0])
    ring = path.sample(0.01)
    ax.plot(ring.x, ring.y, color="0.75", lw=4, label="path", zorder=0)
    for robot in robots:
        ax.plot(refs[robot].x, refs[robot].y, color=colors[robot], lw=1, label=f"{names[robot]} reference")
    for index, time in enumerate(times):
        snap = {robot: follower_reference(path, formation, robot, speed * time, speed) for robot in robots}
        xs = [snap[robot].pose()[0] for robot in robots] + [snap[LEADER].pose()[0]]
        ys = [snap[robot].pose()[1] for robot in robots] + [snap[LEADER].pose()[1]]
        ax.plot(xs, ys, color="k", lw=2.0 if index % 2 else 0.8)
        for robot in robots:
            x, y, theta = snap[robot].pose()
            ax.plot(x, y, "o", color=colors[robot], ms=6)
            ax.arrow(
                x,
                y,
                0.25 * math.cos(theta),
                0.25 * math.sin(theta),
                color=colors[robot],
                width=0.01,
                length_includes_head=True,
            )
        ax.annotate(f"t={time:g} s", (snap[LEADER].x, snap[LEADER].y), textcoords="offset points", xytext=(6, 6))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"formation {formation.name!r} on {path.name} at u_c = {speed:g} m/s")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)

    ax_offsets = fig.add_subplot(grid[0, 1])
    ax_speed = fig.add_subplot(grid[1, 1], sharex=ax_offsets)
    ax_rate = fig.add_subplot(grid[2, 1], sharex=ax_offsets)
    for robot in robots:
        if robot != LEADER:
            ax_offsets.plot(t, refs[robot].p, color=colors[robot], label=f"p{robot}")
            ax_offsets.plot(t, refs[robot].q, "--", color=colors[robot], label=f"q{robot}")
        ax_speed.plot(t, refs[robot].u, color=colors[robot], label=names[robot])
        ax_rate.plot(t, refs[robot].omega, color=colors[robot], label=names[robot])
    for axis, label in ((ax_offsets, "offset [m]"), (ax_speed, "u_i [m/s] (eq. 4)"), (ax_rate, "ω_i [rad/s] (eq. 5)")):
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8, ncol=3)
    ax_rate.set_xlabel("t [s]")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


@guarded("python -m tools.formation_plot")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        times = list(PAPER_SNAPSHOT_TIMES_S) if args.at is None else [float(v) for v in args.at.split(",")]
    except ValueError:
        print(f"error: --at: expected comma-separated numbers, got {args.at!r}", file=sys.stderr)
        return 2
    if not args.speed > 0.0 or any(not time >= 0.0 for time in times):
        print("error: --speed must be > 0 and --at times >= 0", file=sys.stderr)
        return 2
    try:
        path, formation = _load(args)
    except (ConfigError, FormationError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    plot(path, formation, args.speed, times, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
