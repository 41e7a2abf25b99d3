"""``omni-calibrate``: field calibration of the omnidirectional camera, the wheels and the clock.

    omni-calibrate camera (--views VIEWS.txt | --camera FILE.png|/dev/videoN|sim --pose X,Y,THETA
                          [--pose ...]) [--config ROBOT.toml] [--field FIELD.toml]
                          [--initial camera.toml] [--sim-camera TRUE.toml]
                          --out camera.toml [--overlay overlay.png]
    omni-calibrate wheels --config ROBOT.toml [--can SPEC] [--sim] [--yes] [--ground X,Y,THETA]
                          [--camera DEVICE] [--inject-wrong-sign N] [--inject-swap A,B]
                          [--inject-counts N:COUNTS] [--inject-turned-drives DEG]
    omni-calibrate clock --config ROBOT.toml [--exchanges 20]

Each prints a short report and exits 0 when the calibration is good, 1 when it failed or is
poor, 2 for bad arguments or configuration (one line, no traceback). ``camera`` writes ``--out``
only for a calibration that passes its check; a poor one goes beside it (``NAME.rejected.toml``),
saying so. A live camera is opened as the agent opens it (``--config``'s capture settings). ``wheels`` never moves a
wheel without saying so first, and asks for confirmation unless ``--yes`` is given.

``wheels`` checks the drive train in two stages. Lifted, it spins one wheel at a time: drive
identities, encoder signs and counts. With ``--ground X,Y,THETA`` it then asks for the robot on
the floor at that field pose, with half a metre clear around it, drives it +x, +y and +ω, and
compares each move as the encoders report it through eq. 7 with what the camera's localization
saw (:mod:`drivers.drive_geometry`): a robot whose wheels are mounted turned (wheel 1 at +30°
instead of -60°, the drawing in ``docs/wheel-geometry.md``) or mirrored is caught there, and
only there: lifted, every wheel turns the right way.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import sys
import time
import uuid
from pathlib import Path as FilePath
from typing import TYPE_CHECKING

import numpy as np

from drivers.drive_geometry import DIRECTION_TOLERANCE_DEG
from robot_agent.command_line import add_command, current_spellings, new_parser
from robot_agent.completion import offer_completions
from robot_agent.config.camera_file import camera_file_text, read_camera_file
from robot_agent.config.robot import load_robot_config, read_field
from robot_agent.config.toml_reader import ConfigError
from robot_agent.entry_point import guarded
from robot_agent.negative_values import join_negative_values, pose_argument
from robot_agent.version import add_version_option

if TYPE_CHECKING:  # the simulation is imported only with --sim
    from drivers.sim.plant import SimulatedRobot
    from drivers.wheel_drives import WheelDrives

POSE_OPTIONS = ("--pose", "--ground", "--inject-turned-drives")  # values that may start with "-"
POOR_RESIDUAL_M = 0.05  # RMS residual in any band from 0.5 m to 4 m above this: a poor calibration


def build_parser() -> argparse.ArgumentParser:
    parser = new_parser(
        "omni-calibrate",
        "Field calibration: camera, wheels, clock.",
        "omni-calibrate camera --views views.txt --out camera.toml",
        "omni-calibrate wheels --config /etc/omniformation/robot.toml --ground 1,0.5,0",
        "omni-calibrate clock --config /etc/omniformation/robot.toml",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="{camera,wheels,clock}")
    camera = add_command(
        commands,
        "camera",
        "fit the camera model from frames at known poses",
        "omni-calibrate camera --views views.txt --out camera.toml --overlay overlay.png",
        "omni-calibrate camera --camera /dev/video0 --config robot.toml --pose 1,1,0 --pose -2,0.5,1.57"
        " --out camera.toml",
        "omni-calibrate camera --camera sim --pose 1,1,0 --pose 2,-1,0.5 --pose -1,0.5,1 --out camera.toml",
        description="Fit the camera model from frames at known poses: saved images listed in a views file"
        " (lines of IMAGE X,Y,THETA), one image, the camera live (a --pose per frame; it asks for each"
        " placement), or the simulation. A calibration that fails its check is not written to --out but"
        " beside it, as NAME.rejected.toml.",
    )
    camera.add_argument(
        "--camera", help="an image file, /dev/videoN, or sim, with a --pose per frame (default: give --views)"
    )
    camera.add_argument(
        "--views",
        type=FilePath,
        metavar="FILE",
        help="saved frames and their poses: lines of IMAGE X,Y,THETA (default: none; give --camera instead)",
    )
    camera.add_argument(
        "--pose",
        type=pose_argument,
        action="append",
        default=[],
        help="X,Y,THETA of a frame of --camera (repeat: a pose is itself a comma list; default: none)",
    )
    camera.add_argument(
        "--config", type=FilePath, help="robot TOML: its field, camera model and capture settings (default: none)"
    )
    camera.add_argument("--field", type=FilePath, help="field TOML (default: --config's, else RoboCup MSL)")
    camera.add_argument(
        "--initial", type=FilePath, help="camera TOML to start from (default: --config's, else the nominal model)"
    )
    camera.add_argument(
        "--sim-camera", type=FilePath, help="with --camera sim: the true camera of the simulation (default: --initial)"
    )
    camera.add_argument("--out", type=FilePath, required=True, help="camera TOML to write (required)")
    camera.add_argument(
        "--overlay", type=FilePath, help="PNG with the field lines projected by the fitted model (default: none)"
    )
    wheels = add_command(
        commands,
        "wheels",
        "check drive identities, wheel signs and encoder counts",
        "omni-calibrate wheels --config /etc/omniformation/robot.toml",
        "omni-calibrate wheels --config /etc/omniformation/robot.toml --ground 1,0.5,0",
        "omni-calibrate wheels --config examples/robot.toml --sim --yes --inject-swap 1,2",
    )
    wheels.add_argument("--config", type=FilePath, required=True, help="robot TOML (required)")
    wheels.add_argument("--can", help="CAN spec (default: the robot file's [drives] can)")
    wheels.add_argument("--sim", action="store_true", help="against simulated drives on a virtual bus")
    wheels.add_argument("--yes", action="store_true", help="do not ask before moving the wheels")
    wheels.add_argument("--speed", type=float, default=1.0, help="wheel speed of the test spin [rad/s]")
    wheels.add_argument(
        "--ground",
        type=pose_argument,
        metavar="X,Y,THETA",
        help="then drive +x, +y, +ω on the floor from this field pose (default: lifted only)",
    )
    wheels.add_argument("--camera", help="with --ground: the camera device (default: the robot file's)")
    wheels.add_argument(
        "--inject-wrong-sign", type=int, metavar="WHEEL", help="(--sim) reverse one encoder (default: none)"
    )
    wheels.add_argument("--inject-swap", metavar="A,B", help="(--sim) swap the drives of two wheels (default: none)")
    wheels.add_argument(
        "--inject-counts", metavar="WHEEL:COUNTS", help="(--sim) another encoder resolution (default: none)"
    )
    wheels.add_argument(
        "--inject-turned-drives",
        type=float,
        metavar="DEG",
        help="(--sim) wheels mounted turned by DEG about the centre (default: none)",
    )
    clock = add_command(
        commands,
        "clock",
        "offset and round trip to the fleet's time master",
        "omni-calibrate clock --config /etc/omniformation/robot.toml --exchanges 50",
    )
    clock.add_argument("--config", type=FilePath, required=True, help="robot TOML (required)")
    clock.add_argument("--exchanges", type=int, default=20, help="number of exchanges")
    add_version_option(parser)
    return parser


RENAMED = {"--from": "--camera"}  # earlier names of options, still read


@guarded("omni-calibrate")
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    offer_completions(parser)
    given = current_spellings(sys.argv[1:] if argv is None else list(argv), RENAMED, "omni-calibrate")
    args = parser.parse_args(join_negative_values(given, POSE_OPTIONS))
    try:
        if args.command == "camera":
            return camera_command(args)
        if args.command == "wheels":
            return wheels_command(args)
        return clock_command(args)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"omni-calibrate {args.command}: {exc}", file=sys.stderr)
        return 2


# -- camera -----------------------------------------------------------------------------------
def read_views(file: FilePath) -> list[tuple[FilePath, tuple[float, float, float]]]:
    """A views file: one saved frame per line, ``IMAGE X,Y,THETA`` (the image's path, relative to
    the file, and the field pose the robot stood at: m, m, rad); ``#`` starts a comment. A
    ValueError names the line that is not one."""
    try:
        text = file.read_text()
    except OSError as exc:
        raise ValueError(f"views file {file}: {exc.strerror}") from None
    views = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.rsplit(None, 1)
        try:
            if len(parts) != 2:
                raise argparse.ArgumentTypeError("expected IMAGE X,Y,THETA")
            views.append((file.parent / parts[0], pose_argument(parts[1])))
        except argparse.ArgumentTypeError as exc:
            raise ValueError(f"views file {file} line {number}: {exc}") from None
    if not views:
        raise ValueError(f"views file {file}: no views in it (lines of IMAGE X,Y,THETA)")
    return views


def _views(args, field, initial, settings) -> tuple[list, list]:
    """The frames and their poses: a views file, the simulation, a live camera, or one image."""
    from drivers.camera import read_image

    if args.views is not None:
        if args.pose or args.camera:
            raise ValueError("--views names the frames and their poses: give no --camera or --pose with it")
        listed = read_views(args.views)
        return [read_image(image) for image, _ in listed], [pose for _, pose in listed]
    if args.camera is None or not args.pose:
        raise ValueError("give --views FILE, or --camera with a --pose for each frame")
    if args.camera == "sim":
        from drivers.sim.camera import SimulatedCamera

        true_model = read_camera_file(args.sim_camera).model if args.sim_camera else initial
        camera = SimulatedCamera(field, true_model, seed=7)
        return [camera.render(pose) for pose in args.pose], args.pose
    if args.camera.startswith("/dev/video"):
        return _live_frames(args, settings), args.pose
    if len(args.pose) != 1:
        raise ValueError("an image file is one frame: give exactly one --pose (or a --views file)")
    return [read_image(args.camera)], args.pose


def _live_frames(args, settings) -> list:
    """One frame at each ``--pose`` from the camera, opened as the agent opens it."""
    from drivers.camera import CameraError, open_v4l2

    camera = open_v4l2(args.camera, settings)
    frames = []
    try:
        for pose in args.pose:
            x, y, theta = pose
            try:
                input(f"Place the robot at x {x:+.3f} m, y {y:+.3f} m, θ {theta:+.3f} rad and press Enter ")
            except EOFError:
                print()
                raise CameraError("no terminal to say when the robot stands there: use --views FILE") from None
            frame = camera.read_exposed_from_now()  # not one queued while the robot was carried
            if frame is None:
                raise CameraError(f"camera {args.camera}: no frame")
            frames.append(frame)
    finally:
        camera.release()
    return frames


def _camera_inputs(args):
    """(field, initial model, capture settings) from ``--config``, ``--field`` and ``--initial``."""
    from drivers.cameras import CaptureSettings
    from localization.camera import CameraModel
    from localization.field import Field

    robot = load_robot_config(args.config) if args.config else None
    field = read_field(args.field) if args.field else robot.fleet.field_map if robot else Field()
    if args.initial:
        initial = read_camera_file(args.initial).model
    else:
        initial = robot.camera.camera_model if robot else CameraModel()
    height, width = initial.image_size
    settings = robot.camera.capture_settings if robot else CaptureSettings()
    return field, initial, dataclasses.replace(settings, width=int(width), height=int(height))


def rejected_path(out: FilePath) -> FilePath:
    """Where a calibration that fails its check is written instead of ``out``."""
    return out.with_name(f"{out.stem}.rejected{out.suffix or '.toml'}")


def camera_command(args) -> int:
    import cv2

    from drivers.camera import CameraError
    from localization.calibration import BANDS, CalibrationError, View, calibrate_camera, overlay

    field, initial, settings = _camera_inputs(args)
    try:
        frames, poses = _views(args, field, initial, settings)
    except CameraError as exc:
        raise ValueError(str(exc)) from None
    for frame in frames:
        if frame.shape[:2] != tuple(initial.image_size):
            raise ValueError(
                f"frame size {frame.shape[1]}×{frame.shape[0]} differs from the model's "
                f"{initial.image_size[1]}×{initial.image_size[0]}"
            )
    try:
        result = calibrate_camera([View(f, p) for f, p in zip(frames, poses, strict=True)], field, initial)
    except CalibrationError as exc:
        print(f"omni-calibrate camera: failed: {exc}; {args.out} not written", file=sys.stderr)
        return 1
    model = result.model
    offset = math.degrees(model.angle_offset_rad)
    print(f"mirror centre: ({model.center_px[0]:.2f}, {model.center_px[1]:.2f}) px; angle offset {offset:+.2f}°")
    print(f"line crossings matched: {result.matches} in {len(frames)} frame(s)")
    print("residual RMS per distance band:")
    poor = False
    for band in BANDS:
        value = result.residuals[band]
        flag = ""
        if band[1] <= 4.0 and (not math.isfinite(value) or value > POOR_RESIDUAL_M):
            flag, poor = "  <- poor", True
        print(
            f"  {band[0]:.1f}-{band[1]:.1f} m: {value * 100:6.2f} cm{flag}"
            if math.isfinite(value)
            else f"  {band[0]:.1f}-{band[1]:.1f} m: no data{flag}"
        )
    written = rejected_path(args.out) if poor else args.out
    written.write_text(camera_file_text(model, result.colors))
    print(f"wrote {written}")
    if args.overlay:
        cv2.imwrite(str(args.overlay), overlay(frames[0], field, poses[0], model))
        print(f"wrote {args.overlay}")
    if poor:
        print(
            f"omni-calibrate camera: the calibration is poor (add frames from poses with more lines in view): "
            f"{args.out} not written, the fit is in {written}",
            file=sys.stderr,
        )
        return 1
    return 0


# -- wheels -----------------------------------------------------------------------------------
def _check_wheel_numbers(args, wheels: int) -> None:
    """The --inject options' wheel numbers are wheels of this robot (1 ... ``wheels``)."""
    named: list[tuple[str, str]] = []
    if args.inject_wrong_sign is not None:
        named.append(("--inject-wrong-sign", str(args.inject_wrong_sign)))
    if args.inject_swap:
        if len(args.inject_swap.split(",")) != 2:
            raise ValueError(f"--inject-swap: expected two wheels A,B, got {args.inject_swap!r}")
        named += [("--inject-swap", part) for part in args.inject_swap.split(",")]
    if args.inject_counts:
        named.append(("--inject-counts", args.inject_counts.split(":")[0]))
    for option, text in named:
        if not (text.strip().isdigit() and 1 <= int(text) <= wheels):
            raise ValueError(f"{option}: {text!r} is no wheel of this robot (wheels 1 to {wheels})")


def wheels_command(args) -> int:
    """``wheels``: the arguments checked, the simulation (--sim), the camera (--ground) and the
    bus opened, the operator asked; then :func:`_check_wheels`."""
    from drivers.camera import CameraError
    from drivers.can_bus import BusError, open_bus

    robot = load_robot_config(args.config)
    drives = robot.drives
    injected = [name for name in ("wrong_sign", "swap", "counts", "turned_drives") if getattr(args, f"inject_{name}")]
    if injected and not args.sim:
        raise ValueError(f"--inject-{injected[0].replace('_', '-')} needs --sim")
    _check_wheel_numbers(args, len(drives.node_ids))
    if args.inject_turned_drives is not None and args.ground is None:
        raise ValueError("--inject-turned-drives shows only on the floor: add --ground X,Y,THETA")
    if args.ground is not None:
        size = robot.fleet.field_map.dimensions
        if abs(args.ground[0]) > size.length / 2 or abs(args.ground[1]) > size.width / 2:
            raise ValueError(
                f"--ground {args.ground[0]:g},{args.ground[1]:g}: off the {size.length:g} × {size.width:g} m field"
            )
    spec = args.can or drives.can
    simulated = None
    if args.sim:
        from robot_agent.hardware import simulated_drives

        spec = f"virtual:calibrate-{uuid.uuid4().hex}"
        simulated = simulated_drives(open_bus(spec), robot)
        if args.inject_wrong_sign:
            simulated.invert_encoder(drives.node_ids[args.inject_wrong_sign - 1])
        if args.inject_swap:
            a, b = (int(v) for v in args.inject_swap.split(","))
            simulated.swap_drives(drives.node_ids[a - 1], drives.node_ids[b - 1])
        if args.inject_counts:
            wheel, counts = (int(v) for v in args.inject_counts.split(":"))
            simulated.set_encoder_resolution(drives.node_ids[wheel - 1], counts)
        if drives.serial_numbers is None:
            recorded = [simulated.nodes[n].serial_number for n in drives.node_ids]
            if args.inject_swap:  # the configuration records the serials as they were before the swap
                a, b = (int(v) for v in args.inject_swap.split(","))
                recorded[a - 1], recorded[b - 1] = recorded[b - 1], recorded[a - 1]
            drives = dataclasses.replace(drives, serial_numbers=tuple(recorded))
        simulated.start()

    with contextlib.ExitStack() as opened:  # closed in reverse: the bus, the camera, the simulation
        if simulated is not None:
            opened.callback(simulated.bus.shutdown)
            opened.callback(simulated.close)
        try:
            camera = _GroundCamera(args, robot, simulated) if args.ground is not None else None
        except CameraError as exc:
            print(f"omni-calibrate wheels: {exc}", file=sys.stderr)
            return 2
        if camera is not None:
            opened.callback(camera.close)
        try:
            bus = open_bus(spec)  # before anyone is asked anything: a robot without its bus is no question
        except BusError as exc:
            print(f"omni-calibrate wheels: {exc}", file=sys.stderr)
            return 1
        opened.callback(bus.shutdown)
        # Asked before the drives are enabled: they hold only while setpoints keep coming.
        if not _confirm(
            args, "The wheels will spin one after the other. Is the robot lifted?", "not moving the wheels"
        ):
            return 1
        return _check_wheels(args, robot, drives, bus, camera)


def _check_wheels(args, robot, drives, bus, camera: _GroundCamera | None) -> int:
    """The lifted spins, then (``camera``: --ground) the floor moves, with the drives ``drives``
    on ``bus``; the report, and 0 when nothing is wrong."""
    import canopen

    from drivers.wheel_drives import DriveError
    from robot_agent.hardware import wheel_drives

    gearing = robot.drive.gearing

    def new_bank() -> WheelDrives:
        # The drive's settings and serial numbers are read and reported here (a wrong resolution
        # or a swapped cable is a finding, not a refusal).
        return wheel_drives(bus, robot, check_settings=False, serial_numbers=None)

    bank = new_bank()
    problems = []
    try:
        bank.start()
        print("drives (identity 0x1018):")
        serials: dict[int, int] = {}
        for wheel, drive in enumerate(bank.identities(), start=1):
            serials[drive.node_id] = drive.serial
            resolution = drive.increments_per_turn
            said = (
                f"{drive.resolution_name} {resolution} increments per turn ({drive.resolution_object})"
                if resolution is not None
                else "no encoder resolution in its dictionary (the spin below measures it)"
            )
            print(
                f"  wheel {wheel}: node {drive.node_id}, vendor 0x{drive.vendor:08X}, product 0x{drive.product:08X}, "
                f"serial {drive.serial}, {said}"
            )
            if resolution is not None and resolution != gearing.encoder_counts[wheel - 1]:
                problems.append(
                    f"wheel {wheel}: the drive's {drive.resolution_object} {drive.resolution_name} is {resolution} "
                    f"increments per turn, the robot file's [kinematics] says {gearing.encoder_counts[wheel - 1]}"
                )
        node_ids = list(drives.node_ids)
        if drives.serial_numbers is not None:
            for wheel, (node_id, expected) in enumerate(
                zip(drives.node_ids, drives.serial_numbers, strict=True), start=1
            ):
                if serials[node_id] != expected:
                    owner = [n for n, s in serials.items() if s == expected]
                    where = f"answers at node {owner[0]}" if owner else "does not answer"
                    found = serials[node_id]
                    problems.append(
                        f"wheel {wheel}: node {node_id} has serial {found}; wheel {wheel}'s drive ({expected}) {where}"
                    )
                    if owner:
                        node_ids[wheel - 1] = owner[0]
        signs = list(gearing.signs)
        measured_counts = []
        turn = 0.0
        for wheel, node_id in enumerate(drives.node_ids, start=1):
            print(f"spinning wheel {wheel} (node {node_id}) forward at {args.speed:g} rad/s for {SPIN_S:g} s")
            before, after, elapsed = _spin(bank, wheel, args.speed)
            turned = (after - before) * gearing.signs[wheel - 1]  # as the configuration expects
            counts = gearing.encoder_counts[wheel - 1]
            expected = args.speed * elapsed / (2 * math.pi) * gearing.gear_ratios[wheel - 1] * counts
            ratio = turned / expected if expected else 0.0
            if ratio < 0:
                problems.append(f"wheel {wheel}: the encoder counts backwards")
                signs[wheel - 1] = -signs[wheel - 1]
            if not 0.9 <= abs(ratio) <= 1.1:
                measured_counts.append((wheel, round(counts * abs(ratio))))
                problems.append(f"wheel {wheel}: {abs(ratio):.2f} × the expected encoder counts")
            print(f"  moved {after - before:+d} increments in {elapsed:.2f} s at speed ({ratio:+.2f} × expected)")
        if args.ground is not None and problems:
            print("not driving on the floor: the wheels' problems below come first")
        elif camera is not None:
            bank.close()  # disabled while the robot is put down
            if not _confirm_ground(args):
                return 1
            bank = new_bank()
            bank.start()
            report = _ground_check(args, robot, bank, camera)
            problems.extend(report.problems)
            turn = report.drive_frame_turn_deg
    except (DriveError, CheckError) as exc:
        print(f"omni-calibrate wheels: {exc}", file=sys.stderr)
        return 1
    except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
        print(f"omni-calibrate wheels: SDO failed: {exc}", file=sys.stderr)
        return 1
    finally:
        bank.close()
    if not problems:
        print("wheels: identities, signs and encoder counts match the configuration")
        if args.ground is not None:
            print("geometry: +x, +y and +ω move the robot as eq. 7 says (docs/wheel-geometry.md)")
        return 0
    print("problems found:")
    for problem in problems:
        print(f"  {problem}")
    if abs(turn) > DIRECTION_TOLERANCE_DEG:
        mounts = ", ".join(f"wheel {m.wheel} at {m.position_deg:+.0f}°" for m in robot.drive.kinematics.wheel_mounts())
        print(
            f"  the drive frame is turned by {turn:+.0f}° against the camera's: mount {mounts} from the robot's "
            "front, counter-clockwise (docs/wheel-geometry.md), or turn the camera by that much on its mount"
        )
    corrections = []
    if node_ids != list(drives.node_ids):
        corrections.append(f"  [drives] node_ids = {node_ids}")
    if robot.drive.per_wheel:  # [[kinematics.wheels]]: each wheel's own lines
        for wheel, (sign, configured) in enumerate(zip(signs, gearing.signs, strict=True), start=1):
            if sign != configured:
                corrections.append(f"  [[kinematics.wheels]] number {wheel}: sign = {sign}")
        for wheel, value in measured_counts:
            corrections.append(f"  [[kinematics.wheels]] number {wheel}: encoder_counts_per_turn = {value}")
    else:
        if signs != list(gearing.signs):
            corrections.append(f"  [kinematics] wheel_signs = {signs}")
        for wheel, value in measured_counts:
            corrections.append(f"  [kinematics] encoder_counts_per_turn = {value}   # measured on wheel {wheel}")
    if corrections:
        print("corrected configuration lines:", *corrections, sep="\n")
    return 1


SPIN_S = 1.3  # s of a lifted wheel's test spin ...
RAMP_S = 0.3  # ... the first of which it gets up to speed in (not counted)


def _spin(bank: WheelDrives, wheel: int, speed: float) -> tuple[int, int, float]:
    """Spin ``wheel`` alone at ``speed`` [rad/s] for :data:`SPIN_S`, then stop it. Returns its
    encoder position [increments] at the end of the ramp and at the end of the spin, and the time
    between the two readings [s]: at steady speed, so the ramps (the drive's profile acceleration
    and deceleration) and the setpoints' latency do not count, only the wheel at ``speed``. Each
    reading is stamped halfway through its SDO round trip."""
    command = np.zeros(len(bank.node_ids))
    command[wheel - 1] = speed
    readings: list[tuple[int, float]] = []

    def read() -> None:
        sent = time.monotonic()
        position = bank.wheel_position(wheel - 1)
        readings.append((position, (sent + time.monotonic()) / 2))

    started = time.monotonic()
    for at in (RAMP_S, SPIN_S):
        while time.monotonic() - started < at:
            bank.set_wheel_speeds(command)
            time.sleep(0.01)
        read()
    for _ in range(30):
        bank.set_wheel_speeds(np.zeros(len(bank.node_ids)))
        time.sleep(0.01)
    _stop_on_fault(bank, f"wheel {wheel}'s spin")
    (before, before_at), (after, after_at) = readings
    return before, after, after_at - before_at


# Moves of the ground check: commanded body velocity (u [m/s], v [m/s], ω [rad/s]) for MOVE_S.
GROUND_MOVES = (("+x", (0.2, 0.0, 0.0)), ("+y", (0.0, 0.2, 0.0)), ("+ω", (0.0, 0.0, 0.5)))
MOVE_S = 1.25  # s at speed: 0.25 m or 36°, plenty against the localization's centimetres
SETTLE_S = 0.4  # s of zero setpoints after a move, before the camera looks
FRAMES_AT_REST = 40  # frames the localization takes at each stop, to find the robot ...
REST_SPREAD = (0.3, 0.3, 0.6)  # m, m, rad: ... around the last stop (a move may go anywhere)
FRAMES_TO_REFINE = 20  # frames it then takes around what it found ...
REFINE_SPREAD = (0.02, 0.02, 0.02)  # m, m, rad: ... with this spread
GROUND_PARTICLES = 3000  # three times the agent's: the wide look must not settle on a near miss


class CheckError(RuntimeError):
    """A check that cannot conclude: the camera does not see the robot where it should be, or a
    drive stopped during a motion (which then did not happen as commanded)."""


def _stop_on_fault(bank: WheelDrives, during: str) -> None:
    """A drive fault (a stop of its own, or the driver's) ends the check: whatever the wheels and
    the camera measured of ``during`` is no measure of the robot's build."""
    faults = bank.read().faults
    if faults:
        causes = "; ".join(fault.message for fault in faults)
        raise CheckError(
            f"a drive stopped during {during} ({causes}): nothing is concluded from it: run the check again"
        )


class _GroundCamera:
    """Frames and localization for the ground check: the robot's camera, or in ``--sim`` the
    simulated camera rendering a simulated body that the simulated drives move (turned, with
    ``--inject-turned-drives``).

    Built before the drives are enabled (the camera and its tables take longer to set up than
    the drives wait for the host's heartbeat); :meth:`place` puts the simulated body on the floor.
    """

    def __init__(self, args, robot, simulated) -> None:
        from localization.localizer import Localizer
        from localization.mcl import MCLSettings

        self._args, self._robot, self._simulated = args, robot, simulated
        self._plant: SimulatedRobot | None = None
        camera = robot.camera
        settings = MCLSettings(particles=GROUND_PARTICLES)
        self.localizer = Localizer(robot.fleet.field_map, camera.camera_model, settings, camera.colors, seed=robot.id)
        if simulated is not None:
            from drivers.sim.camera import SimulatedCamera

            self._renderer = SimulatedCamera(robot.fleet.field_map, robot.camera.camera_model, seed=1)
        else:
            from robot_agent.hardware import robot_camera

            self._source = robot_camera(robot, args.camera).start()
            self._last = 0.0

    def place(self) -> None:
        """The robot is on the floor at ``--ground`` from now on (simulation: from here the
        wheels move the body; before, they spun in the air)."""
        if self._simulated is not None:
            from drivers.sim.plant import SimulatedRobot, TurnedDriveFrame

            kinematics = self._robot.drive.kinematics
            if self._args.inject_turned_drives:
                kinematics = TurnedDriveFrame(kinematics, math.radians(self._args.inject_turned_drives))
            self._plant = SimulatedRobot(self._simulated, kinematics, self._robot.drive.gearing, self._args.ground)

    def tick(self) -> None:
        """Once per control step: the simulated body follows its wheels."""
        if self._plant is not None:
            self._plant.step()

    def frame(self):
        """A frame newer than the last one (None if the camera gave none within a second)."""
        if self._simulated is not None:
            assert self._plant is not None, "place() the robot first"
            return self._renderer.render(self._plant.step())
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            newest = self._source.latest()
            if newest is not None and newest[1] > self._last:
                self._last = newest[1]
                return newest[0]
            time.sleep(0.005)
        return None

    def close(self) -> None:
        if self._simulated is None:
            self._source.close()


def _localize_at_rest(bank, camera: _GroundCamera, around, min_confidence: float):
    """The pose (x, y, θ) the camera sees, the robot standing still near ``around``; the drives
    get zero setpoints meanwhile (they hold only while setpoints keep coming). No odometry goes
    in: the check is whether odometry is right."""
    localizer = camera.localizer

    def look(guess, spread, frames: int):
        localizer.initialize(guess, spread)
        for _ in range(frames):
            bank.set_wheel_speeds(np.zeros(len(bank.node_ids)))
            localizer.predict(np.zeros(3))  # standing still, with the filter's least noise
            localizer.correct(camera.frame())
        return localizer.estimate()

    found = look(around, REST_SPREAD, FRAMES_AT_REST)  # wide: a move may have gone anywhere
    estimate = look(found.pose, REFINE_SPREAD, FRAMES_TO_REFINE)  # then narrow, around what it found
    if estimate.confidence < min_confidence:
        raise CheckError(
            f"the camera cannot localize the robot near {around[0]:.2f}, {around[1]:.2f}, {around[2]:.2f} "
            f"(confidence {estimate.confidence:.2f}): is it on the field at the --ground pose?"
        )
    return estimate.pose


def _confirm(args, question: str, refused: str) -> bool:
    """Whether the operator says yes to ``question`` (``--yes``: without asking); no answer, or
    no terminal to ask on, is no (one line: ``refused``, or how to go on without one)."""
    if args.yes:
        return True
    try:
        answer = input(f"{question} [y/N] ")
    except EOFError:
        print()  # the question's line end
        print(
            f"omni-calibrate {args.command}: no answer (no terminal): give --yes to go on without one", file=sys.stderr
        )
        return False
    if answer.strip().lower() in ("y", "yes"):
        return True
    print(refused, file=sys.stderr)
    return False


def _confirm_ground(args) -> bool:
    """Asked with the drives disabled (they hold only while setpoints keep coming)."""
    x, y, theta = args.ground
    question = (
        f"The robot will drive 0.25 m forward, 0.25 m left and turn 36° on the spot. Is it on the floor at "
        f"{x:g}, {y:g}, {theta:g} with 0.5 m clear around it?"
    )
    return _confirm(args, question, "not driving on the floor")


def _ground_check(args, robot, bank, camera: _GroundCamera):
    """Drive the moves of GROUND_MOVES on the floor (``bank`` started) and compare odometry with
    the camera: the :class:`GeometryReport`."""
    from drivers.drive_geometry import Move, body_displacement, check_moves
    from drivers.odometry import WheelOdometry

    kinematics = robot.drive.kinematics
    min_confidence = robot.supervisor.min_confidence
    moves = []
    camera.place()
    pose = _localize_at_rest(bank, camera, args.ground, min_confidence)
    print(f"on the floor: the camera sees the robot at {pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}")
    for name, body in GROUND_MOVES:
        print(f"driving {name} at (u, v, ω) = {body}")
        odometry = WheelOdometry(kinematics)
        odometry.update(bank.read().angles)
        wheels = kinematics.wheel_speeds(*body)
        started = time.monotonic()
        while time.monotonic() - started < MOVE_S + SETTLE_S:
            moving = time.monotonic() - started < MOVE_S
            bank.set_wheel_speeds(wheels if moving else np.zeros(len(wheels)))
            camera.tick()
            odometry.update(bank.read().angles)
            time.sleep(0.01)
        _stop_on_fault(bank, name)
        end = _localize_at_rest(bank, camera, pose, min_confidence)
        moves.append(Move(name, odometry.pose, body_displacement(pose, end)))
        wheels_said, seen = moves[-1].odometry, moves[-1].seen
        print(
            f"  wheels: {wheels_said[0]:+.3f} m, {wheels_said[1]:+.3f} m, {math.degrees(wheels_said[2]):+.1f}°; "
            f"camera: {seen[0]:+.3f} m, {seen[1]:+.3f} m, {math.degrees(seen[2]):+.1f}°"
        )
        pose = end
    return check_moves(moves)


# -- clock ------------------------------------------------------------------------------------
def measure_clock(robot, exchanges: int) -> list:
    """The answered ones of ``exchanges`` clock exchanges with the fleet's time master
    (:class:`comms.clock.ClockSample`), from a session beside the robot's agent; SessionError
    when no session can be opened."""
    from comms.clock import ClockSynchronizer, FleetClock
    from comms.publisher import Identity
    from comms.session import open_session
    from robot_agent.geometry import LEADER

    session = open_session(robot.comms.observer())  # also beside a running agent
    try:
        identity = Identity.new(robot.fleet.name, robot.id)
        sync = ClockSynchronizer(
            session, identity, FleetClock(), master=LEADER, limits=robot.fleet.network.clock_limits
        )
        return [sample for _ in range(max(1, exchanges)) if (sample := sync.exchange(timeout=0.5)) is not None]
    finally:
        session.close()


def clock_command(args) -> int:
    from comms.session import SessionError

    robot = load_robot_config(args.config)
    try:
        samples = measure_clock(robot, args.exchanges)
    except SessionError as exc:
        print(f"omni-calibrate clock: {exc}", file=sys.stderr)
        return 1
    if not samples:
        print(f"omni-calibrate clock: no answer from the time master of fleet {robot.fleet.name!r}", file=sys.stderr)
        return 1
    offsets = np.array([s.offset for s in samples]) * 1e3
    trips = np.array([s.round_trip for s in samples]) * 1e3
    print(f"{len(samples)} of {args.exchanges} exchanges answered")
    print(f"offset     min {offsets.min():+.3f}  median {np.median(offsets):+.3f}  max {offsets.max():+.3f} ms")
    print(f"round trip min {trips.min():.3f}  median {np.median(trips):.3f}  max {trips.max():.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
