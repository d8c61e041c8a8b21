"""The message each robot sends over WiFi (Section 4.1.2), and its validation at the edge.

Format (the paper's): ``{"id": i, "count": N_i, "neighbors": [[x_i1, y_i1], ...]}``: the robot's
own id, the number of neighbours it detected, and their relative positions in its fixed frame
(metres; x east, y north; all fixed frames are parallel).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    ConfigDict,
    ValidationError,
    field_validator,
    model_validator,
)

from fleetform._fields import Number, WholeNumber, refuse_unknown_keys
from fleetform.errors import InputError
from fleetform.localize._observe import fixed_from_observations
from fleetform.types import Observation

__all__ = [
    "DEFAULT_SENSING_RANGE",
    "MAX_ROBOT_ID",
    "NAO_SENSING_RANGE",
    "Report",
    "ReportModel",
    "parse_reports",
    "report_from_observations",
    "reports_to_json",
]

FloatArray = NDArray[np.float64]

#: Recognition range of a real NAO's forehead camera, metres (Section 5.3: [0.5 m, 1.45 m]).
NAO_SENSING_RANGE = 1.45
#: Default sensing range at the planner's scale, metres: the NAO range scaled from the NAO
#: experiments' expected distance d_e = 0.8 m to the planner's d_e = 2.0 m (1.45 * 2.0 / 0.8).
DEFAULT_SENSING_RANGE = NAO_SENSING_RANGE * 2.0 / 0.8
#: A neighbour is measured up to this fraction beyond the sensing range before it counts as absurd:
#: a robot just inside the range is seen with the distance error (the paper's +-0.1 d_e, +-0.1 m on
#: real NAOs), so its measured distance can pass the range.
RANGE_SLACK = 0.1
#: The largest robot id: ids are held as 64-bit integers (numpy int64), so 0..2**63 - 1.
MAX_ROBOT_ID = 2**63 - 1


def _check_id(value: int, error: type[Exception] = InputError) -> None:
    """Refuse an id outside 0..MAX_ROBOT_ID (a 20-digit id overflowed numpy's int64)."""
    if not 0 <= value <= MAX_ROBOT_ID:
        shown = str(value) if len(str(value)) <= 30 else f"a {len(str(value))}-digit number"
        raise error(f"robot id must be in 0..2**63-1 ({MAX_ROBOT_ID}), got {shown}")


@dataclass(frozen=True, slots=True)
class Report:
    """What one robot tells the fleet: its id and its neighbours' fixed-frame relative positions.

    Attributes
    ----------
    id : int
        The robot's own id (ids are unique in a fleet, integers 0..``MAX_ROBOT_ID``).
    neighbors : (N_i, 2) array, metres, fixed frame of this robot
        Relative position of every neighbour it detected, in detection order.
    """

    id: int
    neighbors: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        _check_id(self.id)
        arr = np.asarray(self.neighbors, dtype=np.float64)
        if arr.size == 0:
            arr = np.zeros((0, 2))
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise InputError(f"report of robot {self.id}: neighbors must have shape (N, 2)")
        arr = arr.copy()
        arr.setflags(write=False)
        object.__setattr__(self, "neighbors", arr)

    @property
    def count(self) -> int:
        """N_i, the number of detected neighbours."""
        return int(self.neighbors.shape[0])

    def to_json(self) -> dict[str, Any]:
        """The paper's message: ``{"id": i, "count": N_i, "neighbors": [[x, y], ...]}``."""
        return {
            "id": int(self.id),
            "count": self.count,
            "neighbors": [[float(x), float(y)] for x, y in self.neighbors],
        }

    def __repr__(self) -> str:
        return f"Report(id={self.id}, count={self.count})"


class ReportModel(BaseModel):
    """Pydantic model of one report as received (JSON), before the fleet-level checks."""

    model_config = ConfigDict(extra="forbid", strict=False)

    # A JSON true/false or "1.5" is neither an id nor a coordinate (``_fields``).
    id: WholeNumber
    count: WholeNumber
    neighbors: list[tuple[Number, Number]]

    @field_validator("id")
    @classmethod
    def _id_in_range(cls, value: int) -> int:
        _check_id(value, error=ValueError)
        return value

    @field_validator("count")
    @classmethod
    def _count_non_negative(cls, value: int) -> int:
        if value < 0:
            raise ValueError(f"must be >= 0, got {value}")
        return value

    @model_validator(mode="after")
    def _count_matches(self) -> ReportModel:
        if self.count != len(self.neighbors):
            raise ValueError(
                f"count is {self.count} but {len(self.neighbors)} neighbors are listed"
            )
        return self


def _pydantic_message(exc: ValidationError) -> tuple[str, str]:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"])
    msg = str(err["msg"]).removeprefix("Value error, ")
    return where, msg


def parse_reports(
    data: Any, *, sensing_range: float | None = DEFAULT_SENSING_RANGE, position_noise: float = 0.0
) -> list[Report]:
    """Parse and check a fleet's reports (a JSON list of the paper's messages).

    Parameters
    ----------
    data : list of dict
        Each ``{"id": int, "count": int, "neighbors": [[x, y], ...]}``, metres, fixed frame.
    sensing_range : float or None, metres
        Reject a neighbour farther than this plus ``RANGE_SLACK`` (an absurd value for the camera;
        the slack lets a robot just inside the range be measured just beyond it); None turns the
        check off. Defaults to ``DEFAULT_SENSING_RANGE`` (the NAO's 1.45 m scaled to the planner's 2 m
        spacing); use ``NAO_SENSING_RANGE`` for reports from real NAOs.
    position_noise : float, metres
        The bound of a measurement's error: a neighbour within the range may be measured up to
        this beyond it, so the check allows the larger of the two slacks.

    Returns
    -------
    list of Report, in the order given.

    Raises
    ------
    fleetform.errors.InputError
        Not a list, an empty list, a malformed report (count disagreeing with the list, NaN,
        infinities, a neighbour beyond ``sensing_range``), or a robot id that appears twice. The
        message names the robot (or its index in the list) and the field.
    """
    if not isinstance(data, list):
        raise InputError(f"reports: expected a JSON list of reports, got {type(data).__name__}")
    if not data:
        raise InputError("reports: the list is empty, at least one report is needed")
    if sensing_range is not None and not (math.isfinite(sensing_range) and sensing_range > 0):
        raise InputError(f"sensing_range: must be a positive number, got {sensing_range}")
    reports: list[Report] = []
    seen: dict[int, int] = {}
    for index, item in enumerate(data):
        who = f"reports[{index}]"
        if (
            isinstance(item, dict)
            and type(item.get("id")) is int
            and 0 <= item["id"] <= MAX_ROBOT_ID
        ):
            who = f"reports[{index}] (robot {item['id']})"
        if not isinstance(item, dict):
            raise InputError(f"{who}: expected an object with id, count, neighbors")
        # before pydantic, which would report a missing 'neighbors' for a 'neighbours' typo
        refuse_unknown_keys(item, ReportModel.model_fields, who, "a report")
        try:
            model = ReportModel.model_validate(item)
        except ValidationError as exc:
            where, msg = _pydantic_message(exc)
            raise InputError(f"{who}: field '{where or 'count'}': {msg}") from None
        if model.id in seen:
            raise InputError(
                f"{who}: field 'id': robot id {model.id} appears twice "
                f"(also reports[{seen[model.id]}])"
            )
        seen[model.id] = index
        arr = np.asarray(model.neighbors, dtype=np.float64).reshape(-1, 2)
        finite = np.isfinite(arr).all(axis=1)
        if not finite.all():
            j = int(np.flatnonzero(~finite)[0])
            raise InputError(
                f"{who}: field 'neighbors.{j}': coordinates must be finite, got {arr[j].tolist()}"
            )
        if sensing_range is not None and arr.shape[0]:
            dist = np.hypot(arr[:, 0], arr[:, 1])
            slack = max(sensing_range * RANGE_SLACK, position_noise)
            far = dist > sensing_range + slack
            if far.any():
                j = int(np.flatnonzero(far)[0])
                raise InputError(
                    f"{who}: field 'neighbors.{j}': neighbour at {dist[j]:.3g} m is beyond the "
                    f"sensing range {sensing_range:g} m (+{slack:.3g} m for measurement error)"
                )
        reports.append(Report(id=model.id, neighbors=arr))
    return reports


def report_from_observations(robot_id: int, observations: Iterable[Observation]) -> Report:
    """The report of robot ``robot_id`` from its observations, Eqs. (3), (7), (8).

    Parameters
    ----------
    robot_id : int
        The observer's id.
    observations : iterable of Observation
        Distance (m), head yaw (deg) and the observer's orientation (deg) of every neighbour seen.

    Returns
    -------
    Report with the neighbours' relative positions in the observer's fixed frame, metres.
    """
    obs = list(observations)
    if not obs:
        return Report(id=int(robot_id), neighbors=np.zeros((0, 2)))
    p_fixed = fixed_from_observations(
        [o.distance_m for o in obs], [o.head_yaw_deg for o in obs], [o.orientation_deg for o in obs]
    )
    return Report(id=int(robot_id), neighbors=p_fixed)


def reports_to_json(reports: Sequence[Report]) -> list[dict[str, Any]]:
    """A fleet's reports as the JSON list ``parse_reports`` reads."""
    return [r.to_json() for r in reports]
