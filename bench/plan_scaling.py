"""Planner scaling: time, optimality, crossings and clearance of every strategy (issues 2, 15).

For each N, the starts are a shuffled 1.5 m grid jittered by +-0.3 m, planned into the default pyramid
(2 m, 30 degrees). scipy's linear_sum_assignment on the same starts and slots (cost matrix included)
runs in the same process as the reference: its total distance is the exact minimum of Eq. (11).
Exact strategies are skipped where a dense N x N solve does not fit the machine's time.

The CAPT section (issue 15) plans with `auto` (exact min-squared up to 1,500, swap-stable above) on
three seeds of the grid and of uniform random starts at least 1 m apart, and solves the exact
min-squared assignment beside it up to 5,000 with scipy and with every solver of lapx
(`pip install 'fleetform[bench]'`), all in the same run; the fastest exact solver is the reference.

    python bench/plan_scaling.py                 # both tables (takes about a quarter of an hour)
    python bench/plan_scaling.py --sizes 15 100 --capt-sizes 2000  # a quick look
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
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from fleetform.geometry import jittered_fleet
from fleetform.plan import (
    AUTO_EXACT_MAX,
    PlanSafetyWarning,
    assign_fast,
    assign_min_squared,
    assign_swap_stable,
    capt_bound,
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


def uniform_fleet(n: int, rng: np.random.Generator, min_separation: float = 1.0) -> np.ndarray:
    """``n`` uniform random starts in a square, pairwise at least ``min_separation`` apart: a
    Poisson process thinned Matern-II style (of two points too close, the later-marked one goes),
    then ``n`` of the survivors at random (a subset keeps the separation)."""
    rate = 0.5 / min_separation**2  # points per square metre before thinning
    kept_rate = (1.0 - math.exp(-rate * math.pi * min_separation**2)) / (
        math.pi * min_separation**2
    )
    side = math.sqrt(1.15 * n / kept_rate)
    while True:
        p = rng.uniform(0.0, side, (rng.poisson(rate * side * side), 2))
        mark = rng.random(len(p))
        pairs = cKDTree(p).query_pairs(min_separation, output_type="ndarray")
        later = np.where(mark[pairs[:, 0]] > mark[pairs[:, 1]], pairs[:, 0], pairs[:, 1])
        keep = np.setdiff1d(np.arange(len(p)), later)
        if keep.size >= n:
            return p[rng.choice(keep, size=n, replace=False)]
        side *= 1.05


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


def _exact_solvers() -> dict[str, object]:
    """Exact dense solvers of a cost matrix, each returning the optimal total: scipy's and every
    one lapx has (when it is installed)."""
    solvers: dict[str, object] = {
        "scipy linear_sum_assignment": lambda c: float(c[linear_sum_assignment(c)].sum())
    }
    try:
        import lap  # type: ignore[import-untyped]
    except ImportError:
        print("(lapx not installed: pip install 'fleetform[bench]'; scipy only)")
        return solvers
    for name in ("lapjv", "lapjvx", "lapjvc", "lapjvs", "lapjvh", "lapjvr"):
        fn = getattr(lap, name, None)
        if fn is not None:
            solvers[f"lapx {name}"] = lambda c, fn=fn: float(fn(c)[0])
    return solvers


def capt_section(sizes: list[int], seeds: list[int]) -> None:
    """auto against the exact min-squared solve, and auto's safety at every size (issue 15)."""
    r = 0.2
    solvers = _exact_solvers()
    print("\n## CAPT: auto (exact min-squared up to 1,500, swap-stable above) beside exact solves")
    print(
        "\nExact solvers (cost matrix included), grid fleet, seed 0; above 2,000 only those "
        "within 2 x of the fastest at the size before:\n"
    )
    print("| N | solver | seconds | squared cost |")
    print("|---:|---|---:|---:|", flush=True)
    fastest: dict[int, tuple[str, float]] = {}
    contenders = list(solvers)
    for n in [x for x in sizes if x <= EXACT_MAX]:
        p = grid_fleet(n, np.random.default_rng(n))
        slots = slots_for(p)
        times: dict[str, float] = {}
        for name in contenders:
            solve = solvers[name]
            t, total = timed(
                partial(lambda p, q, f: f(cdist(p, q, "sqeuclidean")), p, slots, solve)
            )
            times[name] = t
            print(f"| {n} | {name} | {t:.3f} | {total:.6g} |", flush=True)
        best = min(times, key=times.__getitem__)
        fastest[n] = (best, times[best])
        if n >= 2000:
            contenders = [k for k in contenders if times[k] <= 2 * times[best]]
    print(
        "\n| N | fleet | seed | strategy | plan + verify (s) | assign only (s) | exact (s, solver) | "
        "exact / assign | squared / exact | min clearance (m) | guaranteed (m) | safe |"
    )
    print("|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|", flush=True)
    worst: dict[int, float] = {}
    unsafe = total_plans = 0
    worst_ratio = 0.0
    for n in sizes:
        for kind in ("grid", "uniform"):
            for seed in seeds:
                rng = np.random.default_rng(n + seed)
                p = grid_fleet(n, rng) if kind == "grid" else uniform_fleet(n, rng)
                t_plan, plan = timed(partial(plan_formation, p, radius=r))
                slots = plan.slots
                if n <= AUTO_EXACT_MAX:
                    t_assign, a = timed(partial(assign_min_squared, p, slots))
                else:  # the reach plan_formation gives it
                    reach = max(2 * r, capt_bound(p, slots))
                    t_assign, a = timed(partial(assign_swap_stable, p, slots, reach=reach))
                assert np.array_equal(a, plan.assignment)  # the plan is what was timed
                sq = float(((p - slots[a]) ** 2).sum())
                exact_s = ratio_s = speed_s = ""
                if n <= EXACT_MAX:
                    name = fastest.get(n, ("scipy linear_sum_assignment", 0.0))[0]
                    t_exact, best = timed(
                        partial(
                            lambda p, q, f: f(cdist(p, q, "sqeuclidean")), p, slots, solvers[name]
                        )
                    )
                    exact_s = f"{t_exact:.3f} ({name})"
                    ratio_s = f"{sq / best:.5f}"
                    speed_s = f"{t_exact / t_assign:.1f}x"
                    worst_ratio = max(worst_ratio, sq / best)
                st = plan.stats
                total_plans += 1
                unsafe += not st.safe
                worst[n] = max(worst.get(n, 0.0), t_plan)
                g = "" if st.guaranteed_clearance is None else f"{st.guaranteed_clearance:.3f}"
                print(
                    f"| {n} | {kind} | {seed} | {plan.strategy} | {t_plan:.3f} | {t_assign:.3f} | "
                    f"{exact_s} | {speed_s} | {ratio_s} | {st.min_clearance:.3f} | {g} | "
                    f"{'yes' if st.safe else '**NO**'} |",
                    flush=True,
                )
    print(
        f"\nunsafe auto plans: {unsafe} of {total_plans}; worst squared cost / exact: "
        f"{worst_ratio:.5f}; slowest plan + verify per N: "
        + ", ".join(f"{n}: {t:.2f} s" for n, t in worst.items())
    )
    # auto up to AUTO_EXACT_MAX is the exact CAPT assignment, unchanged.
    same = 0
    for seed in range(20):
        p = jittered_fleet(
            int(np.random.default_rng(seed).integers(2, AUTO_EXACT_MAX + 1)), rng=seed
        )
        plan = plan_formation(p, radius=r)
        same += plan.strategy == "min-squared" and np.array_equal(
            plan.assignment, assign_min_squared(p, plan.slots)
        )
    print(f"auto up to {AUTO_EXACT_MAX}: the exact min-squared assignment on {same} of 20 fleets")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--sizes", type=int, nargs="*", default=[15, 100, 1000, 5000, 10000, 20000, 100000]
    )
    ap.add_argument(
        "--capt-sizes",
        type=int,
        nargs="*",
        default=[1000, 2000, 5000, 10000, 20000, 100000],
        help="sizes of the CAPT section (none to skip it)",
    )
    ap.add_argument("--capt-seeds", type=int, nargs="*", default=[0, 1, 2])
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
        for strategy in ("auto", "paper", "fast", "swap-stable", "min-length", "min-squared"):
            if strategy in ("min-length", "min-squared") and n > EXACT_MAX:
                continue
            if strategy == "paper" and n > 20000:
                continue  # millions of crossings to list
            if strategy == "swap-stable" and n > AUTO_EXACT_MAX:
                continue  # the same as auto here
            if strategy == "auto":
                strategy_label = (
                    "auto (-> swap-stable)" if n > AUTO_EXACT_MAX else "auto (-> min-squared)"
                )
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
            q = jittered_fleet(15, cell=1.2, min_separation=2 * math.sqrt(2) * r, rng=seed)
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
    if args.capt_sizes:
        capt_section(args.capt_sizes, args.capt_seeds)


if __name__ == "__main__":
    main()
