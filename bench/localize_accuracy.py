"""Benchmark of the localize stage (issue 3): identification accuracy, common-frame error, speed.

Fleets: ``fleetform.localize.random_fleet`` at the planner's scale (d_e = 2.0 m): robots at least
1.5 m apart, each within 3.0 m of another, seen up to 3.625 m -- the paper's NAO experiments
(initial distances 0.6-1.2 m, recognition range up to 1.45 m, d_e = 0.8 m) scaled by 2.0 / 0.8.
Noise: the paper's, relative positions off by an error uniform in a disc of radius 0.1 d_e = 0.2 m
(footnote 2), compasses off by up to +-1 degree.

Usage: python bench/localize_accuracy.py [--fleets 1000] [--sizes 3 10 15] [--first-seed 0]
       [--no-searches]

The first tables use the first search only. The last one runs the whole procedure: while the
reports leave an identification ambiguous, the robots involved search again from the same spot (up
to 2 rounds), then one of them steps aside and the fleet searches again (up to 3 rounds); the fleet
counts as all right when it ends ready with every detection of every robot identified correctly.

Fleet seeds are first-seed .. first-seed + fleets - 1, noise seeds 10,000 + the fleet seed. A fleet
counts as all right only when every detection of every robot has its true id; fleets whose reports
fit two identifications (``Localization.ambiguous``, left unidentified) are not all right, and are
also counted on their own.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from fleetform.localize import (
    DEFAULT_EPSILON,
    DEFAULT_SENSING_RANGE,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
    simulate_searches,
)
from fleetform.localize._resolve import DEFAULT_STEP

NOISE = 0.2
COMPASS_DEG = 1.0


def truth_ids(p_world: np.ndarray, i: int) -> list[int]:
    """The ids robot i sees, in report order (simulate_reports lists neighbours by id)."""
    return neighbours_in_range(p_world, DEFAULT_SENSING_RANGE)[i]


def accuracy_table(
    n_fleets: int, sizes: list[int], identification: str, first_seed: int, epsilon: float
) -> None:
    print(
        f"\n## identification={identification!r}, epsilon={epsilon} m, {n_fleets} fleets "
        f"(seeds {first_seed}-{first_seed + n_fleets - 1})"
    )
    print(
        "| N | fleets all right | fleets with a wrong id | fleets ambiguous | detections right "
        "| wrong | unidentified | not ready "
        "| chain median / p95 (m) | lsq median / p95 (m) | lsq p95 vs chain | used "
        "| flagged (wrong) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        fleets_ok = dets = right = wrong = unident = not_ready = 0
        fleets_wrong = fleets_ambiguous = 0
        errs: dict[str, list[float]] = {"chain": [], "lsq": []}
        used: dict[str, int] = {}
        flagged = flagged_wrong = 0
        for seed in range(first_seed, first_seed + n_fleets):
            p_world = random_fleet(n, rng=seed)
            reps = simulate_reports(
                p_world, position_noise=NOISE, orientation_noise_deg=COMPASS_DEG, rng=10_000 + seed
            )
            fleet_ok = True
            fleet_wrong = False
            for method in ("chain", "lsq"):
                loc = localize(reps, method=method, identification=identification, epsilon=epsilon)
                if method == "chain":
                    for i, got in enumerate(loc.neighbor_ids):
                        for k, t in zip(got, truth_ids(p_world, i), strict=True):
                            dets += 1
                            if k == t:
                                right += 1
                            elif k == -1:
                                unident += 1
                                fleet_ok = False
                            else:
                                wrong += 1
                                fleet_ok = False
                                fleet_wrong = True
                    if loc.disagreements:
                        flagged += 1
                        flagged_wrong += fleet_wrong
                    fleets_wrong += fleet_wrong
                    fleets_ambiguous += bool(loc.ambiguous)
                used[loc.identification] = used.get(loc.identification, 0) + 1
                if not loc.ready:
                    not_ready += method == "chain"
                    fleet_ok = False
                    continue
                ref = p_world - p_world[loc.common_frame_robot]
                errs[method].extend(np.hypot(*(loc.positions - ref).T).tolist())
            fleets_ok += fleet_ok
        c = np.array(errs["chain"])
        q = np.array(errs["lsq"])
        cp, qp = np.percentile(c, 95), np.percentile(q, 95)
        print(
            f"| {n} | {fleets_ok}/{n_fleets} ({100 * fleets_ok / n_fleets:.1f} %) "
            f"| {fleets_wrong} | {fleets_ambiguous} "
            f"| {right}/{dets} ({100 * right / dets:.3f} %) | {wrong} | {unident} | {not_ready} "
            f"| {np.median(c):.3f} / {cp:.3f} | {np.median(q):.3f} / {qp:.3f} "
            f"| {100 * (cp - qp) / cp:.0f} % lower "
            f"| {', '.join(f'{k} {v // 2}' for k, v in sorted(used.items()))} "
            f"| {flagged} ({flagged_wrong}) |"
        )


def search_table(n_fleets: int, sizes: list[int], first_seed: int, epsilon: float) -> None:
    """The same fleets and first search, then searching again while anything is ambiguous."""
    print(
        f"\n## searching again while ambiguous (simulate_searches: up to 2 rescans from the same "
        f"spot, then up to 3 steps aside of {DEFAULT_STEP} m), epsilon={epsilon} m, {n_fleets} "
        f"fleets (seeds {first_seed}-{first_seed + n_fleets - 1})"
    )
    print(
        "| N | fleets all right | fleets with a wrong id | still ambiguous | not ready "
        "| needed a rescan | rescans (robot searches) | needed a step aside | steps "
        "| detections right | lsq median / p95 (m) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        ok = wrong_f = amb = not_ready = rescanned = rescans = stepped = steps = 0
        dets = right = 0
        errs: list[float] = []
        for seed in range(first_seed, first_seed + n_fleets):
            out = simulate_searches(
                random_fleet(n, rng=seed),
                position_noise=NOISE,
                orientation_noise_deg=COMPASS_DEG,
                epsilon=epsilon,
                rng=10_000 + seed,
            )
            loc, p_world = out.localization, out.positions
            fleet_ok, fleet_wrong = loc.ready, False
            for i, got in enumerate(loc.neighbor_ids):
                for k, t in zip(got, truth_ids(p_world, i), strict=True):
                    dets += 1
                    right += k == t
                    fleet_ok &= k == t
                    fleet_wrong |= k not in (-1, t)
            ok += fleet_ok
            wrong_f += fleet_wrong
            amb += bool(loc.ambiguous)
            not_ready += not loc.ready
            rescanned += out.rescans > 0
            rescans += out.rescans
            stepped += bool(out.steps)
            steps += len(out.steps)
            if loc.ready:
                ref = p_world - p_world[loc.common_frame_robot]
                errs.extend(np.hypot(*(loc.positions - ref).T).tolist())
        q = np.array(errs)
        print(
            f"| {n} | {ok}/{n_fleets} ({100 * ok / n_fleets:.1f} %) | {wrong_f} | {amb} "
            f"| {not_ready} | {rescanned} | {rescans} | {stepped} | {steps} "
            f"| {right}/{dets} ({100 * right / dets:.3f} %) "
            f"| {np.median(q):.3f} / {np.percentile(q, 95):.3f} |"
        )


def timing_table(sizes: list[int], noisy_max: int, runs: int) -> None:
    print(
        f"\n## time to localize (best of {runs} run(s) after one warm-up, default settings, lsq; "
        "wall and CPU seconds of this process)"
    )
    print(
        "| N | noise | detections | seconds (wall) | seconds (CPU) | identification used "
        "| detections right | wrong | ready |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        p_world = random_fleet(n, rng=1)
        for noise, compass in ((0.0, 0.0), (NOISE, COMPASS_DEG)):
            if noise and n > noisy_max:
                continue
            reps = simulate_reports(
                p_world, position_noise=noise, orientation_noise_deg=compass, rng=2
            )
            localize(reps)
            best = best_cpu = np.inf
            loc = None
            for _ in range(runs):
                t0, c0 = time.perf_counter(), time.process_time()
                loc = localize(reps)
                best = min(best, time.perf_counter() - t0)
                best_cpu = min(best_cpu, time.process_time() - c0)
            assert loc is not None
            dets = sum(r.count for r in reps)
            right = wrong = 0
            for i, got in enumerate(loc.neighbor_ids):
                for k, t in zip(got, truth_ids(p_world, i), strict=True):
                    right += k == t
                    wrong += k not in (-1, t)
            label = "none" if noise == 0 else f"{noise} m disc, +-{compass} deg"
            print(
                f"| {n} | {label} | {dets} | {best:.3f} | {best_cpu:.3f} | {loc.identification} "
                f"| {100 * right / dets:.2f} % | {100 * wrong / dets:.2f} % | {loc.ready} |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fleets", type=int, default=1000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 10, 15])
    ap.add_argument("--timing-sizes", type=int, nargs="*", default=[100, 1000, 10000])
    ap.add_argument("--first-seed", type=int, default=0, help="First fleet seed.")
    ap.add_argument("--epsilon", type=float, default=DEFAULT_EPSILON, help="Eq. (9) threshold.")
    ap.add_argument("--paper", action="store_true", help="Also run identification='paper'.")
    ap.add_argument(
        "--consistent", action="store_true", help="Also run identification='consistent'."
    )
    ap.add_argument(
        "--noisy-timing-max", type=int, default=10000, help="Largest fleet timed with noise."
    )
    ap.add_argument("--timing-runs", type=int, default=2, help="Timed runs after the warm-up.")
    ap.add_argument("--no-searches", action="store_true", help="Skip the table of searching again.")
    args = ap.parse_args()
    print(f"# localize benchmark ({platform.machine()}, Python {platform.python_version()})")
    for ident in ["auto"] + ["consistent"] * args.consistent + ["paper"] * args.paper:
        accuracy_table(args.fleets, args.sizes, ident, args.first_seed, args.epsilon)
    if not args.no_searches:
        search_table(args.fleets, args.sizes, args.first_seed, args.epsilon)
    if args.timing_sizes:
        timing_table(args.timing_sizes, args.noisy_timing_max, args.timing_runs)


if __name__ == "__main__":
    main()
