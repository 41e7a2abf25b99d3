"""A follower's reference pose and velocities from the leader's reference point (paper, eqs. 4-5).

Given the leader's reference point C at cumulative arc length s_c [m] moving at u_c [m/s], the
follower i has its path point at σ = s_i = s_c + p_i(s_c) and its reference position on the
offset curve P(σ) = r(σ) + Q(σ) n(σ), with n the path's left normal.

The paper writes eq. 5 with q and its derivatives taken along the path at the follower, d/dσ.
The formation defines q as a function of s_c, and when p changes (a follower dropping back),
dσ/ds_c = 1 + p'(s_c) ≠ 1. So, with ' = d/ds_c,

    Q'  = dq/dσ   = q' / (1 + p'),
    Q'' = d²q/dσ² = (q'' (1 + p') - q' p'') / (1 + p')³,
    u_p = dσ/dt   = u_c (1 + p'),

and then eqs. 4-5 literally (k_p = k(σ), dk_p/ds = dk/ds(σ)):

    H = √((1 - k_p Q)² + Q'²),   G = (1 - k_p Q)(-k_p Q' - Q dk_p/ds) + Q' Q'',
    a = -2 k_p Q' - Q dk_p/ds - (1 - k_p Q) G / H²,   b = k_p - k_p² Q + Q'' - Q' G / H²,
    κ_i = sign(b) √(a² + b²) / H²,   u_i = H u_p (eq. 4),   ω_i = κ_i u_i (eq. 5).

(a, b) is the component of P'' normal to P' in the path's (tangent, normal) frame, so κ_i is the
signed curvature of the offset curve; the sign is that of b as long as 1 - k_p Q > 0, which
``Formation.check`` guarantees. The reference heading is the direction of motion along the
offset curve, θ_i = θ_r(σ) + atan2(Q', 1 - k_p Q).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_agent.geometry import _kernels
from robot_agent.geometry.formation import Formation, FormationOffset, OffsetProfile

if TYPE_CHECKING:
    from robot_agent.geometry.path import Path

LEADER = 0
"""Robot id 0 in :func:`follower_reference` stands for the leader: its reference is C itself."""


@dataclass(frozen=True)
class FollowerReference:
    """A follower's reference at one instant (floats) or over a horizon (arrays of one shape).

    Attributes:
        s: path arc length σ = s_c + p of the follower's path point [m], cumulative.
        x, y: reference position in the world frame [m].
        theta: reference heading, the direction of motion along the offset curve [rad], (-π, π].
        u: reference speed along the offset curve [m/s] (eq. 4).
        omega: reference yaw rate [rad/s] (eq. 5).
        kappa: curvature of the offset curve [1/m] (eq. 5), positive turning left.
        p, q: the formation offset at s_c [m].
    """

    s: float | NDArray
    x: float | NDArray
    y: float | NDArray
    theta: float | NDArray
    u: float | NDArray
    omega: float | NDArray
    kappa: float | NDArray
    p: float | NDArray
    q: float | NDArray

    def pose(self, k: int = 0) -> tuple[float, float, float]:
        """(x, y, θ) [m, m, rad] at step ``k`` of a horizon (any ``k`` of 0 for one instant)."""
        return (_item(self.x, k), _item(self.y, k), _item(self.theta, k))

    def velocity(self, k: int = 0) -> tuple[float, float]:
        """(u, ω) [m/s, rad/s] at step ``k`` of a horizon (0 for one instant)."""
        return (_item(self.u, k), _item(self.omega, k))


def _item(value: float | NDArray, k: int) -> float:
    return float(np.asarray(value, dtype=float).reshape(-1)[k])


def follower_reference(
    path: Path, formation: Formation, follower_id: int, s_c: ArrayLike, u_c: ArrayLike
) -> FollowerReference:
    """Reference of ``follower_id`` when C is at ``s_c`` [m] moving at ``u_c`` [m/s] (eqs. 4-5).

    ``s_c`` and ``u_c`` broadcast against each other; scalars give floats, arrays give arrays.
    ``follower_id`` 0 (:data:`LEADER`) gives the leader's reference, C itself.
    """
    s_c_arr, u_c_arr = np.broadcast_arrays(np.asarray(s_c, dtype=float), np.asarray(u_c, dtype=float))
    if follower_id == LEADER:
        zero = np.zeros(s_c_arr.shape)
        offset = FormationOffset(zero, zero, zero, zero, zero, zero)
    else:
        offset = formation.offset(follower_id, s_c_arr)
    progress = 1.0 + offset.dp  # dσ/ds_c
    sigma = s_c_arr + offset.p
    q = offset.q
    q1 = offset.dq / progress
    q2 = (offset.ddq * progress - offset.dq * offset.ddp) / progress**3
    u_p = u_c_arr * progress

    frame = path.frame(sigma)
    k, dk = frame.kappa, frame.dkappa
    along = 1.0 - k * q  # 1 - k_p q
    h_sq = along**2 + q1**2
    h = np.sqrt(h_sq)
    g = along * (-k * q1 - q * dk) + q1 * q2
    a = -2.0 * k * q1 - q * dk - along * g / h_sq
    b = k - k * k * q + q2 - q1 * g / h_sq
    kappa = np.sign(b) * np.sqrt(a * a + b * b) / h_sq
    u = h * u_p  # eq. 4
    omega = kappa * u  # eq. 5

    x = frame.x - q * np.sin(frame.theta)
    y = frame.y + q * np.cos(frame.theta)
    theta = frame.theta + np.arctan2(q1, along)
    theta = np.pi - np.mod(np.pi - theta, 2.0 * np.pi)

    def out(value: NDArray) -> float | NDArray:
        return float(value) if value.ndim == 0 else value

    return FollowerReference(
        s=out(sigma),
        x=out(x),
        y=out(y),
        theta=out(theta),
        u=out(u),
        omega=out(omega),
        kappa=out(kappa),
        p=out(np.asarray(offset.p)),
        q=out(np.asarray(q)),
    )


_STILL = OffsetProfile(0.0)  # the leader's offsets: none


def follower_reference_along(
    path: Path, formation: Formation, follower_id: int, s_c: NDArray, u_c: NDArray
) -> tuple[FollowerReference, bool]:
    """:func:`follower_reference` at C's arc lengths ``s_c`` [m] and rates ``u_c`` [m/s], both
    float64 arrays of one dimension and length (a follower's horizon), in one C loop
    (robot_agent/geometry/_kernels.c): the same arithmetic, where after the control loop's sleep
    numpy's sixty calls took 0.6 ms. Also whether x, y, θ, u and ω are all finite."""
    if s_c.ndim != 1 or s_c.shape != u_c.shape:
        raise ValueError(f"s_c and u_c: one-dimensional, of one length (got {s_c.shape} and {u_c.shape})")
    p, q = (_STILL, _STILL) if follower_id == LEADER else formation.profiles(follower_id)
    tables = path.tables()
    out = np.empty((9, len(s_c)))
    finite = _kernels.follower_reference(
        np.ascontiguousarray(s_c, dtype=float), np.ascontiguousarray(u_c, dtype=float),
        p.initial, p.ramp_table, q.initial, q.ramp_table,
        tables.nodes, tables.spans, tables.coefficients, tables.length, tables.closed, tables.start, tables.end, out,
    )  # fmt: skip
    sigma, x, y, theta, u, omega, kappa, p_values, q_values = out
    return FollowerReference(sigma, x, y, theta, u, omega, kappa, p_values, q_values), finite


def start_pose(path: Path, formation: Formation, robot: int) -> tuple[float, float, float]:
    """Where ``robot`` starts: its reference at s_c = 0, at rest (the leader: the path's start;
    follower i: its offsets (p_i, q_i) there, eqs. 4-5). x, y [m], θ [rad], field frame."""
    return follower_reference(path, formation, robot, 0.0, 0.0).pose()
