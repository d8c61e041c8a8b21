"""Pydantic field types shared by the JSON inputs: numbers that are numbers.

pydantic's lax mode turns JSON ``true`` into 1 and ``"1.5"`` into 1.5; strict mode also refuses
numpy's integers. These types take any real number (Python's or numpy's) and refuse booleans and
text, so a malformed file gets a message naming the field instead of a robot at x = 1.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import BeforeValidator

__all__ = ["Number", "WholeNumber"]


def _not_bool_or_text(value: Any) -> Any:
    if isinstance(value, bool | np.bool_ | str | bytes):
        raise ValueError(f"must be a number, not {type(value).__name__}")
    return value


#: A real number, metres or degrees; not a boolean, not text.
Number = Annotated[float, BeforeValidator(_not_bool_or_text)]
#: A whole number (an id, a count); not a boolean, not text.
WholeNumber = Annotated[int, BeforeValidator(_not_bool_or_text)]
