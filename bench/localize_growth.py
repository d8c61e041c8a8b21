"""How the sound identification's work per robot grows with the fleet (issue 17), stage by stage.

For each size: one fleet (``random_fleet(n, rng=seed)``, the paper-simulation profile), the
paper's noise drawn uniformly (seed ``n + seed``), and ``sound_pairs`` (the first pass of
identification "sound", two workers) run on it. Printed per size: detections per robot, then
the candidate pairs each stage leaves per detection (each pair counted for both its detections:
rule 1, the coarse and the fine cell tests, the exact rule 2, and the pairs settled), and the
milliseconds per robot each stage takes.

Rule 2 is the strongest test two robots' reports allow about each other (each one's view, both
ways, of every neighbour the other surely sees); what it leaves is what any identification
built on a pair test first must carry to the rules that relate three or more reports.

``--pair-join`` also measures a join on two detections at once, the way out the issue suggests
(cost per robot flat): every ordered pair (b, f) of one robot's detections as a 4D point (X_b,
X_f), looked up for each detection a of robot i with one neighbour e of i that the seen robot
surely sees, in the box of rule 1's tolerance around -X_a and of rule 2's around X_e - X_a
(both bounds' largest values). It is a necessary condition of the true pair, like rule 1; the
table shows how many pairs a < b of two robots it leaves per detection, before and after the
exact rule 1, against rule 1 alone.

Usage: python bench/localize_growth.py [--sizes 1000 3000 10000] [--seed 0] [--pair-join]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from scipy.spatial import cKDTree

from fleetform.localize import DEFAULT_SENSING_RANGE, NoiseBounds, random_fleet, simulate_reports
from fleetform.localize._sound import _Bounds, _pad, _ragged, _rule1, sound_pairs

NOISE = NoiseBounds(position_noise=0.2, orientation_noise_deg=1.0)


def _detections(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    p = random_fleet(n, rng=seed)
    reports = sorted(
        simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=n + seed),
        key=lambda r: r.id,
    )
    counts = np.array([r.count for r in reports], dtype=np.int64)
    owner = np.repeat(np.arange(n, dtype=np.int64), counts)
    X = np.concatenate([r.neighbors for r in reports if r.count]).astype(np.float64)
    return X, owner


def _pair_join(X: np.ndarray, owner: np.ndarray, n: int) -> tuple[float, float, float, float]:
    """Pairs a < b of two robots per detection the 4D box join leaves (before, after the exact
    rule 1), rule 1 alone's, and the join's seconds."""
    R = DEFAULT_SENSING_RANGE
    b = _Bounds(NOISE, R)
    _, start, _ = _pad(X, owner, n)
    D = X.shape[0]
    cnt = np.diff(start)
    t0 = time.perf_counter()
    # the index: every ordered pair (b, f), f != b, of one robot's detections
    bb, off = _ragged(cnt[owner])
    ff = start[owner[bb]] + off
    keep = bb != ff
    bb, ff = bb[keep], ff[keep]
    t1 = float(b.pair_tol(np.array(R), np.array(R)))
    t2 = float(b.view_tol(np.array(R)))
    scale = t1 / t2  # one box half-width in the scaled coordinates
    index = cKDTree(np.column_stack([X[bb], X[ff] * scale]))
    # the queries: each detection a with one neighbour e its robot surely sees (the farthest)
    aa, off = _ragged(cnt[owner])
    ee = start[owner[aa]] + off
    u = X[ee] - X[aa]
    du = np.hypot(u[:, 0], u[:, 1])
    keep = (aa != ee) & b.required(du)
    aa, u, du = aa[keep], u[keep], du[keep]
    order = np.lexsort((-du, aa))
    aa, u = aa[order], u[order]
    first = np.r_[True, aa[1:] != aa[:-1]]
    qa, qu = aa[first], u[first]
    found = cKDTree(np.column_stack([-X[qa], qu * scale])).sparse_distance_matrix(
        index, t1 + 1e-9, p=np.inf, output_type="ndarray"
    )
    A, B = qa[found["i"]], bb[found["j"]]
    keep = (A < B) & (owner[A] != owner[B])
    pairs = np.unique(A[keep] * D + B[keep])
    seconds = time.perf_counter() - t0
    A, B = pairs // D, pairs % D
    after = int(_rule1(X[A], X[B], b).sum())
    # rule 1 alone, every pair a < b of two robots
    reach = 2 * b.rho + 2 * b.s * b.R + 1e-9
    alone = 0
    tree = cKDTree(X)
    for c0 in range(0, D, 4_000):
        r = cKDTree(-X[c0 : c0 + 4_000]).sparse_distance_matrix(tree, reach, output_type="ndarray")
        A, B = r["i"].astype(np.int64) + c0, r["j"].astype(np.int64)
        keep = (A < B) & (owner[A] != owner[B])
        alone += int(_rule1(X[A[keep]], X[B[keep]], b).sum())
    return 2 * pairs.shape[0] / D, 2 * after / D, 2 * alone / D, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000, 10000])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pair-join", action="store_true")
    args = ap.parse_args()
    print(
        f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()},"
        f" numpy {np.__version__}; seed {args.seed}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    stages = ["rule 1", "coarse cells", "fine cells", "rule 2", "settled pairs"]
    steps = ["rule 1 and cells", "rule 2", "triangles"]
    print()
    print(
        "| N | detections per robot | "
        + " | ".join(f"{s}, per detection" for s in stages)
        + " | "
        + " | ".join(f"{s}, ms per robot" for s in steps)
        + " | all, ms per robot |"
    )
    print("|---" * (3 + len(stages) + len(steps)) + "|")
    joins = []
    for n in args.sizes:
        X, owner = _detections(n, args.seed)
        D = X.shape[0]
        t0 = time.perf_counter()
        found = sound_pairs(X, owner, n, NOISE, DEFAULT_SENSING_RANGE, workers=2)
        total = time.perf_counter() - t0
        per = [2 * found.counts[s] / D for s in stages]
        ms = [1000 * found.seconds[s] / n for s in steps]
        print(
            f"| {n:,} | {D / n:.2f} | "
            + " | ".join(f"{v:,.2f}" for v in per)
            + " | "
            + " | ".join(f"{v:.3f}" for v in ms)
            + f" | {1000 * total / n:.3f} |",
            flush=True,
        )
        if args.pair_join:
            joins.append((n, *_pair_join(X, owner, n)))
    if joins:
        print()
        print(
            "| N | two-detection join, per detection | ... after the exact rule 1 |"
            " rule 1 alone, per detection | join s |"
        )
        print("|---|---|---|---|---|")
        for n, box, after, alone, s in joins:
            print(f"| {n:,} | {box:,.1f} | {after:,.1f} | {alone:,.1f} | {s:.1f} |")


if __name__ == "__main__":
    main()
