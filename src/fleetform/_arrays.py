"""Array helpers numpy has, made fast where numpy's own is slow."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["unique_ints"]


def unique_ints(x: NDArray[np.int64]) -> NDArray[np.int64]:
    """``np.unique(x)`` for integers, by sorting: numpy 2.4's ``np.unique`` hashes integers
    first, which takes 70 times as long on millions of distinct keys (5.7 s against 0.08 s for
    five million)."""
    s = np.sort(np.asarray(x).ravel())
    if s.shape[0] == 0:
        return s
    keep = np.empty(s.shape[0], dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    out: NDArray[np.int64] = s[keep]
    return out
