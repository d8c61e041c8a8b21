"""Values that cross stage boundaries (small frozen dataclasses).

Frames and units used everywhere (the paper's conventions, Section 3.2 and Fig. 9):

* World / fixed / common frames: x east, y north, metres. All fixed frames are parallel (every
  robot starts facing the same way, its fixed frame's north, Section 4.1.1); a simulated world's
  north may differ from theirs (``MissionResult.common_to_world`` turns one into the other).
* A robot's orientation ``theta`` is measured counter-clockwise from north: at theta = 0 it faces +y,
  its heading vector is (-sin theta, cos theta). The local frame of Fig. 9(b) has its y axis along the
  robot's forward axis and its x axis to the robot's right, so at theta = 0 it coincides with the
  fixed frame and Eq. (8) rotates by theta.
* Head yaw ``phi_N`` is positive to the robot's left (NAO's HeadYaw), in [-119.5, 119.5] degrees.
* Radians inside the library; degrees at the edges (CLI, JSON files) and where a name says ``_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Observation"]


@dataclass(frozen=True, slots=True)
class Observation:
    """One neighbour seen by one robot: what vision hands to localization.

    Attributes
    ----------
    distance_m : float
        Distance to the neighbour from the distance model, Eq. (6), metres.
    head_yaw_deg : float
        Head yaw phi_N at which the neighbour was seen (bearing in the robot frame), degrees,
        positive to the left.
    orientation_deg : float
        The observer's own orientation theta from its compass, degrees, counter-clockwise from
        the fixed frame's north (+y).
    """

    distance_m: float
    head_yaw_deg: float
    orientation_deg: float
