"""Formation planning (Sections 2 and 4.2): pyramid pattern, pyramid frame, assignment, trajectories.

Needs numpy and scipy only::

    from fleetform.plan import plan_formation
    plan = plan_formation(positions)          # (N, 2) metres, common frame
    plan.goals, plan.trajectories, plan.stats.safe
"""

from fleetform.plan._assign import (
    assign_fast,
    assign_min_length,
    assign_min_squared,
    assign_paper,
    assign_swap_stable,
    capt_bound,
)
from fleetform.plan._frame import PyramidFrame, pyramid_frame
from fleetform.plan._input import PlanInput, parse_plan_input
from fleetform.plan._plan import (
    AUTO_EXACT_MAX,
    SCHEDULES,
    STRATEGIES,
    Plan,
    PlanGuaranteeWarning,
    PlanSafetyWarning,
    PlanStats,
    Schedule,
    Strategy,
    Trajectory,
    closest_pair_names,
    plan_formation,
    plan_to_json,
    positions_at,
)
from fleetform.plan._plot import DRAW_EVERY_ROBOT_MAX, TRAJECTORY_SAMPLE, draw_plan, plot_plan
from fleetform.plan._pyramid import Pattern, PyramidSpec, pyramid_pattern
from fleetform.plan._verify import (
    close_pairs,
    crossing_pairs,
    min_clearance,
    verify_motion,
)

__all__ = [
    "DRAW_EVERY_ROBOT_MAX",
    "TRAJECTORY_SAMPLE",
    "AUTO_EXACT_MAX",
    "SCHEDULES",
    "STRATEGIES",
    "Pattern",
    "Plan",
    "PlanGuaranteeWarning",
    "PlanInput",
    "PlanSafetyWarning",
    "PlanStats",
    "PyramidFrame",
    "PyramidSpec",
    "Schedule",
    "Strategy",
    "Trajectory",
    "assign_fast",
    "assign_min_length",
    "assign_min_squared",
    "assign_paper",
    "assign_swap_stable",
    "capt_bound",
    "close_pairs",
    "closest_pair_names",
    "crossing_pairs",
    "draw_plan",
    "min_clearance",
    "parse_plan_input",
    "plan_formation",
    "plan_to_json",
    "plot_plan",
    "positions_at",
    "pyramid_frame",
    "pyramid_pattern",
    "verify_motion",
]
