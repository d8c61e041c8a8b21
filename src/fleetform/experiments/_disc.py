"""The 2D disc world of the paper's Section 5.1 as a ``fleetform.mission.Fleet``.

The mission's steps (``fleetform.mission``) are the same as on NAOs; this world carries them out
without cameras: every member observes every other one with the paper's noise (``_observe``),
walks are straight with uniform distance and heading errors (``_execute``), a measurement of a
neighbour is the true relative position with the observation noise, averaged. Every path is
recorded in a :class:`FleetPath`, on which the contact check is exact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fleetform.experiments._config import MissionConfig
from fleetform.experiments._execute import noisy_walk, walk_noise
from fleetform.experiments._observe import disc_error, study_reports
from fleetform.experiments._world import FleetPath, Move
from fleetform.geometry import rot2

if TYPE_CHECKING:
    from fleetform.control import MotionCommand
    from fleetform.localize import Report
    from fleetform.mission import Context, Moved
    from fleetform.plan import Trajectory

__all__ = ["DiscFleet"]

FloatArray = NDArray[np.float64]


class DiscFleet:
    """Disc robots in the 2D study: ``positions`` (N, 2) metres, world frame, all facing north.

    Parameters
    ----------
    config : MissionConfig (noise, spacing, speed, correction walks).
    path : FleetPath the walks are recorded in (its last positions are where the robots stand).
    sensing_range : every member within it is observed (the whole distribution in the study).
    rng : every draw of the world, in the order the mission asks.
    obstacles : (K, 2) static obstacles, metres; with ``guard_clearance`` a walk stops where a
        robot's centre would come closer to one.
    """

    def __init__(
        self,
        config: MissionConfig,
        path: FleetPath,
        sensing_range: float,
        rng: np.random.Generator,
        *,
        obstacles: FloatArray | None = None,
        guard_clearance: float | None = None,
    ) -> None:
        self.config = config
        self.path = path
        self.sensing_range = sensing_range
        self.rng = rng
        self.obstacles = np.zeros((0, 2)) if obstacles is None else obstacles
        self.guard_clearance = guard_clearance
        self.guard_stops = 0

    @property
    def size(self) -> int:
        return self.path.n

    def clock(self, robot: int) -> float:
        return self.path.end_time

    def truth(self) -> FloatArray:
        final = self.path.final
        return np.column_stack([final, np.zeros(final.shape[0])])

    def paths(self) -> None:
        return None

    def orientation_deg(self, robot: int) -> float:
        return 0.0

    def stop(self) -> None:
        return None

    def search(self, who: Sequence[int], *, first: bool, ctx: Context) -> dict[int, Report]:
        """Every member observes every other one within the range (one draw of the noise)."""
        reports = study_reports(self.config, self.path.final, self.sensing_range, self.rng)
        return {int(i): reports[int(i)] for i in who}

    def walk(self, trajectories: Sequence[Trajectory], ctx: Context) -> dict[int, Moved]:
        """Straight walks with one distance and one heading error each (Section 5.1's delta_d_i,
        delta_eta_i), each starting at its planned time and walking at its planned speed."""
        from fleetform.mission import Moved

        cfg = self.config
        noise = walk_noise(cfg)
        here = self.path.final
        moves = []
        for t in trajectories:
            i = int(t.robot)
            end, walked, _ = noisy_walk(
                here[i], float(t.heading), float(t.distance), noise, self.rng
            )
            if walked > 0.0:
                speed = float(t.distance) / float(t.duration) if t.duration > 0 else cfg.max_speed
                t0 = float(t.start_time)
                moves.append(Move(i, here[i].copy(), end, t0, t0 + walked / speed))
        self.path.add_phase("formation", moves)
        return {int(t.robot): Moved() for t in trajectories}

    def face(self, who: Sequence[int], orientation_deg: float, ctx: Context) -> dict[int, Moved]:
        return {}  # discs have no front

    def measure(
        self,
        robot: int,
        expected: FloatArray,
        gate: float,
        samples: int,
        ctx: Context,
        neighbour: int | None = None,
    ) -> FloatArray | None:
        """The neighbour's true relative position plus the observation noise (a disc of radius
        distance x d_e, then the compass error), averaged over ``samples`` draws. The world knows
        which member is meant (``neighbour``), so it never mixes two up."""
        cfg = self.config
        here = self.path.final
        if neighbour is None:
            d = np.hypot(*(here - (here[robot] + expected)).T)
            d[robot] = np.inf
            neighbour = int(np.argmin(d))
            if d[neighbour] > gate:
                return None
        true_rel = here[neighbour] - here[robot]
        if math.hypot(*true_rel) > self.sensing_range:
            return None  # out of sight (a study with a sensing range)
        radius = cfg.noise.distance * cfg.spacing
        out = []
        for _ in range(samples):
            err = disc_error(self.rng, radius, cfg.noise.distance_draw)
            theta = math.radians(self.rng.uniform(-1.0, 1.0) * cfg.noise.orientation_deg)
            out.append(rot2(theta) @ true_rel + err)
        return np.mean(out, axis=0)

    def correct(
        self, commands: dict[int, MotionCommand], face_deg: float | None, ctx: Context
    ) -> dict[int, Moved]:
        """The correction walks of one layer: heading error as any walk's, distance error
        +-trajectory noise x the walk's length (the paper's +-0.1 d_e is for walks of about d_e)."""
        from fleetform.mission import Moved

        cfg = self.config
        noise = walk_noise(cfg, "correction")
        here = self.path.final
        moves = []
        for i in sorted(commands):
            cmd = commands[i]
            end, walked, stopped = noisy_walk(
                here[i],
                cmd.heading,
                cmd.walk,
                noise,
                self.rng,
                obstacles=self.obstacles,
                guard_clearance=self.guard_clearance,
            )
            self.guard_stops += int(stopped)
            if walked > 0.0:
                moves.append(Move(int(i), here[i].copy(), end, 0.0, walked / cfg.max_speed))
        self.path.add_phase("correction", moves)
        return {int(i): Moved() for i in commands}
