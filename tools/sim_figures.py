"""omni-sim's figures: the paper's Figs. 6, 7 and 8 from the agents' run logs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FilePath

import numpy as np

from robot_agent.geometry import LEADER
from tools.scenario import Scenario
from tools.sim_analysis import WHOLE, Window, load, start_time


def convex_hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The convex hull of ``points``, counter-clockwise (Andrew's monotone chain)."""
    ordered = sorted(set(points))
    if len(ordered) <= 2:
        return ordered

    def half(sequence):
        chain: list[tuple[float, float]] = []
        for p in sequence:
            while len(chain) >= 2:
                (ax, ay), (bx, by) = chain[-2], chain[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 0:
                    break
                chain.pop()
            chain.append(p)
        return chain[:-1]

    return half(ordered) + half(reversed(ordered))


FORMATS = ("png", "svg", "pdf")  # what --format may ask for
FIGURES = ("fig6_snapshots", "fig7_pose_errors", "fig8_velocities")  # the files' names, without suffix


def figures(
    out: FilePath,
    scenario: Scenario,
    formats: Sequence[str] = ("png",),
    window: Window = WHOLE,
) -> None:
    """Figs. 6, 7 and 8 of the run in ``window`` (fleet time [s]) into ``out``, each in every
    one of ``formats`` (of :data:`FORMATS`).
    Figs. 7 and 8 have one y-scale per row, across the robots, and the formation changes shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = scenario.fleet.path
    logs = out / "logs"
    robots = list(scenario.robots)
    data = {robot: load(logs, robot, window) for robot in robots}
    if not data[LEADER]:
        return
    t0 = start_time(data[LEADER])
    data = {robot: [row for row in rows if row["t"] >= t0 - 0.05] for robot, rows in data.items()}
    names = {LEADER: "L", **{f: f"F{f}" for f in scenario.followers}}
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
    for number, moment in enumerate(scenario.snapshot_times):
        corners = []
        for robot in robots:
            rows = data[robot]
            if rows:
                t = np.array([row["t"] for row in rows]) - t0
                if t[0] <= moment <= t[-1]:
                    true = np.array([row["true"] for row in rows])
                    corners.append((np.interp(moment, t, true[:, 0]), np.interp(moment, t, true[:, 1])))
        if len(corners) >= 2:
            outline = convex_hull(corners)  # the formation's outline; every robot gets a dot
            xs, ys = zip(*[*outline, outline[0]], strict=True)
            ax.plot(xs, ys, "k-", lw=2.0 if number % 2 else 0.8)
            ax.plot(*zip(*corners, strict=True), "k.", ms=6)
            ax.annotate(f"{moment:g} s", outline[0], textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Fig. 6: formation snapshots (true poses)")
    ax.legend(fontsize=8, loc="upper right")
    _save(fig, out / FIGURES[0], formats)
    plt.close(fig)
    # Figs. 7 and 8
    for name, keys, labels, title in (
        (FIGURES[1], "errors", ("x_e [m]", "y_e [m]", "θ_e [rad]"), "Fig. 7: pose errors"),
        (FIGURES[2], "command", ("u [m/s]", "v [m/s]", "ω [rad/s]"), "Fig. 8: velocities and references"),
    ):
        fig, axes = plt.subplots(
            3,
            len(robots),
            figsize=(3 + 3 * len(robots), 7),
            sharex=True,
            sharey="row",
            layout="constrained",
            squeeze=False,
        )
        for axis in axes.flat:
            for begin, end in scenario.formation_changes_s:
                axis.axvspan(begin, end, color="0.92", zorder=0)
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
        fig.suptitle(title + (" (shaded: formation changes)" if scenario.formation_changes_s else ""))
        _save(fig, out / name, formats)
        plt.close(fig)


def _save(fig, stem: FilePath, formats: Sequence[str]) -> None:
    for suffix in formats:
        fig.savefig(stem.with_suffix("." + suffix), dpi=100)
