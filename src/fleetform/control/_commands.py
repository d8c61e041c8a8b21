"""Motion commands: rotate to a heading, then walk straight (rotation and distance control)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from fleetform.errors import InputError
from fleetform.geometry import orientation_of, wrap_angle

__all__ = [
    "MotionCommand",
    "correction_command",
    "displacement",
    "go_to",
    "heading_of",
    "trajectory_command",
]


class _TrajectoryLike(Protocol):
    @property
    def heading(self) -> float: ...

    @property
    def distance(self) -> float: ...


@dataclass(frozen=True, slots=True)
class MotionCommand:
    """Face ``heading``, then walk ``walk`` metres straight ahead.

    Attributes
    ----------
    heading : float
        Absolute orientation to rotate to, radians counter-clockwise from +y (common/fixed frame).
    rotate : float
        The rotation that gets there from the robot's orientation when the command was made,
        radians in [-pi, pi), positive counter-clockwise (to the left).
    walk : float
        Distance to walk after rotating, metres, >= 0.
    """

    heading: float
    rotate: float
    walk: float


def heading_of(vector: ArrayLike) -> float:
    """The orientation (radians, counter-clockwise from +y) that faces along ``vector`` (2,)."""
    return float(orientation_of(vector))


def displacement(heading: float, distance: float) -> np.ndarray:
    """The (2,) displacement, metres, of walking ``distance`` facing ``heading`` (radians)."""
    return distance * np.array([-np.sin(heading), np.cos(heading)])


def go_to(p_from: ArrayLike, p_to: ArrayLike, orientation: float = 0.0) -> MotionCommand:
    """The command that takes a robot at ``p_from`` (2,) facing ``orientation`` to ``p_to`` (2,).

    Examples
    --------
    >>> import math
    >>> import numpy as np
    >>> from fleetform.control import go_to
    >>> cmd = go_to(np.array([0.0, 0.0]), np.array([1.0, 1.0]))  # facing north
    >>> round(math.degrees(cmd.rotate)), round(cmd.walk, 3)  # turn right 45 degrees, walk
    (-45, 1.414)
    """
    delta = np.asarray(p_to, dtype=np.float64) - np.asarray(p_from, dtype=np.float64)
    walk = float(np.hypot(delta[0], delta[1]))
    heading = heading_of(delta) if walk > 0.0 else float(orientation)
    return MotionCommand(
        heading=heading, rotate=float(wrap_angle(heading - orientation)), walk=walk
    )


def trajectory_command(trajectory: _TrajectoryLike, orientation: float = 0.0) -> MotionCommand:
    """The command for a planned trajectory (eta_i, d_i) (``fleetform.plan.Trajectory``).

    ``trajectory.heading`` is the common-frame orientation facing the goal and
    ``trajectory.distance`` the straight-line distance (metres); ``orientation`` is the robot's
    orientation before it starts (all robots face north, 0, in the paper's initial state).
    """
    heading = float(trajectory.heading)
    return MotionCommand(
        heading=heading,
        rotate=float(wrap_angle(heading - orientation)),
        walk=float(trajectory.distance),
    )


def correction_command(
    measured_parent: ArrayLike,
    desired_parent: ArrayLike,
    orientation: float = 0.0,
    *,
    deadband: float = 0.0,
    gain: float = 1.0,
) -> MotionCommand | None:
    """Closed-loop correction of a follower from a new measurement of its parent (beyond the paper).

    Parameters
    ----------
    measured_parent : (2,) array, metres, fixed frame
        The parent's position relative to the follower, as the follower measures it now.
    desired_parent : (2,) array, metres, common frame (parallel to the fixed frame)
        Where the parent should be relative to the follower in the pattern: slot of the parent
        minus slot of the follower.
    orientation : float
        The follower's orientation, radians.
    deadband : float
        Corrections shorter than this (metres) are not worth a walk: None is returned.
    gain : float, in [0, 1]
        Fraction of the measured offset walked: 1 trusts the measurement fully; less weighs it
        against what the follower expects its offset to be (0, i.e. none), as a Kalman gain
        ``P / (P + R)`` does with P the expected offset's variance and R the measurement's.

    Returns
    -------
    MotionCommand or None
        Walking by ``gain * (measured_parent - desired_parent)``; with gain 1 that puts the parent
        where the pattern wants it.
    """
    if not (math.isfinite(gain) and 0.0 <= gain <= 1.0):
        raise InputError(f"gain: must be within [0, 1], got {gain}")
    delta = gain * (
        np.asarray(measured_parent, dtype=np.float64) - np.asarray(desired_parent, dtype=np.float64)
    )
    if float(np.hypot(delta[0], delta[1])) <= deadband:
        return None
    return go_to(np.zeros(2), delta, orientation)
