"""Planner scaling: time, optimality, crossings and clearance of every strategy (issue 2).

For each N, the starts are a shuffled 1.5 m grid jittered by +-0.3 m, planned into the default pyramid
(2 m, 30 degrees). scipy's linear_sum_assignment on the same starts and slots (cost matrix included)
runs in the same process as the reference: its total distance is the exact minimum of Eq. (11).
Exact strategies are skipped where a dense N x N solve does not fit the machine's time.

    python bench/plan_scaling.py                 # the full table (takes a few minutes)
    python bench/plan_scaling.py --sizes 15 100  # a quick look
"""

from __future__ import annotations

import argparse
import math
import platform
import time
import warnings
from functools import partial

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from fleetform.geometry import random_fleet
from fleetform.plan import (
    PlanSafetyWarning,
    assign_fast,
    crossing_pairs,
    min_clearance,
    plan_formation,
    pyramid_frame,
    pyramid_pattern,
)

EXACT_MAX = 5000  # dense exact solves above this take hours here


def grid_fleet(n: int, rng: np.random.Generator) -> np.ndarray:
    side = int(math.ceil(math.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.5
    g = g + rng.uniform(-0.3, 0.3, g.shape)
    rng.shuffle(g)
    return g.astype(np.float64)


def slots_for(p: np.ndarray) -> np.ndarray:
    f = pyramid_frame(p)
    pat = pyramid_pattern(len(p))
    return f.to_common(pat.slots - pat.slots.mean(axis=0))


def _verify_only(p: np.ndarray, goals: np.ndarray, z: np.ndarray) -> None:
    crossing_pairs(p, goals)
    min_clearance(p, goals, z, z + 1.0)


def timed(fn, repeat: int = 1, cpu: list | None = None):
    """Best wall-clock seconds of ``repeat`` calls and the last result; the best process (CPU)
    seconds are appended to ``cpu`` when given (less disturbed by other jobs on the machine)."""
    best, best_cpu, out = math.inf, math.inf, None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    if cpu is not None:
        cpu.append(best_cpu)
    return best, out


def print_row(n, what, t, rel, cr, cl) -> None:
    rel_s = "" if rel is None or rel != rel else f"{rel:.5f}"
    if "LSA time / fast" in what:
        print(f"| {n} | {what} | **{t:.3g}x** | | | |", flush=True)
        return
    cr_s = "" if cr is None else str(cr)
    cl_s = "" if cl is None else f"{cl:.3f}"
    print(f"| {n} | {what} | {t:.6f} | {rel_s} | {cr_s} | {cl_s} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--sizes", type=int, nargs="*", default=[15, 100, 1000, 5000, 10000, 20000, 100000]
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore", PlanSafetyWarning)
    print(
        f"# plan_scaling  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  "
        f"{platform.machine()}, {platform.python_version()}, numpy {np.__version__}"
    )
    print("| N | what | seconds (best) | total / exact min | crossings | min clearance (m) |")
    print("|---:|---|---:|---:|---:|---:|", flush=True)
    rows: list[tuple] = []
    printed = 0
    fast_times: dict[int, float] = {}
    fast_cpu: dict[int, float] = {}
    for n in args.sizes:
        rng = np.random.default_rng(args.seed + n)
        p = grid_fleet(n, rng)
        slots = slots_for(p)
        repeat = 20 if n <= 1000 else 1
        exact_total = math.nan
        if n <= EXACT_MAX:
            t_lsa, (r, c) = timed(
                partial(lambda p, q: linear_sum_assignment(cdist(p, q)), p, slots), repeat
            )
            exact_total = float(cdist(p, slots)[r, c].sum())
            rows.append((n, "scipy LSA (assign only)", t_lsa, 1.0, None, None))
        else:
            t_lsa = math.nan
        cpu: list[float] = []
        t_fast, a = timed(partial(assign_fast, p, slots), 3, cpu)
        fast_times[n] = t_fast
        fast_cpu[n] = cpu[0]
        total = float(np.hypot(*(p - slots[a]).T).sum())
        rows.append(
            (
                n,
                "fast (assign only)",
                t_fast,
                total / exact_total,
                len(crossing_pairs(p, slots[a])),
                None,
            )
        )
        for strategy in ("auto", "paper", "fast", "min-length", "min-squared"):
            if strategy in ("min-length", "min-squared") and n > EXACT_MAX:
                continue
            if strategy in ("paper", "fast") and n > 20000:
                continue  # paper: millions of crossings to list; fast: the same as auto here
            if strategy == "auto" and n > EXACT_MAX:
                strategy_label = "auto (-> fast)"
            else:
                strategy_label = strategy
            rep = 200 if (n <= 15) else (5 if n <= 1000 else 1)
            t_plan, plan = timed(partial(plan_formation, p, strategy=strategy), rep)
            rows.append(
                (
                    n,
                    f"{strategy_label} (plan + verify)",
                    t_plan,
                    plan.stats.total_distance / exact_total,
                    plan.stats.crossings,
                    plan.stats.min_clearance,
                )
            )
        if n <= EXACT_MAX and t_lsa == t_lsa:
            rows.append((n, "  -> LSA time / fast time", t_lsa / t_fast, None, None, None))
        # the verification alone, on the fast plan
        z = np.zeros(n)
        t_ver, _ = timed(partial(_verify_only, p, slots[a], z))
        rows.append((n, "verification alone (fast plan)", t_ver, None, None, None))
        t_cross, _ = timed(partial(crossing_pairs, p, slots[a]))
        rows.append((n, "  of which crossings", t_cross, None, None, None))
        for row in rows[printed:]:
            print_row(*row)
        printed = len(rows)

    if 10000 in fast_times and 100000 in fast_times:
        print(
            f"\nfast(100,000) / fast(10,000) = {fast_times[100000] / fast_times[10000]:.2f} "
            f"wall-clock ({fast_times[100000]:.2f} s / {fast_times[10000]:.3f} s), "
            f"{fast_cpu[100000] / fast_cpu[10000]:.2f} process time "
            f"({fast_cpu[100000]:.2f} s / {fast_cpu[10000]:.3f} s) "
            "(target <= 15; n log n gives ~12.5)"
        )

    # Safety of auto at N = 15: starts and slots at least 2 sqrt(2) r apart -> clearance >= 2 r.
    if 15 in args.sizes:
        r = 0.2
        worst, unsafe, times = math.inf, 0, []
        for seed in range(1000):
            q = random_fleet(15, cell=1.2, min_separation=2 * math.sqrt(2) * r, rng=seed)
            t = time.perf_counter()
            plan = plan_formation(q, radius=r)
            times.append(time.perf_counter() - t)
            worst = min(worst, plan.stats.min_clearance)
            unsafe += not plan.stats.safe
        print(
            f"\nauto, N=15, 1000 fleets with starts >= 2*sqrt(2)*r apart: mean plan time "
            f"{np.mean(times) * 1e3:.3f} ms, median {np.median(times) * 1e3:.3f} ms; worst clearance "
            f"{worst:.3f} m (>= {2 * r:.3f} required); unsafe plans: {unsafe}"
        )


if __name__ == "__main__":
    main()
