"""Kinematic walking with the errors real NAOs make (Table 2 of the paper), and contact.

Pure functions on plain numbers and arrays; the world calls them. World frame x east, y north,
metres; orientation theta radians counter-clockwise from north, heading (-sin theta, cos theta).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["MotionErrorModel", "arc_path", "first_contact"]


@dataclass(frozen=True, slots=True)
class MotionErrorModel:
    """How far a NAO's walking and turning stray from what was commanded.

    Fitted by eye to Table 2 (orientation error after walking 0.2-1.0 m: near zero at 0.2-0.4 m,
    0.14-0.45 rad at 0.5-1.0 m, two of fourteen walks with a heavy sway) and Fig. 21 (turns in place
    that sometimes go badly because of sways).

    Walking ``d`` metres turns the robot by ``sign * drift * (|d| / 1 m) ** 1.5`` plus a normal
    error of ``heading_sd * sqrt(|d|)``, plus, with probability ``sway_prob``, a sway of
    ``N(0, sway_sd)``; the heading changes uniformly along the way, so the path is a circular arc.
    ``sign * drift`` is a robot's own systematic curve (its aging joints): ``drift`` times a factor
    drawn once per robot from U(0.6, 1.4), with a random sign. The distance itself is off by a
    relative normal error ``distance_sd``.

    Turning ``a`` radians turns ``a * (1 + N(0, turn_scale_sd)) + N(0, turn_sd)``, plus with
    probability ``turn_sway_prob`` a sway ``N(0, turn_sway_sd)``.
    """

    drift_rad: float = 0.42
    heading_sd_rad: float = 0.08
    sway_prob: float = 0.14
    sway_sd_rad: float = 0.3
    distance_sd: float = 0.03
    turn_scale_sd: float = 0.05
    turn_sd_rad: float = math.radians(1.0)
    turn_sway_prob: float = 0.1
    turn_sway_sd_rad: float = math.radians(8.0)
    #: Walking speed and turning rate (NAO's defaults are about 0.1 m/s and 0.5 rad/s), head turn
    #: rate and the time a picture takes (grab and transfer at kQVGA); they set the simulated
    #: clock, which the inertial unit's drift runs on.
    speed_m_s: float = 0.1
    turn_rate_rad_s: float = 0.5
    head_rate_rad_s: float = 2.0
    frame_s: float = 0.1

    def walk_heading_error(
        self, distance_m: float, robot_curve: float, rng: np.random.Generator
    ) -> float:
        """Heading change (radians) picked up while walking ``distance_m``."""
        d = abs(distance_m)
        err = robot_curve * d**1.5 + rng.normal(0.0, self.heading_sd_rad * math.sqrt(d))
        if rng.random() < self.sway_prob:
            err += rng.normal(0.0, self.sway_sd_rad)
        return float(err)

    def turn_error(self, angle_rad: float, rng: np.random.Generator) -> float:
        """Turn actually performed (radians) when ``angle_rad`` is commanded."""
        actual = angle_rad * (1.0 + rng.normal(0.0, self.turn_scale_sd))
        actual += rng.normal(0.0, self.turn_sd_rad)
        if rng.random() < self.turn_sway_prob:
            actual += rng.normal(0.0, self.turn_sway_sd_rad)
        return float(actual)


def arc_path(
    x: float, y: float, theta: float, length: float, dtheta: float, s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions and headings along a walk.

    The robot starts at (x, y) facing ``theta``, walks ``length`` metres (negative: backwards) while
    its heading changes uniformly by ``dtheta``; ``s`` are arc lengths in [0, |length|].

    Returns
    -------
    xy : (len(s), 2) positions, metres, world frame.
    heading : (len(s),) orientations, radians.
    """
    total = abs(length)
    sign = 1.0 if length >= 0 else -1.0
    kappa = dtheta / total if total > 0 else 0.0
    th = theta + kappa * s
    if abs(kappa) < 1e-9:
        dx = -np.sin(theta) * s
        dy = np.cos(theta) * s
    else:
        dx = (np.cos(th) - math.cos(theta)) / kappa
        dy = (np.sin(th) - math.sin(theta)) / kappa
    return np.stack([x + sign * dx, y + sign * dy], axis=1), th


def first_contact(
    xy: NDArray[np.float64],
    radius: float,
    half_room: float,
    others: NDArray[np.float64],
    other_radii: NDArray[np.float64],
    start: NDArray[np.float64] | None = None,
) -> int:
    """Index of the first position in ``xy`` (K, 2) where a disc of ``radius`` touches something.

    Something is a wall of the room [-half_room, half_room]^2 or another disc (``others`` (M, 2)
    centres, ``other_radii`` (M,)), overlapped at all, or more than at the start of the path (``start``, default ``xy[0]``; so a robot a scene file puts in contact can always
    back away). Returns K if the whole
    path is free.
    """
    # what the start already overlaps only stops a move deeper into it: backing away is free
    p0 = xy[0] if start is None else np.asarray(start, dtype=np.float64)
    wall = np.maximum(half_room - radius, np.abs(p0))
    hit = np.any(np.abs(xy) > wall, axis=1)
    if len(others):
        d = np.linalg.norm(xy[:, None, :] - others[None, :, :], axis=2)
        d0 = np.linalg.norm(others - p0[None, :], axis=1)
        touch = np.minimum(radius + other_radii - 1e-9, d0)
        hit |= np.any(d < touch[None, :], axis=1)
    idx = np.flatnonzero(hit)
    return int(idx[0]) if len(idx) else len(xy)
