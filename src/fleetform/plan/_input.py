"""INPUT.json, the planner's input file, parsed once at the edge (pydantic)."""

from __future__ import annotations

from collections import Counter
from typing import Annotated, Any

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from fleetform._fields import (
    Number,
    check_robot_id,
    first_error,
    plan_option_fault,
    refuse_unknown_keys,
)
from fleetform.errors import InputError

__all__ = ["PlanInput", "parse_plan_input"]

# A JSON true/false or "1.5" is not a coordinate (``_fields.Number``).
Finite = Annotated[Number, Field(allow_inf_nan=False)]
# REPORTS.json's rule: a whole number 0..2**63-1, 2.0 read as 2; not true, "3" or 2**63 (which
# PLAN.json carried on although localize refuses it).
RobotId = Annotated[int, BeforeValidator(lambda v: check_robot_id(v, error=ValueError))]


# What POSITIONS.json (`fleetform localize -o`) carries besides the planner's fields: read, not used.
_LOCALIZE_KEYS = ("common_frame_robot", "pairs", "method", "epsilon")


class PlanInput(BaseModel):
    """``{"positions": [[x, y], ...], "obstacles": [[x, y], ...], "spacing": 2.0, "angle_deg": 30.0,
    "radius": 0.2, "ids": [...]}``: metres and degrees, common frame; all but ``positions``
    optional; ``ids`` (POSITIONS.json's) names the robot of each row, once each. The other keys
    POSITIONS.json adds (``_LOCALIZE_KEYS``) are accepted and ignored; any other key is refused (a
    misspelt ``"spacng"`` would otherwise plan silently with the default)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    positions: list[tuple[Finite, Finite]] = Field(min_length=1)
    # POSITIONS.json's robot id of each row: PLAN.json then names each trajectory's robot by it
    ids: list[RobotId] | None = None
    obstacles: list[tuple[Finite, Finite]] = Field(default_factory=list)
    spacing: Finite = 2.0
    angle_deg: Finite = 30.0
    radius: Finite = 0.2

    @field_validator("spacing", "angle_deg", "radius")
    @classmethod
    def _option(cls, v: float, info: ValidationInfo) -> float:
        fault = plan_option_fault(str(info.field_name), v)
        if fault is not None:
            raise ValueError(fault)
        return v

    @model_validator(mode="after")
    def _one_id_per_position(self) -> PlanInput:
        if self.ids is not None:
            if len(self.ids) != len(self.positions):
                raise ValueError(
                    f"ids: {len(self.ids)} ids for {len(self.positions)} positions (one per row)"
                )
            if len(set(self.ids)) != len(self.ids):
                # counted once: ids.count per id took 79 s to refuse 100,000 robots
                twice = sorted(i for i, times in Counter(self.ids).items() if times > 1)
                raise ValueError(f"ids: robot id(s) {twice} appear twice")
        return self

    def positions_array(self) -> np.ndarray:
        return np.array(self.positions, dtype=np.float64).reshape(-1, 2)

    def obstacles_array(self) -> np.ndarray:
        return np.array(self.obstacles, dtype=np.float64).reshape(-1, 2)


def _other_document(data: dict[str, Any]) -> str | None:
    """What ``data`` is when it is another of fleetform's documents, and what to give instead;
    None for any other. "unknown field 'ready'" did not say that ``localize --json``'s output
    is not POSITIONS.json: it lacks the spacing, angle and radius localize planned with, which
    ``plan`` would take from its defaults without a word, so it is refused, by its name."""
    if "ready" in data and "must_search" in data:
        return (
            "this is `fleetform localize --json`'s output, not POSITIONS.json (it has no spacing, "
            "angle_deg or radius): plan takes POSITIONS.json, written by `localize -o FILE`"
        )
    if "seed" in data and "positions" in data:
        return (
            "this is `fleetform localize --simulate --truth`'s file of true positions, not "
            "POSITIONS.json: plan takes what localize finds (`localize REPORTS.json -o FILE`); "
            "to plan the true positions, remove its 'seed'"
        )
    if "trajectories" in data and "assignment" in data:
        return "this is PLAN.json, a plan's output: plan takes POSITIONS.json or INPUT.json"
    return None


def parse_plan_input(data: Any, source: str = "input") -> PlanInput:
    """Validate a decoded INPUT.json document; InputError naming the field on failure, or
    naming the document when it is another of fleetform's (localize --json's output, a --truth
    file, PLAN.json)."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a JSON object with a 'positions' list")
    other = _other_document(data)
    if other is not None and not set(data) <= set(PlanInput.model_fields) | set(_LOCALIZE_KEYS):
        raise InputError(f"{source}: {other}")
    refuse_unknown_keys(data, PlanInput.model_fields, source, "INPUT.json", ignored=_LOCALIZE_KEYS)
    data = {k: v for k, v in data.items() if k not in _LOCALIZE_KEYS}
    try:
        return PlanInput.model_validate(data)
    except ValidationError as exc:
        where, msg, _ = first_error(exc)
        if not where:  # a check of the whole document, which names its field
            raise InputError(f"{source}: {msg}") from None
        raise InputError(f"{source}: field '{where}': {msg}") from None
