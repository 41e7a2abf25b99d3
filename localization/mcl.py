"""Monte Carlo Localization on the field lines (paper, section V; Thrun et al., Probabilistic
Robotics, ch. 8; the omni motion model and augmented MCL as in nav2_amcl).

* Particles (x, y, θ) in the world frame [m, m, rad].
* Motion update: the odometry displacement (Δx, Δy, Δθ) in the body frame, with Gaussian noise
  whose spread grows with the motion (alpha1: rotation from rotation, alpha2: rotation from
  translation, alpha3: translation from translation, alpha4: translation from rotation,
  alpha5: strafe from translation), applied in each particle's own frame.
* Measurement update: the line points (robot frame) of the frame, transformed by every
  particle and looked up in the likelihood field (distance to the nearest line); each point
  contributes z_hit·exp(-d²/2σ²) + z_rand, a robust mixture: a point far from every line lowers a
  particle's weight but does not zero it. σ grows with the point's range (σ₀ + k·range), because
  one pixel of the mirror covers more ground far away; points beyond ``max_range`` are unused.
* Low-variance resampling when the effective sample size drops below a fraction of N. The
  number of particles adapts (as KLD-sampling's does, by a simpler test): while the filter
  tracks (no particles being injected, the weighted cloud within ``tracking_spread`` of its
  mean) a resampling keeps ``tracking_particles`` of them, else ``particles``. Tracking, 300
  localize as well as 1000 (0.69-0.78 against 0.66-0.75 cm RMS over three seeds); lost, the
  filter has all of them back at the first resampling.
* Recovery (augmented MCL): short- and long-term averages of the per-point likelihood; when the
  short one falls below the long one, random particles are injected (a kidnapped robot
  relocalizes), with headings near the heaviest particle's: a robot that was carried away keeps
  its heading, which resolves the field's 180° symmetry. Global initialization is uniform over
  the field; there the symmetry is resolved by a hint (which half of the field the robot is in).
* Estimate: the weighted mean of the best cluster (circular mean for θ), its covariance, and a
  confidence in [0, 1] for the safety supervisor; computed after a measurement update and
  carried by each odometry step until the next one (the particles move by that step, so their
  mean does too; recomputing it over every particle each control cycle cost 0.2 ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from localization import _kernels
from localization.field import Field
from localization.se2 import Pose, as_motion, compose


@dataclass(frozen=True)
class MCLSettings:
    """Filter parameters (units as named; alphas are dimensionless)."""

    particles: int = 1000
    alpha1: float = 0.05
    alpha2: float = 0.02
    alpha3: float = 0.05
    alpha4: float = 0.02
    alpha5: float = 0.02
    min_noise: float = 0.002  # m or rad per update, so a standing robot's particles do not collapse
    sigma_hit: float = 0.04  # m, at the robot
    sigma_per_metre: float = 0.03  # the spread grows with range: one pixel covers more ground far away
    max_range: float = 5.0  # m; farther line points are not used
    z_hit: float = 0.9
    z_rand: float = 0.1
    resample_ratio: float = 0.5
    alpha_slow: float = 0.001
    alpha_fast: float = 0.2
    cluster_radius: float = 0.5  # m
    max_points: int = 100
    tracking_particles: int | None = 300  # while tracking (None: always `particles`)
    tracking_spread: float = 0.15  # m: the weighted cloud's position spread while tracking


@dataclass(frozen=True)
class PoseEstimate:
    """The filter's pose (x, y, θ), its 3×3 covariance and a confidence in [0, 1]."""

    x: float
    y: float
    theta: float
    covariance: NDArray
    confidence: float

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)


_INJECT_CAP = 0.5  # at most this share of the particles is replaced per frame (0.25 took up to 4.5 s to recover)


def _wrap(angle: NDArray) -> NDArray:
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


class MonteCarloLocalization:
    """The particle filter; build once, initialize, then predict/update per frame."""

    def __init__(self, field: Field, settings: MCLSettings | None = None, seed: int = 0) -> None:
        self.field = field
        self.settings = settings or MCLSettings()
        self._rng = np.random.default_rng(seed)
        n = self.settings.particles
        self.particles = np.zeros((n, 3))
        self.weights = np.full(n, 1.0 / n)
        self._w_slow = 0.0
        self._w_fast = 0.0
        self._hint: tuple[float, float] | None = None  # the symmetry hint of initialize_global
        self.last_likelihood = 0.0
        self._estimate: PoseEstimate | None = None  # the last one, carried by odometry since
        # Odometry steps predicted, not yet applied to the particles (see predict).
        self._pending_motion: tuple[float, float, float]
        self._pending_variance: tuple[float, float, float]
        self._pending_steps: int
        self._forget_motion()
        # Log-likelihood rasters, one per range band (σ grows with range), computed once: the
        # measurement update is then one lookup per point and particle, no exp/log per element.
        s = self.settings
        self._band_edges = np.array([1.5, 3.0])  # m
        band_ranges = (0.75, 2.25, 0.5 * (3.0 + s.max_range))
        distance = field.distance.astype(np.float32)
        log_likelihood = np.stack(
            [
                np.log(s.z_hit * np.exp(-0.5 * (distance / (s.sigma_hit + s.sigma_per_metre * r)) ** 2) + s.z_rand)
                for r in band_ranges
            ]
        )  # (bands, rows, cols)
        # Quantized to 8 bits over [log z_rand, log(z_hit + z_rand)] (steps of 0.009): three bands
        # of a 20 m × 14 m field fit in 2 MB, where float32 took 25 MB and the lookups missed cache.
        self._log_floor = math.log(s.z_rand)
        self._log_step = (math.log(s.z_hit + s.z_rand) - self._log_floor) / 255.0
        quantized = np.rint((log_likelihood - self._log_floor) / self._log_step).clip(0, 255).astype(np.uint8)
        self._raster_stack = np.ascontiguousarray(quantized.reshape(len(band_ranges), *distance.shape))

    @property
    def particles(self) -> NDArray:
        """The particles (n, 3): x, y [m], θ [rad], world frame; float64, C-contiguous (as the C
        loops of localization/_kernels.c take them, whatever is assigned)."""
        return self._particles

    @particles.setter
    def particles(self, value: ArrayLike) -> None:
        self._particles = np.ascontiguousarray(value, dtype=float)

    @property
    def weights(self) -> NDArray:
        """The particles' weights (n), summing to 1; float64, C-contiguous."""
        return self._weights

    @weights.setter
    def weights(self, value: ArrayLike) -> None:
        self._weights = np.ascontiguousarray(value, dtype=float)

    # -- initialization -----------------------------------------------------------------------
    def initialize(self, pose: tuple[float, float, float], std: tuple[float, float, float] = (0.1, 0.1, 0.1)) -> None:
        """Particles around a known start pose."""
        n = self.settings.particles
        self.particles = np.column_stack([self._rng.normal(pose[i], std[i], n) for i in range(3)])
        self.particles[:, 2] = _wrap(self.particles[:, 2])
        self.weights = np.full(n, 1.0 / n)
        self._w_slow = self._w_fast = 0.0
        self._estimate = None
        self._forget_motion()

    def initialize_global(
        self,
        toward: tuple[float, float] | None = None,
        within: float | None = None,
        heading: tuple[float, float] | None = None,
    ) -> None:
        """A search: particles uniform over the carpet, any heading. ``toward`` (x, y [m]) is the
        symmetry hint: the field looks the same turned by 180° about its centre, so only the
        half on the side of ``toward`` (the robot's formation place, say) is searched, then and
        whenever particles are injected. ``within`` [m]: search only the disc of that radius
        about ``toward`` (a robot put down near its place; a standing robot's view alone does not
        tell places of the field apart that look alike, some metres apart), and with ``heading``
        (θ, tolerance [rad]) only headings within the tolerance of θ (near the centre circle every
        place along it looks alike, turned: the heading tells them apart)."""
        self._hint = toward
        n = self.settings.particles
        if toward is not None and within is not None:
            radius = within * np.sqrt(self._rng.uniform(0.0, 1.0, n))
            bearing = self._rng.uniform(-math.pi, math.pi, n)
            theta = (
                self._rng.uniform(-math.pi, math.pi, n)
                if heading is None
                else _wrap(heading[0] + self._rng.uniform(-heading[1], heading[1], n))
            )
            self.particles = np.column_stack(
                [toward[0] + radius * np.cos(bearing), toward[1] + radius * np.sin(bearing), theta]
            )
        else:
            self.particles = self._random_particles(n)
        self.weights = np.full(n, 1.0 / n)
        self._w_slow = self._w_fast = 0.0
        self._estimate = None
        self._forget_motion()

    def _random_particles(self, count: int, heading: float | None = None) -> NDArray:
        """Uniform over the field; headings uniform, or near ``heading`` (which resolves the
        field's 180° symmetry for a robot that was moved but not turned)."""
        d = self.field.dimensions
        x = self._rng.uniform(-d.length / 2, d.length / 2, count)
        y = self._rng.uniform(-d.width / 2, d.width / 2, count)
        if self._hint is not None:  # the other half, turned by 180° about the centre, is this one
            flip = np.where(x * self._hint[0] + y * self._hint[1] < 0.0, -1.0, 1.0)
            x, y = x * flip, y * flip
        if heading is None:
            theta = self._rng.uniform(-math.pi, math.pi, count)
        else:
            theta = _wrap(heading + self._rng.normal(0.0, 0.3, count))
        return np.column_stack([x, y, theta])

    # -- motion --------------------------------------------------------------------------------
    def predict(self, displacement: ArrayLike) -> None:
        """Move every particle by the body-frame displacement (Δx, Δy, Δθ), with noise.

        The particles move when they are next used (the next :meth:`update`, or
        :meth:`move_particles`): the steps since are composed into one, with the sum of their
        noise variances (each step's σ as if it were applied alone). To first order in the
        steps' rotation (0.01 rad for 20 ms at 0.5 rad/s) that is the distribution of the steps
        one by one, at one draw per frame instead of one per control cycle. The estimate moves
        at once (:meth:`estimate`)."""
        dx, dy, dtheta = as_motion(displacement)
        s = self.settings
        translation = math.hypot(dx, dy)
        rotation = abs(dtheta)
        sigma_rot = math.sqrt(s.alpha1 * rotation**2 + s.alpha2 * translation**2) + s.min_noise
        sigma_trans = math.sqrt(s.alpha3 * translation**2 + s.alpha4 * rotation**2) + s.min_noise
        sigma_strafe = math.sqrt(s.alpha4 * rotation**2 + s.alpha5 * translation**2) + s.min_noise
        x, y, heading = compose(self._pending_motion, (dx, dy, dtheta))
        self._pending_motion = (x, y, heading)
        v_trans, v_strafe, v_rot = self._pending_variance
        self._pending_variance = (v_trans + sigma_trans**2, v_strafe + sigma_strafe**2, v_rot + sigma_rot**2)
        self._pending_steps += 1
        if self._estimate is not None:
            e = self._estimate
            x, y, heading = compose(e.pose, (dx, dy, dtheta))
            self._estimate = PoseEstimate(x, y, math.remainder(heading, 2.0 * math.pi), e.covariance, e.confidence)

    def move_particles(self) -> None:
        """Apply the motion of the steps predicted since the particles last moved (see :meth:`predict`)."""
        if not self._pending_steps:
            return
        (dx, dy, dtheta), (v_trans, v_strafe, v_rot) = self._pending_motion, self._pending_variance
        self._forget_motion()
        noise = self._rng.standard_normal((3, len(self.particles)))  # one draw for the three, scaled per row
        # Each particle moved in its own frame, its heading wrapped: one C loop
        # (localization/_kernels.c) where numpy's arrays took a dozen calls.
        _kernels.move(self.particles, noise, dx, dy, dtheta, math.sqrt(v_trans), math.sqrt(v_strafe), math.sqrt(v_rot))

    def _forget_motion(self) -> None:
        self._pending_motion = (0.0, 0.0, 0.0)
        self._pending_variance = (0.0, 0.0, 0.0)
        self._pending_steps = 0

    # -- measurement ---------------------------------------------------------------------------
    def update(self, points: ArrayLike, moved_since: Pose = (0.0, 0.0, 0.0)) -> None:
        """Weight the particles by the line points (M, 2) [m] seen in the robot frame;
        ``moved_since``: the robot's motion (Δx, Δy, Δθ) since the points were seen, in the frame
        they were seen in (they are carried into the robot's frame now:
        :func:`localization.se2.into_later_frame`)."""
        self.move_particles()
        seen = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
        s = self.settings
        # The points carried into the robot's frame now, those within max_range, evenly thinned
        # to max_points, each looked up in its range band's raster from every particle (nearest
        # cell; off the raster, its edge) and summed per particle, and the weights updated with
        # the sums: one C loop (localization/_kernels.c), where the carry, the range filter, the
        # thinning and the bands, a (M, 3) @ (3, 2n) product, cv2.remap and cv2.reduce per band
        # and a dozen numpy calls on the weights took four dozen calls, each run cold after the
        # camera thread's sleep.
        field = self.field
        rows, cols = field.shape
        dx, dy, dtheta = moved_since
        used, average, squares = _kernels.weigh(
            self.particles, self.weights, seen, dx, dy, dtheta, s.max_range, s.max_points, self._band_edges,
            self._raster_stack, rows, cols, field.x0, field.y0, 1.0 / field.resolution, self._log_floor,
            self._log_step,
        )  # fmt: skip
        if used == 0:
            return
        # The per-point geometric mean likelihood (comparable across frames with different M),
        # averaged under the weights before this update.
        self.last_likelihood = average / (s.z_hit + s.z_rand)
        self._w_slow = average if self._w_slow == 0.0 else self._w_slow + s.alpha_slow * (average - self._w_slow)
        self._w_fast = average if self._w_fast == 0.0 else self._w_fast + s.alpha_fast * (average - self._w_fast)
        inject = max(0.0, 1.0 - self._w_fast / self._w_slow) if self._w_slow > 0 else 0.0
        if inject > 0.05 or 1.0 / squares < s.resample_ratio * len(self.weights):
            self._resample(inject)
        self._estimate = None

    def _next_count(self, inject: float) -> int:
        """How many particles the resampling keeps: ``tracking_particles`` while the filter
        tracks (nothing injected, the weighted cloud's spread within ``tracking_spread``),
        else ``particles``."""
        s = self.settings
        if s.tracking_particles is None or inject > 0.0:
            return s.particles
        mean = self.weights @ self.particles[:, :2]
        offset = self.particles[:, :2] - mean
        spread = math.sqrt(float(self.weights @ np.einsum("ij,ij->i", offset, offset)))
        return min(s.tracking_particles, s.particles) if spread <= s.tracking_spread else s.particles

    def _resample(self, inject: float) -> None:
        """Low-variance resampling to :meth:`_next_count` particles; with probability ``inject``
        (at most 50 %) a particle is replaced by a random one (augmented MCL), every frame until
        the likelihood recovers."""
        n = self._next_count(inject)
        random_count = int(self._rng.binomial(n, min(inject, _INJECT_CAP)))
        heading = float(self.particles[int(np.argmax(self.weights)), 2]) if random_count else None
        kept = n - random_count
        # The systematic comb u/kept, (u + 1)/kept, ...: each tooth picks the particle in whose
        # share of the cumulative weight, (C[i-1], C[i]], it falls (one binary search in C per
        # tooth: in C, faster than counting the teeth per share with numpy's diff and repeat).
        cumulative = np.cumsum(self.weights)
        cumulative[-1] = 1.0  # the last share ends at 1 (rounding may leave it a hair short)
        comb = (np.arange(kept) + self._rng.random()) / kept
        particles = self.particles.take(np.searchsorted(cumulative, comb), axis=0)
        if random_count:
            particles = np.vstack([particles, self._random_particles(random_count, heading)])
        self.particles = particles
        self.weights = np.full(n, 1.0 / n)

    # -- estimate -------------------------------------------------------------------------------
    def estimate(self) -> PoseEstimate:
        """Weighted mean of the cluster around the heaviest particle (circular mean for θ), as of
        the last measurement update and carried by odometry since."""
        if self._estimate is None:
            self._estimate = self._cluster_estimate()
        return self._estimate

    def _cluster_estimate(self) -> PoseEstimate:
        self.move_particles()
        # The particles within cluster_radius and 0.5 rad of the heaviest one: their weighted
        # mean offset from it (circular for the heading: rotation-invariant), and the covariance
        # of their offsets about it. One C loop (localization/_kernels.c).
        covariance = np.zeros((3, 3))
        best, total, dx, dy, dtheta = _kernels.cluster(
            self.particles, self.weights, self.settings.cluster_radius, 0.5, covariance
        )
        bx, by, bt = (float(value) for value in self.particles[best])
        x, y = bx + dx, by + dy
        theta = math.remainder(bt + dtheta, 2.0 * math.pi)
        spread = math.sqrt(max(covariance[0, 0] + covariance[1, 1], 0.0))
        confidence = total * self.last_likelihood * math.exp(-spread / 0.1)
        return PoseEstimate(x, y, theta, covariance, float(min(max(confidence, 0.0), 1.0)))
