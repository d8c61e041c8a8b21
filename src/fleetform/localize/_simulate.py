"""Observations and reports made from ground truth, with the paper's noise model.

Noise (Section 5.1 and footnote 2): a relative position is off by an error drawn uniformly in a disc
of radius ``position_noise`` metres (the paper's r_delta = 0.1 d_e: relative distance errors within
+-0.1 d_e and unlimited relative angle errors); each robot's compass is off by one error drawn
uniformly in +-``orientation_noise_deg`` (the same for all its observations), which turns all its
observations by that angle (Eq. 8).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from fleetform._fields import is_real
from fleetform._rng import generator, whole_number
from fleetform.errors import InputError
from fleetform.geometry import as_points, least_separation, turn
from fleetform.localize._report import DEFAULT_SENSING_RANGE, Report, check_sensing_range
from fleetform.types import Observation

__all__ = [
    "DRAWS",
    "neighbours_in_range",
    "random_fleet",
    "simulate_observations",
    "simulate_reports",
]

FloatArray = NDArray[np.float64]


def _check_params(
    sensing_range: float, position_noise: float, orientation_noise_deg: float
) -> None:
    if sensing_range is None:
        raise InputError("sensing_range: must be a positive number, got None")
    check_sensing_range(sensing_range)
    if not (is_real(position_noise) and np.isfinite(position_noise) and position_noise >= 0):
        raise InputError(f"position_noise: must be >= 0, got {position_noise!r}")
    if not (is_real(orientation_noise_deg) and 0 <= orientation_noise_deg <= 180):
        raise InputError(
            f"orientation_noise_deg: must be in [0, 180] degrees, got {orientation_noise_deg!r}"
        )


#: How the errors are drawn: ``"uniform"`` (the paper's: uniform in the disc and the interval),
#: or every error at its bound, to test what the bounds promise: ``"edge"`` (|error| = the
#: radius, in a uniform direction), ``"short"`` / ``"long"`` (the radius straight towards or away
#: from the observer: every range too short or too long); the compass then is off by exactly
#: +- its bound.
DRAWS = ("uniform", "edge", "short", "long")


def _draw(
    positions: ArrayLike,
    sensing_range: float,
    position_noise: float,
    orientation_noise_deg: float,
    rng: np.random.Generator | int | None,
    draw: str = "uniform",
) -> tuple[FloatArray, list[FloatArray], FloatArray]:
    """Truth (N, 2), each robot's noisy fixed-frame relative positions, compass errors (deg)."""
    _check_params(sensing_range, position_noise, orientation_noise_deg)
    if draw not in DRAWS:
        raise InputError(f"draw: must be one of {', '.join(DRAWS)}, got {draw!r}")
    p_world = as_points(positions, "positions")
    _refuse_co_located(p_world)
    gen = generator(rng)
    n = p_world.shape[0]
    if draw == "uniform":
        compass = gen.uniform(-orientation_noise_deg, orientation_noise_deg, n)
    else:
        compass = orientation_noise_deg * gen.choice(np.array([-1.0, 1.0]), n)
    compass_err_deg: FloatArray = np.asarray(compass, dtype=np.float64)
    rel: list[FloatArray] = []
    for i, seen in enumerate(neighbours_in_range(p_world, sensing_range)):
        js = np.array(seen, dtype=np.int64)
        true_rel = p_world[js] - p_world[i]
        if draw in ("uniform", "edge"):
            # Disc error: radius r * sqrt(u) makes the density uniform over the disc.
            u = gen.uniform(0.0, 1.0, js.shape[0])
            radius = position_noise * (np.sqrt(u) if draw == "uniform" else np.ones_like(u))
            angle = gen.uniform(0.0, 2.0 * np.pi, js.shape[0])
            err = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
        else:
            length = np.hypot(true_rel[:, 0], true_rel[:, 1])[:, None]
            sign = -1.0 if draw == "short" else 1.0
            err = sign * position_noise * true_rel / np.maximum(length, 1e-12)
        noisy = true_rel + err.reshape(-1, 2)
        # Eq. (8) with a wrong orientation turns every observation of robot i by the error.
        rel.append(turn(noisy, np.deg2rad(compass_err_deg[i])))
    return p_world, rel, compass_err_deg


def _refuse_co_located(p_world: FloatArray) -> None:
    """Two robots at one spot would see each other at (0, 0), which no camera reports (and
    ``localize`` refuses): refuse the fleet, naming the pair."""
    dist, (a, b) = least_separation(p_world)
    if dist == 0.0:
        raise InputError(
            f"positions[{a}] and positions[{b}] are both at {p_world[a].tolist()}: two robots "
            "cannot stand on one spot"
        )


def neighbours_in_range(
    positions: ArrayLike, sensing_range: float = DEFAULT_SENSING_RANGE
) -> list[list[int]]:
    """Who sees whom in the simulation: for each robot (row order), the ids of every other robot
    within ``sensing_range`` (true distance), increasing -- the order the simulated observations
    and reports list their neighbours in, so also the true identity of each of them."""
    check_sensing_range(sensing_range)
    if sensing_range is None:
        raise InputError("sensing_range: must be a positive number, got None")
    p_world = as_points(positions, "positions")
    seen = cKDTree(p_world).query_ball_point(p_world, sensing_range)
    return [sorted(j for j in seen[i] if j != i) for i in range(p_world.shape[0])]


def simulate_observations(
    positions: ArrayLike,
    *,
    sensing_range: float = DEFAULT_SENSING_RANGE,
    position_noise: float = 0.0,
    orientation_noise_deg: float = 0.0,
    rng: np.random.Generator | int | None = None,
) -> dict[int, list[Observation]]:
    """What every robot of a fleet would observe, as ``Observation`` values.

    Parameters
    ----------
    positions : (N, 2) array-like, metres, world frame
        Ground truth; all robots face north so their fixed frames are parallel to the world frame.
        Robot ids are 0..N-1 in row order. Two robots on one spot are refused (InputError).
    sensing_range : float, metres
        Every robot sees every other robot within this distance (true distance).
    position_noise : float, metres
        Radius of the disc in which each relative position's error is drawn uniformly (footnote 2:
        0.1 d_e).
    orientation_noise_deg : float, degrees
        Each robot's compass error, uniform in +- this value, the same for all its observations.
    rng : numpy Generator, int seed or None

    Returns
    -------
    dict robot id -> list of Observation (distance m, head yaw deg, the robot's compass reading
    deg), neighbours in increasing id order. The head yaw of each observation is the bearing of the
    noisy relative position seen from a robot that faces north, wrapped into (-180, 180].
    """
    _, rel, compass_err_deg = _draw(
        positions, sensing_range, position_noise, orientation_noise_deg, rng
    )
    out: dict[int, list[Observation]] = {}
    for i, r_fixed in enumerate(rel):
        # The robot faces north (theta = 0) but its compass reads compass_err; it converts with
        # Eq. (8) using the reading, so the head yaw is the bearing in the true local frame.
        theta_read = float(compass_err_deg[i])
        obs = []
        for x, y in r_fixed:
            d = float(np.hypot(x, y))
            # p_fixed = d (-sin(phi + theta), cos(phi + theta)) -> phi = atan2(-x, y) - theta
            phi = float(np.rad2deg(np.arctan2(-x, y))) - theta_read
            phi = (phi + 180.0) % 360.0 - 180.0
            obs.append(Observation(distance_m=d, head_yaw_deg=phi, orientation_deg=theta_read))
        out[i] = obs
    return out


def simulate_reports(
    positions: ArrayLike,
    *,
    sensing_range: float = DEFAULT_SENSING_RANGE,
    position_noise: float = 0.0,
    orientation_noise_deg: float = 0.0,
    rng: np.random.Generator | int | None = None,
    robots: Sequence[int] | None = None,
    draw: str = "uniform",
    with_ids: bool = False,
) -> list[Report]:
    """The fleet's reports (one per robot, ids 0..N-1) from ground truth; see
    ``simulate_observations`` for the parameters and the noise model.

    The fixed-frame relative positions are exactly those ``simulate_observations`` would give
    after Eqs. (3), (7), (8) (same rng, same numbers). ``robots``: only these robots' reports
    (a search made again by them, with its own noise draws: pass a fresh rng), in the order given;
    the draws are those of the whole fleet, so a subset's numbers are the whole fleet's.
    ``draw``: how the errors are drawn (``DRAWS``; default the paper's uniform noise).
    ``with_ids``: each report also names the robots it saw (``Report.neighbor_ids``, for
    ``localize(identification="given")``: robots that tell each other apart).
    """
    if not isinstance(with_ids, bool | np.bool_):
        raise InputError(f"with_ids: True or False, got {with_ids!r}")
    p, rel, _ = _draw(positions, sensing_range, position_noise, orientation_noise_deg, rng, draw)
    seen = neighbours_in_range(p, sensing_range) if with_ids else None

    def report(i: int) -> Report:
        return Report(id=i, neighbors=rel[i], neighbor_ids=None if seen is None else seen[i])

    if robots is None:
        return [report(i) for i in range(len(rel))]
    out = []
    for i in robots:
        if isinstance(i, bool) or not (isinstance(i, int | np.integer) and 0 <= int(i) < len(rel)):
            raise InputError(f"robots: {i!r} is not a robot of this fleet (0..{len(rel) - 1})")
        out.append(report(int(i)))
    return out


def random_fleet(
    n: int,
    *,
    min_separation: float = 1.5,
    max_nearest: float = 3.0,
    rng: np.random.Generator | int | None = None,
) -> FloatArray:
    """A random connected fleet with spaced robots, (n, 2) metres, centred on the origin.

    Robots are added one at a time, each at a uniform direction and a distance uniform in
    [``min_separation``, ``max_nearest``] from a robot already placed (chosen uniformly), and kept
    when no other robot is closer than ``min_separation``. So every robot has a neighbour within
    ``max_nearest``. The defaults are the paper's NAO experiments (initial distances 0.6-1.2 m for
    d_e = 0.8 m, Section 5.3) scaled to the planner's d_e = 2.0 m.
    """
    n = whole_number(n, "n", minimum=1)
    if not (
        is_real(min_separation)
        and is_real(max_nearest)
        and np.isfinite(max_nearest)
        and 0 < min_separation <= max_nearest
    ):
        raise InputError(
            f"min_separation, max_nearest: need 0 < min_separation <= max_nearest, got "
            f"{min_separation}, {max_nearest}"
        )
    gen = generator(rng)
    pts = np.zeros((n, 2))
    count = 1
    cell = min_separation
    grid: dict[tuple[int, int], list[int]] = {(0, 0): [0]}
    while count < n:
        base = pts[gen.integers(count)]
        ang = gen.uniform(0.0, 2.0 * np.pi)
        r = gen.uniform(min_separation, max_nearest)
        p = base + r * np.array([np.cos(ang), np.sin(ang)])
        cx, cy = int(np.floor(p[0] / cell)), int(np.floor(p[1] / cell))
        near = [
            j for dx in (-1, 0, 1) for dy in (-1, 0, 1) for j in grid.get((cx + dx, cy + dy), [])
        ]
        if near and np.min(np.hypot(*(pts[near] - p).T)) < min_separation:
            continue
        pts[count] = p
        grid.setdefault((cx, cy), []).append(count)
        count += 1
    out: FloatArray = pts - pts.mean(axis=0)
    return out
