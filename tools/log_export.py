"""``omni-log``: a run's logs as one file a viewer reads, MCAP for Foxglove (:mod:`tools.mcap_log`)
or a ROS 2 bag (:mod:`tools.rosbag_log`).

It takes an omni-sim results folder (``runs/<timestamp>/``: its ``logs/`` and its fleet file in
``config/``) or a folder of run logs (a robot's ``/var/log/omniformation``, or several robots'
copied together). In a log folder, ``robotN.jsonl`` is each robot's newest run and
``robotN.<end time>.jsonl`` the runs before it, kept when the agent started again (after a crash
too: robot_agent.runtime.run_log). ``--list`` shows them; ``--run`` picks one by its end time
(the newest by default). A last line cut short (the crash came while it was written) is left
out, saying so; any other line that is not a row is an error.

Examples::

    omni-log runs/20261224-101500                     # run.mcap beside the results
    omni-log /var/log/omniformation --fleet /etc/omniformation/fleet.toml --format rosbag2
    omni-log logs --list
    omni-log logs --run 20261224T050000Z --out crashed.mcap
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path as FilePath

from robot_agent.command_line import new_parser
from robot_agent.entry_point import guarded
from robot_agent.version import add_version_option
from tools.mcap_log import path_poses, write_run

FORMATS = ("mcap", "rosbag2")
NEWEST = "newest"
_LOG = re.compile(r"^robot(\d+)(?:\.(\d{8}T\d{6}Z(?:-\d+)?))?\.jsonl$")


class LogError(Exception):
    """A folder or a log that cannot be converted, in one line."""


@dataclass(frozen=True)
class Run:
    """One run in a log folder: ``name`` (:data:`NEWEST`, or its end time) and each robot's file."""

    name: str
    files: dict[int, FilePath]


def runs_in(folder: FilePath) -> list[Run]:
    """The runs of ``folder``'s run logs: the newest first, then the kept ones, newest first."""
    by_name: dict[str, dict[int, FilePath]] = {}
    for file in folder.iterdir():
        match = _LOG.match(file.name)
        if match and file.is_file():
            by_name.setdefault(match[2] or NEWEST, {})[int(match[1])] = file
    names = sorted((name for name in by_name if name != NEWEST), reverse=True)
    return [Run(name, dict(sorted(by_name[name].items()))) for name in ([NEWEST] if NEWEST in by_name else []) + names]


def read_rows(file: FilePath, warn) -> list[dict]:
    """A run log's rows; a cut last line is left out (``warn`` says so)."""
    try:
        lines = file.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{file}: {exc}") from None
    rows = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            if number == len(lines):
                warn(f"{file}: its last line is cut short (the run ended in a crash): left out")
                continue
            raise LogError(f"{file}:{number}: not a JSON row") from None
        if not isinstance(row, dict) or not isinstance(row.get("t"), int | float):
            raise LogError(f"{file}:{number}: not a run-log row (no time t)")
        rows.append(row)
    return rows


def _folders(target: FilePath, fleet: FilePath | None) -> tuple[FilePath, FilePath | None, FilePath]:
    """(the log folder, the fleet file or None, where the output goes by default)."""
    if not target.is_dir():
        raise LogError(f"{target}: no such folder")
    if (target / "logs").is_dir():  # an omni-sim results folder
        default_fleet = target / "config" / "fleet.toml"
        return target / "logs", fleet or (default_fleet if default_fleet.is_file() else None), target
    return target, fleet, target


def export(args: argparse.Namespace, warn) -> str:
    logs, fleet, home = _folders(args.target, args.fleet)
    runs = runs_in(logs)
    if not runs:
        raise LogError(f"{logs}: no robotN.jsonl run logs")
    if args.list:
        return "\n".join(f"{run.name}: robots {', '.join(map(str, run.files))}" for run in runs)
    chosen = next((run for run in runs if run.name == args.run), None)
    if chosen is None:
        raise LogError(f"{logs}: no run {args.run!r}; there are: {', '.join(run.name for run in runs)}")
    rows_by_robot = {robot: rows for robot, file in chosen.files.items() if (rows := read_rows(file, warn))}
    if not rows_by_robot:
        raise LogError(f"{logs}: run {chosen.name}'s logs have no rows")
    poses = []
    if fleet is not None:
        from robot_agent.config.robot import load_fleet_config
        from robot_agent.config.toml_reader import ConfigError

        try:
            poses = path_poses(load_fleet_config(fleet).path)
        except ConfigError as exc:
            raise LogError(str(exc)) from None
    t0 = min(rows[0]["t"] for rows in rows_by_robot.values())
    t1 = max(rows[-1]["t"] for rows in rows_by_robot.values())
    newest = max(chosen.files[robot].stat().st_mtime for robot in rows_by_robot)
    wall0 = newest - (t1 - t0)  # the last line was written last
    suffix = "" if chosen.name == NEWEST else f".{chosen.name}"
    if args.format == "mcap":
        out = args.out or home / f"run{suffix}.mcap"
        count = write_run(out, rows_by_robot, poses, t0, wall0)
    else:
        from tools.rosbag_log import write_rosbag

        out = args.out or home / f"rosbag2{suffix}"
        if out.exists():
            raise LogError(f"{out} exists: a bag is a new folder (remove it, or give --out)")
        count = write_rosbag(out, rows_by_robot, poses, t0, wall0)
    return f"{out}: {count} messages from robots {', '.join(map(str, rows_by_robot))} (run {chosen.name})"


def build_parser(prog: str = "omni-log") -> argparse.ArgumentParser:
    parser = new_parser(
        prog,
        "A run's logs as one MCAP file (Foxglove) or a ROS 2 bag (rosbag2, MCAP storage).",
        f"{prog} runs/20261224-101500",
        f"{prog} /var/log/omniformation --fleet /etc/omniformation/fleet.toml --format rosbag2",
        f"{prog} /var/log/omniformation --list",
    )
    parser.add_argument("target", type=FilePath, metavar="RUN_DIR_OR_LOG_DIR", help="omni-sim's results or run logs")
    parser.add_argument("--format", choices=FORMATS, default="mcap", help="what to write")
    parser.add_argument("--out", type=FilePath, help="the file or bag folder (default: run.mcap or rosbag2/ there)")
    parser.add_argument(
        "--fleet", type=FilePath, help="a fleet file, to add its path (default: a results folder's own)"
    )
    parser.add_argument("--run", default=NEWEST, help="which run: newest, or a kept run's end time (--list shows them)")
    parser.add_argument("--list", action="store_true", help="list the runs in the folder, and write nothing")
    add_version_option(parser)
    return parser


@guarded("omni-log")
def main(argv: list[str] | None = None, prog: str = "omni-log") -> int:
    args = build_parser(prog).parse_args(argv)

    def warn(text: str) -> None:
        print(f"{prog}: {text}", file=sys.stderr)

    try:
        print(export(args, warn))
    except LogError as exc:
        warn(str(exc))
        return 2
    except BrokenPipeError:
        raise  # its reader has gone (robot_agent.entry_point)
    except OSError as exc:
        warn(f"{exc.filename or ''}: {exc.strerror or exc}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
