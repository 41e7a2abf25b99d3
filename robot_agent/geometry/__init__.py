"""Path and formation geometry of the paper (eqs. 1-5, 16): pure math, no I/O.

The path and formation files are read by :mod:`robot_agent.config`.

* :class:`Path`: a curve parameterized by arc length (position, tangent angle, curvature, dk/ds,
  local projection).
* :class:`Formation`: the followers' curvilinear offsets (p_i(s_c), q_i(s_c)) with quintic
  transitions (eqs. 1-3), and its safety check on a path.
* :func:`follower_reference`: a follower's reference pose and velocities (eqs. 4-5), and
  :func:`start_pose`: each robot's at s_c = 0.
"""

from robot_agent.geometry.follower_reference import LEADER, FollowerReference, follower_reference, start_pose
from robot_agent.geometry.formation import (
    Formation,
    FormationError,
    FormationOffset,
    SafetyLimits,
)
from robot_agent.geometry.path import Path, PathFrame, Projection

__all__ = [
    "LEADER",
    "FollowerReference",
    "Formation",
    "FormationError",
    "FormationOffset",
    "Path",
    "PathFrame",
    "Projection",
    "SafetyLimits",
    "follower_reference",
    "start_pose",
]
