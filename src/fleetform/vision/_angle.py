"""The angle model (Section 3.2.2, Eq. 3) and the pixel-offset bearing (beyond the paper)."""

from __future__ import annotations

import math
from typing import Literal

from fleetform.errors import InputError

__all__ = ["CAMERA_FORWARD_M", "local_angle_deg", "neighbour_polar", "pixel_bearing_deg"]

# The forehead camera sits 0.05871 m in front of the head yaw axis (NAO V4 documentation).
CAMERA_FORWARD_M = 0.05871

BearingMode = Literal["pixel", "paper"]


def local_angle_deg(head_yaw_deg: float) -> float:
    """Eq. (3): the angle phi_l of a neighbour in the local frame, phi_l = phi_N + 90 degrees.

    ``head_yaw_deg`` is the bearing phi_N in the robot frame (positive to the left); the local frame
    of Fig. 9(b) measures phi_l from its x axis (to the robot's right), so a neighbour straight
    ahead has phi_l = 90.
    """
    return head_yaw_deg + 90.0


def pixel_bearing_deg(u: float, width: int, focal_px: float) -> float:
    """Bearing of pixel column ``u`` from the optical axis, degrees, positive to the left.

    ``u`` is in edge coordinates (pixel k spans [k, k + 1]), so the principal point is
    ``width / 2``.
    """
    if not (focal_px > 0 and width > 0):
        raise InputError("pixel_bearing_deg: width and focal_px must be positive")
    cx = width / 2.0
    return math.degrees(math.atan((cx - u) / focal_px))


def neighbour_polar(
    distance_m: float,
    u: float,
    head_yaw_deg: float,
    width: int,
    focal_px: float,
    *,
    mode: BearingMode = "pixel",
    camera_forward_m: float = CAMERA_FORWARD_M,
) -> tuple[float, float]:
    """Distance and bearing of a neighbour from the observer's neck (robot centre).

    ``mode="paper"``: the paper's angle model, the bearing is the head yaw (the neighbour is assumed
    centred) and the distance is the distance model's. ``mode="pixel"`` (default): the distance
    model gives the depth of a centred neighbour, ``Z = d - camera_forward_m`` from the camera
    (calibration had the neighbour on the optical axis); the neighbour's column gives its lateral
    offset ``Z * tan(alpha)``; both are rotated by the head yaw about the neck.

    Returns
    -------
    (distance_m, bearing_deg) : metres, degrees in the robot frame, positive to the left.

    Raises InputError for a distance that is not a positive number, a non-finite head yaw, or a
    column that is not finite or lies outside [-width, 2 width].
    """
    # (per detection: plain float comparisons, no arrays)
    if not (distance_m > 0.0 and math.isfinite(distance_m)):
        raise InputError(f"neighbour_polar: distance_m must be a positive number, got {distance_m}")
    # A detection's column is its NAO's body axis inside the placed mask, which lies inside the
    # picture: [0, width]. One a whole picture width beyond either side is no detection of this
    # picture (another picture's column or width), not a NAO far off to the side.
    if not (-width <= u <= 2 * width):
        raise InputError(
            f"neighbour_polar: column u must lie within [{-width}, {2 * width}] (a detection's "
            f"lies in [0, {width}], the picture's width), got {u}"
        )
    if not math.isfinite(head_yaw_deg):
        raise InputError(f"neighbour_polar: head_yaw_deg must be finite, got {head_yaw_deg}")
    if mode == "paper":
        return distance_m, head_yaw_deg
    if mode != "pixel":
        raise InputError(f"bearing mode: expected 'pixel' or 'paper', got {mode!r}")
    z = max(distance_m - camera_forward_m, 1e-3)
    alpha = math.radians(pixel_bearing_deg(u, width, focal_px))
    forward = camera_forward_m + z
    left = z * math.tan(alpha)
    return math.hypot(forward, left), head_yaw_deg + math.degrees(math.atan2(left, forward))
