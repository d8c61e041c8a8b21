"""Noisy execution of motion commands by disc robots (the walking errors of Section 5.1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from fleetform.control import displacement

if TYPE_CHECKING:
    from fleetform.experiments._config import MissionConfig

__all__ = ["WalkNoise", "guard_distance", "noisy_walk", "walk_noise"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class WalkNoise:
    """Bounds of the uniform walking errors of one kind of walk.

    Attributes
    ----------
    distance : float
        Half-width of the walked-distance error, metres (absolute) or, when ``relative``, a
        fraction of the commanded distance.
    heading : float
        Half-width of the heading error, radians.
    relative : bool
    """

    distance: float
    heading: float
    relative: bool = False


def walk_noise(
    config: MissionConfig, kind: Literal["trajectory", "translation", "correction"] = "trajectory"
) -> WalkNoise:
    """The walking errors of one kind of walk of a study (Section 5.1): a trajectory's walk
    (+-``noise.trajectory`` d_e, +-``noise.heading`` theta_e), the obstacle procedure's
    translation (its own two bounds), or a correction walk (the trajectory's distance error as
    a fraction of the walk's length)."""
    n = config.noise
    if kind == "translation":
        return WalkNoise(
            n.translation_distance * config.spacing, n.translation_heading * config.theta_e
        )
    if kind == "correction":
        return WalkNoise(n.trajectory, n.heading * config.theta_e, relative=True)
    return WalkNoise(n.trajectory * config.spacing, n.heading * config.theta_e)


def guard_distance(
    start: FloatArray, heading: float, walk: float, obstacles: FloatArray, clearance: float
) -> float:
    """How far (metres, <= walk) a robot can walk before its centre comes within ``clearance``.

    A robot already inside ``clearance`` of an obstacle may only walk away from it.
    """
    if walk <= 0.0 or obstacles.size == 0:
        return max(walk, 0.0)
    u = np.array([-np.sin(heading), np.cos(heading)])
    w = np.asarray(start, dtype=np.float64)[None, :] - obstacles
    uw = w @ u
    ww = (w * w).sum(axis=1)
    allowed = walk
    inside = ww <= clearance * clearance
    if (inside & (uw < 0.0)).any():
        return 0.0
    disc = uw * uw - ww + clearance * clearance
    hit = (~inside) & (disc >= 0.0)
    if hit.any():
        s = -uw[hit] - np.sqrt(disc[hit])
        s = s[s >= 0.0]
        if s.size:
            allowed = min(allowed, float(s.min()))
    return max(allowed, 0.0)


def noisy_walk(
    start: FloatArray,
    heading: float,
    walk: float,
    noise: WalkNoise,
    rng: np.random.Generator,
    *,
    obstacles: FloatArray | None = None,
    guard_clearance: float | None = None,
) -> tuple[FloatArray, float, bool]:
    """Rotate to ``heading`` (radians) and walk ``walk`` metres from ``start``, with errors.

    The heading error is uniform in +-``noise.heading`` radians and the distance error uniform in
    +-``noise.distance`` metres (times ``walk`` when relative), each drawn once per walk; a walk of
    zero length is not made (no error). With ``obstacles`` (K, 2) and ``guard_clearance`` the walk
    stops where the robot's centre would come within that distance of an obstacle.

    Returns
    -------
    end : (2,) array, metres; walked : float, metres; stopped : bool (the guard cut the walk).
    """
    start = np.asarray(start, dtype=np.float64)
    if walk <= 0.0:
        return start.copy(), 0.0, False
    h = heading + rng.uniform(-noise.heading, noise.heading)
    bound = noise.distance * walk if noise.relative else noise.distance
    d = max(walk + rng.uniform(-bound, bound), 0.0)
    stopped = False
    if obstacles is not None and guard_clearance is not None and obstacles.size:
        allowed = guard_distance(start, h, d, obstacles, guard_clearance)
        if allowed < d:
            d, stopped = allowed, True
    return start + displacement(h, d), d, stopped


def noisy_polyline(
    start: FloatArray,
    waypoints: FloatArray,
    noise: WalkNoise,
    rng: np.random.Generator,
    *,
    obstacles: FloatArray | None = None,
    guard_clearance: float | None = None,
) -> tuple[list[tuple[FloatArray, FloatArray]], int]:
    """Walk a planned polyline (one trajectory of several straight legs) from the true ``start``.

    ``waypoints`` (W, 2) are where the robot believes the corners are (W >= 2, the first is where
    it believes it starts). The trajectory's errors are drawn once, as for a straight trajectory:
    the heading error turns every leg by the same angle and the distance error (metres, or a
    fraction when relative) is spread over the legs in proportion to their lengths.

    Returns the true legs [(from, to), ...] walked and the number of guard stops (0 or 1; the
    robot stays where the guard stopped it).
    """
    from fleetform.control import go_to

    wp = np.asarray(waypoints, dtype=np.float64)
    cmds = [go_to(a, b) for a, b in zip(wp[:-1], wp[1:], strict=True)]
    total = sum(c.walk for c in cmds)
    legs: list[tuple[FloatArray, FloatArray]] = []
    if total <= 0.0:
        return legs, 0
    dh = rng.uniform(-noise.heading, noise.heading)
    bound = noise.distance * total if noise.relative else noise.distance
    scale = max(total + rng.uniform(-bound, bound), 0.0) / total
    here = np.asarray(start, dtype=np.float64).copy()
    exact = WalkNoise(0.0, 0.0)
    for c in cmds:
        if c.walk <= 0.0:
            continue
        end, walked, stopped = noisy_walk(
            here,
            c.heading + dh,
            c.walk * scale,
            exact,
            rng,
            obstacles=obstacles,
            guard_clearance=guard_clearance,
        )
        if walked > 0.0:
            legs.append((here.copy(), end))
            here = end
        if stopped:
            return legs, 1
    return legs, 0
