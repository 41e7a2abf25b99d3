"""Self-localization as the agent uses it: odometry in, frames in, a pose with a confidence out.

``Localizer`` joins the line extractor and the particle filter. Given the time of each
odometry step and of each frame's capture (monotonic seconds, the same clock), a frame used
some milliseconds after it was taken is first carried to the present: its line points are
moved into the body frame of the last odometry step by the odometry since the capture (a
short chain of stamped dead-reckoned poses, interpolated at the capture time; a frame taken
after the last step is carried back to it by that step's rate). Without that,
the filter compares what the camera saw then with where odometry has already moved the
particles, and the estimate trails a moving robot by speed × age. Bad input never raises into
the caller: a missing frame, a frame of the wrong size or type, a black or saturated frame, or
one with too few line points is skipped; the filter keeps predicting from odometry, the
confidence decays with every skipped frame, and the event is logged (at most once per kind per
``log_period`` seconds, with a count).

A frame's use is two steps: :meth:`Localizer.measure` (the extractor only: its line points, or
why it cannot be used) and :meth:`Localizer.correct_measurement` (the filter only), so that a
caller can run the first where the frame arrives. Single-threaded: the agent shares it between
its threads through robot_agent/runtime/concurrent_localizer.py.
"""

from __future__ import annotations

import bisect
import logging
import math
import time
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from localization.camera import CameraModel
from localization.field import Field
from localization.lines import BadFrame, ColorClasses, LineExtractor
from localization.mcl import MCLSettings, MonteCarloLocalization, PoseEstimate
from localization.se2 import Pose, between, compose

log = logging.getLogger(__name__)

MIN_POINTS = 8
CONFIDENCE_DECAY = 0.85  # per skipped frame
ODOMETRY_CHAIN = 64  # stamped odometry steps kept for carrying frames to the present (1.3 s at 50 Hz)
MAX_AHEAD_S = 0.1  # a frame this long after the last odometry step is carried back no further (a stalled loop) [s]


@dataclass(frozen=True)
class LineMeasurement:
    """What one frame gave: its line points (N, 2) [m] in the robot frame at its capture, or
    None and the problem (kind, detail) that made it unusable."""

    points: NDArray | None
    problem: tuple[str, str] | None = None


class Localizer:
    """Frames + odometry → pose estimates (world frame, with covariance and confidence)."""

    def __init__(
        self,
        field: Field,
        camera: CameraModel,
        settings: MCLSettings | None = None,
        colors: ColorClasses | None = None,
        seed: int = 0,
        log_period: float = 5.0,
    ) -> None:
        self.extractor = LineExtractor(camera, colors=colors)
        self.filter = MonteCarloLocalization(field, settings, seed)
        self.skipped: Counter[str] = Counter()
        self.frames = 0
        self._penalty = 1.0
        self._log_period = log_period
        self._logged: dict[str, float] = {}
        # (stamp [s], dead-reckoned pose in the odometry's own frame), oldest first.
        self._chain: deque[tuple[float, Pose]] = deque(maxlen=ODOMETRY_CHAIN)

    def initialize(self, pose: tuple[float, float, float], std=(0.1, 0.1, 0.1)) -> None:
        self.filter.initialize(pose, std)

    def initialize_global(
        self,
        toward: tuple[float, float] | None = None,
        within: float | None = None,
        heading: tuple[float, float] | None = None,
    ) -> None:
        """A search of the field, its half towards ``toward`` (the symmetry hint), or the disc of
        radius ``within`` about it, headings near ``heading`` (θ, tolerance [rad]) if given
        (:meth:`MonteCarloLocalization.initialize_global`)."""
        self.filter.initialize_global(toward, within, heading)

    def predict(self, displacement: ArrayLike, stamp: float | None = None) -> None:
        """Odometry since the last call: (Δx, Δy, Δθ) in the body frame [m, m, rad], measured
        up to ``stamp`` (monotonic [s]; give it to let frames be carried to the present)."""
        if isinstance(displacement, tuple) and len(displacement) == 3:  # the loop's odometry: floats
            step: object = displacement
            values = tuple(float(v) for v in displacement)
        else:
            array = np.asarray(displacement, dtype=float)
            step, values = array, tuple(array.tolist()) if array.shape == (3,) else ()  # math on floats
        if values and all(math.isfinite(v) for v in values):
            self.filter.predict(values)
            if stamp is not None:
                last = self._chain[-1][1] if self._chain else (0.0, 0.0, 0.0)
                self._chain.append((stamp, compose(last, values)))
        else:
            self._skip("bad odometry", f"odometry step {step!r} ignored")

    def _motion_since(self, stamp: float) -> Pose:
        """Odometry's motion from ``stamp`` to the last step, in the body frame at ``stamp``
        (poses interpolated between steps; before the oldest step kept, from the oldest). After
        the last step (a frame taken while the loop sleeps, and used before its next step) the
        motion is backwards: the last step's rate carried on from it, for at most
        ``MAX_AHEAD_S``."""
        if not self._chain:
            return (0.0, 0.0, 0.0)
        stamps = [entry[0] for entry in self._chain]
        index = bisect.bisect_left(stamps, stamp)
        if index == 0:
            return between(self._chain[0][1], self._chain[-1][1])
        if index < len(stamps):
            (t0, p0), (t1, p1) = self._chain[index - 1], self._chain[index]
            w = (stamp - t0) / (t1 - t0) if t1 > t0 else 1.0
        else:  # after the last step: the line through the last two carried on (w > 1)
            (t0, p0), (t1, p1) = self._chain[max(len(stamps) - 2, 0)], self._chain[-1]
            w = 1.0 + min(stamp - t1, MAX_AHEAD_S) / (t1 - t0) if t1 > t0 else 1.0
        then = (p0[0] + w * (p1[0] - p0[0]), p0[1] + w * (p1[1] - p0[1]), p0[2] + w * (p1[2] - p0[2]))
        return between(then, self._chain[-1][1])

    def correct(self, frame: NDArray | None, stamp: float | None = None) -> bool:
        """Use a camera frame captured at ``stamp`` (monotonic [s], the clock of
        :meth:`predict`'s stamps; None: now); False (and nothing raised) when it could not be
        used. :meth:`measure`, then :meth:`correct_measurement`."""
        return self.correct_measurement(self.measure(frame), stamp)

    def measure(self, frame: NDArray | None) -> LineMeasurement:
        """A frame's line points (robot frame [m]), or why it cannot be used. Uses only the
        extractor (whose state is the mirror centre it tracks), never the filter: the agent
        runs it on the camera's thread, as each frame arrives, and the control loop only
        :meth:`correct_measurement`."""
        if frame is None:
            return LineMeasurement(None, ("bad frame", "no frame"))
        try:
            points = self.extractor.extract(frame)
        except BadFrame as exc:
            return LineMeasurement(None, ("bad frame", str(exc)))
        mean = self.extractor.brightness  # over the ring the lines are read from, not the whole frame
        if mean < 15.0 or mean > 240.0:
            return LineMeasurement(None, ("black or saturated frame", f"mean brightness {mean:.0f}"))
        if len(points) < MIN_POINTS:
            return LineMeasurement(None, ("too few line points", f"{len(points)} points"))
        return LineMeasurement(points)

    def correct_measurement(self, measurement: LineMeasurement, stamp: float | None = None) -> bool:
        """Use a frame's :meth:`measure` (the frame captured at ``stamp``, as in :meth:`correct`);
        False when the frame could not be used (skipped, counted and logged)."""
        if measurement.points is None:
            kind, detail = measurement.problem or ("bad frame", "no points")
            self._skip(kind, detail)
            return False
        # A frame taken before (or after) the last odometry step: its points carried to it.
        self.filter.update(measurement.points, self._motion_since(stamp) if stamp is not None else (0.0, 0.0, 0.0))
        self.frames += 1
        self._penalty = 1.0
        return True

    def estimate(self) -> PoseEstimate:
        estimate = self.filter.estimate()
        if self._penalty == 1.0:
            return estimate
        return PoseEstimate(
            estimate.x, estimate.y, estimate.theta, estimate.covariance, estimate.confidence * self._penalty
        )

    def _skip(self, kind: str, detail: str) -> None:
        self.skipped[kind] += 1
        self._penalty *= CONFIDENCE_DECAY
        now = time.monotonic()
        if now - self._logged.get(kind, -1e9) >= self._log_period:
            log.warning("localization: %s (%d so far): %s", kind, self.skipped[kind], detail)
            self._logged[kind] = now
