"""The camera's frame thread (``drivers/camera.py``) under the agent unit's real-time scheduling.

The unit runs the agent at SCHED_FIFO, and every thread inherits it. FIFO does not share a CPU
between threads of equal priority: one that never sleeps keeps it. A camera whose frames take
longer than its period (a slow computer, the simulated camera's render under emulation) then
starved the control loop on its CPU: in the systemd test guest the agent stopped for minutes
between two SDO transfers of its start-up. The frame thread must leave the CPU to the loop.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.camera import FrameSource

PROJECT = Path(__file__).resolve().parent.parent

# A "control loop" (the main thread: 20 short sleeps) beside a camera whose grab takes 50 ms of
# pure Python (holding the GIL) at a 30 Hz rate, so it is always behind.
STARVED_LOOP = """
import time
import numpy as np
from drivers.camera import FrameSource

def grab():
    end = time.monotonic() + 0.05
    while time.monotonic() < end:
        pass
    return np.zeros((2, 2, 3), np.uint8)

source = FrameSource(grab, rate=30.0).start()
for _ in range(20):
    time.sleep(0.01)
source.close()
print("loop done, frames", source.frames)
"""


def fifo_on_one_cpu(argv: list[str]) -> list[str]:
    """``argv`` at SCHED_FIFO priority 10, on CPU 0 only (as the unit's agent on a one-core computer)."""
    return ["chrt", "--fifo", "10", "taskset", "--cpu-list", "0", *argv]


def can_run_real_time() -> str | None:
    """Why this machine cannot run a SCHED_FIFO process, or None."""
    if not (shutil.which("chrt") and shutil.which("taskset")):
        return "needs chrt and taskset (util-linux)"
    probe = subprocess.run(fifo_on_one_cpu(["true"]), capture_output=True, text=True, timeout=10)
    return None if probe.returncode == 0 else f"cannot run at SCHED_FIFO here: {probe.stderr.strip()}"


def test_a_camera_that_cannot_keep_up_leaves_the_cpu_to_the_control_loop_under_sched_fifo():
    reason = can_run_real_time()
    if reason:
        pytest.skip(reason)
    process = subprocess.Popen(
        fifo_on_one_cpu([sys.executable, "-c", STARVED_LOOP]),
        cwd=PROJECT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        # The loop needs about 0.3 s; a starved one never ends. This bounds the test's run time.
        output, _ = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, 9)
        output, _ = process.communicate()
        pytest.fail("the control loop never got the CPU back from the camera thread (SCHED_FIFO, one CPU)")
    assert process.returncode == 0 and "loop done" in output, output


def test_a_camera_behind_its_rate_does_not_burst_to_catch_up():
    """Frames come at most at the rate: after a stall the thread does not grab back-to-back to
    make up the frames it missed (that burst is the CPU the control loop needs)."""
    stamps: list[float] = []

    def grab():
        stamps.append(time.monotonic())
        if len(stamps) == 2:
            time.sleep(0.3)  # a stall of nine frame periods
        return np.zeros((2, 2, 3), np.uint8)

    source = FrameSource(grab, rate=30.0).start()
    try:
        deadline = time.monotonic() + 30.0
        while len(stamps) < 8 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        source.close()
    assert len(stamps) >= 8, stamps
    gaps = np.diff(stamps[2:8])
    assert np.all(gaps > 0.5 / 30.0), gaps  # a burst would show gaps near zero


def test_frames_processed_on_the_cameras_thread_keep_their_stamps_and_a_failing_one_is_said_once(caplog):
    """The agent extracts each frame's lines on the camera's thread (process_with): latest()
    gives what that made of the newest frame, with the frame's capture stamp. A processing that
    raises is a failed frame, never a dead thread, and is logged once, not at 30 Hz."""
    calls: list[float] = []

    def grab():
        calls.append(time.monotonic())
        return np.full((2, 2, 3), len(calls), np.uint8)

    source = FrameSource(grab, rate=100.0, captured_at_call=True)
    source.process_with(lambda frame, stamp: ("lines of frame", int(frame[0, 0, 0]), stamp))
    source.start()
    with pytest.raises(RuntimeError, match="process_with"):
        source.process_with(lambda frame, stamp: None)
    try:
        while source.frames < 3:
            time.sleep(0.01)
    finally:
        source.close()
    (kind, number, given), stamp = source.latest()
    assert kind == "lines of frame" and given == stamp  # the processing is given the frame's stamp
    assert calls[number - 2] < stamp <= calls[number - 1]  # that of the frame's grab

    def broken(frame, stamp):
        raise ValueError("a bug in the extraction")

    failing = FrameSource(grab, rate=100.0)
    failing.process_with(broken)
    with caplog.at_level("ERROR", logger="drivers.camera"):
        failing.start()
        try:
            while failing.processing_failures < 5:
                time.sleep(0.01)
        finally:
            failing.close()
    assert failing.latest() is None and failing.failures >= 5
    assert len([r for r in caplog.records if "processing a frame failed" in r.getMessage()]) == 1


# -- the robot file's camera sources (drivers.cameras) --------------------------------------------
def _newest(source, timeout: float = 5.0):
    deadline = time.monotonic() + timeout
    while (newest := source.latest()) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    return newest


def test_recorded_frames_play_as_a_camera_in_a_loop(tmp_path):
    """``[camera] source = "file"``: a folder of images in name order, or a video, played at the
    camera's rate and from the start again at the end (a bench or a replay without a camera)."""
    import cv2

    from drivers.cameras import CaptureSettings, open_camera

    folder = tmp_path / "frames"
    folder.mkdir()
    for index in range(3):
        cv2.imwrite(str(folder / f"frame{index}.png"), np.full((48, 64, 3), 10 * (index + 1), np.uint8))
    (folder / "notes.txt").write_text("not a frame")
    source = open_camera("file", str(folder), CaptureSettings(rate_hz=200.0)).start()
    try:
        deadline = time.monotonic() + 5.0
        seen = set()
        while (len(seen) < 3 or source.frames <= 3) and time.monotonic() < deadline:
            newest = source.latest()
            if newest is not None:
                seen.add(int(newest[0][0, 0, 0]))
            time.sleep(0.002)
        assert seen == {10, 20, 30} and source.frames > 3  # every image, and round again
        assert newest[0].shape == (48, 64, 3)
    finally:
        source.close()
    video = tmp_path / "run.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for index in range(4):
        writer.write(np.full((48, 64, 3), 50 * index, np.uint8))
    writer.release()
    played = open_camera("file", str(video), CaptureSettings(rate_hz=200.0)).start()
    try:
        assert _newest(played)[0].shape == (48, 64, 3)
        deadline = time.monotonic() + 5.0
        while played.frames < 10 and time.monotonic() < deadline:  # past its end: looped
            time.sleep(0.01)
        assert played.frames >= 10 and played.failures == 0
    finally:
        played.close()


def test_a_camera_source_that_cannot_open_says_which_in_one_line(tmp_path):
    from drivers.camera import CameraError
    from drivers.cameras import open_camera

    (tmp_path / "empty").mkdir()
    (tmp_path / "broken.avi").write_text("not a video")
    for device, says in (
        (tmp_path / "none", "not found"),
        (tmp_path / "empty", "a folder without images"),
        (tmp_path / "broken.avi", "not a video OpenCV reads"),
    ):
        with pytest.raises(CameraError, match=says) as raised:
            open_camera("file", str(device))
        assert str(device) in str(raised.value)
    with pytest.raises(ValueError, match="no camera source 'usb'; there are file, v4l2"):
        open_camera("usb", "/dev/video0")
