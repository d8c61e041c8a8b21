"""The random generator of a stochastic function, from what its caller passed as ``rng``."""

from __future__ import annotations

from typing import Any

import numpy as np

from fleetform.errors import InputError

__all__ = ["generator", "whole_number"]


def generator(rng: Any, name: str = "rng") -> np.random.Generator:
    """``np.random.default_rng(rng)``, with its TypeError or ValueError for a seed that is none
    (1.5, -1, "1", True) raised as an InputError naming ``name``. A Generator passes through as
    it is; None draws fresh entropy."""
    if isinstance(rng, bool | np.bool_ | str | bytes):
        # numpy takes True as the seed 1; text fails deep inside SeedSequence
        raise InputError(
            f"{name}: a numpy Generator, a whole-number seed >= 0 or None, got {rng!r}"
        )
    try:
        return np.random.default_rng(rng)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{name}: a numpy Generator, a whole-number seed >= 0 or None, got {rng!r} ({exc})"
        ) from None


def whole_number(value: Any, name: str, *, minimum: int = 0) -> int:
    """``value`` as an int when it is a whole number (Python's or numpy's integers; not a
    boolean, 2.5 or "2") of at least ``minimum``; else an InputError naming ``name``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise InputError(f"{name}: a whole number, got {value!r}")
    if value < minimum:
        raise InputError(f"{name}: must be >= {minimum}, got {value!r}")
    return int(value)
