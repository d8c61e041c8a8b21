"""The message each robot sends over WiFi (Section 4.1.2), and its validation at the edge.

Format (the paper's): ``{"id": i, "count": N_i, "neighbors": [[x_i1, y_i1], ...]}``: the robot's
own id, the number of neighbours it detected, and their relative positions in its fixed frame
(metres; x east, y north; all fixed frames are parallel).
"""

from __future__ import annotations

import math
import reprlib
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

from fleetform._fields import (
    MAX_ROBOT_ID,
    Number,
    WholeNumber,
    check_robot_id,
    first_error,
    is_real,
    refuse_unknown_keys,
)
from fleetform.errors import InputError, SensingRangeError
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
#: experiments' expected distance d_e = 0.8 m to the planner's d_e = 2.0 m (1.45 * 2.0 / 0.8),
#: written out: the product in floats is 3.6249999999999996, which help() and every file showed.
DEFAULT_SENSING_RANGE = 3.625
#: A neighbour is measured up to this fraction beyond the sensing range before it counts as absurd:
#: a robot just inside the range is seen with the distance error (the paper's +-0.1 d_e, +-0.1 m on
#: real NAOs), so its measured distance can pass the range.
RANGE_SLACK = 0.1


def check_sensing_range(sensing_range: Any) -> None:
    """Refuse a sensing range (metres) that is neither None nor a positive finite number."""
    if sensing_range is not None and not (
        is_real(sensing_range) and math.isfinite(sensing_range) and sensing_range > 0
    ):
        raise InputError(f"sensing_range: must be a positive number, got {sensing_range!r}")


def neighbour_fault(
    neighbors: FloatArray, sensing_range: float | None, position_noise: float = 0.0
) -> tuple[int, str, type[InputError]] | None:
    """The first neighbour (row of ``neighbors``, (N, 2) metres, fixed frame) no camera could
    have reported, why, and the error to raise; None when every one could. Refused: NaN or
    infinite coordinates, a neighbour at (0, 0) (where the observer itself stands), and, with a
    ``sensing_range``, one farther than the range plus its slack (``parse_reports``;
    SensingRangeError, which the CLI tells how to give another range). One pass over the array,
    so a whole fleet's neighbours can be checked at once."""
    finite = np.isfinite(neighbors).all(axis=1)
    if not finite.all():
        j = int(np.flatnonzero(~finite)[0])
        return j, f"coordinates must be finite, got {neighbors[j].tolist()}", InputError
    dist = np.hypot(neighbors[:, 0], neighbors[:, 1])
    here = dist == 0.0
    if here.any():
        j = int(np.flatnonzero(here)[0])
        return j, "neighbour at (0, 0), where the observer itself stands", InputError
    if sensing_range is not None:
        slack = max(sensing_range * RANGE_SLACK, position_noise)
        far = dist > sensing_range + slack
        if far.any():
            j = int(np.flatnonzero(far)[0])
            why = (
                f"neighbour at {dist[j]:.3g} m is beyond the sensing range {sensing_range:g} m "
                f"(+{slack:.3g} m for measurement error)"
            )
            return j, why, SensingRangeError
    return None


def _neighbour_array(value: Any, who: str) -> FloatArray:
    """``value`` as an (N, 2) float64 array of numbers: text, booleans and complex numbers are
    refused (numpy would read "1.5" as 1.5 and True as 1.0), as the JSON reports refuse them."""
    try:
        raw = np.asarray(value)
        kind = raw.dtype.kind
        if kind not in "iuf" and raw.size:
            if kind != "O" or not all(is_real(v) for v in raw.flat):
                what = {"U": "text", "S": "text", "b": "booleans", "c": "complex numbers"}
                raise TypeError(f"got {what.get(kind, 'values that are not numbers')}")
        arr = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{who}: neighbors must be numbers ({exc})") from None
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"{who}: neighbors must have shape (N, 2), got {arr.shape}")
    return arr


@dataclass(frozen=True, slots=True)
class Report:
    """What one robot tells the fleet: its id and its neighbours' fixed-frame relative positions.

    Attributes
    ----------
    id : int
        The robot's own id (ids are unique in a fleet, whole numbers 0..``MAX_ROBOT_ID``; 2.0 is
        taken as 2, as in the JSON reports; 0.2, True or "1" are refused with InputError).
    neighbors : (N_i, 2) array, metres, fixed frame of this robot
        Relative position of every neighbour it detected, in detection order (numbers; text is
        refused). ``localize`` holds them to ``parse_reports``' checks (finite, not at (0, 0),
        within the sensing range) as it does the JSON reports.
    neighbor_ids : tuple of int, or None
        Beyond the paper, for robots that can tell each other apart (a tag each; or a
        simulation's ground truth, as the paper's own simulation assumes: "a common frame has
        been constructed", Section 5.1): the id of each neighbour, in the order of ``neighbors``
        (none twice, never the robot's own). ``localize(identification="given")`` pairs the
        detections by them and skips the neighbour check. None (the paper's setting, and NAOs,
        which look alike): not known.
    """

    id: int
    neighbors: FloatArray = field(repr=False)
    neighbor_ids: Sequence[int] | None = field(default=None, repr=False)  # (kept as a tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "id", check_robot_id(self.id))
        arr = _neighbour_array(self.neighbors, f"report of robot {self.id}")
        arr = arr.copy()
        arr.setflags(write=False)
        object.__setattr__(self, "neighbors", arr)
        if self.neighbor_ids is not None:
            object.__setattr__(self, "neighbor_ids", _neighbour_ids(self, self.neighbor_ids))

    @property
    def count(self) -> int:
        """N_i, the number of detected neighbours."""
        return int(self.neighbors.shape[0])

    def to_json(self) -> dict[str, Any]:
        """The paper's message: ``{"id": i, "count": N_i, "neighbors": [[x, y], ...]}``, and
        ``"neighbor_ids"`` when they are known."""
        doc: dict[str, Any] = {
            "id": int(self.id),
            "count": self.count,
            "neighbors": [[float(x), float(y)] for x, y in self.neighbors],
        }
        if self.neighbor_ids is not None:
            doc["neighbor_ids"] = list(self.neighbor_ids)
        return doc

    def __repr__(self) -> str:
        return f"Report(id={self.id}, count={self.count})"


def _neighbour_ids(report: Report, value: Any) -> tuple[int, ...]:
    """``value`` as the ids of ``report``'s neighbours: one whole id each, none twice, never the
    robot's own (InputError naming the robot otherwise)."""
    who = f"report of robot {report.id}"
    # (a set has no order: its ids would go to the wrong neighbours)
    if isinstance(value, str | bytes | dict | set | frozenset) or not isinstance(value, Iterable):
        raise InputError(f"{who}: neighbor_ids must be a list of robot ids, got {value!r}")
    try:
        ids = tuple(check_robot_id(v) for v in value)
    except InputError as exc:
        raise InputError(f"{who}: neighbor_ids: {exc}") from None
    if len(ids) != report.count:
        raise InputError(
            f"{who}: {len(ids)} neighbor_ids for {report.count} neighbors (one id each)"
        )
    if report.id in ids:
        raise InputError(f"{who}: neighbor_ids names the robot itself ({report.id})")
    if len(set(ids)) != len(ids):
        twice = next(v for v in ids if ids.count(v) > 1)
        raise InputError(f"{who}: neighbor_ids names robot {twice} twice")
    return ids


class ReportModel(BaseModel):
    """Pydantic model of one report as received (JSON), before the fleet-level checks."""

    model_config = ConfigDict(extra="forbid", strict=False)

    # A JSON true/false or "1.5" is neither an id nor a coordinate (``_fields``).
    id: WholeNumber
    count: WholeNumber
    neighbors: list[tuple[Number, Number]]
    neighbor_ids: list[WholeNumber] | None = None

    @field_validator("id")
    @classmethod
    def _id_in_range(cls, value: int) -> int:
        return check_robot_id(value, error=ValueError)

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
        infinities, a neighbour at (0, 0) or beyond ``sensing_range``), a ``sensing_range`` that
        is not a positive number, or a robot id that appears twice. The
        message names the robot (or its index in the list) and the field.
    """
    if not isinstance(data, list):
        raise InputError(f"reports: expected a JSON list of reports, got {type(data).__name__}")
    if not data:
        raise InputError("reports: the list is empty, at least one report is needed")
    check_sensing_range(sensing_range)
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
            where, msg, _ = first_error(exc)
            raise InputError(f"{who}: field '{where or 'count'}': {msg}") from None
        if model.id in seen:
            raise InputError(
                f"{who}: field 'id': robot id {model.id} appears twice "
                f"(also reports[{seen[model.id]}])"
            )
        seen[model.id] = index
        arr = np.asarray(model.neighbors, dtype=np.float64).reshape(-1, 2)
        fault = neighbour_fault(arr, sensing_range, position_noise)
        if fault is not None:
            row, why, error = fault
            raise error(f"{who}: field 'neighbors.{row}': {why}")
        try:
            reports.append(Report(id=model.id, neighbors=arr, neighbor_ids=model.neighbor_ids))
        except InputError as exc:  # (neighbor_ids: said of the report's place in the list)
            why = str(exc).split(": ", 1)[1].removeprefix("neighbor_ids: ")
            raise InputError(f"{who}: field 'neighbor_ids': {why}") from None
    return reports


def report_from_observations(
    robot_id: int, observations: Iterable[Observation], *, sensing_range: float | None = None
) -> Report:
    """The report of robot ``robot_id`` from its observations, Eqs. (3), (7), (8).

    Parameters
    ----------
    robot_id : int
        The observer's id.
    observations : iterable of Observation
        Distance (m), head yaw (deg) and the observer's orientation (deg) of every neighbour seen.
    sensing_range : float, optional
        Metres. Observations farther than the range plus its slack (``RANGE_SLACK`` of it, what
        ``localize`` and ``parse_reports`` allow for measurement error) are left out, as the
        mission leaves them out: the recognizer finds NAOs beyond the D-base's range, where the
        distance model extrapolates (a NAO 2.3 m away read as 1.65 m), and ``localize`` given
        the fleet's range refuses such a report. None keeps every observation.

    Returns
    -------
    Report with the neighbours' relative positions in the observer's fixed frame, metres.
    """
    if sensing_range is not None:
        check_sensing_range(sensing_range)
    obs = list(observations)
    for k, o in enumerate(obs):
        if not all(hasattr(o, f) for f in ("distance_m", "head_yaw_deg", "orientation_deg")):
            raise InputError(
                f"report of robot {robot_id!r}: observation {k} is {reprlib.repr(o)}, not a "
                "fleetform.types.Observation (distance_m, head_yaw_deg, orientation_deg)"
            )
    if sensing_range is not None:
        far = sensing_range * (1.0 + RANGE_SLACK)
        obs = [o for o in obs if not o.distance_m > far]  # (NaN kept: refused below)
    # (the id as given: Report refuses 1.5 or "a", where int() made 1.5 robot 1)
    if not obs:
        return Report(id=robot_id, neighbors=np.zeros((0, 2)))
    p_fixed = fixed_from_observations(
        [o.distance_m for o in obs], [o.head_yaw_deg for o in obs], [o.orientation_deg for o in obs]
    )
    return Report(id=robot_id, neighbors=p_fixed)


def reports_to_json(reports: Sequence[Report]) -> list[dict[str, Any]]:
    """A fleet's reports as the JSON list ``parse_reports`` reads."""
    return [r.to_json() for r in reports]
