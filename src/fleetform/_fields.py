"""Pydantic field types shared by the JSON inputs: numbers that are numbers; unknown keys.

pydantic's lax mode turns JSON ``true`` into 1 and ``"1.5"`` into 1.5; strict mode also refuses
numpy's integers. These types take any real number (Python's or numpy's) and refuse booleans and
text, so a malformed file gets a message naming the field instead of a robot at x = 1. Lax mode
also turns ``"yes"``, ``"off"`` and 1 into booleans: a flag takes JSON true and false only. An unknown
key is refused naming the closest known one (pydantic's "Extra inputs are not permitted" does not
say what was meant).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Annotated, Any

import numpy as np
from pydantic import BeforeValidator, ValidationError

from fleetform.errors import InputError

__all__ = [
    "MAX_ROBOT_ID",
    "Flag",
    "Number",
    "WholeNumber",
    "check_fields",
    "check_robot_id",
    "first_error",
    "is_real",
    "plan_option_fault",
    "refuse_unknown_keys",
]


def is_real(value: Any) -> bool:
    """Whether a parameter given in Python is a real number: Python's or numpy's, a 0-d numeric
    array among them; not a boolean, a complex number or text."""
    if isinstance(value, bool | np.bool_):
        return False
    if isinstance(value, int | float | np.integer | np.floating):
        return True
    return isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"


def check_fields(
    where: str,
    obj: Any,
    *,
    flags: Iterable[str] = (),
    counts: Iterable[str] = (),
    kinds: Mapping[str, type | tuple[type, ...]] | None = None,
) -> None:
    """Refuse, naming ``where`` and the field, what a parameters object of the library was given
    of the wrong kind: ``flags`` must be True or False (``closed_loop="no"`` is truthy, and ran
    closed loop), ``counts`` whole numbers (1.5 rescan rounds ran as 2), ``kinds`` instances of
    their type (a dict given for a dataclass failed later, deep inside, as an AttributeError).
    numpy's booleans and integers are taken, as Python's (``object.__setattr__``: the frozen
    dataclasses too), so that the records they go into write as JSON."""
    for name in flags:
        value = getattr(obj, name)
        if not isinstance(value, bool | np.bool_):
            raise InputError(f"{where}: {name} must be True or False, got {value!r}")
        object.__setattr__(obj, name, bool(value))
    for name in counts:
        value = getattr(obj, name)
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise InputError(f"{where}: {name} must be a whole number, got {value!r}")
        object.__setattr__(obj, name, int(value))
    for name, kind in (kinds or {}).items():
        value = getattr(obj, name)
        if not isinstance(value, kind):
            names = " or ".join(
                ("an " if k.__name__[0] in "AEIOU" else "a ") + k.__name__
                for k in (kind if isinstance(kind, tuple) else (kind,))
            )
            raise InputError(
                f"{where}: {name} must be {names}, got {type(value).__name__} {value!r:.80}"
            )


#: The largest robot id: ids are held as 64-bit integers (numpy int64), so 0..2**63 - 1.
MAX_ROBOT_ID = 2**63 - 1


def check_robot_id(value: Any, error: type[Exception] = InputError) -> int:
    """The robot id ``value`` as an int: a whole number (Python's or numpy's integers, or a float
    without a fractional part, 2.0, as the JSON reports take it) in 0..MAX_ROBOT_ID. A boolean,
    text, 0.2 (which int() would truncate, merging two robots) or a 20-digit id (which overflowed
    numpy's int64) is refused: the one rule of REPORTS.json's ids and INPUT.json's."""
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise error(f"robot id must be a whole number, got {value!r}")
    if isinstance(value, float | np.floating):
        if not (math.isfinite(value) and float(value).is_integer()):
            raise error(f"robot id must be a whole number, got {value!r}")
    whole = int(value)
    if not 0 <= whole <= MAX_ROBOT_ID:
        shown = str(whole) if len(str(whole)) <= 30 else f"a {len(str(whole))}-digit number"
        raise error(f"robot id must be in 0..2**63-1 ({MAX_ROBOT_ID}), got {shown}")
    return whole


def plan_option_fault(name: str, value: Any) -> str | None:
    """What is wrong with the planner's option ``name`` (``spacing`` metres, ``angle_deg``
    degrees, ``radius`` metres) set to ``value``, or None: the one rule INPUT.json's parser
    (``fleetform.plan.parse_plan_input``) and the POSITIONS.json that ``localize`` writes for it
    (``fleetform.localize.positions_to_json``) both apply."""
    if not is_real(value):
        return "must be a number"
    if not math.isfinite(value):
        return "must be a finite number"
    if name == "spacing" and value <= 0:
        return "must be positive"
    if name == "angle_deg" and not 0 < value < 90:
        return "must lie strictly between 0 and 90 degrees"
    if name == "radius" and value < 0:
        return "must not be negative"
    return None


def _not_bool_or_text(value: Any) -> Any:
    if isinstance(value, bool | np.bool_ | str | bytes):
        raise ValueError(f"must be a number, not {type(value).__name__}")
    return value


def _true_or_false(value: Any) -> Any:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"must be true or false, not {type(value).__name__} {value!r:.40}")
    return value


#: A real number, metres or degrees; not a boolean, not text.
Number = Annotated[float, BeforeValidator(_not_bool_or_text)]
#: A whole number (an id, a count); not a boolean, not text.
WholeNumber = Annotated[int, BeforeValidator(_not_bool_or_text)]
#: JSON true or false; not "yes", not 1.
Flag = Annotated[bool, BeforeValidator(_true_or_false)]


def first_error(exc: ValidationError) -> tuple[str, str, Any]:
    """The first error of a pydantic ``ValidationError`` as a file's one-line message takes it:
    the dotted path of the field (``"robots.0.x"``; "" for a check of the whole document), the
    message without pydantic's ``"Value error, "``, and the error itself (its ``type``,
    ``input``)."""
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"])
    return where, str(err["msg"]).removeprefix("Value error, "), err


def refuse_unknown_keys(
    data: Mapping[Any, Any],
    fields: Iterable[str],
    source: str,
    what: str,
    *,
    ignored: Iterable[str] = (),
) -> None:
    """Raise InputError for the first key of ``data`` that is neither one of ``fields`` nor
    ``ignored``: ``"{source}: unknown field 'spacng' (did you mean 'spacing'?); {what} holds
    positions, obstacles, ..."`` (the closest of ``fields``, when one is close)."""
    fields = list(fields)
    allowed = set(fields) | set(ignored)
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), sorted(fields), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise InputError(
                f"{source}: unknown field '{key}'{hint}; {what} holds " + ", ".join(fields)
            )
