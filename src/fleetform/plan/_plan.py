"""plan_formation: from positions in the common frame to slots, goals, trajectories and a check."""

from __future__ import annotations

import logging
import math
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fleetform._fields import is_real
from fleetform.errors import InputError
from fleetform.geometry import (
    MAX_COORDINATE,
    as_points,
    check_separation,
    least_separation,
    orientation_of,
)
from fleetform.plan._assign import (
    assign_fast,
    assign_min_length,
    assign_min_squared,
    assign_paper,
    swap_stable,
)
from fleetform.plan._frame import PyramidFrame, pyramid_frame
from fleetform.plan._pyramid import PyramidSpec, pyramid_pattern
from fleetform.plan._verify import THREADS_MIN, _positions, crossing_pairs, min_clearance

__all__ = [
    "STRATEGIES",
    "AUTO_EXACT_MAX",
    "Plan",
    "PlanStats",
    "PlanGuaranteeWarning",
    "PlanSafetyWarning",
    "Trajectory",
    "closest_pair_names",
    "plan_formation",
    "plan_to_json",
    "positions_at",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: The assignment strategies of ``plan_formation`` (the type, and its values).
Strategy = Literal["auto", "paper", "min-length", "min-squared", "swap-stable", "fast"]
STRATEGIES: tuple[str, ...] = get_args(Strategy)
#: The schedules of ``plan_formation`` (the type, and its values).
Schedule = Literal["synchronized", "leader-first"]
SCHEDULES: tuple[str, ...] = get_args(Schedule)
# Strategies that keep CAPT's clearance bound under the synchronized schedule.
CAPT_STRATEGIES: tuple[str, ...] = ("min-squared", "swap-stable")

#: Largest fleet (robots plus obstacles) for which ``auto`` solves the exact min-squared (CAPT)
#: assignment; above it ``auto`` uses ``swap-stable``, which keeps the same clearance bound. A
#: dense exact solve at this size takes ~1 s here.
AUTO_EXACT_MAX = 1500


class PlanSafetyWarning(UserWarning):
    """A plan's minimum clearance is below two radii: discs would touch or overlap."""


class PlanGuaranteeWarning(UserWarning):
    """Starts or slots are too close for CAPT's bound (Delta / sqrt(2)) to keep two radii: the
    strategy proves less than the plan needs, and only the exact verification can tell."""


@dataclass(frozen=True, slots=True)
class Trajectory:
    """One robot's straight trajectory (eta_i, d_i) and its place in the schedule.

    Attributes
    ----------
    robot : int
        Index of the robot in the input positions.
    start, goal : (2,) arrays, metres, common frame
    heading : float
        Direction of travel, radians, common frame, measured like an orientation (counter-clockwise
        from +y): a robot that turns to ``heading`` faces its goal. 0 for a robot that does not move.
    heading_pyramid : float
        eta_i: the same direction in the pyramid frame (counter-clockwise from the pyramid's +y).
    distance : float
        d_i, metres.
    start_time, duration : float
        Seconds; the robot moves at constant speed distance / duration in between and stands still
        before and after.
    """

    robot: int
    start: FloatArray
    goal: FloatArray
    heading: float
    heading_pyramid: float
    distance: float
    start_time: float
    duration: float


@dataclass(frozen=True, slots=True)
class PlanStats:
    """Verification of a plan, computed for every plan.

    Attributes
    ----------
    total_distance, max_distance : float
        Sum and maximum of the robots' d_i, metres.
    crossings : int
        Pairs of robot trajectories that properly cross (collinear overlaps do not count).
    min_clearance : float
        Smallest centre-to-centre distance between two robots, or a robot and an obstacle, over the
        whole schedule, metres (exact for the piecewise-linear motion); discs touch at 2 * radius.
        ``inf`` for a single robot without obstacles.
    closest_pair : tuple of int
        The two members at ``min_clearance`` (indices >= N are obstacles N, N+1, ...); (-1, -1)
        without a pair. ``closest_pair_names`` names them as messages do.
    safe : bool
        ``min_clearance >= 2 * radius``.
    guaranteed_clearance : float or None
        The clearance the strategy proves before any verification, metres: CAPT's Delta / sqrt(2)
        (Delta: the smaller of the least start and the least slot separation) for ``min-squared``
        and ``swap-stable`` under the synchronized schedule without obstacles; None otherwise.
    plan_seconds : float
        Wall-clock time to plan, verification included.
    """

    total_distance: float
    max_distance: float
    crossings: int
    min_clearance: float
    closest_pair: tuple[int, int]
    safe: bool
    guaranteed_clearance: float | None
    plan_seconds: float


@dataclass(frozen=True, slots=True)
class Plan:
    """A formation plan. N robots, K obstacles; the pattern has N + K slots.

    Attributes
    ----------
    slots : (N + K, 2) array, metres, common frame
    slots_pyramid : (N + K, 2) array, metres, pyramid frame
    parent : (N + K,) int array, parent slot of each slot, -1 for slot 0
    layer : (N + K,) int array, layer of each slot (0 for the leader's)
    assignment : (N,) int array, slot of each robot
    obstacle_slots : (K,) int array, slot held by each obstacle
    leader : int, robot in slot 0, or -1 when an obstacle holds it
    frame : PyramidFrame
    spec : PyramidSpec
    radius : float, robots' (and obstacles') disc radius, metres
    strategy : str, the strategy used (``auto`` resolved)
    schedule : str, ``synchronized`` or ``leader-first``
    max_speed : float, metres per second
    starts : (N,  2) array, metres, common frame, the robots' start positions
    headings, headings_pyramid : (N,) arrays, radians (see Trajectory)
    distances : (N,) array, metres
    start_times, durations : (N,) arrays, seconds
    stats : PlanStats

    ``trajectories`` gives the same per robot as Trajectory values.
    """

    slots: FloatArray
    slots_pyramid: FloatArray
    parent: IntArray
    layer: IntArray
    assignment: IntArray
    obstacle_slots: IntArray
    leader: int
    frame: PyramidFrame
    spec: PyramidSpec
    radius: float
    strategy: str
    schedule: str
    max_speed: float
    starts: FloatArray
    headings: FloatArray
    headings_pyramid: FloatArray
    distances: FloatArray
    start_times: FloatArray
    durations: FloatArray
    stats: PlanStats

    @property
    def goals(self) -> FloatArray:
        """(N, 2) goals, metres, common frame (``slots[assignment]``)."""
        return self.slots[self.assignment]

    @property
    def trajectories(self) -> tuple[Trajectory, ...]:
        """One Trajectory per robot, in robot order (built on access)."""
        goals = self.goals
        return tuple(
            Trajectory(
                robot=i,
                start=self.starts[i].copy(),
                goal=goals[i].copy(),
                heading=float(self.headings[i]),
                heading_pyramid=float(self.headings_pyramid[i]),
                distance=float(self.distances[i]),
                start_time=float(self.start_times[i]),
                duration=float(self.durations[i]),
            )
            for i in range(len(self.starts))
        )


def _member_names(n: int, k: int, ids: ArrayLike | None) -> list[str]:
    """How messages name the N robots (by ``ids``, else by row) and the K obstacles."""
    rows = range(n) if ids is None else [int(i) for i in np.asarray(ids).reshape(-1)]
    if len(rows) != n:
        raise InputError(f"ids: {len(rows)} ids for {n} robots (one per row)")
    return [f"robot {i}" for i in rows] + [f"obstacle {i}" for i in range(k)]


def closest_pair_names(plan: Plan, ids: ArrayLike | None = None) -> list[str] | None:
    """The two members at ``plan.stats.min_clearance`` as messages name them ("robot 155401",
    "obstacle 0"; robots by ``ids``, the id of each row, else by row), or None without a pair."""
    a, b = plan.stats.closest_pair
    if a < 0:
        return None
    names = _member_names(len(plan.starts), len(plan.obstacle_slots), ids)
    return [names[a], names[b]]


def _schedule(
    distances: FloatArray, leader: int, max_speed: float, schedule: str
) -> tuple[FloatArray, FloatArray]:
    n = distances.size
    starts = np.zeros(n)
    if schedule == "synchronized":
        # Everyone starts together and arrives together: the CAPT execution.
        return starts, np.full(n, float(distances.max(initial=0.0)) / max_speed)
    # leader-first (Section 5.2.2(iii) step (7)): the leader walks to its slot, then the followers
    # start together and arrive together.
    durations = np.zeros(n)
    t_leader = 0.0
    if leader >= 0:
        t_leader = float(distances[leader]) / max_speed
        durations[leader] = t_leader
    followers = np.ones(n, dtype=bool)
    if leader >= 0:
        followers[leader] = False
    if followers.any():
        starts[followers] = t_leader
        durations[followers] = float(distances[followers].max()) / max_speed
    return starts, durations


def plan_formation(
    positions: ArrayLike,
    *,
    spacing: float = 2.0,
    angle_deg: float = 30.0,
    radius: float = 0.2,
    strategy: Strategy = "auto",
    obstacles: ArrayLike | None = None,
    max_speed: float = 0.1,
    schedule: Schedule = "synchronized",
    warn: bool = True,
    ids: ArrayLike | None = None,
) -> Plan:
    """Plan a pyramid formation and straight trajectories for a fleet (Section 4.2).

    Parameters
    ----------
    positions : (N, 2) array, metres, common frame
        Robots' positions; N >= 1, finite, pairwise at least ``2 * radius`` apart.
    spacing, angle_deg : float
        The pattern's d_e (metres) and phi_e (degrees, in (0, 90)).
    radius : float
        Disc radius of robots and obstacles, metres (0.2 in the paper's simulations).
    strategy : {"auto", "paper", "min-length", "min-squared", "swap-stable", "fast"}
        ``auto`` takes ``min-squared`` (CAPT: proven clearance under the synchronised schedule) up to
        ``AUTO_EXACT_MAX`` members and ``swap-stable`` (the same bound, near-minimum squared
        distance) above. ``fast`` (near-minimum total distance) proves no clearance.
    obstacles : (K, 2) array, metres, common frame, optional
        Static obstacles, which take part in the matching as robots do (Section 5.1.2 step (1)): the
        pattern gets N + K slots, the obstacles hold K of them and do not move. That step alone:
        the slots they hold stay empty (slot 0 too, ``leader`` -1) and the straight trajectories
        are checked against them, not steered around; the whole procedure (translation to a free
        area, refill) is ``fleetform.experiments.simulate_mission`` with obstacles.
    max_speed : float
        Metres per second; sets the schedule's times (NAOs walk at about 0.1 m/s).
    schedule : {"synchronized", "leader-first"}
        Everyone starts and arrives together, or the paper's leader first, then the followers.
        A ``min-squared`` or ``min-length`` leader-first plan (``auto`` resolved) that comes
        closer than ``2 * radius`` is planned again with each of the 8 robots nearest slot 0 as
        the leader, the followers matched by the same rule to the other slots, and the clearest
        is kept (its assignment may then not be the minimum; no obstacles; up to
        ``AUTO_EXACT_MAX`` robots).
    warn : bool
        False: no ``PlanSafetyWarning`` or ``PlanGuaranteeWarning``; ``stats.safe`` and
        ``stats.guaranteed_clearance`` say the same (for callers that check them anyway).
    ids : (N,) ints, optional
        The robot id of each row (POSITIONS.json's), for the messages alone: an overlap and the
        warnings then name "robot 155401", not its row; the plan still counts rows.

    Returns
    -------
    Plan
        With ``stats.safe`` False (and a ``PlanSafetyWarning``) when the clearance is below
        ``2 * radius``. A ``PlanGuaranteeWarning`` comes first, before the assignment, when the
        strategy is ``min-squared`` or ``swap-stable`` (``auto`` resolved), the schedule
        synchronized, and starts or slots are too close for CAPT's bound to reach ``2 * radius``.

    Raises
    ------
    fleetform.errors.InputError
        NaN/infinite coordinates, wrong shape, empty fleet, overlapping discs (naming the pair),
        spacing that makes slots overlap, an angle outside (0, 90) degrees, unknown options.

    Examples
    --------
    >>> import numpy as np
    >>> from fleetform.plan import plan_formation
    >>> starts = np.array([[0.0, 0.0], [3.0, 0.5], [-2.5, 1.0], [1.0, -3.0], [-1.0, 3.5]])
    >>> plan = plan_formation(starts)  # metres, common frame
    >>> plan.stats.safe, plan.goals.shape, len(plan.trajectories)
    (True, (5, 2), 5)
    """
    t_start = time.perf_counter()
    p = as_points(positions, "positions")
    obs = (
        np.zeros((0, 2))
        if obstacles is None
        else as_points(obstacles, "obstacles", allow_empty=True)
    )
    spec = PyramidSpec(spacing=spacing, angle_deg=angle_deg)
    _check_options(spec, radius, max_speed, strategy, schedule)
    n, k = len(p), len(obs)
    members = np.concatenate([p, obs]) if k else p
    names = _member_names(n, k, ids)
    gap, pair = check_separation(members, 2 * radius, names)

    frame = pyramid_frame(members)
    pattern = pyramid_pattern(n + k, spec)
    slots_pyramid = pattern.slots - pattern.slots.mean(axis=0)
    slots_common = frame.to_common(slots_pyramid)

    used = strategy
    if strategy == "auto":
        used = "min-squared" if n + k <= AUTO_EXACT_MAX else "swap-stable"
    guaranteed, reach = _capt_bound(
        used, schedule, slots_common, gap, pair, names, float(radius), k, warn
    )
    assignment, proven = _assign(used, members, slots_common, frame, slots_pyramid, reach)
    if not proven:
        guaranteed = None

    def executed(slots: IntArray) -> tuple[int, FloatArray, FloatArray, FloatArray, FloatArray]:
        """The leader, goals, distances and schedule of an assignment (robots' slots)."""
        holders = np.flatnonzero(slots == 0)
        leader = int(holders[0]) if holders.size else -1
        goals = slots_common[slots]
        distances = np.hypot(*(goals - p).T)
        t0, dur = _schedule(distances, leader, float(max_speed), schedule)
        return leader, goals, distances, t0, dur

    robot_slots = assignment[:n]
    obstacle_slots = assignment[n:]
    touching = 2 * radius * (1 - 1e-12)  # two discs touch (rounding aside)
    leader, goals, distances, t0, dur = executed(robot_slots)
    crossings, clearance, closest = _verify(p, goals, obs, t0, dur)
    if (
        clearance < touching
        and schedule == "leader-first"
        and k == 0
        and used in _LEADER_SEARCH
        and n <= AUTO_EXACT_MAX  # (each try is an exact solve)
    ):
        # The paper's schedule walks the leader while the followers stand, then the followers
        # while it stands in slot 0: CAPT's argument covers neither, and the least squares put a
        # leader into robots standing near slot 0 (5 of 11 missions of 6 NAOs touched). Another
        # leader, the followers matched as before to the other slots, may keep clear.
        for other in _other_leaders(p, slots_common[0], leader):
            slots = _with_leader(used, members, slots_common, int(other))
            lead_t, goals_t, dist_t, t0_t, dur_t = executed(slots)
            c, cl, cp = _verify(p, goals_t, obs, t0_t, dur_t)
            if cl > clearance:
                robot_slots, crossings, clearance, closest = slots, c, cl, cp
                leader, goals, distances, t0, dur = lead_t, goals_t, dist_t, t0_t, dur_t
            if clearance >= touching:
                break
    safe = bool(clearance >= touching)

    delta = goals - p
    moving = distances > 0
    heading = np.where(moving, orientation_of(delta), 0.0)
    heading_pyr = np.where(moving, orientation_of(delta @ frame.rotation), 0.0)

    stats = PlanStats(
        total_distance=float(distances.sum()),
        max_distance=float(distances.max(initial=0.0)),
        crossings=crossings,
        min_clearance=float(clearance),
        closest_pair=closest,
        safe=safe,
        guaranteed_clearance=guaranteed,
        plan_seconds=time.perf_counter() - t_start,
    )
    if warn and not safe:
        a, b = closest
        msg = (
            f"plan is NOT safe: {names[a]} and {names[b]} come within {clearance:.3f} m, "
            f"less than 2 x radius = {2 * radius:.3f} m (strategy {used}, schedule {schedule})"
        )
        warnings.warn(msg, PlanSafetyWarning, stacklevel=2)
    return Plan(
        slots=slots_common,
        slots_pyramid=slots_pyramid,
        parent=pattern.parent,
        layer=pattern.layer,
        assignment=robot_slots,
        obstacle_slots=obstacle_slots,
        leader=leader,
        frame=frame,
        spec=spec,
        radius=float(radius),
        strategy=used,
        schedule=schedule,
        max_speed=float(max_speed),
        starts=p,
        headings=heading,
        headings_pyramid=heading_pyr,
        distances=distances,
        start_times=t0,
        durations=dur,
        stats=stats,
    )


#: Strategies whose leader-first plans, when they come too close, are tried with other leaders
#: (the followers matched by the same rule), and how many leaders (the robots nearest slot 0);
#: up to ``AUTO_EXACT_MAX`` robots.
_LEADER_SEARCH = ("min-squared", "min-length")
_LEADER_TRIES = 8


def _other_leaders(p: FloatArray, apex: FloatArray, leader: int) -> IntArray:
    """The robots nearest slot 0 (``_LEADER_TRIES`` of them), nearest first, but ``leader``."""
    order = np.argsort(np.hypot(*(p - apex).T), kind="stable")
    return order[order != leader][:_LEADER_TRIES]


def _with_leader(used: str, members: FloatArray, slots: FloatArray, leader: int) -> IntArray:
    """Every robot's slot with ``leader`` in slot 0 and the others matched to the other slots
    by ``used`` (min-squared or min-length)."""
    rest = np.flatnonzero(np.arange(len(members)) != leader)
    assign = assign_min_squared if used == "min-squared" else assign_min_length
    out = np.zeros(len(members), dtype=np.int64)
    out[rest] = assign(members[rest], slots[1:]) + 1
    return out


def _capt_bound(
    used: str,
    schedule: str,
    slots_common: FloatArray,
    gap: float,
    pair: tuple[int, int],
    names: list[str],
    radius: float,
    k: int,
    warn: bool,
) -> tuple[float | None, float]:
    """CAPT's clearance guarantee Delta / sqrt(2) (Delta: the least distance between two starts
    or two slots) for a strategy that keeps it under the synchronized schedule, else None; and
    the reach the assignment must keep pairs apart by (at least 2 r). A lone robot needs no
    bound; obstacles stand still, which CAPT's argument leaves out. Warns
    (``PlanGuaranteeWarning``) when the bound is below 2 r."""
    reach = 2 * radius
    if used not in CAPT_STRATEGIES or schedule != "synchronized":
        return None, reach
    slot_gap = least_separation(slots_common)[0]
    bound = min(gap, slot_gap) / math.sqrt(2.0)
    guaranteed = bound if k == 0 and math.isfinite(bound) else None
    if warn and len(names) >= 2 and bound < 2 * radius * (1 - 1e-12):
        where = (
            f"{names[pair[0]]} and {names[pair[1]]} start {gap:.3f} m apart"
            if gap <= slot_gap
            else f"slots are {slot_gap:.3f} m apart"
        )
        warnings.warn(
            f"no clearance guarantee: {where}, so CAPT's bound Delta / sqrt(2) = "
            f"{bound:.3f} m is less than 2 x radius = {2 * radius:.3f} m (starts at least "
            f"{2 * math.sqrt(2) * radius:.3f} m apart would do); the plan is verified exactly",
            PlanGuaranteeWarning,
            stacklevel=3,  # plan_formation's caller
        )
    return guaranteed, max(reach, bound)


def check_pattern_options(
    spacing: float, angle_deg: float, radius: float, max_speed: float
) -> None:
    """InputError unless ``plan_formation`` takes these (the pattern, the disc, the speed): for
    whoever holds them before a plan is made (a fleet profile, checked when it is loaded)."""
    spec = PyramidSpec(spacing=spacing, angle_deg=angle_deg)
    _check_options(spec, radius, max_speed, "auto", "synchronized")


def _check_options(
    spec: PyramidSpec, radius: float, max_speed: float, strategy: str, schedule: str
) -> None:
    """The options ``PyramidSpec`` does not check itself; InputError naming the first wrong one."""
    for name, value in (("radius", radius), ("max_speed", max_speed)):
        if not is_real(value):
            raise InputError(f"{name} must be a number, got {value!r}")
    if not (math.isfinite(radius) and radius >= 0):
        raise InputError(f"radius must be a non-negative number of metres, got {radius}")
    if radius > MAX_COORDINATE:
        raise InputError(
            f"radius must be at most {MAX_COORDINATE:g} m (coordinates' bound), got {radius:g}"
        )
    if not (math.isfinite(max_speed) and max_speed > 0):
        raise InputError(f"max_speed must be a positive number of m/s, got {max_speed}")
    if strategy not in STRATEGIES:
        raise InputError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    if schedule not in SCHEDULES:
        raise InputError(f"unknown schedule {schedule!r}; choose one of {', '.join(SCHEDULES)}")
    if spec.min_slot_distance < 2 * radius:
        raise InputError(
            f"spacing {spec.spacing} m at {spec.angle_deg} degrees puts slots "
            f"{spec.min_slot_distance:.3f} m apart, closer than 2 x radius = {2 * radius:.3f} m"
        )


def _assign(
    used: str,
    members: FloatArray,
    slots_common: FloatArray,
    frame: PyramidFrame,
    slots_pyramid: FloatArray,
    reach: float,
) -> tuple[IntArray, bool]:
    """The assignment of strategy ``used`` (``auto`` resolved), and whether its proof holds
    (swap-stable may stop before it is proven; the others need none)."""
    if used == "paper":  # Section 4.2's ordering, in the pyramid frame
        return assign_paper(frame.from_common(members), slots_pyramid), True
    if used == "min-length":
        return assign_min_length(members, slots_common), True
    if used == "min-squared":
        return assign_min_squared(members, slots_common), True
    if used == "swap-stable":
        return swap_stable(members, slots_common, reach=reach)
    return assign_fast(members, slots_common), True


def _verify(
    p: FloatArray, goals: FloatArray, obs: FloatArray, t0: FloatArray, dur: FloatArray
) -> tuple[int, float, tuple[int, int]]:
    """Section 4.2's claim, checked: crossings among the robots' trajectories, and the smallest
    clearance over the motion of robots and (standing) obstacles, with the pair."""
    k = len(obs)
    all_s = np.concatenate([p, obs]) if k else p
    all_g = np.concatenate([goals, obs]) if k else goals
    all_t0 = np.concatenate([t0, np.zeros(k)]) if k else t0
    all_t1 = np.concatenate([t0 + dur, np.zeros(k)]) if k else t0 + dur
    if len(p) + k >= THREADS_MIN:
        # The two checks are independent and spend their time in numpy and k-d trees, which let
        # go of the interpreter: on two cores they take about the time of the longer one.
        with ThreadPoolExecutor(1) as pool:
            counting = pool.submit(crossing_pairs, p, goals)
            clearance, closest, _ = min_clearance(all_s, all_g, all_t0, all_t1)
            crossings = int(len(counting.result()))
    else:
        crossings = int(len(crossing_pairs(p, goals)))
        clearance, closest, _ = min_clearance(all_s, all_g, all_t0, all_t1)
    return crossings, float(clearance), closest


def positions_at(plan: Plan, t: float) -> FloatArray:
    """Robots' positions (N, 2), metres, common frame, at time ``t`` seconds of the schedule."""
    t0 = plan.start_times
    return _positions(plan.starts, plan.goals, t0, t0 + plan.durations, t)


def _r(x: float, nd: int = 6) -> float:
    # + 0.0 turns a rounded -0.0 into 0.0: "-0.0" in PLAN.json only puzzles a reader.
    return round(float(x), nd) + 0.0


def plan_to_json(plan: Plan) -> dict[str, Any]:
    """The PLAN.json document of a plan (the README's format); angles in degrees.

    Planning is deterministic: two plans of the same input give the same document but for
    ``stats.plan_seconds``, the wall-clock planning time (drop it to diff or hash plans)."""
    clearance = plan.stats.min_clearance
    return {
        "leader": plan.leader,
        "strategy": plan.strategy,
        "schedule": plan.schedule,
        "spacing": plan.spec.spacing,
        "angle_deg": plan.spec.angle_deg,
        "radius": plan.radius,
        "max_speed": plan.max_speed,
        "slots": [[_r(x), _r(y)] for x, y in plan.slots],
        "parent": [int(v) for v in plan.parent],
        "assignment": [int(v) for v in plan.assignment],
        "obstacle_slots": [int(v) for v in plan.obstacle_slots],
        "pyramid_frame": {
            "origin": [_r(v) for v in plan.frame.origin],
            "beta_deg": _r(math.degrees(plan.frame.beta)),
        },
        "trajectories": [
            {
                "robot": t.robot,
                "start_position": [_r(v) for v in t.start],
                "goal": [_r(v) for v in t.goal],
                "heading_deg": _r(math.degrees(t.heading)),
                "heading_pyramid_deg": _r(math.degrees(t.heading_pyramid)),
                "distance": _r(t.distance),
                "start": _r(t.start_time),
                "duration": _r(t.duration),
            }
            for t in plan.trajectories
        ],
        "stats": {
            "total_distance": _r(plan.stats.total_distance),
            "max_distance": _r(plan.stats.max_distance),
            "crossings": plan.stats.crossings,
            "min_clearance": _r(clearance) if math.isfinite(clearance) else None,
            "closest_pair": list(plan.stats.closest_pair),
            "closest_pair_names": closest_pair_names(plan),
            "safe": plan.stats.safe,
            "guaranteed_clearance": (
                None
                if plan.stats.guaranteed_clearance is None
                else _r(plan.stats.guaranteed_clearance)
            ),
            "plan_seconds": _r(plan.stats.plan_seconds, 9),
        },
    }
