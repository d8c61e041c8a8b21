"""Benchmark of localization in crowds: every robot sees tens to hundreds of others.

Two kinds of crowd, each size in a fresh process (its peak memory is its own):

- ``study``: the 2D Monte-Carlo study's setting (Section 5.1): members uniform in a square of
  side d_e sqrt(N), at least 1 m apart, every member seeing every other one; the study's noise
  (0.1 d_e = 0.2 m, +-1 degree, uniform), sensing range and Eq. (9) threshold
  (``study_localize_settings``), identification "auto" (the map search up to 40, "sound" above).
- ``dense``: ``random_fleet(n, min_separation=0.6, max_nearest=1.0)`` seen up to the paper
  simulation's 3.625 m (about 50 neighbours each), every error at its bound ("edge" draws),
  identification "sound".

Printed per size: detections per robot, the localization's wall time, the peak resident memory
of the process and its workers, detections with a wrong id (the target is 0), and robots
identified (in the common frame with every detection identified).

Usage: python bench/localize_crowd.py [--kind study] [--sizes 150 300 600 1000] [--seed 3]
       [--timeout 1800]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np


def _one(kind: str, n: int, seed: int) -> dict[str, float]:
    from fleetform.localize import localize, neighbours_in_range, random_fleet, simulate_reports

    if kind == "study":
        from fleetform.experiments import MissionConfig
        from fleetform.experiments._mission import random_distribution
        from fleetform.experiments._observe import study_localize_settings, study_reports

        cfg = MissionConfig(robots=n)
        rng = np.random.default_rng(seed)
        p = random_distribution(n, cfg.fleet.side(n, cfg.spacing), cfg.fleet.min_separation, rng)
        st = study_localize_settings(cfg, p)
        reports = study_reports(cfg, p, st.sensing_range, rng)
        kw = {
            "epsilon": st.epsilon,
            "sensing_range": st.sensing_range,
            "noise": st.noise,
            "identification": st.identification,
        }
        reach = float(st.sensing_range)
    else:
        p = random_fleet(n, min_separation=0.6, max_nearest=1.0, rng=seed)
        reach = 3.625
        reports = simulate_reports(
            p, position_noise=0.2, orientation_noise_deg=1.0, rng=seed + 1, draw="edge"
        )
        kw = {"identification": "sound"}
    truth = neighbours_in_range(p, reach)
    t0 = time.perf_counter()
    loc = localize(reports, **kw)
    seconds = time.perf_counter() - t0
    wrong = sum(
        int(k >= 0 and k != truth[i][j])
        for i, ids in enumerate(loc.neighbor_ids)
        for j, k in enumerate(ids)
    )
    placed = set(int(i) for i in loc.ids)
    whole = sum(
        1 for i, ids in enumerate(loc.neighbor_ids) if i in placed and min(ids, default=0) >= 0
    )
    peak = max(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
    )
    return {
        "n": n,
        "per_robot": float(np.mean([r.count for r in reports])),
        "seconds": seconds,
        "peak_mb": peak / 1024,
        "wrong": wrong,
        "identified": whole,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", choices=["study", "dense"], default="study")
    ap.add_argument("--sizes", type=int, nargs="+", default=[150, 300, 600, 1000])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per size")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one is not None:
        print(json.dumps(_one(a.kind, a.one, a.seed)))
        return
    print(
        f"# localize_crowd ({a.kind}): {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print("| N | detections per robot | localize s | peak MB | wrong ids | robots identified |")
    print("|---|---|---|---|---|---|")
    for n in a.sizes:
        cmd = [sys.executable, __file__, "--kind", a.kind, "--seed", str(a.seed), "--one", str(n)]
        try:
            out = subprocess.run(
                cmd, capture_output=True, text=True, check=False, timeout=a.timeout
            )
        except subprocess.TimeoutExpired:
            print(f"| {n:,} | | no answer in {a.timeout:.0f} s | | | |", flush=True)
            continue
        if out.returncode != 0:
            why = (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[-1]
            print(f"| {n:,} | | failed: {why} | | | |", flush=True)
            continue
        r = json.loads(out.stdout)
        print(
            f"| {n:,} | {r['per_robot']:.1f} | {r['seconds']:.1f} | {r['peak_mb']:,.0f} | "
            f"**{r['wrong']}** | {r['identified']:,} / {n:,} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
