"""Formation errors at convergence, the paper's measures (Section 5.1.1).

For each follower i and its parent j: r_d = (d_ij - d_e) / d_e and r_phi = (phi_ij - phi_e) / phi_e,
where d_ij is the distance between them and phi_ij the angle of the parent-to-follower vector from
the pyramid's backward axis, counted positive towards the side the pattern puts the follower on
(so a follower that ended up on the wrong side of its parent has r_phi near -2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["FormationErrors", "formation_errors"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class FormationErrors:
    """Per follower (one entry per robot that has a parent), in follower order by slot.

    Attributes
    ----------
    follower, parent : (F,) int arrays: robot indices.
    distance : (F,) array, metres: d_ij.
    angle : (F,) array, radians: phi_ij (signed towards the follower's side in the pattern).
    r_d, r_phi : (F,) arrays: the ratios (dimensionless; 0.3 is 30 %).
    """

    follower: IntArray
    parent: IntArray
    distance: FloatArray
    angle: FloatArray
    r_d: FloatArray
    r_phi: FloatArray

    def max_abs(self) -> tuple[float, float]:
        """(max |r_d|, max |r_phi|), 0 when there is no follower."""
        if self.r_d.size == 0:
            return 0.0, 0.0
        return float(np.abs(self.r_d).max()), float(np.abs(self.r_phi).max())

    def within(self, threshold: float) -> bool:
        d, p = self.max_abs()
        return d <= threshold and p <= threshold


def formation_errors(
    positions: FloatArray,
    slot_of_robot: IntArray,
    parent_slot: IntArray,
    slots_pyramid: FloatArray,
    beta: float,
    spacing: float,
    angle: float,
) -> FormationErrors:
    """The paper's r_d and r_phi for every follower.

    Parameters
    ----------
    positions : (N, 2) array, metres, a frame parallel to the common frame (world or common)
        Where the robots actually are.
    slot_of_robot : (N,) int: the pattern slot each robot holds.
    parent_slot : (S,) int: parent slot of every slot, -1 for the leader's.
    slots_pyramid : (S, 2) array, metres, pyramid frame: the pattern (gives each follower's side).
    beta : float, radians: the pyramid frame's angle (Eq. 13): its +y axis is (cos b, sin b).
    spacing, angle : d_e (metres) and phi_e (radians).
    """
    positions = np.asarray(positions, dtype=np.float64)
    slot_of_robot = np.asarray(slot_of_robot, dtype=np.int64)
    parent_slot = np.asarray(parent_slot, dtype=np.int64)
    robot_in_slot = np.full(parent_slot.size, -1, dtype=np.int64)
    robot_in_slot[slot_of_robot] = np.arange(slot_of_robot.size)
    followers = [i for i in np.argsort(slot_of_robot) if parent_slot[slot_of_robot[i]] >= 0]
    follower = np.array(followers, dtype=np.int64)
    if follower.size == 0:
        empty = np.zeros(0)
        return FormationErrors(follower, follower.copy(), empty, empty, empty, empty.copy())
    pslot = parent_slot[slot_of_robot[follower]]
    parent = robot_in_slot[pslot]
    if (parent < 0).any():
        raise ValueError("a follower's parent slot holds no robot")
    # Eq. (13) inverse for vectors: pyramid x axis is (sin b, -cos b), y axis (cos b, sin b).
    x_axis = np.array([np.sin(beta), -np.cos(beta)])
    y_axis = np.array([np.cos(beta), np.sin(beta)])
    v = positions[follower] - positions[parent]
    vx, vy = v @ x_axis, v @ y_axis
    side = np.sign(slots_pyramid[slot_of_robot[follower], 0] - slots_pyramid[pslot, 0])
    side[side == 0] = 1.0
    distance = np.hypot(vx, vy)
    phi = np.arctan2(side * vx, -vy)
    return FormationErrors(
        follower=follower,
        parent=parent,
        distance=distance,
        angle=phi,
        r_d=(distance - spacing) / spacing,
        r_phi=(phi - angle) / angle,
    )
