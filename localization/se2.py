"""Planar poses (x [m], y [m], θ [rad]) composed and compared: the little SE(2) the localizer
needs to carry a camera frame's line points from the moment it was taken to the present."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Pose = tuple[float, float, float]


def as_motion(motion: ArrayLike) -> Pose:
    """(Δx, Δy, Δθ) as three floats; a tuple of three is taken as it is (the loop's odometry
    steps, several times a cycle: numpy's conversion of three numbers costs more than the math)."""
    if isinstance(motion, tuple) and len(motion) == 3:
        return (float(motion[0]), float(motion[1]), float(motion[2]))
    dx, dy, dtheta = (float(v) for v in np.asarray(motion, dtype=float).reshape(3))
    return (dx, dy, dtheta)


def compose(pose: Pose, motion: ArrayLike) -> Pose:
    """``pose`` moved by ``motion`` = (Δx, Δy, Δθ), given in ``pose``'s own frame."""
    dx, dy, dtheta = as_motion(motion)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, pose[2] + dtheta)


def between(start: Pose, end: Pose) -> Pose:
    """The motion (Δx, Δy, Δθ) that takes ``start`` to ``end``, in ``start``'s frame
    (the inverse of :func:`compose`; Δθ is not wrapped, poses here are unwrapped chains)."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    c, s = math.cos(start[2]), math.sin(start[2])
    return (c * dx + s * dy, -s * dx + c * dy, end[2] - start[2])


def into_later_frame(points: ArrayLike, motion: Pose) -> NDArray:
    """Points (M, 2) [m] in a body frame → the same ground points in that frame moved by
    ``motion`` (its (Δx, Δy, Δθ), in the earlier frame): p' = R(-Δθ) (p - (Δx, Δy))."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    c, s = math.cos(motion[2]), math.sin(motion[2])
    shifted = points - np.array([motion[0], motion[1]])
    return np.column_stack([c * shifted[:, 0] + s * shifted[:, 1], -s * shifted[:, 0] + c * shifted[:, 1]])
