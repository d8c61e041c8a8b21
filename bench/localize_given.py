"""Localization when the robots tell each other apart (identification "given"), beside the
sound identification of robots that look alike (issue 17), one run, the same fleets.

For each size: one fleet (``random_fleet(n, rng=seed)``), the paper's noise drawn uniformly
(seed ``n + seed``), and two localizations of it: ``identification="given"`` on the reports
with ``neighbor_ids`` (``simulate_reports(..., with_ids=True)``), and ``"sound"`` on the same
reports without them (the paper's setting). Printed per size: milliseconds per robot, robots
in the common frame, and the largest position error against the truth (metres; the common
frame's robot at its true place).

Usage: python bench/localize_given.py [--sizes 1000 3000 10000] [--seed 0] [--no-sound]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numpy as np

from fleetform.localize import localize, random_fleet, simulate_reports


def _row(n: int, seed: int, sound: bool) -> list[str]:
    p = random_fleet(n, rng=seed)
    reports = simulate_reports(
        p, position_noise=0.2, orientation_noise_deg=1.0, rng=n + seed, with_ids=True
    )
    plain = [dataclasses.replace(r, neighbor_ids=None) for r in reports]
    cells = [f"{n:,}"]
    for identification, given in (("given", reports), ("sound", plain)):
        if identification == "sound" and not sound:
            cells += ["-", "-", "-"]
            continue
        t0 = time.perf_counter()
        loc = localize(given, identification=identification)
        seconds = time.perf_counter() - t0
        placed = np.isfinite(loc.partial_positions()).all(axis=1)
        ids = np.asarray(loc.ids)
        truth = p[ids] - p[loc.common_frame_robot]
        error = np.hypot(*(loc.partial_positions()[placed] - truth[placed]).T).max()
        cells += [f"{seconds / n * 1e3:.3f}", f"{placed.sum():,}", f"{error:.3f}"]
    return cells


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000, 10000])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-sound", action="store_true", help="time 'given' alone")
    a = ap.parse_args()
    print(
        f"# localize_given: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(
        "| N | given: ms per robot | in the common frame | max error, m "
        "| sound: ms per robot | in the common frame | max error, m |"
    )
    print("|---|---|---|---|---|---|---|")
    for n in a.sizes:
        print("| " + " | ".join(_row(n, a.seed, not a.no_sound)) + " |", flush=True)


if __name__ == "__main__":
    main()
