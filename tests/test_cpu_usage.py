"""CPU accounting of the agent's loop (robot_agent.runtime.cpu_usage): the simulated hardware's threads
are counted apart from the agent's."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from robot_agent.runtime.cpu_usage import CpuMeter


def _spin(count: int) -> int:
    """CPU work in Python (it holds the GIL), ``count`` steps of it."""
    total = 0
    for i in range(count):
        total += i * i
    return total


def _spin_then_wait(done: threading.Event, release: threading.Event) -> None:
    _spin(300_000)
    done.set()
    release.wait(30.0)


def test_the_simulation_threads_are_counted_apart_from_the_agent():
    meter = CpuMeter(lambda thread: thread.name == "sim camera")
    release = threading.Event()
    threads, done = [], []
    for name in ("sim camera", "agent notifier"):
        finished = threading.Event()
        threads.append(threading.Thread(target=_spin_then_wait, args=(finished, release), name=name))
        done.append(finished)
        threads[-1].start()
    try:
        assert all(finished.wait(30.0) for finished in done)
        usage = meter.usage()  # both threads alive (waiting), their CPU clocks readable
    finally:
        release.set()
        for thread in threads:
            thread.join(30.0)
    by_name = {name.rsplit(" (", 1)[0]: seconds for name, seconds in usage.threads.items()}
    assert by_name["sim camera"] > 0.0 and by_name["agent notifier"] > 0.0
    assert usage.simulation_s == pytest.approx(by_name["sim camera"], abs=1e-4)  # only the simulation's thread
    assert usage.agent_s == usage.process_s - usage.simulation_s  # the agent: all the rest
    assert usage.loop_s == pytest.approx(by_name["MainThread"], abs=1e-4)
    assert "agent" in usage.summary() and "simulated hardware" in usage.summary()
    assert set(usage.as_dict()) >= {"wall_s", "process_s", "agent_s", "loop_s", "simulation_s", "threads"}


def test_the_agents_own_work_on_a_simulation_thread_is_the_agents():
    """The agent extracts each frame's lines on the camera's thread; in simulation that thread
    also renders the frames. The extraction's CPU is the agent's (on a robot it is all of that
    thread's), the rendering's the simulation's."""
    from drivers.camera import FrameSource

    frames = []
    parked, release = threading.Event(), threading.Event()

    def grab() -> np.ndarray:
        if len(frames) == 5:  # five frames rendered and processed: hold still while measured
            parked.set()
            release.wait(30.0)
        frames.append(_spin(100_000))
        return np.zeros((2, 2, 3), np.uint8)

    camera = FrameSource(grab, rate=200.0, name="sim camera")
    camera.process_with(lambda frame, stamp: _spin(300_000))
    meter = CpuMeter(lambda thread: thread.name == "sim camera", lambda: camera.processing_s)
    camera.start()
    try:
        assert parked.wait(30.0)
        usage = meter.usage()  # the camera's thread waits meanwhile: both clocks read at one point
        processed = camera.processing_s
    finally:
        release.set()
        camera.close()
    by_name = {name.rsplit(" (", 1)[0]: seconds for name, seconds in usage.threads.items()}
    assert 0.0 < processed < by_name["sim camera"]
    # The thread's time less its processing: what the simulation alone took. The thread is parked
    # while the meter reads both (it used to run on between the two readings, by up to a frame's
    # work: 0.032 s more than the bound on a slow machine).
    assert usage.simulation_s == pytest.approx(by_name["sim camera"] - processed, abs=0.01)
    assert usage.simulation_s < 0.6 * by_name["sim camera"]  # a quarter of each frame's work is rendering
    assert usage.agent_s == usage.process_s - usage.simulation_s
    parts = usage.parts("sim camera")
    assert parts["agent: frames (extraction, MCL)"] == pytest.approx(processed, abs=0.01)
    assert parts["simulated camera"] == pytest.approx(by_name["sim camera"] - processed, abs=0.01)
    assert parts["simulated drives"] == pytest.approx(0.0, abs=0.01)  # no other simulation thread
    assert sum(parts.values()) == pytest.approx(usage.process_s)


def test_the_simulations_own_work_on_the_loop_is_the_simulations():
    """The loop steps the simulated body to the instant of the run log's true pose (on a robot
    there is none): that CPU is the simulation's, though the loop's thread spends it."""
    import time

    stepped = [0.0]
    meter = CpuMeter(lambda thread: False, simulation_on_agent=lambda: stepped[0])
    _spin(100_000)  # the agent's own work on the loop
    started = time.thread_time()
    _spin(300_000)  # the simulation's, on the same thread
    stepped[0] += time.thread_time() - started
    usage = meter.usage()
    assert stepped[0] > 0.0
    assert usage.simulation_s == pytest.approx(stepped[0], abs=1e-6)  # no simulation thread: only that
    assert usage.loop_s > usage.simulation_s  # the loop's thread did both
    assert usage.agent_s == usage.process_s - usage.simulation_s
    parts = usage.parts("sim camera")
    assert parts["simulated body"] == pytest.approx(stepped[0], abs=1e-6)
    assert parts["agent: control loop"] == pytest.approx(usage.loop_s - stepped[0], abs=1e-6)
    assert parts["simulated camera"] == parts["simulated drives"] == pytest.approx(0.0, abs=1e-6)
    assert sum(parts.values()) == pytest.approx(usage.process_s)


def test_a_cpu_file_of_an_earlier_agent_still_reads(tmp_path):
    """``robot<N>.cpu.json`` written before the frames' and body's shares were kept: read, as 0."""
    import json

    from robot_agent.runtime.cpu_usage import CpuUsage

    path = tmp_path / "robot0.cpu.json"
    path.write_text(json.dumps({"wall_s": 10.0, "process_s": 2.0, "loop_s": 1.0, "simulation_s": 0.5, "threads": {}}))
    usage = CpuUsage.read(path)
    assert (usage.frames_s, usage.body_s, usage.agent_s) == (0.0, 0.0, 1.5)
