"""Benchmark of the sound identification for large fleets (issue 17): wrong ids, identified, speed.

Fleets: ``fleetform.localize.random_fleet`` (robots at least 1.5 m apart, each within 3.0 m of
another, seen up to 3.625 m: the paper-simulation profile at d_e = 2.0 m). Noise: the paper's (each
relative position off by up to 0.1 d_e = 0.2 m, each compass by up to 1 degree), drawn four ways
(``simulate_reports(draw=...)``): uniform (the paper's), and every error at its bound -- "edge"
(0.2 m in a random direction), "short" / "long" (0.2 m along the line of sight: every range short,
or long) -- with the compass off by exactly +-1 degree.

For every fleet: the first pass (``localize``, identification "auto", which is "sound" above 40
robots), then at most two rounds of searching again, as ``simulate_searches`` runs them for a
large fleet (``step_rounds=1, rescan_rounds=1``): (1) the robots in ``must_search`` that can step
aside together (``steps_aside``: 1.3 m, clear of everyone) do so and the whole fleet searches
again, the earlier searches of the robots that stayed kept; (2) the robots still in
``must_search`` search again from the same spot. Every search draws fresh noise of the same draw.
Reported per size and draw: detections with a wrong id in the first pass and in the last
localization (the target is 0), robots identified (in the common frame, every detection of the
robot identified) after the first pass and at the end, robots in the common frame at the end,
and the first pass's wall time, beside the noiseless fleet's.

Usage: python bench/localize_scale.py [--sizes 100 1000 10000] [--fleets 20 20 3]
       [--draws uniform edge short long] [--first-seed 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from fleetform.localize import (
    DEFAULT_SENSING_RANGE,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
    simulate_searches,
)

NOISE = 0.2
COMPASS_DEG = 1.0


def _reports(p: np.ndarray, draw: str, seed: int) -> list:
    noise = 0.0 if draw == "none" else NOISE
    compass = 0.0 if draw == "none" else COMPASS_DEG
    return simulate_reports(
        p,
        position_noise=noise,
        orientation_noise_deg=compass,
        rng=seed,
        draw="uniform" if draw == "none" else draw,
    )


def _score(loc, truth: list[list[int]]) -> tuple[int, int, int, int]:
    """(wrong detections, identified detections, robots identified: in the common frame with
    every detection identified, robots in the common frame)."""
    wrong = ident = full = 0
    placed = np.isfinite(loc.partial_positions()[:, 0])
    for i, ids in enumerate(loc.neighbor_ids):
        ok = bool(placed[i])
        for j, k in enumerate(ids):
            if k >= 0:
                ident += 1
                wrong += k != truth[i][j]
            else:
                ok = False
        full += ok
    in_frame = int(placed.sum())
    return wrong, ident, full, in_frame


def run_size(n: int, fleets: int, draws: list[str], first_seed: int) -> list[str]:
    rows = []
    noiseless_s: list[float] = []
    for seed in range(first_seed, first_seed + fleets):
        p = random_fleet(n, rng=seed)
        t0 = time.perf_counter()
        localize(_reports(p, "none", 0))
        noiseless_s.append(time.perf_counter() - t0)
        if n >= 10_000:
            break  # once is enough for the noiseless time at this size
    for draw in draws:
        wrong = dets = first_full = final_full = in_frame = rescans = stepped = 0
        robots = 0
        seconds: list[float] = []
        for seed in range(first_seed, first_seed + fleets):
            p = random_fleet(n, rng=seed)
            truth = neighbours_in_range(p, DEFAULT_SENSING_RANGE)
            t0 = time.perf_counter()
            loc = localize(_reports(p, draw, 10_000 + seed))
            seconds.append(time.perf_counter() - t0)
            w, _, full, _ = _score(loc, truth)
            wrong += w
            first_full += full
            # the same first search, then a step aside and a search again from the same spot
            out = simulate_searches(
                p,
                position_noise=NOISE,
                orientation_noise_deg=COMPASS_DEG,
                rng=10_000 + seed,
                draw=draw,
                step_rounds=1,
                rescan_rounds=1,
            )
            loc = out.localization
            truth = neighbours_in_range(out.positions, DEFAULT_SENSING_RANGE)
            w, ident, full, frame = _score(loc, truth)
            wrong += w
            rescans += out.rescans
            stepped += len(out.steps)
            final_full += full
            in_frame += frame
            dets += sum(len(t) for t in truth)
            robots += n
            print(
                f"  n={n} draw={draw} seed={seed}: {seconds[-1]:.2f} s, {loc.identification}, "
                f"wrong {w}, robots identified {full}/{n}, in frame {frame}, "
                f"rescans so far {rescans}, steps {stepped}",
                flush=True,
            )
        rows.append(
            f"| {n:,} | {draw} | {fleets} | **{wrong}** | {100 * first_full / robots:.2f} % | "
            f"{100 * final_full / robots:.3f} % | {100 * in_frame / robots:.3f} % | {rescans:,} | "
            f"{stepped:,} | "
            f"{np.median(seconds):.2f} / {max(seconds):.2f} | {np.median(noiseless_s):.2f} |"
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10_000])
    ap.add_argument("--fleets", type=int, nargs="+", default=[20, 20, 3])
    ap.add_argument("--draws", nargs="+", default=["uniform", "edge", "short", "long"])
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()
    fleets = args.fleets + [args.fleets[-1]] * (len(args.sizes) - len(args.fleets))
    print(
        f"# localize_scale: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    header = (
        "| N | draw | fleets | wrong ids (detections) | robots identified, first pass | "
        "after a step aside and a rescan | robots in the common frame | rescans (robots) | "
        "steps aside | first pass s, median / max | noiseless s |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = []
    for n, k in zip(args.sizes, fleets, strict=True):
        rows += run_size(n, k, args.draws, args.first_seed)
        print(header)
        print("\n".join(rows), flush=True)


if __name__ == "__main__":
    main()
