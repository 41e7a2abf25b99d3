"""Localization figures: cost per frame and accuracy in closed loop on the simulated camera.

    python bench/localization.py [--json]

Costs (median, p95 over a drive along the paper's path, the filter tracking the robot):
rendering a frame (the simulated camera, which costs nothing on a robot), line extraction, the
MCL update at 300 / 1000 / 3000 particles × 100 points, the particles' motion by odometry before
each update (1000 particles), and extraction + update with 1000 particles and with the agent's
adaptive count (300 while tracking), each with the filter's median position error, to show it
tracked. Accuracy (after the first
2 s, 20 s at 0.4 m/s, 30 fps, odometry with 2 % scale noise): position and heading RMS with the
nominal camera and with a mismatched one (centre 5 px off, radial mapping 3 % off); seconds to
relocalize after a 2 m kidnap; seconds to converge from a global start with the symmetry hint.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import _paths  # noqa: F401 (first: puts the repository on sys.path, keeps bench/can.py from shadowing python-can)
import numpy as np
from test_localization import run, settled_after

from drivers.sim.camera import SimulatedCamera
from localization.camera import CameraModel
from localization.field import Field
from localization.lines import LineExtractor
from localization.mcl import MCLSettings, MonteCarloLocalization
from localization.se2 import between
from robot_agent.geometry import Path
from tools.machine_pace import timing


def costs(field: Field, path: Path) -> list[dict]:
    """Per frame along the path. The filter tracks, as on a robot: before each update its
    particles move by the motion between the frames' poses (exact odometry, with the filter's
    own motion noise). Without that (this bench until the commit that added it) it was lost
    after the first frames, 1.8 m off at the median, and its figures were those of a lost
    filter resampling random particles over the whole field every frame."""
    model = CameraModel()
    camera, extractor = SimulatedCamera(field, model, seed=1), LineExtractor(model)
    poses = poses_along(path)
    motions = [between(before, after) for before, after in zip(poses[:1] + poses[:-1], poses, strict=True)]
    frames, points, render_s, extract_s = [], [], [], []
    for pose in poses:
        start = time.perf_counter()
        frame = camera.render(pose)
        render_s.append(time.perf_counter() - start)
        start = time.perf_counter()
        found = extractor.extract(frame)
        extract_s.append(time.perf_counter() - start)
        frames.append(frame)
        points.append(found)
    rows = [timing("render frame (simulation only)", render_s), timing("line extraction", extract_s)]
    rng = np.random.default_rng(0)
    for particles in (300, 1000, 3000):
        mcl = MonteCarloLocalization(field, MCLSettings(particles=particles, tracking_particles=None), seed=2)
        mcl.initialize(poses[0])
        update_s, motion_s = [], []
        for motion, found in zip(motions, points, strict=True):
            mcl.predict(motion)
            chosen = found[rng.choice(len(found), 100, replace=len(found) < 100)]
            start = time.perf_counter()
            mcl.move_particles()  # the odometry since the last frame (predict only composes it)
            motion_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            mcl.update(chosen)
            update_s.append(time.perf_counter() - start)
        rows.append(timing(f"MCL update, {particles} particles x 100 points", update_s, particles=particles))
        if particles == 1000:
            rows.append(timing("MCL motion (the particles moved by odometry), 1000 particles", motion_s))
    for name, tracking in (("1000 particles", None), ("the agent's: 1000, 300 while tracking", 300)):
        rows.append(frame_work(field, extractor, poses, frames, name, tracking))
    return rows


def poses_along(path: Path) -> list[tuple[float, float, float]]:
    """The bench's drive: 200 poses (x, y, θ) [m, m, rad] along the first 12 m of ``path``."""
    return [(*path.point(s), float(path.heading(s))) for s in np.linspace(0.0, 12.0, 200)]


def drive_along(path: Path, field: Field) -> tuple[list, list]:
    """:func:`poses_along` and the simulated camera's frames from them (as :func:`costs` renders)."""
    camera = SimulatedCamera(field, CameraModel(), seed=1)
    poses = poses_along(path)
    return poses, [camera.render(pose) for pose in poses]


def frame_work(
    field: Field, extractor: LineExtractor, poses: list, frames: list, name: str, tracking: int | None
) -> dict:
    """A frame's work (line extraction + MCL update, 1000 particles, ``tracking`` while
    tracking) along ``poses`` with their ``frames``, back to back, the particles moved by the
    exact odometry between frames; with the filter's median position error."""
    motions = [between(before, after) for before, after in zip(poses[:1] + poses[:-1], poses, strict=True)]
    mcl = MonteCarloLocalization(field, MCLSettings(particles=1000, tracking_particles=tracking), seed=3)
    mcl.initialize(poses[0])
    combined, errors = [], []
    for motion, frame, pose in zip(motions, frames, poses, strict=True):
        mcl.predict(motion)
        mcl.move_particles()  # timed on its own in costs(), as it was when predict moved them
        start = time.perf_counter()
        mcl.update(extractor.extract(frame))
        combined.append(time.perf_counter() - start)
        estimate = mcl.estimate()
        errors.append(math.hypot(estimate.x - pose[0], estimate.y - pose[1]))
    return timing(
        f"line extraction + MCL update ({name})", combined, position_error_median_m=round(float(np.median(errors)), 4)
    )


def accuracy(field: Field, path: Path) -> list[dict]:
    out = []
    for name, camera in (("nominal camera", None), ("mismatched camera", CameraModel().with_changes((5.0, 0.0), 1.03))):
        rows = run(field, path, true_camera=camera)
        after = rows[rows[:, 0] > 2.0]
        out.append(
            {
                "measure": f"accuracy, {name}",
                "position_rms_m": round(float(math.sqrt(np.mean(after[:, 1] ** 2))), 4),
                "position_max_m": round(float(after[:, 1].max()), 4),
                "heading_rms_deg": round(float(math.degrees(math.sqrt(np.mean(after[:, 2] ** 2)))), 3),
            }
        )
    kidnap = run(field, path, seconds=14.0, kidnap_at=8.0)
    out.append({"measure": "kidnapped 2 m: relocalized after", "seconds": round(settled_after(kidnap, 8.0), 2)})
    start = run(field, path, seconds=10.0, start="global")
    out.append(
        {"measure": "global start (symmetry hint): converged after", "seconds": round(settled_after(start, 0.0), 2)}
    )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)
    field, path = Field(), Path.lemniscate()
    for row in [*costs(field, path), *accuracy(field, path)]:
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            values = ", ".join(f"{k} {v}" for k, v in row.items() if k != "measure")
            print(f"{row['measure']:52s} {values}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
