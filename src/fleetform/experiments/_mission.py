"""One simulated mission of the whole method without cameras (paper Section 5.1).

ground truth -> noisy observations and reports -> localization (common frame) -> planning ->
noisy execution under the plan's schedule [-> obstacle procedure] [-> closed-loop correction] ->
formation errors and contact checks on the recorded paths.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fleetform.control import correction_command
from fleetform.errors import FleetformError, InputError
from fleetform.experiments._config import MissionConfig
from fleetform.experiments._execute import WalkNoise, noisy_walk
from fleetform.experiments._formation import FormationErrors, formation_errors
from fleetform.experiments._observe import disc_error, observe_and_localize
from fleetform.experiments._obstacles import (
    ObstacleOutcome,
    choose_basic_plan,
    obstacle_procedure,
    walk_basic_pyramid,
)
from fleetform.experiments._world import Contact, FleetPath, Move, contact_report

if TYPE_CHECKING:
    from fleetform.plan import Plan

__all__ = [
    "MissionResult",
    "random_distribution",
    "simulate_mission",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def random_distribution(
    members: int,
    side: float,
    min_separation: float,
    rng: np.random.Generator | int | None = None,
    *,
    max_throws: int = 200_000,
) -> FloatArray:
    """``members`` points uniform in a ``side`` x ``side`` square centred on the origin, pairwise at
    least ``min_separation`` metres apart (dart throwing). (members, 2) array, metres.

    Raises
    ------
    InputError
        When no such distribution was found within ``max_throws`` throws.
    """
    rng = np.random.default_rng(rng)
    points = np.zeros((members, 2))
    count = 0
    throws = 0
    batch = 64
    while count < members:
        if throws >= max_throws:
            raise InputError(
                f"cannot place {members} members at least {min_separation} m apart in a "
                f"{side:.1f} m square"
            )
        cand = rng.uniform(-side / 2.0, side / 2.0, size=(batch, 2))
        throws += batch
        for c in cand:
            if count == 0 or np.min(np.hypot(*(points[:count] - c).T)) >= min_separation:
                points[count] = c
                count += 1
                if count == members:
                    break
    return points


@dataclass(frozen=True)
class MissionResult:
    """Everything one simulated mission produced. World frame, metres, unless stated.

    Attributes
    ----------
    config : MissionConfig
    initial : (N, 2) true start positions; obstacles : (K, 2) true obstacle positions.
    estimated : (N + K, 2) localized positions of robots then obstacles, mapped to the world.
    localization_error : (N + K,) |estimated - true|, metres.
    plan : fleetform.plan.Plan, in the common frame; ``common_to_world`` (2,) is the translation
        from the common frame to the world (the fixed frames are parallel to the world).
    path : FleetPath, every robot's true path.
    targets : (N, 2) the slot each robot was finally meant to hold, world frame.
    slot_of_robot, parent_slot, slots_pyramid : the final pattern (see ``formation_errors``).
    errors : FormationErrors at the end; contact : Contact over the whole motion.
    guard_stops : walks the obstacle guard cut short.
    obstacle : ObstacleOutcome or None (what the obstacle procedure decided).
    failure : "" or why the mission could not be carried out.
    success : every |r_d| and |r_phi| within the threshold, no contact, no failure.
    """

    config: MissionConfig
    initial: FloatArray
    obstacles: FloatArray
    estimated: FloatArray
    localization_error: FloatArray
    plan: Plan | None
    common_to_world: FloatArray
    path: FleetPath
    targets: FloatArray
    slot_of_robot: IntArray
    parent_slot: IntArray
    slots_pyramid: FloatArray
    beta: float
    errors: FormationErrors
    contact: Contact
    guard_stops: int
    obstacle: ObstacleOutcome | None
    failure: str
    success: bool
    extra: dict[str, Any] = field(default_factory=dict)


def simulate_mission(
    config: MissionConfig,
    rng: np.random.Generator | int | None = None,
    *,
    initial: FloatArray | None = None,
    obstacles: FloatArray | None = None,
) -> MissionResult:
    """Run the method once on a random (or the given) initial distribution.

    Parameters
    ----------
    config : MissionConfig
    rng : seed or Generator; every random draw of the mission comes from it, in a fixed order.
    initial : (N, 2) array, metres, world frame, optional
        Start positions (all robots face north); drawn by ``config.fleet`` when None.
    obstacles : (K, 2) array, optional; drawn with the robots when None and ``config.obstacles``.
    """
    from fleetform.plan import plan_formation as _plan_formation

    def plan_formation(*args: Any, **kwargs: Any) -> Plan:
        # An unsafe plan is walked anyway: the contact check on the true paths is what counts.
        from fleetform.plan import PlanSafetyWarning

        plan_logger = logging.getLogger("fleetform.plan")
        level = plan_logger.level
        plan_logger.setLevel(logging.ERROR)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", PlanSafetyWarning)
                return _plan_formation(*args, **kwargs)
        finally:
            plan_logger.setLevel(level)

    rng = np.random.default_rng(rng)
    n, k = config.robots, config.obstacles
    spacing = config.spacing
    noise = config.noise
    side = config.fleet.side(n + k, spacing)
    if initial is None:
        members = random_distribution(n + k, side, config.fleet.min_separation, rng)
        initial = members[:n]
        if obstacles is None:
            obstacles = members[n:]
    initial = np.asarray(initial, dtype=np.float64).reshape(-1, 2)
    obstacles = (
        np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, float).reshape(-1, 2)
    )
    if initial.shape[0] != n or obstacles.shape[0] != (k if k else obstacles.shape[0]):
        raise InputError("initial/obstacles: do not match the configured robot/obstacle counts")
    k = obstacles.shape[0]
    everyone = np.vstack([initial, obstacles])

    # Observations and reports: obstacles are regarded as robots (Section 5.1.2 step (1)).
    path = FleetPath(initial)
    try:
        p_common, c = observe_and_localize(config, everyone, rng)
    except FleetformError as exc:
        return _failed(config, initial, obstacles, path, f"localization: {exc}")
    common_to_world = everyone[c] - p_common[c]
    estimated = p_common + common_to_world
    loc_error = np.hypot(*(estimated - everyone).T)

    plan_kwargs = dict(
        spacing=spacing,
        angle_deg=config.angle_deg,
        radius=config.radius,
        obstacles=p_common[n:] if k else None,
        max_speed=config.max_speed,
        schedule=config.schedule,
    )
    guard_stops = 0
    waiting: list[int] = []
    believed_basic = None
    try:
        plan = plan_formation(p_common[:n], strategy=config.strategy, **plan_kwargs)
    except FleetformError as exc:
        # E.g. a wrong identification put two robots on top of each other.
        return _failed(config, initial, obstacles, path, f"planning: {exc}")
    if k:
        strategies = dict.fromkeys(["min-squared", "min-length", "paper"])
        strategies.pop(config.strategy, None)
        plan = choose_basic_plan(
            [plan] + [plan_formation(p_common[:n], strategy=s, **plan_kwargs) for s in strategies],
            p_common[n:],
        )
        guard_stops, waiting, believed_basic = walk_basic_pyramid(
            config, plan, path, initial, p_common[n:], obstacles, rng
        )
    else:
        walk_noise = WalkNoise(noise.trajectory * spacing, noise.heading * config.theta_e)
        moves: list[Move] = []
        for traj in plan.trajectories:
            i = int(traj.robot)
            end, walked, _ = noisy_walk(
                initial[i], float(traj.heading), float(traj.distance), walk_noise, rng
            )
            if walked > 0.0:
                speed = (
                    float(traj.distance) / float(traj.duration)
                    if traj.duration > 0
                    else config.max_speed
                )
                t0 = float(traj.start_time)
                moves.append(Move(i, initial[i].copy(), end, t0, t0 + walked / speed))
        path.add_phase("formation", moves)

    targets_common = np.asarray(plan.slots, dtype=np.float64)[np.asarray(plan.assignment)]
    slot_of_robot = np.asarray(plan.assignment, dtype=np.int64)
    parent_slot = np.asarray(plan.parent, dtype=np.int64)
    slots_pyramid = np.asarray(plan.slots_pyramid, dtype=np.float64)
    all_slots_common = np.asarray(plan.slots, dtype=np.float64)
    outcome = None
    failure = ""
    if k:
        outcome = obstacle_procedure(
            config, plan, path, p_common[n:], obstacles, common_to_world, rng, believed_basic
        )
        guard_stops += outcome.guard_stops
        failure = outcome.failure
        slot_of_robot = outcome.slot_of_robot
        parent_slot = outcome.parent_slot
        slots_pyramid = outcome.slots_pyramid
        all_slots_common = outcome.slots_common
        targets_common = all_slots_common[slot_of_robot]

    if config.closed_loop and not failure:
        guard_stops += _closed_loop(
            config, path, all_slots_common, slot_of_robot, parent_slot, obstacles, rng
        )

    beta = float(plan.frame.beta)
    if failure:
        ei = np.zeros(0, dtype=np.int64)
        ef = np.zeros(0)
        errors = FormationErrors(ei, ei.copy(), ef, ef.copy(), ef.copy(), ef.copy())
    else:
        errors = formation_errors(
            path.final,
            slot_of_robot,
            parent_slot,
            slots_pyramid,
            beta,
            spacing,
            math.radians(config.angle_deg),
        )
    contact = contact_report(path, config.radius, obstacles if k else None)
    success = (not failure) and (not contact.collided) and errors.within(config.success_threshold)
    return MissionResult(
        config=config,
        initial=initial,
        obstacles=obstacles,
        estimated=estimated,
        localization_error=loc_error,
        plan=plan,
        common_to_world=common_to_world,
        path=path,
        targets=targets_common + common_to_world,
        slot_of_robot=slot_of_robot,
        parent_slot=parent_slot,
        slots_pyramid=slots_pyramid,
        beta=beta,
        errors=errors,
        contact=contact,
        guard_stops=guard_stops,
        obstacle=outcome,
        failure=failure,
        success=bool(success),
        extra={"waiting": waiting},
    )


def _failed(
    config: MissionConfig, initial: FloatArray, obstacles: FloatArray, path: FleetPath, why: str
) -> MissionResult:
    empty = np.zeros(0)
    ei = np.zeros(0, dtype=np.int64)
    errors = FormationErrors(ei, ei.copy(), empty, empty, empty.copy(), empty.copy())
    n = initial.shape[0]
    return MissionResult(
        config=config,
        initial=initial,
        obstacles=obstacles,
        estimated=np.full((n + obstacles.shape[0], 2), np.nan),
        localization_error=np.full(n + obstacles.shape[0], np.nan),
        plan=None,
        common_to_world=np.zeros(2),
        path=path,
        targets=np.full((n, 2), np.nan),
        slot_of_robot=np.arange(n, dtype=np.int64),
        parent_slot=np.full(n, -1, dtype=np.int64),
        slots_pyramid=np.zeros((n, 2)),
        beta=0.0,
        errors=errors,
        contact=contact_report(path, config.radius, obstacles if obstacles.size else None),
        guard_stops=0,
        obstacle=None,
        failure=why,
        success=False,
    )


def _closed_loop(
    config: MissionConfig,
    path: FleetPath,
    slots_common: FloatArray,
    slot_of_robot: IntArray,
    parent_slot: IntArray,
    obstacles: FloatArray,
    rng: np.random.Generator,
) -> int:
    """Beyond the paper: every follower re-measures its parent and walks the difference.

    Layer by layer from the front, so each parent has finished its own correction before its
    children measure it. A measurement has the observation noise of the reports (uniform in a
    disc of radius noise.distance * d_e, plus the compass error); the correction walk has the
    heading error of any walk and a distance error of +-noise.trajectory times its length (the
    paper's +-0.1 d_e is for walks of about d_e). Returns the guard stops.
    """
    noise = config.noise
    radius_noise = noise.distance * config.spacing
    walk_noise = WalkNoise(noise.trajectory, noise.heading * config.theta_e, relative=True)
    guard_clear = (
        2.0 * config.radius + config.procedure.guard_gap
        if (obstacles.size and config.procedure.guard)
        else None
    )
    robot_in_slot = np.full(parent_slot.size, -1, dtype=np.int64)
    robot_in_slot[slot_of_robot] = np.arange(slot_of_robot.size)
    depth = _depth(parent_slot)
    # Only sub-millimetre corrections are skipped: a larger deadband (tried: the averaged
    # measurement's noise level) leaves more error in setting 2 than it saves in setting 1.
    deadband = 1e-3
    stops = 0
    gain = config.resolved_correction_gain()
    for _ in range(config.correction_rounds):
        current = path.final
        moves: list[Move] = []
        t = 0.0
        for layer in range(1, int(depth[slot_of_robot].max(initial=0)) + 1):
            layer_end = t
            for i in np.flatnonzero(depth[slot_of_robot] == layer):
                j = robot_in_slot[parent_slot[slot_of_robot[i]]]
                true_rel = current[j] - current[i]
                samples = []
                for _s in range(config.correction_samples):
                    err = disc_error(rng, radius_noise, noise.distance_draw)
                    theta = math.radians(rng.uniform(-1.0, 1.0) * noise.orientation_deg)
                    c, s = math.cos(theta), math.sin(theta)
                    samples.append(np.array([[c, -s], [s, c]]) @ true_rel + err)
                measured = np.mean(samples, axis=0)
                desired = (
                    slots_common[parent_slot[slot_of_robot[i]]] - slots_common[slot_of_robot[i]]
                )
                cmd = correction_command(measured, desired, deadband=deadband, gain=gain)
                if cmd is None:
                    continue
                end, walked, stopped = noisy_walk(
                    current[i],
                    cmd.heading,
                    cmd.walk,
                    walk_noise,
                    rng,
                    obstacles=obstacles,
                    guard_clearance=guard_clear,
                )
                stops += int(stopped)
                if walked > 0.0:
                    t1 = t + walked / config.max_speed
                    moves.append(Move(int(i), current[i].copy(), end, t, t1))
                    layer_end = max(layer_end, t1)
                    current[i] = end
            t = layer_end
        path.add_phase("correction", moves)
        if config.correction_gain is None:
            # The next round's prior: what this one left, P (1 - k), so k' = k / (1 + k).
            gain = gain / (1.0 + gain)
    return stops


def _depth(parent_slot: IntArray) -> IntArray:
    depth = np.zeros(parent_slot.size, dtype=np.int64)
    for s in range(parent_slot.size):
        d, p = 0, s
        while parent_slot[p] >= 0:
            p = int(parent_slot[p])
            d += 1
        depth[s] = d
    return depth
