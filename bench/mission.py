"""The whole mission over seeds and fleet sizes: success, errors, contacts, failures, time.

    python bench/mission.py --sizes 3 6 10 --seeds 50 20 20 --workers 2

Each mission is the one ``fleetform mission --robots N --seed S`` runs (simulated NAOs, NAO
profile, starts 0.6-1.2 m apart, synchronized schedule, closed loop unless --open-loop). Prints one
table per size and a summary against issue 12's targets. Wall times are per mission, with
``--workers`` missions side by side (2 on a 2-core machine: each gets one core). ``--method``
sets the common frame's method (default: the mission's, the profile's ``robust``; ``lsq`` is
the least squares it used before 2026-12-25).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def one(args: tuple[int, int, str, bool, int, str | None]) -> dict[str, object]:
    n, seed, schedule, closed_loop, first_seed, method = args
    from dataclasses import replace

    from fleetform.experiments._sim_mission import simulate_nao_mission
    from fleetform.mission import LocalizeSettings, MissionParams
    from fleetform.profile import get_profile

    t0 = time.perf_counter()
    params = MissionParams(schedule=schedule, closed_loop=closed_loop, frames_per_robot=0)
    settings = LocalizeSettings.from_profile(get_profile("nao"))
    if method is not None:
        settings = replace(settings, method=method)
    result, _scene = simulate_nao_mission(n, seed=seed, params=params, localize=settings)
    rec = result.to_json(seed=seed)
    failed_phase = None
    if result.failure:
        failed_phase = result.failure.split(":", 1)[0]
    notes = Counter(
        f"{ph['name']}: {f['what'].split(' (')[0]}" for ph in rec["phases"] for f in ph["notes"]
    )
    return {
        "n": n,
        "seed": seed,
        "success": result.success,
        "failure": result.failure,
        "failed_phase": failed_phase,
        "errors": [e["error_m"] for e in result.errors],
        "contacts": len(result.contacts),
        "sim_s": result.sim_seconds,
        "wall_s": time.perf_counter() - t0,
        "notes": dict(notes),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 6, 10])
    ap.add_argument("--seeds", type=int, nargs="+", default=[50, 20, 20], help="seeds per size")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--schedule", default="synchronized")
    ap.add_argument("--open-loop", action="store_true")
    ap.add_argument("--method", choices=["lsq", "robust", "chain"], default=None)
    ns = ap.parse_args()
    seeds = ns.seeds if len(ns.seeds) == len(ns.sizes) else [ns.seeds[0]] * len(ns.sizes)
    jobs = [
        (n, ns.first_seed + s, ns.schedule, not ns.open_loop, ns.first_seed, ns.method)
        for n, k in zip(ns.sizes, seeds, strict=True)
        for s in range(k)
    ]
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(
        f"# mission  {now}  {platform.machine()}, {platform.python_version()}, "
        f"{os.cpu_count()} cores, {ns.workers} workers, schedule {ns.schedule}, "
        f"{'open' if ns.open_loop else 'closed'} loop, common frame "
        f"{ns.method or 'robust (the profile default)'}"
    )
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=ns.workers) as pool:
        rows = list(pool.map(one, jobs))
    total = time.perf_counter() - t0
    print()
    print(
        "| robots | missions | success | followers within 0.1 m | median error (m) | p95 error (m) "
        "| max error (m) | contacts (runs) | wall s / mission (median, max) | sim s (median) "
        "| sim / wall |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in ns.sizes:
        mine = [r for r in rows if r["n"] == n]
        errs = np.array([e for r in mine for e in r["errors"]])  # type: ignore[attr-defined]
        ok = sum(bool(r["success"]) for r in mine)
        wall = np.array([r["wall_s"] for r in mine])
        sim = np.array([r["sim_s"] for r in mine])
        contact_runs = sum(int(r["contacts"]) > 0 for r in mine)  # type: ignore[call-overload]
        within = f"{(errs <= 0.1).mean() * 100:.1f} %" if errs.size else "-"
        q = (
            (np.median(errs), np.percentile(errs, 95), errs.max())
            if errs.size
            else (np.nan, np.nan, np.nan)
        )
        print(
            f"| {n} | {len(mine)} | {ok}/{len(mine)} ({ok / len(mine) * 100:.0f} %) | {within} "
            f"| {q[0]:.4f} | {q[1]:.4f} | {q[2]:.4f} | {contact_runs} "
            f"| {np.median(wall):.1f}, {wall.max():.1f} | {np.median(sim):.0f} "
            f"| {np.median(sim / wall):.1f} |"
        )
    print()
    print("What failed, by phase (runs that did not succeed):")
    for n in ns.sizes:
        mine = [r for r in rows if r["n"] == n and not r["success"]]
        for r in mine:
            errs = r["errors"]
            worst = f"max error {max(errs):.3f} m" if errs else ""  # type: ignore[type-var]
            print(f"  {n} robots, seed {r['seed']}: {r['failure'] or worst}")
        if not mine:
            print(f"  {n} robots: none")
    print()
    print("Recovered on the way (notes in the phases, counted over runs):")
    for n in ns.sizes:
        counts: Counter[str] = Counter()
        for r in rows:
            if r["n"] == n:
                counts.update(r["notes"])  # type: ignore[arg-type]
        text = "; ".join(f"{k} x{v}" for k, v in counts.most_common(8)) or "none"
        print(f"  {n} robots: {text}")
    print(f"\n{len(rows)} missions in {total:.0f} s wall")


if __name__ == "__main__":
    main()
