"""Settings of the NMPC controllers (paper, section IV and Table I), as typed dataclasses.

Units: weights are dimensionless factors on SI quantities (m, rad, m/s, rad/s); limits are in the
units their names say.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Weights:
    """Diagonal weights of eq. 9's F = x_e' Q x_e + u_e' R u_e (Table I)."""

    q: tuple[float, float, float] = (1.0, 1.0, 1.0)
    r: tuple[float, float, float] = (0.1, 0.1, 0.1)

    def __post_init__(self) -> None:
        for name in ("q", "r"):
            values = getattr(self, name)
            if len(values) != 3 or not all(math.isfinite(v) and v > 0.0 for v in values):
                raise ValueError(f"weights {name.upper()} must be three positive numbers, got {values}")


TABLE_I = {
    "leader": Weights((1.0, 1.0, 1.0), (0.1, 0.1, 0.1)),
    "follower1": Weights((1.0, 1.0, 1.0), (0.2, 0.2, 0.2)),
    "follower2": Weights((0.5, 0.5, 0.5), (0.1, 0.1, 0.1)),
}
"""The paper's Table I: Q and R of the leader and the two followers."""


def table_i_column(slot: int) -> str:
    """The Table I column of formation slot ``slot``: the leader's (0), follower 1's, follower
    2's, and beyond the paper's three robots follower 1's and 2's alternately."""
    if slot == 0:
        return "leader"
    return "follower1" if slot % 2 else "follower2"


@dataclass(frozen=True)
class TerminalGains:
    """Gains α, β, γ of the terminal controller, eq. 14 (Table I: 2, 2, 2)."""

    alpha: float = 2.0
    beta: float = 2.0
    gamma: float = 2.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(g) and g >= 0.0 for g in (self.alpha, self.beta, self.gamma)):
            raise ValueError("terminal gains α, β, γ must be >= 0")

    @property
    def vector(self) -> tuple[float, float, float]:
        return (self.alpha, self.beta, self.gamma)


@dataclass(frozen=True)
class ControlLimitSettings:
    """What the robot can do.

    Attributes:
        max_wheel_speed: |wheel angular speed| [rad/s], through eq. 7.
        max_wheel_acceleration: |change of wheel angular speed| per second [rad/s²], between steps.
        max_speed: |(u, v)| [m/s], as an inscribed polygon of ``speed_polygon_sides`` sides.
        max_yaw_rate: |ω| [rad/s].
        max_path_rate: ṡ_max [m/s] of the leader's virtual vehicle (0 ≤ ṡ ≤ ṡ_max).
    """

    max_wheel_speed: float = 40.0
    max_wheel_acceleration: float = 100.0
    max_speed: float = 1.2
    max_yaw_rate: float = 3.0
    max_path_rate: float = 0.8
    speed_polygon_sides: int = 8

    def __post_init__(self) -> None:
        for name in ("max_wheel_speed", "max_wheel_acceleration", "max_speed", "max_yaw_rate", "max_path_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value}")
        if self.speed_polygon_sides < 4 or self.speed_polygon_sides % 2:
            raise ValueError("speed_polygon_sides must be an even number >= 4")


@dataclass(frozen=True)
class MPCSettings:
    """Everything an NMPC controller is built from.

    Attributes:
        horizon: prediction steps N (Table I uses 3). The default 20 steps look N δ ahead: 0.4 s at
            the agent's usual δ = 20 ms, 1.5 s at the paper's δ of about 0.075 s.
        weights: Q and R of eq. 9.
        terminal: α, β, γ of eq. 14 (also the fallback controller).
        limits: constraints.
        wheel_matrix: eq. 7 of the robot divided by the wheel radius, one row per wheel: body
            velocity (u, v, ω) → wheel speeds [rad/s], for the wheel constraints. A model of
            the robot the drivers read too (:attr:`drivers.kinematics.OmniKinematics.wheel_matrix`).
        path_rate_weight: weight of (ṡ - u_o)² in the leader's stage cost.
        desired_speed: u_o [m/s], the leader's desired speed along the path (0.4 in the paper).
        max_iterations: SQP iterations per solve from a warm start. The default 1 is the
            real-time iteration: one Gauss-Newton QP per cycle, the plan converging over cycles
            (in the closed-loop tests it tracks as well as iterating to convergence).
        cold_start_iterations: SQP iterations when there is no previous plan to start from.
        tolerance: stop when the step's largest component is below this.
        max_consecutive_failures: after this many failed solves in a row, report that the
            controller is unable to control.
    """

    wheel_matrix: tuple[tuple[float, float, float], ...]
    horizon: int = 20
    weights: Weights = field(default_factory=Weights)
    terminal: TerminalGains = field(default_factory=TerminalGains)
    limits: ControlLimitSettings = field(default_factory=ControlLimitSettings)
    path_rate_weight: float = 1.0
    desired_speed: float = 0.4
    max_iterations: int = 1
    cold_start_iterations: int = 10
    tolerance: float = 1e-5
    max_consecutive_failures: int = 5

    def __post_init__(self) -> None:
        if len(self.wheel_matrix) < 3 or any(len(row) != 3 for row in self.wheel_matrix):
            raise ValueError("wheel_matrix has one row (u, v, ω) per wheel, and at least three wheels")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1 step, got {self.horizon}")
        if not (0.0 <= self.desired_speed <= self.limits.max_path_rate):
            raise ValueError(
                f"desired_speed {self.desired_speed} m/s must lie in [0, max_path_rate = {self.limits.max_path_rate}]"
            )
        if not self.path_rate_weight > 0.0:
            raise ValueError("path_rate_weight must be > 0")
        if min(self.max_iterations, self.cold_start_iterations, self.max_consecutive_failures) < 1:
            raise ValueError("max_iterations, cold_start_iterations and max_consecutive_failures must be >= 1")
