"""The planar pyramid pattern of Section 2 (Fig. 2), in the pyramid frame.

::

        +y (forward: the pattern's orientation)
         ^
         |        layer 0:            0            <- leader, slot 0
         |                          /   \
         |        layer 1:         1     2         each child stands `spacing` (d_e) behind
         |                       /   \\ /   \\       its parent, at `angle_deg` (phi_e) from
         |        layer 2:      3     4     5      the backward axis (-y)
         +-----> +x (right)

Layer k holds k + 1 slots (the paper counts layers from 1, so "layer k holds k slots" there). Slots are
numbered layer by layer, left to right (increasing x). A last, partial layer is filled symmetrically
from the middle outwards; when the middle cannot be kept exact, the extra slot goes left.

Parents: a child left of the axis (x < 0) follows the parent in front of it on its right, a child
right of the axis follows the parent in front of it on its left, and a child on the axis follows the
one on its left. So every chain from the leader runs outwards, and the two outer edges are straight
lines of children each behind the one before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from fleetform._fields import is_real
from fleetform.errors import InputError
from fleetform.geometry import MAX_COORDINATE

__all__ = ["Pattern", "PyramidSpec", "pyramid_pattern"]


@dataclass(frozen=True, slots=True)
class PyramidSpec:
    """The pattern's parameters, with the paper's defaults (Section 5.1).

    Attributes
    ----------
    spacing : float
        d_e, distance from every child to its parent, metres.
    angle_deg : float
        phi_e, angle between the child-parent line and the pattern's backward axis, degrees,
        strictly between 0 and 90.
    """

    spacing: float = 2.0
    angle_deg: float = 30.0

    def __post_init__(self) -> None:
        for name in ("spacing", "angle_deg"):
            value = getattr(self, name)
            if not is_real(value):
                raise InputError(f"{name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))  # (frozen) a float in every output
        if not (math.isfinite(self.spacing) and self.spacing > 0):
            raise InputError(f"spacing must be a positive number of metres, got {self.spacing}")
        if self.spacing > MAX_COORDINATE:
            # Squared distances of such a pattern overflow: the assignment would see only inf.
            raise InputError(
                f"spacing must be at most {MAX_COORDINATE:g} m (coordinates' bound), "
                f"got {self.spacing:g}"
            )
        if not (math.isfinite(self.angle_deg) and 0.0 < self.angle_deg < 90.0):
            raise InputError(
                f"angle must lie strictly between 0 and 90 degrees, got {self.angle_deg}"
            )

    @property
    def min_slot_distance(self) -> float:
        """Smallest distance between two slots, metres: within a layer, or parent to child."""
        return min(self.spacing, 2.0 * self.spacing * math.sin(math.radians(self.angle_deg)))


@dataclass(frozen=True, slots=True)
class Pattern:
    """A pyramid pattern for n members, in the pyramid frame.

    Attributes
    ----------
    slots : (n, 2) array, metres, pyramid frame, slot 0 the leader's at (0, 0)
    parent : (n,) int array, parent slot of every slot, -1 for slot 0
    layer : (n,) int array, layer of every slot, 0 for the leader
    """

    slots: NDArray[np.float64]
    parent: NDArray[np.intp]
    layer: NDArray[np.intp]


@lru_cache(maxsize=64)
def _pattern_cached(n: int, spacing: float, angle_deg: float) -> Pattern:
    phi = math.radians(angle_deg)
    dx = spacing * math.sin(phi)  # lateral offset child -> parent
    dy = spacing * math.cos(phi)  # depth of one layer
    # Number of full layers: largest L with L (L + 1) / 2 <= n.
    full = int((math.isqrt(8 * n + 1) - 1) // 2)
    rest = n - full * (full + 1) // 2
    layers = full + (1 if rest else 0)
    units: list[NDArray[np.intp]] = []  # lateral position of each slot in units of dx
    layer_of: list[NDArray[np.intp]] = []
    for k in range(layers):
        u = 2 * np.arange(k + 1) - k  # -k, -k+2, ..., k
        if k == full:  # partial layer: the `rest` units nearest the middle, ties to the left
            order = np.lexsort((u, np.abs(u)))
            u = np.sort(u[order[:rest]])
        units.append(u)
        layer_of.append(np.full(u.size, k, dtype=np.intp))
    unit = np.concatenate(units)
    layer = np.concatenate(layer_of)
    slots = np.column_stack([unit * dx, -layer * dy]).astype(np.float64)
    # Parent: the slot one layer ahead at unit + 1 (children left of or on the axis... see module
    # docstring) or unit - 1; full layers ahead mean both always exist where needed.
    first = np.concatenate([[0], np.cumsum([u.size for u in units])[:-1]])  # first slot per layer
    parent = np.full(n, -1, dtype=np.intp)
    for s in range(1, n):
        k = int(layer[s])
        pu = int(unit[s]) + 1 if unit[s] < 0 else int(unit[s]) - 1
        # In full layer k - 1, unit pu sits at index (pu + (k - 1)) / 2.
        parent[s] = first[k - 1] + (pu + k - 1) // 2
    for a in (slots, parent, layer):
        a.flags.writeable = False
    return Pattern(slots=slots, parent=parent, layer=layer)


def pyramid_pattern(n: int, spec: PyramidSpec | None = None) -> Pattern:
    """The pyramid pattern for ``n`` >= 1 members (Section 2, Fig. 2), leader slot at the origin.

    Parameters
    ----------
    n : int
        Number of slots (robots, plus obstacles when they take part in the matching).
    spec : PyramidSpec, optional
        Spacing and angle; the paper's defaults (2.0 m, 30 degrees) when omitted.

    Returns
    -------
    Pattern
        Read-only arrays (the result is cached): ``slots`` (n, 2) in the pyramid frame, metres.
    """
    spec = spec or PyramidSpec()
    if not (is_real(n) and math.isfinite(n) and float(n).is_integer()):
        raise InputError(f"n: the number of slots must be a whole number, got {n!r}")
    if n < 1:
        raise InputError(f"a pyramid needs at least one slot, got n={n}")
    return _pattern_cached(int(n), float(spec.spacing), float(spec.angle_deg))
