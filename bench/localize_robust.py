"""The robust common frame beside least squares: the noise model's own noise, a gross error, missions.

Three tables, each for ``localize(method="lsq")`` and ``localize(method="robust")`` on the same
reports, with the same identification:

1. ``clean``: fleets ``random_fleet(n, rng=1000 + s)`` with the paper's noise drawn uniformly
   (0.2 m disc, +-1 degree; ``simulate_reports(rng=2000 + s)``), the default bounds; the worst
   position error of each fleet against the truth (the common frame robot at its true place),
   its mean and maximum over the seeds, and the fleets with a measurement in ``far_off``.
2. ``gross``: the same fleets, and the longest pair of two robots that each see 4 or more
   measured 20 % short both ways (as a camera whose box took in a nearer robot's orange); the
   fleets still ready after it (a pair off by 0.6-0.7 m on top of the paper's noise often fails
   the map check, and the fleet must search again), and how far each map moves from its own
   uncorrupted map (the maximum over the robots).
3. ``--missions``: simulated NAO missions (``simulate_nao_mission``, least squares), and each
   method on the reports of the mission's last observation (its first search when nobody had to
   search again), with the nao profile's bounds: the worst position error per mission against
   the truth at the start; median, 90th percentile and maximum over the missions.

Usage: python bench/localize_robust.py [--sizes 6 10 50] [--seeds 15]
                                        [--missions 6:0-19 6:100-109 10:0-9 10:100-104]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from fleetform.localize import (
    Report,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
)

METHODS = ("lsq", "robust")


def _worst(loc, truth: np.ndarray) -> float:
    ref = truth - truth[loc.common_frame_robot]
    return float(np.hypot(*(loc.positions - ref).T).max())


def clean_and_gross(n: int, seeds: int) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {
        f"{m} {k}": [] for m in METHODS for k in ("err", "far", "moved", "s")
    }
    for s in range(seeds):
        p = random_fleet(n, rng=1000 + s)
        reports = sorted(
            simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=2000 + s),
            key=lambda r: r.id,
        )
        truth = neighbours_in_range(p, 3.625)
        pairs = [
            (i, k)
            for i in range(n)
            for k in truth[i]
            if i < k and len(truth[i]) >= 4 and len(truth[k]) >= 4
        ]
        short = None
        if pairs:
            i, k = max(pairs, key=lambda t: float(np.hypot(*(p[t[1]] - p[t[0]]))))
            X = [r.neighbors.copy() for r in reports]
            X[i][list(truth[i]).index(k)] *= 0.8
            X[k][list(truth[k]).index(i)] *= 0.8
            short = [Report(id=r.id, neighbors=X[r.id]) for r in reports]
        for m in METHODS:
            t0 = time.perf_counter()
            loc = localize(reports, method=m)
            out[f"{m} s"].append(time.perf_counter() - t0)
            out[f"{m} err"].append(_worst(loc, p))
            out[f"{m} far"].append(float(bool(loc.far_off)))
            if short is not None:
                after = localize(short, method=m)
                if after.ready:
                    moved = np.hypot(*(after.positions - loc.positions).T).max()
                    out[f"{m} moved"].append(float(moved))
    return out


def _mission(args: tuple[int, int]) -> tuple[int, int, dict[str, float]]:
    from dataclasses import replace

    from fleetform.experiments._sim_mission import simulate_nao_mission
    from fleetform.mission import LocalizeSettings, MissionParams
    from fleetform.profile import get_profile

    n, seed = args
    prof = get_profile("nao")
    lsq = replace(LocalizeSettings.from_profile(prof), method="lsq")
    result, _ = simulate_nao_mission(
        n, seed=seed, params=MissionParams(frames_per_robot=0), localize=lsq
    )
    rec = result.to_json(seed=seed)
    start = np.array(rec["truth"]["start"], dtype=np.float64)[:, :2]
    reports = [
        Report(id=r["id"], neighbors=np.array(r["neighbors"], dtype=np.float64).reshape(-1, 2))
        for r in rec["reports"]
    ]
    out = {}
    for m in METHODS:
        loc = localize(
            reports,
            epsilon=prof.epsilon,
            sensing_range=prof.sensing_range,
            noise=prof.noise_bounds(),
            method=m,
        )
        out[m] = _worst(loc, start) if loc.ready else float("nan")
        out[f"{m} far"] = float(len(loc.far_off))
    return n, seed, out


def _seeds(text: str) -> list[tuple[int, int]]:
    n, span = text.split(":")
    lo, hi = (int(v) for v in span.split("-"))
    return [(int(n), s) for s in range(lo, hi + 1)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 10, 50])
    ap.add_argument("--seeds", type=int, default=15)
    ap.add_argument("--missions", nargs="*", default=[], metavar="N:FIRST-LAST")
    ap.add_argument("--workers", type=int, default=2)
    ns = ap.parse_args()
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(
        f"# localize_robust  {now}  {platform.machine()}, {platform.python_version()}, "
        f"{os.cpu_count()} cores"
    )
    print()
    print(
        "| robots | fleets | worst error lsq, mean / max (m) | robust (m) | robust / lsq "
        "| fleets with far_off, lsq / robust | 20 % short pair: fleets still ready, lsq / robust "
        "| map moved, lsq mean / max (m) | robust (m) | s per localize, lsq / robust |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in ns.sizes:
        o = clean_and_gross(n, ns.seeds)
        el, er = np.array(o["lsq err"]), np.array(o["robust err"])
        ml, mr = np.array(o["lsq moved"]), np.array(o["robust moved"])
        print(
            f"| {n} | {ns.seeds} | {el.mean():.3f} / {el.max():.3f} | {er.mean():.3f} / "
            f"{er.max():.3f} | {er.mean() / el.mean():.3f} | {int(sum(o['lsq far']))} / "
            f"{int(sum(o['robust far']))} | {ml.size} / {mr.size} | {ml.mean():.3f} / {ml.max():.3f} "
            f"| {mr.mean():.3f} / {mr.max():.3f} | {np.median(o['lsq s']):.3f} / "
            f"{np.median(o['robust s']):.3f} |"
        )
    jobs = [job for text in ns.missions for job in _seeds(text)]
    if not jobs:
        return
    with ProcessPoolExecutor(max_workers=ns.workers) as pool:
        rows = list(pool.map(_mission, jobs))
    print()
    print(
        "| missions | worst error per mission, lsq: median / p90 / max (m) | robust (m) "
        "| robust nearer / farther (by > 0.1 mm) | missions with far_off, lsq / robust |"
    )
    print("|---|---|---|---|---|")
    lsq = np.array([r[2]["lsq"] for r in rows])
    rob = np.array([r[2]["robust"] for r in rows])
    print(
        f"| {len(rows)} | {np.median(lsq):.4f} / {np.quantile(lsq, 0.9):.4f} / {lsq.max():.4f} "
        f"| {np.median(rob):.4f} / {np.quantile(rob, 0.9):.4f} / {rob.max():.4f} "
        f"| {int((rob < lsq - 1e-4).sum())} / {int((rob > lsq + 1e-4).sum())} "
        f"| {sum(r[2]['lsq far'] > 0 for r in rows)} / {sum(r[2]['robust far'] > 0 for r in rows)} |"
    )
    worst = sorted(rows, key=lambda r: -r[2]["lsq"])[:3]
    for n, seed, o in worst:
        print(f"  {n} NAOs, seed {seed}: lsq {o['lsq']:.3f} m, robust {o['robust']:.3f} m")


if __name__ == "__main__":
    main()
