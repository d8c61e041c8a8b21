"""localize: from each robot's observations to one common frame (paper Section 4.1).

* ``fixed_from_observations``: observation (distance, head yaw, orientation) to a relative position
  in the observer's fixed frame, Eqs. (3), (7), (8).
* ``Report`` / ``parse_reports``: the message each robot sends, ``{"id", "count", "neighbors"}``.
* ``localize``: neighbour-check (Eq. 9, Algorithm 2) to find who is who, then the common frame
  (Eq. 10) by the paper's breadth-first chain or by least squares.
* ``simulate_observations`` / ``simulate_reports``: test data from ground truth with the paper's
  noise model.
* ``step_aside`` / ``simulate_searches``: settling ambiguous identifications by searching again
  (from the same spot, then after one robot steps aside).
"""

from fleetform.localize._check import paper_check
from fleetform.localize._feasible import DEFAULT_NOISE, NoiseBounds
from fleetform.localize._localize import (
    DEFAULT_EPSILON,
    IDENTIFICATIONS,
    METHODS,
    Localization,
    eq9_bound,
    localize,
    positions_to_json,
)
from fleetform.localize._observe import (
    fixed_from_observation,
    fixed_from_observations,
    local_from_observations,
)
from fleetform.localize._report import (
    DEFAULT_SENSING_RANGE,
    MAX_ROBOT_ID,
    NAO_SENSING_RANGE,
    Report,
    ReportModel,
    parse_reports,
    report_from_observations,
    reports_to_json,
)
from fleetform.localize._resolve import SearchOutcome, simulate_searches, step_aside, steps_aside
from fleetform.localize._simulate import (
    neighbours_in_range,
    random_fleet,
    simulate_observations,
    simulate_reports,
)

__all__ = [
    "DEFAULT_EPSILON",
    "DEFAULT_NOISE",
    "DEFAULT_SENSING_RANGE",
    "IDENTIFICATIONS",
    "MAX_ROBOT_ID",
    "METHODS",
    "NAO_SENSING_RANGE",
    "Localization",
    "NoiseBounds",
    "Report",
    "ReportModel",
    "SearchOutcome",
    "eq9_bound",
    "fixed_from_observation",
    "fixed_from_observations",
    "local_from_observations",
    "localize",
    "neighbours_in_range",
    "paper_check",
    "parse_reports",
    "positions_to_json",
    "random_fleet",
    "report_from_observations",
    "reports_to_json",
    "simulate_observations",
    "simulate_reports",
    "simulate_searches",
    "step_aside",
    "steps_aside",
]
