"""The Monte-Carlo study: many missions with independent seeds, in parallel, and their summary.

Run ``i`` of a study with seed ``S`` draws everything from
``np.random.SeedSequence(S).spawn(R)[i]``,
so the results do not depend on how many worker processes share the runs.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleetform._parallel import map_in_processes
from fleetform._rng import whole_number
from fleetform.errors import InputError
from fleetform.experiments._config import MissionConfig
from fleetform.experiments._mission import simulate_mission

__all__ = ["PAPER_ENVELOPES", "RunRecord", "StudyResult", "run_study", "run_seeds"]

FloatArray = NDArray[np.float64]

#: The paper's envelopes (Section 5.1.1): |r_d|, |r_phi| "mainly within" these, settings (1), (2).
PAPER_ENVELOPES = {
    "setting1": {"r_d": 0.13, "r_phi": 0.20},
    "setting2": {"r_d": 0.20, "r_phi": 0.30},
}

CSV_COLUMNS = [
    "run",
    "success",
    "collided",
    "robot_collisions",
    "obstacle_collisions",
    "min_robot_robot",
    "min_robot_obstacle",
    "r_d_abs_max",
    "r_phi_abs_max",
    "r_d_abs_mean",
    "r_phi_abs_mean",
    "localization_error_max",
    "guard_stops",
    "direction",
    "strategy",
    "total_distance",
    "failure",
]


@dataclass(frozen=True)
class RunRecord:
    """What a study keeps of one mission (all floats in metres or ratios)."""

    run: int
    success: bool
    collided: bool
    robot_collisions: int
    obstacle_collisions: int
    min_robot_robot: float
    min_robot_obstacle: float
    r_d: FloatArray
    r_phi: FloatArray
    localization_error_max: float
    guard_stops: int
    direction: str
    strategy: str
    total_distance: float
    failure: str

    def row(self) -> dict[str, Any]:
        rd = np.abs(self.r_d)
        rp = np.abs(self.r_phi)
        return {
            "run": self.run,
            "success": int(self.success),
            "collided": int(self.collided),
            "robot_collisions": self.robot_collisions,
            "obstacle_collisions": self.obstacle_collisions,
            "min_robot_robot": _fmt(self.min_robot_robot),
            "min_robot_obstacle": _fmt(self.min_robot_obstacle),
            # a run that ended before its followers stood measured no error: an empty cell,
            # not a 0 that reads as a perfect pyramid
            "r_d_abs_max": _fmt(rd.max() if rd.size else math.nan),
            "r_phi_abs_max": _fmt(rp.max() if rp.size else math.nan),
            "r_d_abs_mean": _fmt(rd.mean() if rd.size else math.nan),
            "r_phi_abs_mean": _fmt(rp.mean() if rp.size else math.nan),
            "localization_error_max": _fmt(self.localization_error_max),
            "guard_stops": self.guard_stops,
            "direction": self.direction,
            "strategy": self.strategy,
            "total_distance": _fmt(self.total_distance),
            "failure": self.failure,
        }


def failure_kind(failure: str) -> str:
    """A failure's phase and cause without the numbers that differ from run to run:
    ``"localization: nobody sees anybody (10 robots, 1 search): every robot ..."`` is
    ``"localization: nobody sees anybody"``, so that a study's failures can be counted by kind."""
    phase, sep, why = failure.partition(": ")
    if not sep:
        phase, why = "", phase
    phase = phase.split(" (")[0]  # "localization (members 0..7 robots, ...)"
    cause = re.split(r" \(|: |; ", why, maxsplit=1)[0].strip()
    # counts inside the cause ("in 3 place(s)", "4 detection(s) ... in 4 pieces") are N;
    # thresholds ("an error beyond 30 %") stay
    cause = _COUNT.sub("N", cause)
    return f"{phase}: {cause}" if phase else cause


_COUNT = re.compile(r"(?<![\w.])\d+(?:,\d{3})*(?![\w.,]|\s*%)")


def _fmt(x: float) -> str:
    # Not measured (no second robot, no obstacle): an empty cell, as summary.json says null.
    return "" if not math.isfinite(float(x)) else f"{float(x):.6g}"


def _one_run(task: tuple[MissionConfig, int, np.random.SeedSequence]) -> RunRecord:
    config, index, seq = task
    result = simulate_mission(config, np.random.default_rng(seq))
    c = result.contact
    loc = result.localization_error
    return RunRecord(
        run=index,
        success=result.success,
        collided=c.collided,
        robot_collisions=len(c.robot_collisions),
        obstacle_collisions=len(c.obstacle_collisions),
        min_robot_robot=c.min_robot_robot,
        min_robot_obstacle=c.min_robot_obstacle,
        r_d=result.errors.r_d,
        r_phi=result.errors.r_phi,
        localization_error_max=float(np.nanmax(loc)) if np.isfinite(loc).any() else math.nan,
        guard_stops=result.guard_stops,
        direction=result.obstacle.direction if result.obstacle else "",
        strategy=result.plan.strategy if result.plan is not None else "",
        total_distance=float(result.plan.stats.total_distance) if result.plan else math.nan,
        failure=result.failure,
    )


@dataclass(frozen=True)
class StudyResult:
    """All runs of a study, in run order."""

    config: MissionConfig
    seed: int
    records: list[RunRecord] = field(default_factory=list)

    @property
    def r_d(self) -> FloatArray:
        return np.concatenate([r.r_d for r in self.records]) if self.records else np.zeros(0)

    @property
    def r_phi(self) -> FloatArray:
        return np.concatenate([r.r_phi for r in self.records]) if self.records else np.zeros(0)

    def summary(self) -> dict[str, Any]:
        """The summary.json content: rates, percentiles of |r_d| and |r_phi| over every follower
        of every run (the paper's histograms pool them), the parameters and the seed."""
        runs = len(self.records)
        rd, rp = np.abs(self.r_d), np.abs(self.r_phi)

        def pct(a: FloatArray, q: float) -> float | None:
            return float(np.percentile(a, q)) if a.size else None

        finite_rr = [r.min_robot_robot for r in self.records if math.isfinite(r.min_robot_robot)]
        finite_ro = [
            r.min_robot_obstacle for r in self.records if math.isfinite(r.min_robot_obstacle)
        ]
        out: dict[str, Any] = {
            "runs": runs,
            "seed": self.seed,
            "success_rate": sum(r.success for r in self.records) / runs if runs else 0.0,
            "collision_runs": sum(r.collided for r in self.records),
            "robot_collision_runs": sum(r.robot_collisions > 0 for r in self.records),
            "obstacle_collision_runs": sum(r.obstacle_collisions > 0 for r in self.records),
            "failed_runs": sum(bool(r.failure) for r in self.records),
            "guard_stop_runs": sum(r.guard_stops > 0 for r in self.records),
            "failure_kinds": dict(self.failure_counts()),
            "followers": int(rd.size),
            # The paper judges the pooled errors ("mainly within"); a run succeeds only when
            # every one of its followers is within the threshold. Both, to compare.
            "followers_within_threshold": (
                float(
                    np.mean(
                        (rd <= self.config.success_threshold)
                        & (rp <= self.config.success_threshold)
                    )
                )
                if rd.size
                else None
            ),
            "r_d_abs_p50": pct(rd, 50),
            "r_d_abs_p90": pct(rd, 90),
            "r_d_abs_p95": pct(rd, 95),
            "r_d_abs_max": float(rd.max()) if rd.size else None,
            "r_phi_abs_p50": pct(rp, 50),
            "r_phi_abs_p90": pct(rp, 90),
            "r_phi_abs_p95": pct(rp, 95),
            "r_phi_abs_max": float(rp.max()) if rp.size else None,
            "min_clearance_robot_robot": min(finite_rr) if finite_rr else None,
            "min_clearance_robot_obstacle": min(finite_ro) if finite_ro else None,
            "parameters": self.config.to_dict(),
        }
        return out

    def failure_counts(self) -> list[tuple[str, int]]:
        """Why the runs that did not succeed failed, by kind (``failure_kind``; a run that ran to
        its end failed by a contact or by an error beyond the threshold), with the number of runs
        of each, most common first (ties in the order first met)."""
        kinds: Counter[str] = Counter()
        for r in self.records:
            if r.success:
                continue
            if r.failure:
                kinds[failure_kind(r.failure)] += 1
            elif r.collided:
                kinds["a contact"] += 1
            else:
                kinds[f"an error beyond {100 * self.config.success_threshold:g} %"] += 1
        return kinds.most_common()

    def csv_text(self) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for r in self.records:
            writer.writerow(r.row())
        return buf.getvalue()


def run_seeds(seed: int, runs: int) -> list[np.random.SeedSequence]:
    """The per-run seed sequences of a study (independent of the number of workers)."""
    return np.random.SeedSequence(whole_number(seed, "seed")).spawn(whole_number(runs, "runs"))


def run_study(
    config: MissionConfig,
    runs: int,
    seed: int,
    *,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> StudyResult:
    """Run ``runs`` missions of ``config`` with seed ``seed`` over ``workers`` processes.

    ``progress(k)`` is called after each finished run with the number finished so far.
    Results are identical for any ``workers``.
    """
    # Whole numbers, checked before SeedSequence or the pool meets them (seed=None or "1" was a
    # TypeError, 1.5 one from SeedSequence). A study records its seed, so None is no seed.
    if not isinstance(config, MissionConfig):
        raise InputError(
            f"config: must be a MissionConfig, got {type(config).__name__} {config!r:.80}"
        )
    runs = whole_number(runs, "runs")
    workers = whole_number(workers, "workers")
    seed = whole_number(seed, "seed")
    if runs < 1:
        raise InputError(f"runs: must be at least 1, got {runs}")
    if runs > 1_000_000:
        raise InputError(f"runs: at most 1000000, got {runs}")
    if workers < 1:
        raise InputError(f"workers: must be at least 1, got {workers}")
    if not 0 <= seed < 2**63:
        raise InputError(f"seed: must be within 0..2**63-1, got {seed}")
    tasks = [(config, i, s) for i, s in enumerate(run_seeds(seed, runs))]
    records: list[RunRecord] = []
    if workers == 1 or runs == 1:
        for task in tasks:
            records.append(_one_run(task))
            if progress:
                progress(len(records))
    else:
        import multiprocessing
        import sys

        # fork where it is safe and cheap (Linux; scripts need no __main__ guard), else spawn.
        ctx = multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")
        chunk = max(1, min(25, runs // (workers * 4)))
        # a worker killed for memory raises instead of leaving the study waiting for it;
        # Ctrl-C or SIGTERM stops the workers now, not after their queue
        done = map_in_processes(
            _one_run, tasks, workers, what="the study", chunksize=chunk, context=ctx
        )
        # closed on any way out, progress() raising included: the workers are killed at once
        with contextlib.closing(done):
            for rec in done:
                records.append(rec)
                if progress:
                    progress(len(records))
    records.sort(key=lambda r: r.run)
    return StudyResult(config=config, seed=seed, records=records)
