"""Hand-made layouts a lab uses: rows, grids, a hexagon, and jittered lattices of 20-40 robots.

    python bench/localize_layouts.py rows  --fleets 20     # the mission's search loop, NAO profile
    python bench/localize_layouts.py auto  --fleets 60     # identification="auto" on lattices
    python bench/localize_layouts.py silent --fleets 300   # auto with one robot's report lost
    python bench/localize_layouts.py hexagon --fleets 40   # 7 NAOs, the opposite ones hidden

``rows``: the loop a mission runs (NAO profile): a search, up to two searches made again by the
robots that must, then one robot steps aside (``step_aside``, half of d_e, 0.5 m clear, 0.2 m inside
the range, unlike the steps taken before), carried out exactly, up to ``--steps`` steps; per layout
kind, fleets ready, with a wrong identity, and steps used. ``auto``: jittered lattices of 20-40
robots (``jittered_fleet``, the paper's noise): which identification settled them, ready, wrong.
``silent``: random fleets of 5-11, the paper's noise, one random robot's report left out: ready, and
ready with a wrong identity (the search's assumption that every robot seen reports breaks).
``hexagon``: seven NAOs, one at the centre of a hexagon 0.45 m across, each outer one seeing all
but the one opposite (hidden by the centre), the NAO profile's noise: ready, and with a wrong
identity.
"""

from __future__ import annotations

import argparse
import datetime as dt
import platform
import time

import numpy as np

from fleetform.geometry import jittered_fleet
from fleetform.localize import (
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
    step_aside,
)
from fleetform.profile import PROFILES

PAPER = {"position_noise": 0.2, "orientation_noise_deg": 1.0}


def _wrong(loc, truth) -> bool:
    return any(
        k >= 0 and k != t
        for got, row in zip(loc.neighbor_ids, truth, strict=True)
        for k, t in zip(got, row, strict=True)
    )


def _layout(kind: str, seed: int) -> np.ndarray:
    g = np.random.default_rng(seed)

    def jitter(a: np.ndarray) -> np.ndarray:
        return a + g.uniform(-0.02, 0.02, a.shape)

    if kind.startswith("row"):
        n, s = int(kind[3:]), float(g.choice([0.6, 0.7, 0.8, 0.9]))
        return jitter(np.c_[np.arange(n) * s, np.zeros(n)])
    if kind == "grid":
        a, b = [(2, 3), (3, 3), (2, 4), (3, 4)][int(g.integers(4))]
        s = float(g.choice([0.6, 0.7, 0.8]))
        return jitter(np.array([(x * s, y * s) for x in range(a) for y in range(b)], float))
    if kind == "hex":
        r = float(g.choice([0.5, 0.6, 0.7]))
        ang = np.arange(6) * np.pi / 3
        return jitter(np.r_[[[0.0, 0.0]], np.c_[r * np.cos(ang), r * np.sin(ang)]])
    if kind == "random":
        return random_fleet(3 + seed % 8, min_separation=0.6, max_nearest=1.2, rng=seed)
    if kind == "dense":
        return random_fleet(4 + seed % 6, min_separation=0.45, max_nearest=0.6, rng=seed)
    raise SystemExit(f"unknown layout {kind!r}")


def _mission_loop(p: np.ndarray, seed: int, steps_max: int) -> tuple[bool, bool, int]:
    nao = PROFILES["nao"]
    p = p.copy()
    k = [0]

    def search(robots=None):
        k[0] += 1
        return simulate_reports(
            p,
            sensing_range=nao.sensing_range,
            position_noise=nao.position_noise,
            orientation_noise_deg=nao.orientation_noise_deg,
            rng=np.random.default_rng([seed, k[0]]),
            robots=robots,
        )

    taken: list[np.ndarray] = []
    while True:
        reps, again = search(), []
        loc = localize(reps, **nao.localize_kwargs())
        for _ in range(2):
            if loc.ready or not loc.must_search:
                break
            again += search(list(loc.must_search))
            loc = localize(reps, rescans=again, **nao.localize_kwargs())
        if loc.ready:
            return True, _wrong(loc, neighbours_in_range(p, nao.sensing_range)), len(taken)
        if len(taken) >= steps_max:
            return False, False, len(taken)
        step = step_aside(
            loc,
            reps,
            step=0.5 * nao.spacing,
            clearance=2 * nao.radius + 0.1,
            sensing_range=nao.sensing_range,
            margin=0.2,
            taken=taken,
        )
        if step is None:
            return False, False, len(taken)
        p[step[0]] += step[1]
        taken.append(step[1])


def rows(fleets: int, steps: int) -> None:
    print("| layout | fleets | ready | wrong | steps used |")
    print("|---|---|---|---|---|")
    for kind in ("row5", "row6", "row7", "row8", "grid", "hex", "random", "dense"):
        res = [_mission_loop(_layout(kind, s), 1000 + s, steps) for s in range(fleets)]
        print(
            f"| {kind} | {fleets} | {sum(r[0] for r in res)} | {sum(r[1] for r in res)} | "
            f"{sum(r[2] for r in res)} |",
            flush=True,
        )


def auto(fleets: int) -> None:
    counts: dict[tuple[str, bool], list[int]] = {}
    for s in range(fleets):
        p = jittered_fleet(20 + s % 21, rng=s)
        loc = localize(simulate_reports(p, rng=s, **PAPER))
        c = counts.setdefault((loc.identification, loc.ready), [0, 0])
        c[0] += 1
        c[1] += _wrong(loc, neighbours_in_range(p))
    print("| identification | ready | fleets | with a wrong identity |")
    print("|---|---|---|---|")
    for (used, ready), (n, bad) in sorted(counts.items()):
        print(f"| {used} | {ready} | {n} | {bad} |")


def silent(fleets: int) -> None:
    ready = wrong = 0
    for s in range(fleets):
        n = 5 + s % 7
        p = random_fleet(n, rng=s)
        reps = simulate_reports(p, rng=1000 + s, **PAPER)
        gone = int(np.random.default_rng(s).integers(n))
        keep = [r for r in reps if r.id != gone]
        loc = localize(keep)
        if loc.ready:
            ready += 1
            truth = neighbours_in_range(p)
            wrong += _wrong(loc, [truth[r.id] for r in keep])
    print(f"one report lost: ready {ready}/{fleets}, ready with a wrong identity {wrong}")


def hexagon(fleets: int) -> None:
    from fleetform.localize import Report

    nao = PROFILES["nao"]
    ang = np.arange(6) * np.pi / 3
    p = np.r_[[[0.0, 0.0]], np.c_[0.45 * np.cos(ang), 0.45 * np.sin(ang)]]
    near, seen = neighbours_in_range(p, 0.8), neighbours_in_range(p, nao.sensing_range)
    ready = wrong = 0
    for s in range(fleets):
        reps = simulate_reports(
            p,
            sensing_range=nao.sensing_range,
            position_noise=nao.position_noise,
            orientation_noise_deg=nao.orientation_noise_deg,
            rng=s,
        )
        reps = [
            Report(
                r.id, [v for v, k in zip(r.neighbors, seen[r.id], strict=True) if k in near[r.id]]
            )
            for r in reps
        ]
        loc = localize(reps, **nao.localize_kwargs())
        ready += loc.ready
        wrong += _wrong(loc, near)
    print(f"hexagon: ready {ready}/{fleets}, with a wrong identity {wrong}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=["rows", "auto", "silent", "hexagon"])
    ap.add_argument("--fleets", type=int, default=20)
    ap.add_argument("--steps", type=int, default=3, help="rows: steps aside at most")
    a = ap.parse_args()
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"# localize_layouts {a.part}  {now}  {platform.machine()}, {platform.python_version()}")
    t0 = time.perf_counter()
    {
        "rows": lambda: rows(a.fleets, a.steps),
        "auto": lambda: auto(a.fleets),
        "silent": lambda: silent(a.fleets),
        "hexagon": lambda: hexagon(a.fleets),
    }[a.part]()
    print(f"{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
