"""``omni-doctor``: a robot's preflight check, on the robot, before its first run.

    omni-doctor [--config ROBOT.toml] [--sim] [--can SPEC] [--camera DEVICE] [--skip CHECK]

One line per check, ``ok``, ``FAIL`` or ``skip`` (a check that does not apply to this robot
file), then a summary; exit 0 when none failed, 1 when one did, 2 when the configuration cannot
be read (one line, as ``omni-agent`` says it). The checks, in order:

``configuration``  the robot file and its fleet load, the robot's formation slot exists and
                   condition (12) holds for its weights at every δ it allows (as the agent
                   checks at its start);
``can``            the CAN interface is up, its controller ERROR-ACTIVE (or ERROR-WARNING), its
                   bitrate set (``ip -details link show``);
``drive N``        wheel N's drive boots after NMT reset communication, sends its heartbeat at
                   the configured period, and its identity (0x1018), serial number and own
                   settings are those the agent's start checks (:meth:`drivers.epos.EposBank.inspect`);
                   never while another master (a running agent) drives the bus: the drives
                   are left pre-operational and disabled, and nothing moves;
``camera``         the camera opens and delivers frames of the camera model's size at its rate;
``certificates``   ``[comms.tls]``: key and certificate belong together, the chain ends at the
                   fleet CA, the expiry is more than 30 days away, the key closed to other users;
``zenoh``          each ``connect`` endpoint answers, each ``listen`` endpoint can be bound;
``clock``          the offset and round trip to the fleet's time master (robot 0); robot 0 is it.

``--sim`` checks against simulated drives and a simulated camera, to try the tool without a
robot; ``--can`` and ``--camera`` name another bus or device than the robot file's (``--can
virtual:NAME`` reaches simulated drives that another part of the same process runs, as the tests
do). ``--skip`` (repeatable) leaves a check out, e.g. ``--skip clock`` before the leader runs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import TYPE_CHECKING

import numpy as np

from comms.messages import role_of
from robot_agent.command_line import comma_completer, comma_list, new_parser
from robot_agent.completion import parse_command_line
from robot_agent.config.robot import RobotConfig, check_condition_12, load_robot_config, with_role_weights
from robot_agent.config.toml_reader import ConfigError
from robot_agent.entry_point import guarded
from robot_agent.version import add_version_option
from tools.fleet import CONFIG_VARIABLE, ROBOT_CONFIG, default_config

if TYPE_CHECKING:  # the drivers are imported by the checks that use them
    from drivers.wheel_drives import DriveInspection

CHECKS = ("configuration", "can", "drives", "camera", "certificates", "zenoh", "clock")
MASTER_LISTEN_S = 0.5  # longer than the host heartbeat's and the SYNC's periods of a running agent
CAMERA_PROBE_S = 1.0
MIN_RATE_FRACTION = 0.8  # a camera slower than this part of its rate is a finding
OK, FAIL, SKIP = "ok", "FAIL", "skip"


@dataclass(frozen=True)
class Finding:
    """One line of the report: the check, its status (ok, FAIL, skip) and what it found."""

    check: str
    status: str
    text: str

    def line(self) -> str:
        return f"{self.status:<5} {self.check}: {self.text}"


def build_parser() -> argparse.ArgumentParser:
    parser = new_parser(
        "omni-doctor",
        "Preflight check of a robot: CAN, drives, camera, certificates, network, clock.",
        "omni-doctor",
        "omni-doctor --config examples/robot.toml --sim --skip zenoh,clock",
        "omni-doctor --camera /dev/video1 --skip can,drives",
    )
    parser.add_argument(
        "--config", type=FilePath, help=f"robot TOML (default: ${CONFIG_VARIABLE}, else {ROBOT_CONFIG})"
    )
    parser.add_argument("--sim", action="store_true", help="check simulated drives and a simulated camera")
    parser.add_argument("--can", help="CAN spec (default: the robot file's [drives] can)")
    parser.add_argument("--camera", help="camera device (default: the robot file's [camera] device)")
    skip = parser.add_argument(
        "--skip",
        type=comma_list(choices=CHECKS[1:]),
        action="extend",
        default=[],
        metavar="CHECKS",
        help=f"leave checks out: a comma list of {','.join(CHECKS[1:])}, or repeat (default: none)",
    )
    skip.completer = comma_completer(CHECKS[1:])  # type: ignore[attr-defined]  # argcomplete's
    add_version_option(parser)
    return parser


@guarded("omni-doctor")
def main(argv: list[str] | None = None) -> int:
    args = parse_command_line(build_parser(), argv)
    if isinstance(args, int):
        return args
    file = args.config or default_config(os.environ, (ROBOT_CONFIG,))
    if file is None:
        print(
            f"omni-doctor: no configuration: give --config FILE, set ${CONFIG_VARIABLE}, or install {ROBOT_CONFIG}",
            file=sys.stderr,
        )
        return 2
    try:
        robot, detail = load_checked(file)
    except ConfigError as exc:
        print(Finding("configuration", FAIL, str(exc)).line())
        return 2
    print(f"omni-doctor: robot {robot.name} (id {robot.id}), {file}")
    findings = [Finding("configuration", OK, detail)]
    print(findings[0].line(), flush=True)
    for finding in run_checks(robot, args):
        print(finding.line(), flush=True)
        findings.append(finding)
    failed = [f for f in findings if f.status == FAIL]
    print(f"omni-doctor: {len(failed)} of {len(findings)} checks failed" if failed else "omni-doctor: all checks pass")
    return 1 if failed else 0


def load_checked(file: FilePath) -> tuple[RobotConfig, str]:
    """The robot file as the agent takes it (its role from its id), and what was checked; a
    ConfigError in one line when it is not fit to run."""
    robot = load_robot_config(file)
    formation = robot.fleet.formation
    from robot_agent.formation.roles import ROLES

    role = role_of(robot.id)
    if ROLES[role].slot_problem(robot.id, formation) is not None:
        raise ConfigError(
            file, "robot.id", f"{robot.id} is no slot of formation {formation.name!r} {formation.followers}"
        )
    robot = with_role_weights(robot, robot.id)
    check_condition_12(robot, role)
    sampling = robot.sampling
    wheels = robot.drive.kinematics.count
    return robot, (
        f"{robot.file} and {robot.fleet.file} load; {role} in slot {robot.id}; {wheels} wheels on nodes "
        f"{', '.join(str(n) for n in robot.drives.node_ids)}; condition (12) holds for "
        f"δ {sampling.minimum:.3f}-{sampling.maximum:.3f} s"
    )


def run_checks(robot: RobotConfig, args: argparse.Namespace) -> Iterator[Finding]:
    """Every check but the configuration's, in order, each yielded once it has run."""
    simulated = _SimulatedDrives(robot) if args.sim and args.can is None else None
    spec = simulated.spec if simulated is not None else (args.can or robot.drives.can)
    try:
        if "can" not in args.skip:
            yield _check_can(spec)
        if "drives" not in args.skip:
            yield from _check_drives(robot, spec)
    finally:
        if simulated is not None:
            simulated.close()
    if "camera" not in args.skip:
        yield _check_camera(robot, args)
    if "certificates" not in args.skip:
        yield _check_certificates(robot)
    if "zenoh" not in args.skip:
        yield from _check_endpoints(robot)
    if "clock" not in args.skip:
        yield _check_clock(robot)


class _SimulatedDrives:
    """Simulated drives on a virtual bus of their own, answering with the robot file's serials."""

    def __init__(self, robot: RobotConfig) -> None:
        from drivers.can_bus import open_bus
        from robot_agent.hardware import simulated_drives

        drives = robot.drives
        self.spec = f"virtual:doctor-{uuid.uuid4().hex}"
        self.bus = open_bus(self.spec)
        self.drives = simulated_drives(self.bus, robot)
        for node_id, serial in zip(drives.node_ids, drives.serial_numbers or (), strict=False):
            self.drives.nodes[node_id].serial_number = serial
        self.drives.start()

    def close(self) -> None:
        self.drives.close()
        self.bus.shutdown()


def _check_can(spec: str) -> Finding:
    from drivers.can_bus import BusError, parse_spec
    from drivers.preflight import interface_status

    try:
        status = interface_status(spec)
    except (BusError, RuntimeError) as exc:
        return Finding("can", FAIL, str(exc))
    if status is None:
        return Finding("can", OK, f"{spec}: python-can's virtual bus (simulated drives; no interface to check)")
    problem = status.problem
    text = f"{parse_spec(spec)[0]}:{status.describe()}"
    return Finding("can", FAIL if problem else OK, f"{text}: {problem}" if problem else text)


def _check_drives(robot: RobotConfig, spec: str) -> Iterator[Finding]:
    from drivers.can_bus import BusError, open_bus
    from drivers.preflight import master_traffic
    from drivers.wheel_drives import DriveError
    from robot_agent.hardware import wheel_drives

    drives = robot.drives
    try:
        bus = open_bus(spec)
    except BusError as exc:
        yield Finding("drives", FAIL, str(exc))
        return
    try:
        traffic = master_traffic(bus, drives.node_ids, MASTER_LISTEN_S)
        if traffic is not None:
            yield Finding(
                "drives", FAIL, f"another master drives {spec} ({traffic} seen): stop omni-agent first; not touched"
            )
            return
        bank = wheel_drives(bus, robot)
        try:
            reports = bank.inspect()
        except DriveError as exc:
            yield Finding("drives", FAIL, str(exc))
            return
        for wheel, report in enumerate(reports, start=1):
            yield _drive_finding(wheel, report)
    finally:
        bus.shutdown()


def _drive_finding(wheel: int, report: DriveInspection) -> Finding:
    name = f"drive {wheel}"
    if report.identity is None:
        return Finding(name, FAIL, f"node {report.node_id}: {report.problem}")
    vendor, product, revision, serial = report.identity
    parts = [f"node {report.node_id} serial {serial}", report.state.name if report.state else "state unknown"]
    if report.heartbeat_s is not None:
        parts.append(f"heartbeat {report.heartbeat_s * 1000:.0f} ms at 0x1017 = {report.heartbeat_setting_ms} ms")
    text = ", ".join(parts)
    if report.problem is not None:
        return Finding(name, FAIL, f"{text}: {report.problem}")
    identity = f"0x{vendor:08X} 0x{product:08X} 0x{revision:08X}"
    return Finding(name, OK, f"{text}; identity {identity} and settings as the agent checks them")


def _check_camera(robot: RobotConfig, args: argparse.Namespace) -> Finding:
    from drivers.camera import CameraError, probe_camera

    model = robot.camera.camera_model
    height, width = model.image_size
    if args.sim and args.camera is None:
        from drivers.sim.camera import SimulatedCamera

        frame = SimulatedCamera(robot.fleet.field_map, model, seed=robot.id).render((0.0, 0.0, 0.0))
        size = (int(frame.shape[0]), int(frame.shape[1]))
        problem = None if size == (height, width) else f"frames of {size[1]}×{size[0]} px"
        text = f"simulated, {size[1]}×{size[0]} px"
        return Finding("camera", FAIL if problem else OK, f"{text}: {problem}" if problem else text)
    device = args.camera or robot.camera.device
    if robot.camera.source == "file":
        return _check_recorded_frames(robot, device, (height, width))
    settings = robot.camera.capture_settings
    try:  # as the agent opens it (drivers.camera.open_v4l2), for a second
        probe = probe_camera(device, settings, CAMERA_PROBE_S)
    except CameraError as exc:
        return Finding("camera", FAIL, str(exc))
    if probe.size is None:
        return Finding("camera", FAIL, f"{device} opens at {settings} but delivers no frame")
    got_h, got_w = probe.size
    stamps = "driver time stamps" if probe.driver_stamps else "no driver time stamps (stamped when read)"
    text = f"{device}: {probe.frames} frames of {got_w}×{got_h} px {settings.pixel_format} at {probe.rate_hz:.1f} Hz"
    text += f", {stamps}"
    model_name = robot.camera.model_file or "the nominal model"
    if probe.size != (height, width):
        return Finding("camera", FAIL, f"{text}: the camera model ({model_name}) is {width}×{height} px")
    if probe.rate_hz < MIN_RATE_FRACTION * settings.rate_hz:
        return Finding("camera", FAIL, f"{text}: slower than the {settings.rate_hz:g} Hz the agent reads it at")
    return Finding("camera", OK, text)


def _check_recorded_frames(robot: RobotConfig, device: str, size: tuple[int, int]) -> Finding:
    """``[camera] source = "file"``: the recorded frames open and have the camera model's size."""
    from drivers.camera import CameraError
    from robot_agent.hardware import robot_camera

    try:
        source = robot_camera(robot, device).start()
    except CameraError as exc:
        return Finding("camera", FAIL, str(exc))
    try:
        deadline = time.monotonic() + CAMERA_PROBE_S
        while (newest := source.latest()) is None and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        source.close()
    if newest is None:
        return Finding("camera", FAIL, f"recorded frames {device}: no frame could be read")
    got = (int(newest[0].shape[0]), int(newest[0].shape[1]))
    text = f"recorded frames {device}: {got[1]}×{got[0]} px"
    if got != size:
        return Finding("camera", FAIL, f"{text}: the camera model is {size[1]}×{size[0]} px")
    return Finding("camera", OK, text)


def _check_certificates(robot: RobotConfig) -> Finding:
    from comms.preflight import certificate_problems

    tls = robot.comms.tls
    if tls is None:
        return Finding("certificates", SKIP, "no [comms.tls] in the robot file: the fleet network is not encrypted")
    try:
        report = certificate_problems(tls)
    except OSError as exc:
        return Finding("certificates", FAIL, f"{exc.filename}: {exc.strerror}")
    if report.problems:
        return Finding("certificates", FAIL, "; ".join(report.problems))
    return Finding(
        "certificates",
        OK,
        f"{report.subject!r} chains to {tls.ca.name}, expires in {report.days_left:.0f} days, "
        "key closed to other users",
    )


def _check_endpoints(robot: RobotConfig) -> Iterator[Finding]:
    from comms.preflight import endpoint_problems

    results = endpoint_problems(robot.comms)
    if not results:
        yield Finding("zenoh", SKIP, "no listen or connect endpoints in [comms]")
    for endpoint, problem in results:
        yield Finding("zenoh", FAIL if problem else OK, f"{endpoint}: {problem}" if problem else endpoint)


def _check_clock(robot: RobotConfig) -> Finding:
    from comms.session import SessionError
    from tools.calibrate import measure_clock

    if robot.id == 0:
        return Finding("clock", OK, "this robot (id 0, the leader) is the fleet's time master")
    try:
        samples = measure_clock(robot, exchanges=8)
    except SessionError as exc:
        return Finding("clock", FAIL, str(exc))
    if not samples:
        return Finding(
            "clock", FAIL, f"no answer from the time master of fleet {robot.fleet.name!r} (is the leader up?)"
        )
    offsets = np.array([s.offset for s in samples]) * 1e3
    trips = np.array([s.round_trip for s in samples]) * 1e3
    return Finding(
        "clock",
        OK,
        f"offset {np.median(offsets):+.3f} ms, round trip {np.median(trips):.3f} ms (median of {len(samples)})",
    )


if __name__ == "__main__":
    sys.exit(main())
