"""How the sound identification's work per robot grows with the fleet (issue 17), stage by stage.

For each size: one fleet (``random_fleet(n, rng=seed)``, the paper-simulation profile), the
paper's noise drawn uniformly (seed ``n + seed``), and ``sound_pairs`` (the first pass of
identification "sound", two workers) run on it. Printed per size: detections per robot, then
the candidate pairs each stage leaves per detection (each pair counted for both its detections:
the first cut (rule 1's box and the fine cells one way, as bit sets), rule 1, the coarse and the
fine cell tests, the exact rule 2, and the pairs settled, each of what the stage before left:
"rule 1" is what rule 1 leaves of the first cut's pairs), and the milliseconds per robot each
stage takes. ``--pair-join`` also counts rule 1 alone (every pair it leaves, without the cut).

Rule 2 tests two robots' reports against each other: each one's view, both ways, of every
neighbour the other surely sees (each neighbour alone, with the compasses' worst case; not one
compass for all, nor each neighbour matched once, which a sharper pair test could add). The last
column is the wrong candidates it leaves (all but the true partner) per detection, divided by N:
a rate that stays put as N grows means their number grows in proportion to the fleet.

``--pair-join`` also measures a join on two detections at once: every ordered pair (b, f) of one
robot's detections as a 4D point (X_b, X_f), looked up for each detection a of robot i that has a
neighbour e the seen robot surely sees (the farthest such e), in the box of rule 1's tolerance
around -X_a and of rule 2's around X_e - X_a (both bounds' largest values). For a detection with
such an e this is a necessary condition of its true pair, like rule 1. The table shows the pairs
a < b of two robots per detection that rule 1 leaves, and those of them the join keeps from both
sides (dropped only when a side with a query did not find the other) and from a's side only.

Usage: python bench/localize_growth.py [--sizes 1000 3000 10000] [--seed 0] [--pair-join]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from scipy.spatial import cKDTree

from fleetform.localize import (
    DEFAULT_SENSING_RANGE,
    NoiseBounds,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
)
from fleetform.localize._sound import _Bounds, _ragged, _rule1, _starts, sound_pairs

NOISE = NoiseBounds(position_noise=0.2, orientation_noise_deg=1.0)


def _detections(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first search's detections by observer, their owners, and the true pairs a < b."""
    p = random_fleet(n, rng=seed)
    reports = sorted(
        simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=n + seed),
        key=lambda r: r.id,
    )
    counts = np.array([r.count for r in reports], dtype=np.int64)
    owner = np.repeat(np.arange(n, dtype=np.int64), counts)
    X = np.concatenate([r.neighbors for r in reports if r.count]).astype(np.float64)
    truth = neighbours_in_range(p, DEFAULT_SENSING_RANGE)  # in the reports' order
    start = np.concatenate([[0], np.cumsum(counts)])
    true_pairs = [
        (start[i] + slot, start[k] + list(truth[k]).index(i))
        for i, seen in enumerate(truth)
        for slot, k in enumerate(seen)
        if i < k
    ]
    return X, owner, np.array(true_pairs, dtype=np.int64).reshape(-1, 2)


def _pair_join(
    X: np.ndarray, owner: np.ndarray, n: int, true_pairs: np.ndarray
) -> tuple[float, float, float, int, float]:
    """Pairs a < b of two robots per detection: rule 1 alone; rule 1 and the 4D box join from
    both sides (a pair is kept unless a side with a query did not find the other); the same
    from a's side only; the true pairs the join drops (0: it is a necessary condition); and the
    join's seconds."""
    R = DEFAULT_SENSING_RANGE
    b = _Bounds(NOISE, R)
    start = _starts(owner, n)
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
    queried = np.zeros(D, dtype=bool)
    queried[qa] = True
    found = cKDTree(np.column_stack([-X[qa], qu * scale])).sparse_distance_matrix(
        index, t1 + 1e-9, p=np.inf, output_type="ndarray"
    )
    A, B = qa[found["i"]], bb[found["j"]]
    keep = owner[A] != owner[B]
    hits = np.unique(A[keep] * D + B[keep])  # (queried detection, detection it found)
    del found, A, B, keep
    seconds = time.perf_counter() - t0

    def was_found(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        want = x * D + y
        pos = np.minimum(np.searchsorted(hits, want), max(hits.shape[0] - 1, 0))
        out: np.ndarray = hits[pos] == want if hits.shape[0] else np.zeros(x.shape, dtype=bool)
        return out

    # rule 1, every pair a < b of two robots, and which of them the join keeps
    reach = 2 * b.rho + 2 * b.s * b.R + 1e-9
    alone = both = one_side = 0
    tree = cKDTree(X)
    for c0 in range(0, D, 4_000):
        r = cKDTree(-X[c0 : c0 + 4_000]).sparse_distance_matrix(tree, reach, output_type="ndarray")
        A, B = r["i"].astype(np.int64) + c0, r["j"].astype(np.int64)
        keep = (A < B) & (owner[A] != owner[B])
        A, B = A[keep], B[keep]
        keep = _rule1(X[A], X[B], b)
        A, B = A[keep], B[keep]
        alone += A.shape[0]
        side_a = ~queried[A] | was_found(A, B)
        one_side += int(side_a.sum())
        both += int((side_a & (~queried[B] | was_found(B, A))).sum())
    ta, tb = true_pairs[:, 0], true_pairs[:, 1]
    lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
    kept = (~queried[lo] | was_found(lo, hi)) & (~queried[hi] | was_found(hi, lo))
    dropped = int((~kept).sum())
    return 2 * alone / D, 2 * both / D, 2 * one_side / D, dropped, seconds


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
    stages = ["first cut", "rule 1", "coarse cells", "fine cells", "rule 2", "settled pairs"]
    steps = ["rule 1 and cells", "rule 2", "triangles"]
    print()
    print(
        "| N | detections per robot | "
        + " | ".join(f"{s}, per detection" for s in stages)
        + " | "
        + " | ".join(f"{s}, ms per robot" for s in steps)
        + " | all, ms per robot | wrong after rule 2, per detection / N |"
    )
    print("|---" * (4 + len(stages) + len(steps)) + "|")
    joins = []
    for n in args.sizes:
        X, owner, true_pairs = _detections(n, args.seed)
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
            + f" | {1000 * total / n:.3f} | {(per[stages.index('rule 2')] - 1.0) / n:.5f} |",
            flush=True,
        )
        if args.pair_join:
            joins.append((n, *_pair_join(X, owner, n, true_pairs)))
    if joins:
        print()
        print(
            "| N | rule 1 alone, per detection | rule 1 and the two-detection join, both sides |"
            " kept | ... a's side only | true pairs dropped | join s |"
        )
        print("|---|---|---|---|---|---|---|")
        for n, alone, both, one, dropped, s in joins:
            print(
                f"| {n:,} | {alone:,.1f} | {both:,.1f} | {both / alone:.2f} | {one:,.1f} |"
                f" {dropped} | {s:.1f} |"
            )


if __name__ == "__main__":
    main()
