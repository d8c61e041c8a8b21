"""The mission on simulated NAOs: a PyBullet world, its robots, its ground truth and its clock.

The mission (``fleetform.mission``) never imports the simulator; this module hands it the world's
robots and the two hooks a simulated world has and a real one has not: true poses (to record the
paths and measure the errors) and the simulated clock.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fleetform.errors import InputError
from fleetform.profile import FleetProfile, check_body_radius, check_camera_range, get_profile
from fleetform.robot import BODY_RADIUS_M, CAMERA_NEAR_M, CAMERA_RANGE_M

if TYPE_CHECKING:
    from fleetform.mission import LocalizeSettings, MissionParams, MissionResult, Progress
    from fleetform.sim import Scene

__all__ = [
    "check_one_heading",
    "check_seed",
    "mission_scene",
    "seeded_scene",
    "simulate_nao_mission",
]

#: Largest simulated fleet (the world renders every robot for every picture).
MAX_SIM_ROBOTS = 30


def check_seed(seed: object) -> int:
    """``seed`` as an int; InputError unless it is a whole number >= 0 (numpy's generators take
    no negative seed)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed: a whole number >= 0, got {seed!r}")
    return int(seed)


def seeded_scene(scene: Scene, seed: int | None) -> Scene:
    """``scene`` with the seed a mission on it uses: ``seed`` when given, else the scene's own,
    else 0 (a scene whose seed is null runs the same noise each time, seed 0's)."""
    used = check_seed(seed) if seed is not None else (0 if scene.seed is None else scene.seed)
    return scene if scene.seed == used else scene.model_copy(update={"seed": used})


def mission_scene(robots: int, *, seed: int, profile: FleetProfile | str = "nao") -> Scene:
    """A random start as the paper's (Section 5.3): all facing north, each robot within
    [start_min_m, start_max_m] of another and at least start_min_m from all."""
    from fleetform.sim import random_scene

    prof = get_profile(profile) if isinstance(profile, str) else profile
    if isinstance(robots, bool) or not isinstance(robots, int | np.integer):
        raise InputError(f"robots: a whole number of robots, got {robots!r}")
    if not 2 <= robots <= MAX_SIM_ROBOTS:
        raise InputError(
            f"robots: a simulated mission takes 2 to {MAX_SIM_ROBOTS} robots, got {robots}"
        )
    if prof.start_max_m > prof.sensing_range:
        # (a profile based on paper-sim with a NAO's range kept its 2.5 m starts: robots started
        # out of each other's sight, and the fleet failed as "not connected")
        raise InputError(
            f"{prof.label}: start_max_m {prof.start_max_m:g} m is beyond sensing_range "
            f"{prof.sensing_range:g} m: the random fleet's robots would start out of each "
            "other's sight; lower start_max_m"
        )
    if prof.start_min_m < CAMERA_NEAR_M:
        raise InputError(
            f"{prof.label}: start_min_m {prof.start_min_m:g} is closer than a NAO's camera "
            f"recognises a NAO ({CAMERA_NEAR_M:g} m): robots that near could not see each other"
        )
    return random_scene(
        robots, seed=check_seed(seed), min_distance=prof.start_min_m, max_distance=prof.start_max_m
    )


#: Robots of a scene whose headings differ by at most this many degrees face one way.
ONE_WAY_DEG = 1.0


def check_fleet_size(scene: Scene, source: object = None) -> None:
    """InputError unless ``scene`` has 2 robots or more, as a mission needs; ``source``, when
    given (the scene's file), begins the message (it said "the scene has 0 robot(s)", not which
    scene)."""
    if len(scene.robots) < 2:
        where = f"{source}: " if source is not None else ""
        raise InputError(
            f"{where}the scene has {len(scene.robots)} robot(s); a mission needs 2 or more"
        )


def check_one_heading(scene: Scene, source: object = None) -> None:
    """InputError unless every robot of ``scene`` faces the same way, whichever way that is.

    ``source``, when given (the scene's file), begins the message.

    The mission assumes one initial orientation for all (Section 5.2.2 (iii) step 1): each
    robot's fixed frame has its north where the robot faces at the start, and the frames must be
    parallel. They need not be the world's: the record turns the common frame into the world by
    its true rotation (``MissionResult.common_to_world``). "The same" is within
    ``ONE_WAY_DEG`` (a compass's own error), on the circle: 359.9 and 0 are one way. Also an
    InputError when two robots start closer than a camera recognises a NAO (``CAMERA_NEAR_M``)."""
    try:
        _check_one_heading(scene)
    except InputError as exc:
        if source is None:
            raise
        raise InputError(f"{source}: {exc}") from None


def _check_one_heading(scene: Scene) -> None:
    theta0 = scene.robots[0].theta_deg if scene.robots else 0.0
    off = [abs((r.theta_deg - theta0 + 180.0) % 360.0 - 180.0) for r in scene.robots]
    if max(off, default=0.0) > ONE_WAY_DEG + 1e-9:
        ways = ", ".join(f"{r.theta_deg:g}" for r in scene.robots)
        raise InputError(
            f"the scene's robots face different ways (theta_deg {ways}; one way is within "
            f"{ONE_WAY_DEG:g} deg); the mission assumes one initial orientation for all (Section "
            "5.2.2 (iii) step 1)"
        )
    _check_in_sight(scene)


def _check_in_sight(scene: Scene) -> None:
    """InputError when two robots of ``scene`` start closer than a NAO's camera recognises a
    NAO (``CAMERA_NEAR_M``): they could not see each other, and the fleet would never be ready
    (the map puts them in each other's range), which the mission said as "were the reports made
    with a shorter sensing range?"."""
    xy = np.array([[r.x, r.y] for r in scene.robots], dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        return
    gaps = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    gaps[np.diag_indices(len(xy))] = np.inf
    i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    if 2 * BODY_RADIUS_M <= gaps[i, j] < CAMERA_NEAR_M - 1e-9:  # (overlaps: the world says)
        raise InputError(
            f"robots {min(i, j)} and {max(i, j)} start {gaps[i, j]:.2f} m apart, closer than a "
            f"NAO's camera recognises a NAO ({CAMERA_NEAR_M:g} m): they could not see each "
            "other; start them farther apart"
        )


def simulate_nao_mission(
    robots: int | None = None,
    *,
    seed: int | None = None,
    scene: Scene | None = None,
    profile: FleetProfile | str = "nao",
    params: MissionParams | None = None,
    progress: Progress | None = None,
    localize: LocalizeSettings | None = None,
) -> tuple[MissionResult, Scene]:
    """Run one mission on simulated NAOs, from ``scene`` or a random one of ``robots``.

    ``seed`` seeds the random fleet and every noise; with a ``scene`` it replaces the scene's
    own seed (default: the scene's, else 0). The scene returned carries the seed used, so that
    it runs the same mission again.

    Raises InputError for a scene that cannot be built (robots overlapping, outside the room,
    facing different ways) or a profile radius below a NAO's body (``ROBOT_RADIUS_M``: the plan
    would walk the NAOs into each other) before anything moves; a mission that fails returns
    its result. ``localize``: how the robots localize (default: the profile's,
    ``LocalizeSettings.from_profile``; ``bench/mission.py --method`` compares common frames).
    """
    from fleetform.mission import run_mission
    from fleetform.sim import ROBOT_RADIUS_M, World

    prof = get_profile(profile) if isinstance(profile, str) else profile
    check_body_radius(prof, ROBOT_RADIUS_M)  # before the world is built
    check_camera_range(prof, CAMERA_RANGE_M)
    if scene is not None and robots is not None:
        raise InputError("give a number of robots or a scene, not both")
    if scene is not None:
        scene = seeded_scene(scene, seed)
    elif robots is not None:
        scene = mission_scene(robots, seed=0 if seed is None else check_seed(seed), profile=prof)
    else:
        raise InputError("give a number of robots or a scene")
    check_fleet_size(scene)
    check_one_heading(scene)
    with World.from_scene(scene, rng=scene.seed) as world:
        bots = world.robots
        result = run_mission(
            bots,
            profile=prof,
            params=params,
            truth=world.true_poses,
            clock=lambda k: bots[k].clock_s,
            progress=progress,
            body_radius=ROBOT_RADIUS_M,
            localize=localize,
        )
    return result, scene
