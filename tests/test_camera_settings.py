"""The real camera opened as a camera: the robot file's pixel format and rate and the camera
model's size, set on the device the same way by the agent, ``omni-doctor`` and ``omni-calibrate``,
read back and refused in one line when the device will not take them; one driver buffer, frames
queued while nobody read dropped, and each frame stamped with its driver's capture time.

On a machine without a camera, against :mod:`fake_v4l2` (OpenCV's V4L2 backend as it behaves on
a device); the code path to a real device is the same, and a missing one is opened for real
(``test_command_lines.py``: one line, no OpenCV warning).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import cv2
import pytest
from fake_v4l2 import FakeV4l2Device, frame_number, install

from drivers.camera import CameraError, open_v4l2, v4l2_camera
from drivers.cameras import CaptureSettings
from robot_agent.config.robot import load_robot_config
from robot_agent.hardware import robot_camera
from tools import calibrate, doctor

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
DEVICE = "/dev/video7"
pytestmark = pytest.mark.timeout(120)


def robot_file(folder: Path, **camera: object) -> Path:
    """The example robot file with its ``[camera]`` at ``DEVICE`` and ``camera``'s keys."""
    shutil.copy(EXAMPLES / "fleet.toml", folder / "fleet.toml")
    text = (EXAMPLES / "robot.toml").read_text().split("\n[camera]")[0]
    keys = {"device": DEVICE, **camera}
    table = "\n".join(f"{key} = {value!r}".replace("'", '"') for key, value in keys.items())
    (folder / "robot.toml").write_text(f"{text}\n[camera]\n{table}\n")
    return folder / "robot.toml"


def test_the_agent_the_doctor_and_the_calibration_open_the_camera_the_same_way(tmp_path, monkeypatch, capsys):
    device = FakeV4l2Device(modes=((480, 480, "YUYV", 30.0), (480, 480, "MJPG", 25.0)))
    install(monkeypatch, {DEVICE: device})
    file = robot_file(tmp_path, pixel_format="MJPG", rate_hz=25.0)

    robot_camera(load_robot_config(file)).close()  # the agent's (robot_agent.hardware.real_hardware)
    assert doctor.main(["--config", str(file), "--skip", "can,drives,certificates,zenoh,clock"]) == 0
    doctors = capsys.readouterr().out
    monkeypatch.setattr("builtins.input", lambda prompt="": "")
    argv = ["camera", "--camera", DEVICE, "--config", str(file), "--pose", "1,1,0", "--out", str(tmp_path / "c.toml")]
    calibrate.main(argv)  # the fake's frames are black: no fit, but the camera was opened

    asked = [
        (cv2.CAP_PROP_BUFFERSIZE, 1),
        (cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*"MJPG")),
        (cv2.CAP_PROP_FRAME_WIDTH, 480),
        (cv2.CAP_PROP_FRAME_HEIGHT, 480),
        (cv2.CAP_PROP_FPS, 25.0),
    ]
    assert device.openings == [asked, asked, asked]
    assert all(camera.released for camera in device.cameras)
    assert f"ok    camera: {DEVICE}: " in doctors and "480×480 px MJPG at" in doctors, doctors
    assert "driver time stamps" in doctors


def test_a_device_that_will_not_take_the_settings_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    """A camera that has no 480×480 (the nominal model's size): the driver keeps its own size, and
    every frame would be a bad frame for the camera model. Before, the agent opened it as it was
    and the doctor set the size but never read it back."""
    install(monkeypatch, {DEVICE: FakeV4l2Device(modes=((640, 480, "YUYV", 30.0),))})
    config = load_robot_config(robot_file(tmp_path))
    said = "camera /dev/video7: asked for 480×480 YUYV at 30 Hz, it gives 640×480 YUYV at 30 Hz"
    with pytest.raises(CameraError) as refused:
        robot_camera(config)
    assert str(refused.value) == said
    assert doctor.main(["--config", str(config.file), "--skip", "can,drives,certificates,zenoh,clock"]) == 1
    assert f"FAIL  camera: {said}\n" in capsys.readouterr().out


def test_a_pixel_format_or_rate_the_device_lacks_is_refused(monkeypatch):
    install(monkeypatch, {DEVICE: FakeV4l2Device(modes=((480, 480, "YUYV", 30.0), (480, 480, "YUYV", 15.0)))})
    with pytest.raises(CameraError, match="asked for 480×480 MJPG at 30 Hz, it gives 480×480 YUYV at 30 Hz"):
        open_v4l2(DEVICE, CaptureSettings(pixel_format="MJPG"))
    with pytest.raises(CameraError, match="asked for 480×480 YUYV at 60 Hz, it gives 480×480 YUYV at 30 Hz"):
        open_v4l2(DEVICE, CaptureSettings(rate_hz=60.0))
    open_v4l2(DEVICE, CaptureSettings(rate_hz=15.0)).release()


def test_frames_queued_while_nobody_read_are_dropped(monkeypatch):
    """A driver that keeps four buffers whatever it is asked (some do): while nobody reads, they
    fill with the four frames after the last read, and a plain read hands out the oldest — what
    the camera saw a moment ago, not now (a robot that moved meanwhile is localized where it was).
    The capture drops them by their driver stamps."""
    device = FakeV4l2Device(least_buffers=4)
    install(monkeypatch, {DEVICE: device})

    plain = cv2.VideoCapture(DEVICE, cv2.CAP_V4L2)  # as the agent opened the camera before
    plain.read()
    time.sleep(0.3)  # nine periods: nobody reads
    woke = time.monotonic()
    ok, frame = plain.read()
    assert ok and device.cameras[0].exposures[frame_number(frame)] < woke - 0.2  # the hazard: a stale frame

    camera = open_v4l2(DEVICE, CaptureSettings())
    assert camera.buffers == 4
    camera.read()
    time.sleep(0.3)
    woke = time.monotonic()
    frame = camera.read()
    exposed = device.cameras[1].exposures[frame_number(frame)]
    assert exposed >= woke and camera.stamp == pytest.approx(exposed) and camera.dropped == 4
    camera.release()


def test_each_frame_carries_its_drivers_stamp(monkeypatch):
    """The frame source stamps a frame with its exposure as the driver stamped it, where it does;
    a driver without stamps has it stamped when it is read (never before the exposure)."""
    stamped, unstamped = FakeV4l2Device(), FakeV4l2Device(driver_stamps=False)
    install(monkeypatch, {DEVICE: stamped, "/dev/video8": unstamped})
    for device, name in ((stamped, DEVICE), (unstamped, "/dev/video8")):
        source = v4l2_camera(name, CaptureSettings()).start()
        try:
            deadline = time.monotonic() + 30.0
            while (newest := source.latest()) is None and time.monotonic() < deadline:
                time.sleep(0.01)
        finally:
            source.close()
        assert newest is not None
        frame, stamp = newest
        exposed = device.cameras[0].exposures[frame_number(frame)]
        assert stamp == pytest.approx(exposed, abs=1e-6) if device.driver_stamps else stamp >= exposed
        assert device.cameras[0].released  # closing the source releases the device
