"""Motion commands: rotate to a heading, then walk straight (rotation and distance control)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from fleetform._fields import is_real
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


def _vector(value: ArrayLike, name: str) -> np.ndarray:
    """``value`` as a (2,) float64 vector of finite metres; an InputError naming ``name`` for
    another shape (a 3-vector's third number was dropped or a broadcast error), NaN, infinities,
    text or booleans."""
    raw = np.asarray(value)
    if raw.shape != (2,) or raw.dtype.kind not in "iuf":
        what = f"shape {raw.shape}" if raw.shape != (2,) else f"{raw.dtype} values"
        raise InputError(f"{name}: expected a (2,) vector of numbers, metres, got {what}")
    arr = raw.astype(np.float64)
    if not np.isfinite(arr).all():
        raise InputError(f"{name}: coordinates must be finite, got {arr.tolist()}")
    return arr


def _angle(value: float, name: str) -> float:
    if not (is_real(value) and math.isfinite(value)):
        raise InputError(f"{name}: must be a finite number of radians, got {value!r}")
    return float(value)


def heading_of(vector: ArrayLike) -> float:
    """The orientation (radians, counter-clockwise from +y) that faces along ``vector`` (2,)."""
    return float(orientation_of(_vector(vector, "vector")))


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
    delta = _vector(p_to, "p_to") - _vector(p_from, "p_from")
    orientation = _angle(orientation, "orientation")
    walk = float(np.hypot(delta[0], delta[1]))
    heading = float(orientation_of(delta)) if walk > 0.0 else orientation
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
    if not (is_real(gain) and math.isfinite(gain) and 0.0 <= gain <= 1.0):
        raise InputError(f"gain: must be within [0, 1], got {gain!r}")
    if not (is_real(deadband) and math.isfinite(deadband) and deadband >= 0.0):
        raise InputError(f"deadband: must be a finite number of metres >= 0, got {deadband!r}")
    delta = gain * (
        _vector(measured_parent, "measured_parent") - _vector(desired_parent, "desired_parent")
    )
    if float(np.hypot(delta[0], delta[1])) <= deadband:
        return None
    return go_to(np.zeros(2), delta, orientation)
