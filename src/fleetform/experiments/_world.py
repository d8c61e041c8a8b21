"""The 2D disc world: robots as discs moving along straight segments, and exact contact checks.

Every robot's path is piecewise linear in time. :class:`FleetPath` stores all paths on one common
list of key times (between two key times every robot moves at constant velocity), so the closest
approach of two discs is found exactly on each interval, not only at the sampled instants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fleetform.errors import InputError
from fleetform.geometry import segment_point_distance

__all__ = ["Contact", "FleetPath", "Move", "closest_approach", "contact_report"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Numerical slack when deciding that two discs overlap (metres).
CONTACT_TOLERANCE = 1e-9


@dataclass(frozen=True, slots=True)
class Move:
    """One straight walk of one robot: from ``start`` to ``end`` during [t0, t1] seconds.

    ``start`` and ``end`` are (2,) true world positions, metres.
    """

    robot: int
    start: FloatArray
    end: FloatArray
    t0: float
    t1: float


class FleetPath:
    """The true paths of N robots, piecewise linear in time.

    Attributes
    ----------
    times : (T,) array, seconds, increasing
    positions : (T, N, 2) array, metres, world frame: every robot's position at each key time.
    phases : list of (name, t_start, t_end)
        The mission's phases (``"formation"``, ``"translation"``, ``"refill"``, ``"correction"``).
    """

    def __init__(self, initial: FloatArray) -> None:
        initial = np.asarray(initial, dtype=np.float64)
        self.times = np.zeros(1)
        self.positions = initial[None, :, :].copy()
        self.phases: list[tuple[str, float, float]] = []

    @property
    def n(self) -> int:
        return int(self.positions.shape[1])

    @property
    def end_time(self) -> float:
        return float(self.times[-1])

    @property
    def final(self) -> FloatArray:
        """(N, 2) positions at the end, metres."""
        return self.positions[-1].copy()

    def add_phase(self, name: str, moves: list[Move]) -> None:
        """Append a phase in which each listed move happens; times are relative to the phase start.

        Robots not listed stand still. A robot's moves inside a phase must not overlap in time.
        """
        t_base = self.end_time
        if not moves:
            self.phases.append((name, t_base, t_base))
            return
        t_end = t_base + max(m.t1 for m in moves)
        new_times = {t_base + m.t0 for m in moves} | {t_base + m.t1 for m in moves} | {t_end}
        grid = np.array(sorted(t for t in new_times if t > t_base))
        start = self.positions[-1]
        pos = np.repeat(start[None, :, :], grid.size, axis=0)
        by_robot: dict[int, list[Move]] = {}
        for m in moves:
            by_robot.setdefault(m.robot, []).append(m)
        for robot, rmoves in by_robot.items():
            rmoves.sort(key=lambda m: m.t0)
            kt = [t_base]
            kp = [start[robot]]
            for m in rmoves:
                kt += [t_base + m.t0, t_base + m.t1]
                kp += [np.asarray(m.start, dtype=np.float64), np.asarray(m.end, dtype=np.float64)]
            kt_arr = np.array(kt)
            kp_arr = np.array(kp)
            # np.interp needs increasing abscissae: zero-length moves add duplicate times.
            for axis in range(2):
                pos[:, robot, axis] = _interp_last(grid, kt_arr, kp_arr[:, axis])
        self.times = np.concatenate([self.times, grid])
        self.positions = np.concatenate([self.positions, pos], axis=0)
        self.phases.append((name, t_base, t_end))

    def at(self, t: float) -> FloatArray:
        """(N, 2) positions at time ``t`` seconds (clamped to the recorded span)."""
        t = min(max(t, float(self.times[0])), self.end_time)
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        k = min(max(k, 0), self.times.size - 1)
        if k == self.times.size - 1:
            return self.positions[-1].copy()
        t0, t1 = self.times[k], self.times[k + 1]
        s = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        return (1.0 - s) * self.positions[k] + s * self.positions[k + 1]

    def phase_positions(self, name: str, which: str = "end") -> FloatArray:
        """(N, 2) positions at the start or end of the last phase called ``name``; the final
        positions when there is no such phase (a mission that stopped before it)."""
        for pname, t0, t1 in reversed(self.phases):
            if pname == name:
                return self.at(t0 if which == "start" else t1)
        return self.final


def _interp_last(x: FloatArray, xp: FloatArray, fp: FloatArray) -> FloatArray:
    # Piecewise-linear interpolation where xp may repeat (an instantaneous jump never happens here,
    # repeated times carry equal values); the last value wins, beyond the end the value is held.
    out = np.empty_like(x)
    for i, t in enumerate(x):
        k = int(np.searchsorted(xp, t, side="right")) - 1
        if k >= xp.size - 1:
            out[i] = fp[-1]
            continue
        t0, t1 = xp[k], xp[k + 1]
        s = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        out[i] = fp[k] + s * (fp[k + 1] - fp[k])
    return out


@dataclass(frozen=True, slots=True)
class Contact:
    """The closest approach found by :func:`contact_report`.

    Attributes
    ----------
    min_robot_robot : float
        Smallest centre-to-centre distance between two robots over the whole motion, metres
        (inf with fewer than two robots).
    robot_pair : (int, int)
        The two robots that came closest (-1, -1 if none).
    min_robot_obstacle : float
        Smallest centre-to-centre distance between a robot and an obstacle, metres (inf if none).
    obstacle_pair : (int, int)
        (robot, obstacle) that came closest.
    robot_collisions : list of (int, int)
        Every pair of robots whose discs overlapped at some time (distance < 2 * radius).
    obstacle_collisions : list of (int, int)
        Every (robot, obstacle) whose discs overlapped.
    """

    min_robot_robot: float
    robot_pair: tuple[int, int]
    min_robot_obstacle: float
    obstacle_pair: tuple[int, int]
    robot_collisions: list[tuple[int, int]]
    obstacle_collisions: list[tuple[int, int]]

    @property
    def collided(self) -> bool:
        return bool(self.robot_collisions or self.obstacle_collisions)


def closest_approach(times: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Exact minimum distance between paths, pair by pair, for piecewise-linear motion.

    Parameters
    ----------
    times : (T,) array, seconds (only their order matters)
    a, b : (T, P, 2) arrays, metres: positions of the two members of P pairs at each key time.

    Returns
    -------
    (P,) array: the smallest distance of each pair over [times[0], times[-1]].
    """
    rel = np.asarray(a) - np.asarray(b)
    d_end = np.hypot(rel[..., 0], rel[..., 1]).min(axis=0)
    if rel.shape[0] < 2:
        return d_end
    d_in = segment_point_distance(rel[:-1], rel[1:])[0].min(axis=0)
    return np.minimum(d_end, d_in)


def _robot_pairs(
    times: FloatArray, pos: FloatArray, limit: float
) -> tuple[IntArray, IntArray, FloatArray]:
    """The pairs (i < j, in order) that may come within ``D = max(limit, closest start)`` of each
    other, with their exact closest approach (``closest_approach``'s, over the intervals where
    they may). Every pair closer than ``limit`` at some time, and the closest pair, are among them.

    A pair comes within D on an interval only if the midpoints of its two segments are within
    D plus half of each segment's length; the longer segment's robot finds the other in a k-d
    tree of the midpoints. Two robots that both stand still keep the distance they had when one
    of them last moved (or at the start), so only robots that move are looked up.
    """
    from scipy.spatial import cKDTree

    T, n = pos.shape[0], pos.shape[1]
    start = cKDTree(pos[0])
    D = max(float(start.query(pos[0], k=2)[0][:, 1].min()), limit) * (1 + 1e-9) + 1e-12
    found = [start.query_pairs(D, output_type="ndarray").astype(np.int64)]
    knots = [np.zeros(found[0].shape[0], dtype=np.int64)]  # -1 - k: the knot k alone
    knots[0] -= 1
    for k in range(T - 1):
        step = np.hypot(*(pos[k + 1] - pos[k]).T)
        movers = np.flatnonzero(step > 0)
        if not movers.shape[0]:
            continue
        mid = 0.5 * (pos[k] + pos[k + 1])
        near = cKDTree(mid).query_ball_point(mid[movers], step[movers] + D)
        lens = np.array([len(x) for x in near], dtype=np.int64)
        if not lens.sum():
            continue
        i = np.repeat(movers, lens)
        j = np.concatenate([np.asarray(x, dtype=np.int64) for x in near if len(x)])
        ok = (j != i) & (step[j] <= step[i])
        ok &= np.hypot(*(mid[i] - mid[j]).T) <= 0.5 * (step[i] + step[j]) + D
        i, j = i[ok], j[ok]
        found.append(np.column_stack([np.minimum(i, j), np.maximum(i, j)]))
        knots.append(np.full(i.shape[0], k, dtype=np.int64))
    pairs, kk = np.concatenate(found), np.concatenate(knots)
    a, b = pairs[:, 0], pairs[:, 1]
    at = np.maximum(kk, 0)
    rel0 = pos[at, a] - pos[at, b]
    d = np.hypot(rel0[:, 0], rel0[:, 1])
    seg = kk >= 0
    rel1 = pos[kk[seg] + 1, a[seg]] - pos[kk[seg] + 1, b[seg]]
    d_in = segment_point_distance(rel0[seg][None], rel1[None])[0][0]
    d[seg] = np.minimum(np.minimum(d[seg], np.hypot(rel1[:, 0], rel1[:, 1])), d_in)
    key = a * n + b
    uniq, inv = np.unique(key, return_inverse=True)
    best = np.full(uniq.shape[0], np.inf)
    np.minimum.at(best, inv, d)
    return uniq // n, uniq % n, best


def contact_report(path: FleetPath, radius: float, obstacles: FloatArray | None = None) -> Contact:
    """Check every robot pair and every robot-obstacle pair over the whole recorded motion.

    Discs of radius ``radius`` overlap when their centres are closer than ``2 * radius``
    (touching, exactly ``2 * radius``, is not an overlap). Obstacles are static (K, 2) discs of
    the same radius. NaN or infinite positions are refused (InputError): no distance to them
    can be trusted.
    """
    if not np.isfinite(path.positions).all():
        raise InputError("contact_report: a robot's path has NaN or infinite positions")
    if obstacles is not None and not np.isfinite(np.asarray(obstacles, dtype=np.float64)).all():
        raise InputError("contact_report: an obstacle has a NaN or infinite position")
    if not (math.isfinite(radius) and radius >= 0):
        raise InputError(f"contact_report: radius must be finite and >= 0, got {radius}")
    n = path.n
    limit = 2.0 * radius - CONTACT_TOLERANCE
    robot_collisions: list[tuple[int, int]] = []
    obstacle_collisions: list[tuple[int, int]] = []
    min_rr, pair_rr = np.inf, (-1, -1)
    if n >= 2:
        ii, jj, d = _robot_pairs(path.times, path.positions, limit)
        k = int(np.argmin(d))  # pairs in (i, j) order: the first of equals, as over every pair
        min_rr, pair_rr = float(d[k]), (int(ii[k]), int(jj[k]))
        hit = d < limit
        robot_collisions = [(int(i), int(j)) for i, j in zip(ii[hit], jj[hit], strict=True)]
    min_ro, pair_ro = np.inf, (-1, -1)
    if obstacles is not None and len(obstacles) > 0:
        obst = np.asarray(obstacles, dtype=np.float64)
        kk = obst.shape[0]
        gr, go = np.meshgrid(np.arange(n), np.arange(kk), indexing="ij")
        ri, oi = gr.ravel(), go.ravel()
        b = np.broadcast_to(obst[oi][None, :, :], (path.times.size, ri.size, 2))
        d = closest_approach(path.times, path.positions[:, ri], b)
        k = int(np.argmin(d))
        min_ro, pair_ro = float(d[k]), (int(ri[k]), int(oi[k]))
        obstacle_collisions = [
            (int(r), int(o)) for r, o, dk in zip(ri, oi, d, strict=True) if dk < limit
        ]
    return Contact(
        min_robot_robot=float(min_rr),
        robot_pair=pair_rr,
        min_robot_obstacle=float(min_ro),
        obstacle_pair=pair_ro,
        robot_collisions=robot_collisions,
        obstacle_collisions=obstacle_collisions,
    )
