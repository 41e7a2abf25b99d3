"""omni-calibrate: camera, wheels (--sim fault injection), clock."""

from __future__ import annotations

import math
import shutil
from pathlib import Path as FilePath

import cv2
import numpy as np
import pytest
from test_localization import run
from zenoh_helpers import free_port

from comms.clock import ClockServer, FleetClock, SkewedClock
from comms.publisher import Identity
from comms.session import SessionSettings, open_session
from drivers.sim.camera import SimulatedCamera
from localization.camera import CameraModel
from localization.field import Field
from robot_agent.config.camera_file import camera_file_text, read_camera_file
from robot_agent.geometry import Path
from robot_agent.negative_values import pose_argument
from tools import calibrate
from tools.sim import robot_file_text

EXAMPLES = FilePath(__file__).resolve().parent.parent / "examples"
POSES = ["1,0.5,0.3", "-2,1.5,2", "3.5,-2,-1", "-5.5,-3,0.7", "6.5,2,-2.5", "0.3,-4,1.2"]


def true_camera() -> CameraModel:
    """The mirror centre 8 px off, the mapping 5 % longer at 3 m and curved differently."""
    nominal = CameraModel()
    distance = np.asarray(nominal.ground_distance_m)
    return CameraModel(
        center_px=(nominal.center_px[0] + 6.4, nominal.center_px[1] - 4.8),
        pixel_radius=nominal.pixel_radius,
        ground_distance_m=tuple(distance * (1.0 + 0.05 * (distance / 3.0) ** 2)),
        inner_px=nominal.inner_px,
        outer_px=nominal.outer_px,
    )


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calibration")
    truth = folder / "true.toml"
    truth.write_text(camera_file_text(true_camera()))
    out, picture = folder / "camera.toml", folder / "overlay.png"
    argv = ["camera", "--camera", "sim", "--sim-camera", str(truth), "--out", str(out), "--overlay", str(picture)]
    for pose in POSES:
        argv += ["--pose", pose]
    assert calibrate.main(argv) == 0
    return out, picture


def test_the_fitted_mapping_is_within_2_percent_and_the_centre_within_1_px(fitted):
    out, picture = fitted
    calibration, truth = read_camera_file(out), true_camera()
    model = calibration.model
    assert math.dist(model.center_px, truth.center_px) <= 1.0
    radii = np.linspace(float(truth.radius(0.5)), float(truth.radius(4.0)), 200)
    error = np.abs(model.distance(radii) - truth.distance(radii))
    assert np.all(error <= np.maximum(0.02 * truth.distance(radii), 0.03))
    assert cv2.imread(str(picture)) is not None
    assert calibration.colors is not None  # learned from the frames, and read back for the agent


def test_mcl_with_the_fitted_file_meets_the_localization_accuracy(fitted):
    model = read_camera_file(fitted[0]).model
    rows = run(Field(), Path.lemniscate(), true_camera=true_camera(), model=model, seconds=12.0)
    after = rows[rows[:, 0] > 2.0]
    assert math.sqrt(np.mean(after[:, 1] ** 2)) <= 0.03


def test_bad_camera_inputs_give_one_line_and_a_non_zero_exit(tmp_path, capsys):
    black = tmp_path / "black.png"
    cv2.imwrite(str(black), np.zeros((480, 480, 3), np.uint8))
    out = str(tmp_path / "camera.toml")
    assert calibrate.main(["camera", "--camera", str(black), "--pose", "1,1,0", "--out", out]) == 1
    assert calibrate.main(["camera", "--camera", "sim", "--pose", "30,0,0", "--out", out]) == 1
    assert calibrate.main(["camera", "--camera", str(tmp_path / "missing.png"), "--pose", "1,1,0", "--out", out]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line]
    assert len(lines) == 3 and "Traceback" not in "".join(lines)
    assert "body" in lines[0] or "no field lines" in lines[0] or "crossings" in lines[0]
    assert "off the field" in lines[1] and lines[2].endswith("missing.png: not found")  # no OpenCV warning
    assert not (tmp_path / "camera.toml").exists()


def test_saved_frames_listed_with_their_poses_calibrate_the_camera(tmp_path, capsys):
    """A views file (IMAGE X,Y,THETA per line, paths beside it): the frames a lab saved on the
    field, several per run, fitted as the live camera's would be."""
    truth = true_camera()
    camera = SimulatedCamera(Field(), truth, seed=7)
    lines = ["# saved on the field", ""]
    for number, pose in enumerate(POSES):
        cv2.imwrite(str(tmp_path / f"frame{number}.png"), camera.render(pose_argument(pose)))
        lines.append(f"frame{number}.png   {pose}  # pose {number}")
    (tmp_path / "views.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "camera.toml"
    assert calibrate.main(["camera", "--views", str(tmp_path / "views.txt"), "--out", str(out)]) == 0
    assert f"in {len(POSES)} frame(s)" in capsys.readouterr().out
    assert math.dist(read_camera_file(out).model.center_px, truth.center_px) <= 1.0


def test_a_views_file_line_that_is_not_a_view_names_its_line(tmp_path, capsys):
    (tmp_path / "views.txt").write_text("frame0.png 1,1,0\nframe1.png 1,1\n")
    argv = ["camera", "--views", str(tmp_path / "views.txt"), "--out", str(tmp_path / "camera.toml")]
    assert calibrate.main(argv) == 2
    assert "views.txt line 2: expected X,Y,THETA" in capsys.readouterr().err


def test_a_calibration_that_fails_its_check_leaves_the_camera_file_as_it_was(tmp_path, capsys, monkeypatch):
    """A fit whose residuals fail the check (here a check made strict enough that one frame
    fails it): the robot's camera file (``--out``) keeps the calibration it had; the poor one goes
    beside it, saying so."""
    monkeypatch.setattr(calibrate, "POOR_RESIDUAL_M", 0.001)
    out = tmp_path / "camera.toml"
    out.write_text(camera_file_text(CameraModel()))
    before = out.read_text()
    argv = ["camera", "--camera", "sim", "--pose", "-8.5,-5.5,0.3", "--out", str(out)]
    assert calibrate.main(argv) == 1
    errors = capsys.readouterr().err
    rejected = tmp_path / "camera.rejected.toml"
    assert out.read_text() == before and rejected.exists(), errors
    assert f"{out} not written, the fit is in {rejected}" in errors


def test_wheels_pass_on_correct_wiring_lifted_and_on_the_ground(capsys):
    argv = ["wheels", "--config", str(EXAMPLES / "robot.toml"), "--sim", "--yes", "--ground", "1,0.5,0.3"]
    assert calibrate.main(argv) == 0
    output = capsys.readouterr().out
    assert "spinning wheel 1" in output and "match the configuration" in output
    assert "driving +x" in output and "driving +y" in output and "driving +ω" in output
    assert "geometry: +x, +y and +ω move the robot as eq. 7 says" in output


def test_a_wrong_sign_and_a_swapped_pair_are_detected(capsys):
    argv = [
        "wheels",
        "--config",
        str(EXAMPLES / "robot.toml"),
        "--sim",
        "--yes",
        "--inject-wrong-sign",
        "2",
        "--inject-swap",
        "1,3",
    ]
    assert calibrate.main(argv) == 1
    output = capsys.readouterr().out
    assert "wheel 2: the encoder counts backwards" in output
    assert "[kinematics] wheel_signs = [1, -1, 1]" in output
    assert "[drives] node_ids = [3, 2, 1]" in output


def test_wrong_encoder_counts_are_detected(capsys):
    argv = ["wheels", "--config", str(EXAMPLES / "robot.toml"), "--sim", "--yes", "--inject-counts", "3:4000"]
    assert calibrate.main(argv) == 1
    output = capsys.readouterr().out
    measured = int(output.split("encoder_counts_per_turn = ")[1].split()[0])
    assert measured == pytest.approx(4000, rel=0.02)  # from 1 s at steady speed
    # The drive says so too (0x3000:05): the agent would have refused to start with this file.
    assert "wheel 3: the drive's 0x3000:05 main sensor resolution is 4000 increments per turn" in output


def test_a_robot_built_90_degrees_off_is_caught_on_the_ground_and_only_there(capsys):
    """Wheel 1 mounted at +30° (δ read as a mounting angle) turns the drive
    frame by +90°. Lifted, every wheel turns the right way; on the floor, +x goes left."""
    argv = ["wheels", "--config", str(EXAMPLES / "robot.toml"), "--sim", "--yes"]
    assert calibrate.main([*argv, "--ground", "-2,1,0.3", "--inject-turned-drives", "90"]) == 1
    output = capsys.readouterr().out
    lifted, ground = output.split("on the floor:")
    assert "problems" not in lifted and "backwards" not in lifted
    assert "commanded +x" in ground and "commanded +y" in ground and "commanded +ω" not in ground
    turn = float(ground.split("the drive frame is turned by ")[1].split("°")[0])
    assert turn == pytest.approx(90.0, abs=5.0)
    assert "mount wheel 1 at -60°, wheel 2 at +60°, wheel 3 at +180°" in ground


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--inject-turned-drives", "90"], "--inject-turned-drives shows only on the floor"),
        (["--ground", "1,0.5,0.3", "--inject-turned-drives", "-90", "--no-sim"], "--inject-turned-drives needs --sim"),
        (["--ground", "1,x,0.3"], "expected X,Y,THETA"),
        (["--ground", "30,0,0"], "--ground 30,0: off the 18 × 12 m field"),
        (["--inject-wrong-sign", "4"], "--inject-wrong-sign: '4' is no wheel of this robot (wheels 1 to 3)"),
        (["--inject-swap", "1"], "--inject-swap: expected two wheels A,B, got '1'"),
        (["--inject-counts", "0:4000"], "--inject-counts: '0' is no wheel of this robot"),
        # The real camera's path, as far as this machine allows (it has no /dev/video9).
        (["--ground", "1,0.5,0.3", "--camera", "/dev/video9", "--no-sim"], "camera /dev/video9: cannot open"),
    ],
)
def test_bad_ground_arguments_are_one_line(extra, message, capsys):
    sim = [] if "--no-sim" in extra else ["--sim"]
    argv = ["wheels", "--config", str(EXAMPLES / "robot.toml"), *sim, "--yes", *(a for a in extra if a != "--no-sim")]
    try:
        code = calibrate.main(argv)
    except SystemExit as exit:  # argparse's own one-line usage error
        code = exit.code
    assert code == 2
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error


def test_clock_offset_and_round_trip_to_the_master(tmp_path, capsys):
    port = free_port()
    shutil.copy(EXAMPLES / "fleet.toml", tmp_path / "fleet.toml")
    (tmp_path / "robot.toml").write_text(robot_file_text(1, port))  # a follower connecting to port
    assert calibrate.main(["clock", "--config", str(tmp_path / "robot.toml"), "--exchanges", "3"]) == 1  # no master yet
    master = open_session(SessionSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    try:
        server = ClockServer(master, Identity.new("lab", 0), FleetClock(SkewedClock(offset=0.25)))
        assert calibrate.main(["clock", "--config", str(tmp_path / "robot.toml"), "--exchanges", "10"]) == 0
        output = capsys.readouterr().out
        assert "exchanges answered" in output and "round trip" in output
        server.close()
    finally:
        master.close()


def test_a_missing_v4l2_camera_is_one_line(tmp_path, capsys):
    """The real-camera path, as far as this machine allows (it has no /dev/video9)."""
    argv = ["camera", "--camera", "/dev/video9", "--pose", "1,1,0", "--out", str(tmp_path / "c.toml")]
    assert calibrate.main(argv) == 2
    errors = capsys.readouterr().err
    assert errors.startswith("omni-calibrate camera: camera /dev/video9: cannot open") and len(errors.splitlines()) == 1


def test_a_drive_that_stops_during_a_floor_move_ends_the_check_without_a_verdict(monkeypatch, capsys):
    """A drive that stops mid-move (here an overcurrent in the first move or the second; on a
    loaded machine its lost heartbeat) leaves a move that never happened: no verdict on the
    geometry from it (it said "commanded +ω: ... 0.54 × the turn")."""
    ticks = {"n": 0}
    tick = calibrate._GroundCamera.tick

    def tick_with_a_fault(camera) -> None:
        ticks["n"] += 1
        if ticks["n"] == 60:  # a move is 1.65 s of 10 ms ticks and their work
            camera._simulated.inject_overcurrent(2)
        tick(camera)

    monkeypatch.setattr(calibrate._GroundCamera, "tick", tick_with_a_fault)
    argv = ["wheels", "--config", str(EXAMPLES / "robot.toml"), "--sim", "--yes", "--ground", "-2,1,0.3"]
    assert calibrate.main(argv) == 1
    output = capsys.readouterr()
    assert "on the floor" in output.out and "problems found" not in output.out, output.out
    line = output.err.strip()
    assert line.startswith("omni-calibrate wheels: a drive stopped during +"), line
    assert "(EPOS node 2: EMCY 0x2310 overcurrent" in line, line
    assert line.endswith("nothing is concluded from it: run the check again"), line
