"""Observation to fixed frame: the angle model, Eq. (3), and Eqs. (7), (8) of the paper.

Frames (paper Fig. 9(b) and Fig. 11; see also ``fleetform.types``)::

          fixed-i (north = +y)                local-i (turns with the torso)
               y_f                                   y_l  (robot's forward axis)
               ^                                     ^
               |      * NAO-j                        |      * NAO-j
               |     /                               |     /
               |    / d_ij                           |    / d_ij     phi_l = phi_N + 90 deg  (Eq. 3)
               |   /                                 |   /  phi_N: head yaw, + to the left
               |  /   theta: orientation of i,       |  /
               | /    counter-clockwise from +y_f    | / ) phi_l measured from x_l
        -------o--------------> x_f (east)    -------o--------------> x_l (robot's right)
             NAO-i                                 NAO-i

* Local frame ``local-i``: y along the robot's forward axis, x to its right. A neighbour seen at
  head yaw ``phi_N`` (positive to the robot's left, NAO's HeadYaw) lies at the angle
  ``phi_l = phi_N + 90 deg`` from the local x axis (Eq. 3), so straight ahead
  (``phi_N = 0``) is +y_l.
* Eq. (7): ``x_l = d cos(phi_l)``, ``y_l = d sin(phi_l)``.
* Fixed frame ``fixed-i``: the local frame at the start, when every robot faces north, so all fixed
  frames are parallel (Section 4.1.1). The compass gives the orientation ``theta`` of the robot,
  counter-clockwise from +y_f; Eq. (8) rotates the local position by ``theta`` into fixed-i.

Altogether ``p_fixed = d * (-sin(phi_N + theta), cos(phi_N + theta))``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fleetform.errors import InputError
from fleetform.geometry import turn
from fleetform.types import Observation

__all__ = ["fixed_from_observation", "fixed_from_observations", "local_from_observations"]

FloatArray = NDArray[np.float64]


def _as_1d(values: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: not an array of numbers ({exc})") from None
    if arr.ndim > 1:
        raise InputError(f"{name}: expected a scalar or a 1-D array, got shape {arr.shape}")
    arr = np.atleast_1d(arr)
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name}[{i}]: must be finite, got {arr[i]}")
    return arr


def local_from_observations(distance_m: ArrayLike, head_yaw_deg: ArrayLike) -> FloatArray:
    """Relative positions in the observer's local frame, Eqs. (3) and (7).

    Parameters
    ----------
    distance_m : (M,) array-like, metres
        Distances d_ij from the distance model; must be >= 0.
    head_yaw_deg : (M,) array-like, degrees
        Head yaw phi_N at which each neighbour was seen, positive to the robot's left.

    Returns
    -------
    (M, 2) array, metres, local frame of the observer (x to its right, y forward).
    """
    d = _as_1d(distance_m, "distance_m")
    phi_n = _as_1d(head_yaw_deg, "head_yaw_deg")
    if d.shape != phi_n.shape:
        raise InputError(
            f"distance_m and head_yaw_deg: lengths differ ({d.shape[0]} != {phi_n.shape[0]})"
        )
    if (d < 0).any():
        i = int(np.flatnonzero(d < 0)[0])
        raise InputError(f"distance_m[{i}]: must be >= 0, got {d[i]}")
    phi_l = np.deg2rad(phi_n) + np.pi / 2.0  # Eq. (3): phi_l = phi_N + 90 deg
    return np.column_stack([d * np.cos(phi_l), d * np.sin(phi_l)])  # Eq. (7)


def fixed_from_observations(
    distance_m: ArrayLike, head_yaw_deg: ArrayLike, orientation_deg: ArrayLike
) -> FloatArray:
    """Relative positions of neighbours in the observer's fixed frame, Eqs. (3), (7), (8).

    Parameters
    ----------
    distance_m : (M,) array-like, metres
        Distances d_ij to the neighbours (distance model, Eq. 6).
    head_yaw_deg : (M,) array-like, degrees
        Head yaw phi_N at which each neighbour was seen, positive to the left.
    orientation_deg : (M,) array-like or scalar, degrees
        The observer's orientation theta from its compass, counter-clockwise from north (+y of the
        fixed frame). A scalar applies to every observation.

    Returns
    -------
    (M, 2) array, metres, fixed frame of the observer (x east, y north, parallel to every fixed
    frame).
    """
    p_local = local_from_observations(distance_m, head_yaw_deg)
    theta = np.deg2rad(_as_1d(orientation_deg, "orientation_deg"))
    if theta.shape[0] == 1 and p_local.shape[0] != 1:
        theta = np.full(p_local.shape[0], theta[0])
    if theta.shape[0] != p_local.shape[0]:
        raise InputError(
            f"orientation_deg: length {theta.shape[0]} differs from distance_m ({p_local.shape[0]})"
        )
    return turn(p_local, theta)  # Eq. (8): rotate local-i by theta into fixed-i


def fixed_from_observation(obs: Observation) -> FloatArray:
    """Relative position (2,) of one observed neighbour in the observer's fixed frame, metres."""
    return fixed_from_observations([obs.distance_m], [obs.head_yaw_deg], [obs.orientation_deg])[0]
