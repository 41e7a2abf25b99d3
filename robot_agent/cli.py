"""``omni-agent``: the process that runs on each robot (one per robot, started by systemd).

    omni-agent --config ROBOT.toml [--role leader|follower] [--robot ID] [--sim | --hil] [--log-dir DIR]
               [--duration S] [--start-pose X,Y,THETA] [--clock-offset S] [--clock-drift FRACTION]
               [--sim-fault KIND@S:NODE] [--plan-loss P] [--plan-latency MS]
               [--camera /dev/videoN] [--start-stopped | --start-running] [--state-dir DIR]
               [--lock-memory] [--check]

The robot is the robot file's ``[robot] id`` (0 leads, 1.. are the formation's follower slots);
its role follows from it. ``--robot`` and ``--role`` may repeat them; on hardware a ``--robot`` other
than the file's is refused (one robot, one number). Only ``--sim`` runs one file as another robot.

On hardware (and with ``--hil``) the robot comes up held, "waiting for the start command", until
an operator's ``omni-fleet start`` (or resume); ``--sim`` starts running unless ``--start-stopped``.

``--check`` validates the arguments and the configuration, prints what would run and exits
without touching hardware or network.

Exit codes: 0 after a clean stop (SIGTERM/SIGINT, or --duration), 2 for bad arguments or
configuration (one line naming the file and key), 1 for a fault that stopped the robot (one
line saying which). Logs go to stdout, one line per event (journald picks them up).

A loop that hangs is ended by systemd's watchdog with SIGABRT; the agent then writes every
thread's stack to standard error (the journal: where the loop was) before it dies of it.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import logging
import math
import os
import signal
import sys
import threading
from pathlib import Path as FilePath

from comms.messages import ROLE_NAMES, role_of
from robot_agent.command_line import comma_list, current_spellings, new_parser
from robot_agent.completion import parse_command_line
from robot_agent.config.toml_reader import ConfigError
from robot_agent.entry_point import guarded
from robot_agent.negative_values import join_negative_values, pose_argument
from robot_agent.runtime.log_setup import configure_logging
from robot_agent.version import add_version_option

# The agent's matrices are small, and a multi-threaded BLAS only adds threads that spin between
# calls (OpenBLAS busy-waits: about one whole core per agent, measured). This must happen before
# numpy is first imported, which is why it sits here, in the entry point, and nowhere else.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")


def _fault(text: str) -> tuple[float, str, float]:
    """(seconds, kind, the drive's node id, the camera's or plans' outage [s], the clock's step [s]
    or the battery's open-circuit voltage [V])."""
    try:
        kind, rest = text.split("@")
        seconds, node = rest.split(":")
        if kind not in ("overcurrent", "silence", "camera", "plans", "clock", "supply"):
            raise ValueError
        value = float(node) if kind in ("camera", "plans", "clock", "supply") else int(node)
        if not (math.isfinite(float(seconds)) and math.isfinite(value)):
            raise ValueError
        return float(seconds), kind, value
    except ValueError:
        raise argparse.ArgumentTypeError(
            "expected overcurrent@SECONDS:NODE, silence@SECONDS:NODE, camera@SECONDS:OUTAGE_S, "
            f"plans@SECONDS:OUTAGE_S, clock@SECONDS:STEP_S or supply@SECONDS:VOLTS, got {text!r}"
        ) from None


def _state_directory() -> FilePath | None:
    """systemd's StateDirectory= (the first, if it names several)."""
    value = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return FilePath(value) if value else None


RENAMED = {"--id": "--robot"}  # earlier names of options, still read
NEGATIVE_VALUED = ("--start-pose", "--clock-offset", "--clock-drift")  # options whose value may start with "-"


def build_parser() -> argparse.ArgumentParser:
    parser = new_parser(
        "omni-agent",
        "Formation control agent of one omnidirectional robot.",
        "omni-agent --config /etc/omniformation/robot.toml",
        "omni-agent --config examples/robot.toml --sim --duration 20 --log-dir logs",
        "omni-agent --config examples/robot.toml --check",
    )
    parser.add_argument(
        "--role", choices=ROLE_NAMES, help="this robot's role (default: the one of its id: 0 leads, 1.. follow)"
    )
    parser.add_argument(
        "--robot",
        dest="id",
        type=int,
        metavar="ID",
        help="robot id: 0 the leader, 1.. the followers' formation slots (default: the robot file's [robot] id;"
        " another one only with --sim)",
    )
    parser.add_argument("--config", type=FilePath, required=True, help="the robot file (TOML; required)")
    hardware = parser.add_mutually_exclusive_group()
    hardware.add_argument("--sim", action="store_true", help="simulated drives, robot and camera in this process")
    hardware.add_argument(
        "--hil",
        action="store_true",
        help="hardware in the loop: the robot file's CAN interface and the drives on it (real, or"
        " `python -m drivers.sim --can ...` in another process), a simulated body moved by their encoders,"
        " and the simulated camera",
    )
    parser.add_argument("--log-dir", type=FilePath, help="write a run log (JSON lines) here (default: none)")
    parser.add_argument("--duration", type=float, help="stop cleanly after this many seconds (default: run on)")
    parser.add_argument("--start-pose", type=pose_argument, help="X,Y,THETA start pose (default: the formation place)")
    parser.add_argument("--clock-offset", type=float, default=0.0, help="(--sim) offset of the local clock [s]")
    parser.add_argument("--clock-drift", type=float, default=0.0, help="(--sim) local clock drift (1e-4: 100 ppm)")
    parser.add_argument(
        "--plan-loss",
        type=float,
        default=0.0,
        metavar="P",
        help="(--sim, follower) drop leader plans with probability P",
    )
    parser.add_argument(
        "--plan-latency", type=float, default=0.0, metavar="MS", help="(--sim, follower) delay leader plans by MS ms"
    )
    parser.add_argument("--camera", help="camera device (default: the robot file's [camera] device)")
    parser.add_argument(
        "--sim-fault",
        type=comma_list(_fault),
        action="extend",
        default=[],
        metavar="KIND@SECONDS:N",
        help="(--sim) inject a fault SECONDS after the robot first runs: a drive's overcurrent@3:2 or silence@5:1,"
        " or a camera without frames for OUTAGE_S seconds (0: for good), camera@4:2, or no leader plans reaching"
        " this robot for OUTAGE_S seconds, plans@4:2, or this robot's clock jumping by STEP_S, clock@4:0.5,"
        " or its battery going flat to VOLTS (open circuit), supply@4:19 (a comma list, or repeat; default: none)",
    )
    parser.add_argument(
        "--localize",
        choices=("told", "search"),
        help="told: the localization starts at the start pose (--start-pose, or the formation place); search:"
        " it searches 1.5 m about the formation place, headings within 35° of it. Default: search on the"
        " robot's hardware without --start-pose, told with --sim, --hil or --start-pose",
    )
    parser.add_argument(
        "--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"), help="the least level logged"
    )
    start = parser.add_mutually_exclusive_group()
    start.add_argument(
        "--start-stopped",
        action="store_true",
        help="hold still until the start command (omni-fleet start), so that a fleet starts together;"
        " the default except with --sim",
    )
    start.add_argument(
        "--start-running",
        action="store_true",
        help="(--sim, --hil) move without waiting for the start command (a bench's drives, lifted)",
    )
    parser.add_argument(
        "--state-dir",
        type=FilePath,
        default=_state_directory(),
        help="keep a stop (and a crash) here, so that the next start comes up held until a resume"
        " (default: systemd's $STATE_DIRECTORY; without one, nothing is kept)",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="validate the arguments and configuration, print what would run, and exit (0 when good, 2 when not);"
        " touches no hardware and no network",
    )
    parser.add_argument(
        "--lock-memory",
        action="store_true",
        help="lock the process in RAM (mlockall) so page faults cannot stall a cycle; a warning if not permitted",
    )
    add_version_option(parser)
    return parser


def searches(args: argparse.Namespace) -> bool:
    """Whether the localization searches about the formation place (``--localize``): by default
    only a robot on its own hardware that was not told where it stands."""
    if args.localize is not None:
        return args.localize == "search"
    return not (args.sim or args.hil or args.start_pose is not None)


def starts_held(args: argparse.Namespace) -> bool:
    """Whether the agent comes up held for the start command: always on hardware, with --hil
    unless --start-running, with --sim only with --start-stopped."""
    return args.start_stopped or not (args.start_running or args.sim)


def identity_problem(args: argparse.Namespace, file_id: int) -> str | None:
    """Why ``--robot`` and the robot file's ``[robot] id`` (``file_id``) disagree, where they may not."""
    if args.id is None or args.id == file_id or args.sim:
        return None
    return (
        f"--robot {args.id}, but the robot file says [robot] id = {file_id}: one robot has one id"
        " (leave out --robot, or correct the file; only --sim runs one file as another robot)"
    )


def describe(config, args) -> str:
    """What ``--check`` prints: the robot, its role, and every device and endpoint it would use."""
    drives = config.drives
    comms = config.comms
    camera = "simulated" if args.sim or args.hil else (args.camera or config.camera.device)
    model = config.camera.model_file or "nominal model (not calibrated)"
    where = "simulated" if args.sim else f"{drives.can} (hardware in the loop)" if args.hil else drives.can
    lines = [
        f"{config.file}: OK",
        f"  robot {config.name} (robot id {args.id}) as {args.role}, fleet {config.fleet.name!r},"
        f" {'held until the start command' if starts_held(args) else 'running from the start'}",
        f"  path {config.fleet.path.name} ({config.fleet.path.length:.2f} m),"
        f" formation {config.fleet.formation.name!r}, speed {config.fleet.speed:g} m/s",
        f"  drives {where}, node ids {list(drives.node_ids)}, heartbeat {drives.heartbeat_timeout_ms} ms",
        f"  camera {camera}, {model}",
        f"  zenoh {comms.mode}, listen {list(comms.listen)}, connect {list(comms.connect)},"
        f" TLS {'mutual' if comms.tls and comms.tls.mutual else 'on' if comms.tls else 'off'},"
        f" multicast scouting {'on' if comms.multicast_scouting else 'off'}",
        f"  NMPC horizon {config.control.horizon}, Q {list(config.control.weights.q)},"
        f" R {list(config.control.weights.r)}",
    ]
    return "\n".join(lines)


def say_where_the_loop_was() -> None:
    """On SIGABRT (systemd's watchdog), SIGSEGV, SIGBUS, SIGFPE or SIGILL: the stack of the thread
    that takes the signal to standard error, then the signal's own end (the process still dies of
    it, and systemd still says "watchdog"). Linux gives a signal sent to the process (systemd's
    kill) to its main thread, where the control loop runs, whenever that thread can take it; a
    fault goes to the thread that faulted.

    Only that thread: a dump of every thread reads the frames of threads that run on meanwhile,
    and under load one in ten such dumps itself crashed (SIGSEGV half-way, the stacks lost).
    Without standard error (None: closed at the start) or a file descriptor behind it there is
    nowhere to write, and the agent runs without."""
    with contextlib.suppress(RuntimeError, AttributeError, ValueError):  # io.UnsupportedOperation is a ValueError
        faulthandler.enable(file=sys.stderr, all_threads=False)


@guarded("omni-agent")
def main(argv: list[str] | None = None) -> int:
    given = sys.argv[1:] if argv is None else list(argv)
    given = current_spellings(given, RENAMED, "omni-agent")
    args = parse_command_line(build_parser(), join_negative_values(given, NEGATIVE_VALUED))
    if isinstance(args, int):  # argparse: --help is 0, bad arguments are 2
        return args
    configure_logging(args.log_level, sys.stdout, os.environ)
    for noisy in ("canopen", "can"):  # their INFO lines are one per SDO transfer
        logging.getLogger(noisy).setLevel(max(logging.WARNING, logging.getLogger().level))
    from drivers.wheel_drives import DriveError
    from robot_agent.agent import Agent, AgentOptions
    from robot_agent.config.robot import check_condition_12, load_robot_config, with_role_weights
    from robot_agent.formation.roles import ROLES

    try:
        config = load_robot_config(args.config)
    except ConfigError as exc:
        print(f"omni-agent: {exc}", file=sys.stderr)
        return 2
    problem = identity_problem(args, config.id)
    if problem is not None:
        print(f"omni-agent: {problem}", file=sys.stderr)
        return 2
    if args.id is None:
        args.id = config.id
    if args.role is None:
        args.role = role_of(args.id)
    if args.start_running and not (args.sim or args.hil):
        print("omni-agent: --start-running needs --sim or --hil: on its hardware a robot starts held", file=sys.stderr)
        return 2
    problem = ROLES[args.role].slot_problem(args.id, config.fleet.formation)
    if problem is not None:
        print(f"omni-agent: --robot {args.id}: {problem}", file=sys.stderr)
        return 2
    if (args.plan_loss or args.plan_latency) and not args.sim:
        print("omni-agent: --plan-loss and --plan-latency simulate a bad link; they need --sim", file=sys.stderr)
        return 2
    if not 0.0 <= args.plan_loss < 1.0 or not 0.0 <= args.plan_latency <= 5000.0:
        print("omni-agent: --plan-loss is in [0, 1) and --plan-latency in [0, 5000] ms", file=sys.stderr)
        return 2
    config = with_role_weights(config, args.id)
    try:
        check_condition_12(config, args.role)
    except ConfigError as exc:
        print(f"omni-agent: {exc}", file=sys.stderr)
        return 2
    if args.check:
        print(describe(config, args))
        return 0
    if args.lock_memory:
        from robot_agent.runtime.memory_lock import lock_memory

        problem = lock_memory()
        if problem:
            logging.getLogger("omni-agent").warning("memory not locked: %s", problem)
    # OpenCV's worker pool: the localization's lookups are too small to split, and the pool's
    # workers spinning between them cost 3-4 % of a core (bench/agent.py); one thread, this process.
    import cv2

    cv2.setNumThreads(1)
    options = AgentOptions(
        role=args.role,
        robot_id=args.id,
        sim=args.sim,
        hil=args.hil,
        log_dir=args.log_dir,
        duration=args.duration,
        start_pose=args.start_pose,
        clock_offset=args.clock_offset,
        clock_drift=args.clock_drift,
        camera_device=args.camera,
        sim_faults=tuple(sorted(args.sim_fault)),
        plan_loss=args.plan_loss,
        plan_latency=args.plan_latency / 1000.0,
        start_stopped=starts_held(args),
        state_dir=args.state_dir,
        search=searches(args),
    )
    try:
        agent = Agent(config, options)
    except Exception as exc:
        print(f"omni-agent: cannot start: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, lambda *_: stop.set())
        say_where_the_loop_was()
    try:
        code = agent.run(stop)
    except DriveError as exc:  # a drive that refuses the start (settings, serial number, wiring): one line
        logging.getLogger("omni-agent").error("drives: %s", exc)
        print(f"omni-agent: cannot start the drives: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        logging.getLogger("omni-agent").exception("fault")
        print(f"omni-agent: fault: {exc}", file=sys.stderr)
        return 1
    if code:
        print("omni-agent: stopped by a fault (see the log)", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
