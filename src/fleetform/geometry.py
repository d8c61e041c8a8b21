"""Small planar geometry shared by every stage: rotations, angle wrapping, segment distances.

All angles are radians; all arrays are float64.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "as_points",
    "rot2",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]


def rot2(angle: float) -> FloatArray:
    """The 2 x 2 counter-clockwise rotation matrix by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles (radians) into [-pi, pi)."""
    a = np.asarray(angle, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def as_points(values: ArrayLike, name: str, *, allow_empty: bool = False) -> FloatArray:
    """Check and convert ``values`` to an (N, 2) float64 array of finite coordinates.

    Raises
    ------
    fleetform.errors.InputError
        Wrong shape, non-numeric, NaN or infinite values, or an empty array when not allowed.
    """
    from fleetform.errors import InputError

    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: not an array of numbers ({exc})") from None
    if arr.size == 0 and allow_empty:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"{name}: expected shape (N, 2), got {arr.shape}")
    if arr.shape[0] == 0:
        raise InputError(f"{name}: empty, at least one point is needed")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name}[{i}]: coordinates must be finite, got {arr[i].tolist()}")
    return arr
