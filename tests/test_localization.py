"""Localization: camera model, simulated camera, line extraction, MCL."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.camera import SimulatedCamera
from localization.camera import CameraModel
from localization.field import Field, FieldDimensions
from localization.lines import BadFrame, LineExtractor
from localization.localizer import Localizer
from localization.mcl import MCLSettings, MonteCarloLocalization
from robot_agent.geometry import Path

FPS = 30.0
SPEED = 0.4


@pytest.fixture(scope="module")
def field() -> Field:
    return Field()


@pytest.fixture(scope="module")
def path() -> Path:
    return Path.lemniscate()


def pose_on(path: Path, s: float, shift=(0.0, 0.0)) -> tuple[float, float, float]:
    point = path.point(s)
    return (float(point[0]) + shift[0], float(point[1]) + shift[1], float(path.heading(s)))


def body_displacement(before, after) -> np.ndarray:
    c, s = math.cos(before[2]), math.sin(before[2])
    dx, dy = after[0] - before[0], after[1] - before[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, math.remainder(after[2] - before[2], 2 * math.pi)])


def run(field, path, *, true_camera=None, model=None, seconds=20.0, kidnap_at=None, start="known", seed=0):
    """The robot drives the paper's path at 0.4 m/s; odometry has 2 % scale noise plus jitter.

    Returns rows (t, position error [m], heading error [rad]) of the localization using
    ``model`` (default: the nominal camera model), the frames rendered by ``true_camera``.
    """
    nominal = CameraModel()
    camera = SimulatedCamera(field, true_camera or nominal, seed=seed + 1)
    localizer = Localizer(field, model or nominal, MCLSettings(particles=1000), seed=seed + 2)
    rng = np.random.default_rng(seed + 3)
    shift = (0.0, 0.0)
    previous = pose_on(path, 0.0)
    if start == "known":
        localizer.initialize(previous)
    else:
        localizer.initialize_global(toward=(1.0, 0.0))  # the hint: the robot starts in the x > 0 half
    rows = []
    for k in range(1, int(seconds * FPS)):
        t = k / FPS
        kidnapped = kidnap_at is not None and abs(t - kidnap_at) < 0.5 / FPS
        if kidnapped:
            shift = (1.2, 1.6)  # carried 2 m away; odometry does not notice
        current = pose_on(path, SPEED * t, shift)
        step = np.array([SPEED / FPS, 0.0, 0.0]) if kidnapped else body_displacement(previous, current)
        localizer.predict(step * (1 + 0.02 * rng.standard_normal(3)) + rng.normal(0, [0.002, 0.002, 0.003]))
        localizer.correct(camera.render(current))
        estimate = localizer.estimate()
        previous = current
        error = math.hypot(estimate.x - current[0], estimate.y - current[1])
        rows.append((t, error, abs(math.remainder(estimate.theta - current[2], 2 * math.pi))))
    return np.array(rows)


def test_closed_loop_accuracy_with_the_nominal_camera(field, path):
    rows = run(field, path)
    after = rows[rows[:, 0] > 2.0]
    assert math.sqrt(np.mean(after[:, 1] ** 2)) <= 0.03
    assert math.degrees(math.sqrt(np.mean(after[:, 2] ** 2))) <= 1.5
    assert np.max(after[:, 1]) <= 0.10


def test_closed_loop_accuracy_with_a_mismatched_camera(field, path):
    """The real mirror centre 5 px off and its radial mapping 3 % off the nominal model."""
    rows = run(field, path, true_camera=CameraModel().with_changes((5.0, 0.0), 1.03))
    after = rows[rows[:, 0] > 2.0]
    assert math.sqrt(np.mean(after[:, 1] ** 2)) <= 0.06


def settled_after(rows, moment, tolerance=0.10):
    """Seconds after ``moment`` until the error stays below ``tolerance``."""
    later = rows[rows[:, 0] > moment]
    bad = np.flatnonzero(later[:, 1] > tolerance)
    if bad.size == 0:
        return 0.0
    if bad[-1] + 1 >= len(later):
        return math.inf
    return float(later[bad[-1] + 1, 0] - moment)


def test_a_kidnapped_robot_relocalizes_within_3_s(field, path):
    rows = run(field, path, seconds=16.0, kidnap_at=8.0)
    assert rows[np.searchsorted(rows[:, 0], 8.0 + 0.5 / FPS), 1] > 1.0  # it really was lost (the frame after)
    assert settled_after(rows, 8.0) <= 3.0


def test_a_global_start_with_the_symmetry_hint_converges_within_5_s(field, path):
    rows = run(field, path, seconds=10.0, start="global")
    assert settled_after(rows, 0.0) <= 5.0


def test_line_points_lie_on_the_field_lines(field, path):
    model = CameraModel()
    camera, extractor = SimulatedCamera(field, model, seed=4), LineExtractor(model)
    for s in np.linspace(0.0, 12.0, 6):
        pose = pose_on(path, s)
        points = extractor.extract(camera.render(pose))
        assert 20 <= len(points) <= extractor.max_points
        c, sn = math.cos(pose[2]), math.sin(pose[2])
        distance = field.distance_to_lines(
            pose[0] + c * points[:, 0] - sn * points[:, 1], pose[1] + sn * points[:, 0] + c * points[:, 1]
        )
        # Measured at these poses: median 0-2 cm, 90 % within 2-4.2 cm; a few points 6-8 cm off.
        assert np.median(distance) <= 0.02
        assert np.percentile(distance, 90) <= 0.05


def test_the_extractor_tracks_a_shifted_mirror_centre(field):
    true_model = CameraModel().with_changes((5.0, -3.0))
    extractor = LineExtractor(CameraModel())
    extractor.extract(SimulatedCamera(field, true_model, seed=5).render((1.0, 0.5, 0.3)))
    assert extractor.center == pytest.approx(true_model.center_px, abs=1.0)


def _numpy_body_circle(frame, center, radius, rays=90, brightness=60):
    """The body circle as numpy found it before the C loop: every ray's samples gathered."""
    height, width = frame.shape[:2]
    angles = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)
    radii = np.arange(max(radius * 0.6, 1.0), radius * 1.4, 0.5)
    u = np.clip(np.rint(center[0] + radii[None, :] * np.cos(angles)[:, None]).astype(int), 0, width - 1)
    v = np.clip(np.rint(center[1] + radii[None, :] * np.sin(angles)[:, None]).astype(int), 0, height - 1)
    bright = frame[v, u].max(axis=2) > brightness
    found = bright.any(axis=1)
    if found.sum() < 0.8 * rays:
        return None
    edge = radii[np.argmax(bright, axis=1)[found]] - 0.25
    eu = center[0] + edge * np.cos(angles[found])
    ev = center[1] + edge * np.sin(angles[found])
    system = np.column_stack([eu, ev, np.ones_like(eu)])
    (d, e, f), *_ = np.linalg.lstsq(system, -(eu * eu + ev * ev), rcond=None)
    cx, cy = -d / 2.0, -e / 2.0
    squared = cx * cx + cy * cy - f
    return (float(cx), float(cy), float(math.sqrt(squared))) if squared > 0 else None


def test_the_body_circle_is_numpys_on_rendered_shifted_noise_and_dark_frames(field):
    """The body's edge found by the C loop: the same circle as numpy's gather of every sample,
    on frames of a centred and a shifted mirror, at every brightness threshold of the body's
    edge, near the frame's border (the rays clipped to it), on noise, and none on a dark frame."""
    from localization.mirror import BodyRays, body_circle

    model = CameraModel()
    shifted = model.with_changes((5.0, -3.0))
    rng = np.random.default_rng(8)
    frames = [
        SimulatedCamera(field, model, seed=1).render((0.5, 0.2, 0.3)),
        SimulatedCamera(field, shifted, seed=2).render((-1.0, 0.8, 2.0)),
        rng.integers(0, 256, (*model.image_size, 3), dtype=np.uint8),
    ]
    centres = [model.center_px, (model.center_px[0] + 4.0, model.center_px[1] - 2.5), (3.0, 5.0)]
    for frame in frames:
        for center in centres:
            for brightness in (30, 60, 200):
                expected = _numpy_body_circle(frame, center, model.inner_px, 90, brightness)
                assert body_circle(frame, center, model.inner_px, 90, brightness) == expected
                kept = BodyRays.around(center, model.inner_px, 90, frame.shape)
                assert body_circle(frame, center, model.inner_px, 90, brightness, body_rays=kept) == expected
    assert body_circle(frames[0], model.center_px, model.inner_px) is not None
    dark = np.zeros((*model.image_size, 3), np.uint8)
    assert body_circle(dark, model.center_px, model.inner_px) is None
    with pytest.raises(ValueError, match="BGR uint8"):
        body_circle(frames[0].astype(np.float32), model.center_px, model.inner_px)


def test_the_simulated_camera_shows_body_lines_and_other_robots(field):
    model = CameraModel()
    camera = SimulatedCamera(field, model, noise_std=0.0, blur=False)
    frame = camera.render((0.0, 1.0, 0.0))
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    cx, cy = (int(v) for v in model.center_px)
    assert frame[cy, cx].max() < 40  # the robot's own body
    assert frame[5, 5].max() == 0  # outside the mirror
    # The halfway line x = 0 runs through the robot: straight "up" in the robot frame (+y) is white.
    u, v = model.ray_pixels(math.pi / 2, [model.radius(0.6)])
    assert frame[int(round(v[0])), int(round(u[0]))].min() > 200
    occluded = camera.render((0.0, 1.0, 0.0), others=[(0.0, 1.6)])
    assert occluded[int(round(v[0])), int(round(u[0]))].max() < 40  # a robot 0.6 m to the left hides it


def test_bad_frames_never_raise_and_lower_the_confidence(field):
    localizer = Localizer(field, CameraModel())
    localizer.initialize((1.0, 0.5, 0.3), (0.02, 0.02, 0.02))
    good = SimulatedCamera(field, CameraModel()).render((1.0, 0.5, 0.3))
    assert localizer.correct(good)
    confident = localizer.estimate().confidence
    for frame in (
        None,
        np.zeros((480, 480, 3), np.uint8),
        np.full((480, 480, 3), 255, np.uint8),
        np.zeros((10, 10, 3), np.uint8),
        good.astype(float),
    ):
        assert not localizer.correct(frame)
    assert localizer.estimate().confidence < confident * 0.5
    # None, the 10×10 frame and the float frame are unusable; the black and white ones too dark/bright.
    assert localizer.skipped["bad frame"] == 3 and localizer.skipped["black or saturated frame"] == 2
    localizer.predict([math.nan, 0.0, 0.0])  # ignored, not raised
    assert localizer.correct(good)
    assert localizer.estimate().confidence == pytest.approx(confident, rel=0.5)
    with pytest.raises(BadFrame):
        LineExtractor(CameraModel()).extract(None)


def test_camera_model_mapping_and_validation():
    loaded = CameraModel().with_changes((3.0, -2.0), 1.05)
    x, y = loaded.pixel_to_robot(*loaded.ray_pixels(0.7, [120.0]))
    assert math.atan2(float(y[0]), float(x[0])) == pytest.approx(0.7)
    assert math.hypot(float(x[0]), float(y[0])) == pytest.approx(float(loaded.distance(120.0)))
    with pytest.raises(ValueError, match="increase strictly"):
        CameraModel(pixel_radius=(10.0, 5.0), ground_distance_m=(0.1, 0.2))


def test_field_model(field):
    assert field.resolution <= 0.02
    assert float(field.distance_to_lines(0.0, 3.0)) == pytest.approx(0.0, abs=0.02)  # halfway line
    assert float(field.distance_to_lines(2.0, 0.0)) == pytest.approx(0.0, abs=0.02)  # centre circle
    assert float(field.distance_to_lines(1.0, 0.0)) == pytest.approx(1.0, abs=0.03)
    with pytest.raises(ValueError):
        FieldDimensions(width=-1.0)


def test_mcl_is_deterministic_for_a_seed(field):
    results = []
    for _ in range(2):
        mcl = MonteCarloLocalization(field, MCLSettings(particles=200), seed=9)
        mcl.initialize((0.5, 0.5, 0.0))
        mcl.predict((0.01, 0.0, 0.0))
        mcl.update(np.array([[1.0, 0.0], [0.0, 1.5]]))
        results.append(mcl.estimate().pose)
    assert results[0] == results[1]


def test_a_frame_used_after_the_robot_moved_on_does_not_pull_the_estimate_back(field, path):
    """The agent's loop (50 Hz) uses the newest camera frame (30 Hz) some tens of milliseconds
    after it was taken. Compared with particles that odometry has moved on since, what the
    camera saw then pulls the estimate back by speed × age: in a 10-minute omni-sim run the
    estimate trailed the robot by 1 to 2 cm along the path, and it showed in the formation
    error at every lobe of the lemniscate. With the frame's capture time, the line points are
    moved into the body frame of now by the odometry since then."""

    def along_track_bias(stamped: bool) -> float:
        camera = SimulatedCamera(field, CameraModel(), seed=5)
        localizer = Localizer(field, CameraModel(), MCLSettings(particles=1000), seed=6)
        period, latency = 0.02, 0.015  # the control loop's; from a frame's capture to its use [s]
        previous = pose_on(path, 0.0)
        localizer.initialize(previous, (0.01, 0.01, 0.01))
        pending: list[tuple[float, float, np.ndarray]] = []  # (usable from, captured at, frame)
        next_capture, along = 0.0, []
        for k in range(1, 600):  # 12 s
            t = k * period
            while next_capture <= t:
                frame = camera.render(pose_on(path, SPEED * next_capture))
                pending.append((next_capture + latency, next_capture, frame))
                next_capture += 1.0 / FPS
            current = pose_on(path, SPEED * t)
            localizer.predict(body_displacement(previous, current), **({"stamp": t} if stamped else {}))
            ready = [entry for entry in pending if entry[0] <= t]
            if ready:
                pending = [entry for entry in pending if entry[0] > t]
                localizer.correct(ready[-1][2], **({"stamp": ready[-1][1]} if stamped else {}))
            previous = current
            estimate = localizer.estimate()
            if t > 2.0:
                c, s = math.cos(current[2]), math.sin(current[2])
                along.append(c * (estimate.x - current[0]) + s * (estimate.y - current[1]))
        return float(np.mean(along))

    assert along_track_bias(stamped=False) < -0.006  # the hazard, as the long run showed it
    assert abs(along_track_bias(stamped=True)) < 0.002


def test_between_frames_the_estimate_is_carried_by_odometry(field):
    """The estimate is computed over the particles after a measurement update, then moved by
    each odometry step (recomputing it every control cycle cost 0.2 ms); a new update
    recomputes it from the particles."""
    mcl = MonteCarloLocalization(field, MCLSettings(particles=500), seed=3)
    mcl.initialize((1.0, 0.5, 3.1), (0.02, 0.02, 0.02))
    mcl.update(np.array([[1.0, 0.0], [0.0, 1.5], [-2.0, 0.3]]))
    before = mcl.estimate()
    steps = [(0.01, 0.002, 0.05)] * 3
    for step in steps:
        mcl.predict(step)
    carried = mcl.estimate()
    expected = before.pose
    for dx, dy, dtheta in steps:
        c, s = math.cos(expected[2]), math.sin(expected[2])
        expected = (expected[0] + c * dx - s * dy, expected[1] + s * dx + c * dy, expected[2] + dtheta)
    assert carried.pose[:2] == pytest.approx(expected[:2], abs=1e-12)
    assert carried.theta == pytest.approx(math.remainder(expected[2], 2 * math.pi), abs=1e-12)
    assert -math.pi <= carried.theta <= math.pi  # wrapped (3.1 + 0.15 is past π)
    assert carried.confidence == before.confidence
    # The particles moved with noise; their own cluster mean is close to the carried estimate.
    recomputed = mcl._cluster_estimate()
    assert math.dist(recomputed.pose[:2], carried.pose[:2]) < 0.01
    mcl.update(np.array([[1.0, 0.0], [0.0, 1.5], [-2.0, 0.3]]))
    assert mcl.estimate().pose == mcl._cluster_estimate().pose


def test_the_lookups_off_the_raster_use_its_edge(field):
    """Points seen beyond the field's raster are looked up at its nearest edge cell, as before
    the lookups went through cv2.remap: a particle far off the field is weighted, not lost."""
    mcl = MonteCarloLocalization(field, MCLSettings(particles=2), seed=1)
    mcl.particles = np.array([[0.0, 0.0, 0.0], [50.0, 50.0, 0.0]])
    mcl.weights = np.full(2, 0.5)
    mcl.update(np.array([[0.5, 0.0], [2.0, 1.0], [4.0, -1.0]]))
    assert np.all(np.isfinite(mcl.weights)) and mcl.weights.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("count, max_points", [(80, 100), (240, 100), (240, 7), (30, 1)])
def test_the_weights_are_each_particles_lookups_of_its_points_in_the_likelihood_field(field, count, max_points):
    """The update's C loop against numpy: the points within range (some are beyond it), of more
    than ``max_points`` of them that many evenly spaced, every one seen from every particle (a
    spread cloud, some far off the raster), looked up at the nearest cell of its range band's
    raster (half to even; off the raster, its edge), summed per particle; the weights multiplied
    by the sums' likelihoods and normalized; the likelihood averaged under the weights before."""
    s = MCLSettings(particles=400, tracking_particles=None, resample_ratio=0.0, max_points=max_points)
    mcl = MonteCarloLocalization(field, s, seed=4)
    rng = np.random.default_rng(5)
    mcl.particles = np.column_stack(
        [rng.uniform(-14, 14, 400), rng.uniform(-10, 10, 400), rng.uniform(-math.pi, math.pi, 400)]
    )
    before = rng.uniform(0.5, 1.5, 400)
    mcl.weights = before / before.sum()
    prior = mcl.weights.copy()
    points = rng.uniform(-5.5, 5.5, (count, 2))
    mcl.update(points)

    ranges = np.hypot(points[:, 0], points[:, 1])
    used = points[ranges <= s.max_range]
    assert len(used) > max_points or count == 80  # the cases thin, but for the first
    if len(used) > max_points:
        used = used[np.arange(max_points) * (len(used) - 1) // max(max_points - 1, 1)]
    band = np.searchsorted(mcl._band_edges, np.hypot(used[:, 0], used[:, 1]))
    x, y, theta = (mcl.particles[:, k, None] for k in range(3))
    inverse = 1.0 / field.resolution
    u = np.rint(np.cos(theta) * used[:, 0] * inverse - np.sin(theta) * used[:, 1] * inverse + (x - field.x0) * inverse)
    v = np.rint(np.sin(theta) * used[:, 0] * inverse + np.cos(theta) * used[:, 1] * inverse + (y - field.y0) * inverse)
    rows, cols = field.shape
    looked = mcl._raster_stack[band, np.clip(v, 0, rows - 1).astype(int), np.clip(u, 0, cols - 1).astype(int)]
    log_weight = len(used) * mcl._log_floor + mcl._log_step * looked.sum(axis=1)
    expected = prior * np.exp(log_weight - log_weight.max())
    assert mcl.weights == pytest.approx(expected / expected.sum(), rel=1e-12, abs=1e-300)
    average = float(prior @ np.exp(log_weight / len(used)))
    assert mcl.last_likelihood == pytest.approx(average / (s.z_hit + s.z_rand), rel=1e-12)


@pytest.mark.parametrize("moved", [(0.0, 0.0, 0.0), (0.12, -0.03, 0.05), (-0.4, 0.2, -0.3)])
def test_points_carried_into_the_later_frame_weigh_as_se2_carries_them(field, moved):
    """``update(points, moved_since)`` carries the points in its C loop as
    :func:`localization.se2.into_later_frame` does: twin filters, one given the carried points."""
    from localization.se2 import into_later_frame

    settings = MCLSettings(particles=300, tracking_particles=None, resample_ratio=0.0, max_points=60)
    twins = [MonteCarloLocalization(field, settings, seed=3) for _ in range(2)]
    for mcl in twins:
        mcl.initialize((1.0, -0.5, 0.4), std=(0.3, 0.3, 0.2))
    points = np.random.default_rng(6).uniform(-5.5, 5.5, (150, 2))  # some beyond range, thinned
    twins[0].update(points, moved)
    twins[1].update(into_later_frame(points, moved))
    assert twins[0].weights == pytest.approx(twins[1].weights, rel=1e-12, abs=1e-300)
    assert twins[0].last_likelihood == pytest.approx(twins[1].last_likelihood, rel=1e-12)


def test_points_all_beyond_range_leave_the_weights_as_they_were(field):
    mcl = MonteCarloLocalization(field, MCLSettings(particles=50, tracking_particles=None), seed=1)
    mcl.initialize((0.0, 0.0, 0.0))
    before = np.linspace(1.0, 2.0, 50)
    mcl.weights = before / before.sum()
    prior = mcl.weights.copy()
    mcl.update(np.array([[6.0, 0.0], [0.0, -5.01], [np.nan, 0.0]]))
    mcl.update(np.empty((0, 2)))
    assert np.array_equal(mcl.weights, prior)


def _wrapped(angle):
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def test_the_particles_motion_and_the_cluster_estimate_are_numpys(field):
    """The motion update and the cluster estimate (C loops) against numpy on clouds whose headings
    straddle ±π: each particle moved in its own frame by the step and its scaled noise, the
    heading wrapped; the cluster about the heaviest particle, its weighted mean (circular in
    heading), covariance and confidence."""
    rng = np.random.default_rng(8)
    for trial in range(5):
        mcl = MonteCarloLocalization(field, MCLSettings(particles=500), seed=trial)
        start = np.column_stack(
            [rng.normal(1.0, 0.3, 500), rng.normal(-2.0, 0.3, 500), _wrapped(rng.normal(math.pi, 0.4, 500))]
        )
        mcl.particles = start.copy()
        weights = rng.uniform(0.0, 1.0, 500)
        mcl.weights = weights / weights.sum()
        mcl.predict((0.05, -0.02, 0.03))
        noise = np.random.default_rng(trial).standard_normal((3, 500))  # the filter's own draw
        (dx, dy, dtheta), (vt, vs, vr) = mcl._pending_motion, mcl._pending_variance
        mcl.move_particles()
        ndx, ndy = dx + math.sqrt(vt) * noise[0], dy + math.sqrt(vs) * noise[1]
        c, sn = np.cos(start[:, 2]), np.sin(start[:, 2])
        turned = _wrapped(start[:, 2] + dtheta + math.sqrt(vr) * noise[2])
        moved = np.column_stack([start[:, 0] + c * ndx - sn * ndy, start[:, 1] + sn * ndx + c * ndy, turned])
        assert mcl.particles == pytest.approx(moved, abs=1e-12)

        mcl.last_likelihood = 0.8
        estimate = mcl._cluster_estimate()
        best = mcl.particles[int(np.argmax(mcl.weights))]
        offset = mcl.particles - best
        offset[:, 2] = _wrapped(offset[:, 2])
        member = (offset[:, 0] ** 2 + offset[:, 1] ** 2 < 0.25) & (np.abs(offset[:, 2]) < 0.5)
        w = np.where(member, mcl.weights, 0.0)
        total = w.sum()
        w = w / total
        mean = (w @ offset[:, 0], w @ offset[:, 1], math.atan2(w @ np.sin(offset[:, 2]), w @ np.cos(offset[:, 2])))
        residual = offset - mean
        covariance = (residual * w[:, None]).T @ residual
        assert estimate.pose == pytest.approx(
            (best[0] + mean[0], best[1] + mean[1], math.remainder(best[2] + mean[2], 2 * math.pi)), abs=1e-12
        )
        assert estimate.covariance == pytest.approx(covariance, abs=1e-12)
        spread = math.sqrt(covariance[0, 0] + covariance[1, 1])
        assert estimate.confidence == pytest.approx(min(total * 0.8 * math.exp(-spread / 0.1), 1.0), abs=1e-12)


def true_distance_to_lines(field: Field, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance [m] from points to the nearest line centre, from the segments and circles."""
    distance = np.full(np.shape(x), np.inf)
    for (ax, ay), (bx, by) in field.segments:
        ex, ey = bx - ax, by - ay
        t = np.clip(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        distance = np.minimum(distance, np.hypot(x - ax - t * ex, y - ay - t * ey))
    for (cx, cy), radius in field.circles:
        distance = np.minimum(distance, np.abs(np.hypot(x - cx, y - cy) - radius))
    return distance


def test_the_likelihood_field_and_the_paint_are_the_lines_true_geometry(field):
    """At every cell centre within a metre of a line, the raster holds the true distance to the
    nearest line centre, and the paint covers exactly the cells within half a line width of one.
    Drawn with cv2.circle and an approximate distance transform, the centre circle's raster
    was 1.2 cm too close inside it and 0.5 cm too far outside it: a robot at the lemniscate's
    tips was pulled 0.9 cm towards the field's centre (the next test)."""
    rows, cols = field.shape
    x = field.x0 + field.resolution * np.arange(cols)[None, :]
    y = field.y0 + field.resolution * np.arange(rows)[:, None]
    x, y = np.broadcast_to(x, field.shape), np.broadcast_to(y, field.shape)
    truth = true_distance_to_lines(field, x, y)
    near = truth < 0.9
    assert np.abs(field.distance[near] - truth[near]).max() < 1e-4
    assert np.all(field.distance[~near] >= 0.9 - 1e-4)
    assert np.array_equal(field.paint, truth <= field.dimensions.line_width / 2)


def test_a_robot_at_the_lemniscates_tip_is_not_pulled_towards_the_centre_circle(field):
    """The likelihood of one noise-free frame over poses around the truth (±5 cm, ±0.04 rad):
    its mean, what the particle filter converges to, is on the true pose. It was 0.93 cm off
    towards the field's centre at the tips, the formation's largest errors in a long run."""
    model = CameraModel()
    for truth in ((2.81, 0.0, math.pi / 2), (-2.81, 0.0, -math.pi / 2)):
        points = LineExtractor(model).extract(SimulatedCamera(field, model, noise_std=0.0).render(truth))
        offsets = np.linspace(-0.05, 0.05, 26), np.linspace(-0.04, 0.04, 17)
        grid = np.stack(np.meshgrid(offsets[0], offsets[0], offsets[1], indexing="ij"), axis=-1).reshape(-1, 3)
        mcl = MonteCarloLocalization(field, MCLSettings(particles=len(grid), resample_ratio=0.0))
        mcl.particles = grid + truth
        mcl.update(points)
        bias = mcl.weights @ grid
        assert math.hypot(bias[0], bias[1]) < 0.003, bias
        assert abs(bias[2]) < 0.002, bias


def test_odometry_steps_move_the_particles_as_one_with_the_sum_of_their_noise(field):
    """The loop predicts every cycle (50 Hz), the particles move once per frame (30 Hz): the
    steps since are composed into one, with the sum of their noise variances. The particle
    cloud is that of the steps applied one by one (to first order in the steps' rotation)."""
    settings = MCLSettings(particles=40_000)
    step = (0.008, 0.002, 0.01)  # 20 ms at 0.4 m/s and 0.5 rad/s
    clouds = []
    for one_by_one in (True, False):
        mcl = MonteCarloLocalization(field, settings, seed=3)
        mcl.initialize((0.5, -0.2, 0.3), (1e-9, 1e-9, 1e-9))
        for _ in range(5):
            mcl.predict(step)
            if one_by_one:
                mcl.move_particles()
        mcl.move_particles()
        clouds.append(mcl.particles.copy())
    (mean_a, mean_b), (std_a, std_b) = ([cloud.mean(0) for cloud in clouds], [cloud.std(0) for cloud in clouds])
    assert mean_a == pytest.approx(mean_b, abs=4 * std_a.max() / math.sqrt(settings.particles) + 1e-4)
    assert std_b == pytest.approx(std_a, rel=0.05)


def test_the_estimate_after_a_start_includes_the_steps_predicted_since(field):
    """Steps predicted before the first estimate (no update yet) are in it: the particles are
    moved before the estimate is computed from them."""
    mcl = MonteCarloLocalization(field, seed=1)
    mcl.initialize((0.0, 0.0, 0.0), (1e-4, 1e-4, 1e-4))
    for _ in range(10):
        mcl.predict((0.1, 0.0, 0.0))
    assert mcl.estimate().pose == pytest.approx((1.0, 0.0, 0.0), abs=0.05)


def _crossings_reference(extractor: LineExtractor, frame) -> tuple:
    """The crossings by numpy's arrays in int16 arithmetic throughout (the extractor's own loop
    is C's, in uint8)."""
    pixels = frame.reshape(-1, 3)[extractor._ray_pixels]  # (rays, samples, 3)
    b, g, r = (pixels[:, :, channel].astype(np.int16) for channel in range(3))
    low, high = np.minimum(np.minimum(b, g), r), np.maximum(np.maximum(b, g), r)
    c = extractor.colors
    white = (low >= c.white_min) & (high - low <= c.white_max_spread)
    green = (g >= c.green_min) & (g - np.maximum(b, r) >= c.green_margin)
    rays, samples = white.shape
    padded = np.zeros((rays, samples + 2), dtype=np.int8)
    padded[:, 1:-1] = white
    edges = np.flatnonzero(np.diff(padded, axis=1))
    ray_start, start = np.divmod(edges[0::2], samples + 1)
    stop = edges[1::2] - ray_start * (samples + 1)
    gap = extractor.gap_px
    greens = np.zeros((rays, samples + 2 * gap), dtype=bool)
    greens[:, gap : gap + samples] = green
    before, after = np.zeros(len(start), dtype=bool), np.zeros(len(start), dtype=bool)
    for k in range(gap):
        before |= greens[ray_start, start + k]
        after |= greens[ray_start, stop + gap + k]
    keep = (stop - start <= extractor._max_run[np.minimum(start, samples - 1)]) & before & after
    return ray_start[keep], 0.5 * (start[keep] + stop[keep] - 1)


@pytest.mark.parametrize("margin, spread", [(35, 60), (0, 60), (1, 0), (255, 255), (10, 254)])
def test_the_uint8_colour_classes_find_the_crossings_int16_arithmetic_finds(field, margin, spread):
    """The classification runs in uint8 with saturating arithmetic (in C): the same crossings as
    numpy's int16 arithmetic on rendered frames and on noise, for every edge of the colour
    classes (a green margin of 0, where saturation would call every pixel green, included); and
    the same points and brightness as numpy gives from those crossings."""
    from localization.lines import ColorClasses

    colors = ColorClasses(white_min=170, white_max_spread=spread, green_min=70, green_margin=margin)
    extractor = LineExtractor(CameraModel(), colors=colors, track_center=False)
    rng = np.random.default_rng(margin + spread)
    camera = SimulatedCamera(field, CameraModel())
    frames = [camera.render((0.4 * k, -0.3 * k, 0.5 * k)) for k in range(4)]
    frames += [rng.integers(0, 256, (480, 480, 3), dtype=np.uint8) for _ in range(3)]
    frames += [np.where(rng.random((480, 480, 1)) < 0.5, [40, 140, 45], [235, 235, 235]).astype(np.uint8)]
    extractor.max_points = 10**6  # every point, unthinned
    for frame in frames:
        rays, centre = extractor.crossings(frame)
        expected_rays, expected_centre = _crossings_reference(extractor, frame)
        assert np.array_equal(rays, expected_rays) and np.array_equal(centre, expected_centre)
        distance = np.interp(centre, np.arange(extractor.radii.size), extractor.model.distance(extractor.radii))
        angle = extractor.angles[rays]
        points = np.column_stack([distance * np.cos(angle), distance * np.sin(angle)])[np.isfinite(distance)]
        assert np.array_equal(extractor.extract(frame), points)
        samples = frame.reshape(-1, 3)[extractor._ray_pixels]
        assert extractor.brightness == pytest.approx(float(samples.mean()), abs=1e-9)


def test_the_filter_keeps_fewer_particles_while_it_tracks_and_all_of_them_once_lost(field, path):
    """Tracking, a resampling keeps 300 particles (they localize as well as 1000, at a third of
    the update's cost); carried away (kidnapped), the filter has all 1000 back at once."""
    camera = SimulatedCamera(field, CameraModel(), seed=1)
    localizer = Localizer(field, CameraModel(), MCLSettings(particles=1000, tracking_particles=300), seed=2)
    previous = pose_on(path, 0.0)
    localizer.initialize(previous)
    counts, shift = [], (0.0, 0.0)
    for k in range(1, int(6.0 * FPS)):
        if k == int(3.0 * FPS):
            shift = (1.2, 1.6)  # carried 2 m away; odometry does not notice
        current = pose_on(path, SPEED * k / FPS, shift)
        localizer.predict(body_displacement(previous, current) if k != int(3.0 * FPS) else (SPEED / FPS, 0.0, 0.0))
        localizer.correct(camera.render(current))
        counts.append(len(localizer.filter.particles))
        previous = current
    tracking, lost = counts[: int(3.0 * FPS) - 1], counts[int(3.0 * FPS) - 1 : int(3.0 * FPS) + 5]
    assert 300 in tracking and set(tracking[int(1.0 * FPS) :]) == {300}  # down to 300, and stays there
    assert 1000 in lost  # all of them back within the first frames after the kidnap


def test_a_frame_taken_after_the_last_odometry_step_is_carried_back_to_it(field, path):
    """In the agent a frame is worked on as it arrives, on the camera's thread, while the loop
    sleeps: it was taken after the loop's last odometry step. Taken as if seen from the pose of
    that step (odometry's motion since the frame: none), it put the estimate ahead of the robot
    by speed × the time from the step to the frame, and the next step moved it on from there:
    in omni-sim the estimate led the true pose by 1.3-1.7 mm along the path in every robot of
    four 10-minute runs. Carried back by the motion the last step's rate gives for that time,
    the frame places the particles at the step's pose."""
    camera = SimulatedCamera(field, CameraModel(), seed=5)
    localizer = Localizer(field, CameraModel(), MCLSettings(particles=1000), seed=6)
    period = 0.02  # the loop's odometry steps [s]; the frames at 30 Hz fall between them
    previous = pose_on(path, 0.0)
    localizer.initialize(previous, (0.01, 0.01, 0.01))
    next_capture, along = 0.0, []
    for k in range(1, 600):  # 12 s
        t = k * period
        current = pose_on(path, SPEED * t)
        localizer.predict(body_displacement(previous, current), stamp=t)
        previous = current
        estimate = localizer.estimate()  # what the loop reads, right after its step
        if t > 2.0:
            c, s = math.cos(current[2]), math.sin(current[2])
            along.append(c * (estimate.x - current[0]) + s * (estimate.y - current[1]))
        while next_capture < t + period:  # the frames taken before the next step, each used at once
            if next_capture > t:
                localizer.correct(camera.render(pose_on(path, SPEED * next_capture)), stamp=next_capture)
            next_capture += 1.0 / FPS
    assert abs(float(np.mean(along))) < 0.001


def search_standing(field, pose, toward, within=None, heading=None, seconds=6.0, seed=0):
    """A robot standing at ``pose`` searches the field from a global start with the hint
    ``toward``; its estimate after ``seconds`` of frames."""
    model = CameraModel()
    camera = SimulatedCamera(field, model, seed=seed + 1)
    localizer = Localizer(field, model, MCLSettings(particles=1000), seed=seed + 2)
    localizer.initialize_global(toward=toward, within=within, heading=heading)
    rng = np.random.default_rng(seed + 3)
    for _ in range(int(seconds * FPS)):
        localizer.predict(rng.normal(0, [0.002, 0.002, 0.003]))
        localizer.correct(camera.render(pose))
    return localizer.estimate().pose


@pytest.mark.parametrize(
    ("truth", "place"),
    [
        ((-0.2, 3.0, 0.3), (0.1, 3.0, 0.0)),  # across the halfway line from its place
        ((2.3, 0.3, 1.2), (2.3, 0.0, 1.57)),  # the paper's leader, by the centre circle, turned 21°
        ((2.0, -1.0, 0.9), (2.32, -1.0, 0.68)),  # the paper's follower 2
        ((1.2, 0.3, 0.2), (1.69, -0.22, 0.68)),  # follower 1, 0.7 m and 27° off
    ],
)
def test_a_standing_robot_put_down_near_its_place_is_found_by_a_search_about_it(truth, place):
    """Not told where it stands, a robot searches the disc of 1.5 m about its formation place
    with headings within 0.6 rad of its place's. Measured before: a search of the field's half
    towards the place found, for a robot standing at (-0.2, 3.0), places 4-7 m away that look
    alike (3 seeds of 3), and one of the disc without the heading found places round the centre
    circle for (1.5, -0.5) (2 seeds of 4). And the old hint, the half x > 0 of a place at
    x = 0.1, excluded the robot's own pose at x = -0.2."""
    field = Field()
    for seed in (0, 1):
        x, y, theta = search_standing(field, truth, place[:2], within=1.5, heading=(place[2], 0.6), seed=seed)
        assert math.hypot(x - truth[0], y - truth[1]) < 0.1, (seed, (x, y, theta))
        assert abs(math.remainder(theta - truth[2], math.tau)) < 0.1
