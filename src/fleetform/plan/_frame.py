"""The pyramid frame of Section 4.2 (Eqs. 12-13, Fig. 13).

The origin o_p is the mean of the robots' positions in the common frame, the y axis is the principal
axis of their covariance (Eq. 12), and beta is the angle from the common frame's x axis to the pyramid
frame's y axis, so that (Eq. 13)::

    p_common = R(beta) @ p_pyramid + o_p,   R(beta) = [[sin b,  cos b],
                                                       [-cos b, sin b]]

The paper leaves two choices open; fleetform makes them as follows.

Sign of the axis. The principal axis is a line; its direction decides which end the leader stands at.
A pyramid is a triangle that is narrow at the leader and wide at the back, so along its axis its
members' distribution has a long, thin tail towards the leader: a positive third moment. fleetform
points +y along the axis where the fleet's third central moment is positive, so the leader stands where
the fleet is already thin. This depends only on the point set, so rotating or translating the fleet
rotates or translates the frame with it. When the moment vanishes (a symmetric fleet: two robots, a
regular grid) the axis points to the side with non-negative common-frame y, that is roughly north,
the direction all robots face at the start (Section 4.1.1).

When the covariance is isotropic (one robot, a square), the principal axis is undefined and the
pyramid faces north (beta = 90 degrees).

Offset. The paper places the leader first [19] without saying where. fleetform places the pattern so
that the mean of its slots sits on o_p: for any assignment, matching the centroids is the translation
that minimises the sum of squared distances, and it keeps the pattern inside the fleet's footprint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fleetform.geometry import as_points

__all__ = ["PyramidFrame", "pyramid_frame"]

FloatArray = NDArray[np.float64]

# Relative tolerances for the degenerate cases (isotropic covariance, vanishing third moment).
_ISOTROPIC_RTOL = 1e-9
_SKEW_RTOL = 1e-9


@dataclass(frozen=True, slots=True)
class PyramidFrame:
    """The pyramid frame: origin (2,) in the common frame, metres; beta in radians (Eq. 13)."""

    origin: FloatArray
    beta: float

    @property
    def rotation(self) -> FloatArray:
        """R(beta) of Eq. (13): columns are the pyramid x and y axes in the common frame."""
        s, c = math.sin(self.beta), math.cos(self.beta)
        return np.array([[s, c], [-c, s]])

    @property
    def heading_offset(self) -> float:
        """Orientation of the pyramid's +y axis in the common frame (counter-clockwise from +y)."""
        return self.beta - math.pi / 2.0

    def to_common(self, p_pyramid: FloatArray) -> FloatArray:
        """Pyramid frame -> common frame, (N, 2) metres (Eq. 13)."""
        return np.asarray(p_pyramid, dtype=np.float64) @ self.rotation.T + self.origin

    def from_common(self, p_common: FloatArray) -> FloatArray:
        """Common frame -> pyramid frame, (N, 2) metres (inverse of Eq. 13)."""
        return (np.asarray(p_common, dtype=np.float64) - self.origin) @ self.rotation


def pyramid_frame(p_common: FloatArray) -> PyramidFrame:
    """The pyramid frame of a fleet at ``p_common`` ((N, 2), metres, common frame, at least one
    robot, finite); see module doc."""
    p = as_points(p_common, "p_common")
    origin = p.mean(axis=0)
    q = p - origin
    cov = q.T @ q / len(p)  # Eq. (12)
    evals, evecs = np.linalg.eigh(cov)
    scale = float(evals[1])
    if scale <= 0.0 or (evals[1] - evals[0]) <= _ISOTROPIC_RTOL * scale:
        return PyramidFrame(origin=origin, beta=math.pi / 2.0)
    axis = evecs[:, 1]
    along = q @ axis
    skew = float(np.mean(along**3))
    if abs(skew) > _SKEW_RTOL * scale**1.5:
        if skew < 0.0:
            axis = -axis
    elif axis[1] < 0.0 or (axis[1] == 0.0 and axis[0] < 0.0):
        axis = -axis
    return PyramidFrame(origin=origin, beta=math.atan2(axis[1], axis[0]))
