"""Planned trajectories to motion commands: what each robot does on its own (paper Section 4.2).

A robot executes a trajectory (eta_i, d_i) by rotating to face its goal (rotation control with
the visual compass, Section 5.2.2) and walking the distance (open-loop distance control). This
stage turns plan values into :class:`MotionCommand` values; the robot (real, PyBullet, or the 2D
disc world of ``fleetform.experiments``) carries them out with its own errors.

The paper's kinematic control on the Robot protocol (:mod:`fleetform.control._kinematic`):
:func:`rotate_to`, a PID on the visual compass in steps of at most 15 degrees, and :func:`walk_to`,
walking in steps of at most 20 cm with a heading correction after each; both are generators that
yield after every motion, so that a mission can interleave the robots that move together.

Beyond the paper: :func:`correction_command`, the closed-loop correction a follower makes after it
arrived, from a fresh measurement of its parent.

Frames and units: headings and orientations are measured counter-clockwise from +y (north), so a
robot at orientation theta faces (-sin theta, cos theta): radians in the motion commands
(:class:`MotionCommand`, :func:`go_to`, :func:`heading_of`, :func:`correction_command`), degrees in
the kinematic control on a robot (:func:`rotate_to`'s ``target_deg``, :func:`walk_to`'s
``heading_deg``, :class:`ControlParams`' ``*_deg``), as the robot's compass and head yaw read;
positions are metres in the common frame, which is parallel to every fixed frame.
"""

from fleetform.control._commands import (
    MotionCommand,
    correction_command,
    displacement,
    go_to,
    heading_of,
    trajectory_command,
)
from fleetform.control._kinematic import (
    CompassRefusedError,
    ControlParams,
    Heading,
    RotateOutcome,
    WalkOutcome,
    rotate_to,
    run,
    walk_to,
)

__all__ = [
    "CompassRefusedError",
    "ControlParams",
    "Heading",
    "MotionCommand",
    "RotateOutcome",
    "WalkOutcome",
    "correction_command",
    "displacement",
    "go_to",
    "heading_of",
    "rotate_to",
    "run",
    "trajectory_command",
    "walk_to",
]
