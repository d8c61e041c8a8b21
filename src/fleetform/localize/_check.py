"""Neighbour-check: who is who (Section 4.1.2, Eq. (9), Algorithm 2 and its re-check pass).

All robots' detections are stacked into one array ``X`` (D, 2), metres, each in its observer's
fixed frame (all fixed frames are parallel), with ``owner`` (D,) the observer's index. If robot i
saw robot k (detection a) and k saw i (detection b), then ``X[a] + X[b]`` is about zero (Fig. 11);
Eq. (9) accepts the pair when ``|e_x| < eps``, ``|e_y| < eps`` and ``|e| < eps``, with
``e = X[a] + X[b]``.

Two readings are implemented:

* ``paper_check`` -- Algorithm 2 and the re-check pass. Each detection takes the detection of
  another robot with the minimum error meeting Eq. (9); a pair is kept when both detections took
  each other (Algorithm 2 writes the id on both sides; the re-check pass deletes the pairs whose two
  sides no longer agree or no longer meet Eq. 9). Read literally, Algorithm 2's result depends on
  the order of its loops, because a later match overwrites an earlier one; this mutual reading does
  not. ``paper_check_loops`` is the straightforward four nested loops, for tests; ``paper_check``
  finds the same pairs through a k-d tree (scipy's cKDTree) in O(D log D).
* ``consistent_check`` -- beyond the paper. Eq. (9) alone is ambiguous as soon as a fleet has more
  than a few robots: with position errors of 0.1 d_e, two different robot pairs often have relative
  positions within epsilon of each other (a near-parallelogram), and the minimum error is then the
  wrong one. Every Eq. (9) candidate is scored by how well the two robots' neighbourhoods agree when
  superposed (common neighbours seen by both count for, neighbours that one should see in the
  other's view but does not count against), and the pairs are chosen as a one-to-one matching that
  pairs as many detections as possible, then with the best scores.

Both return pairs of detection indices ``(a, b)`` with ``a < b``; a robot pair is matched at most
once (a second pair of the same two robots is ambiguous and left out).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fleetform._arrays import unique_ints

__all__ = [
    "candidate_edges",
    "consistent_check",
    "edges_from",
    "eq9_candidates",
    "eq9_errors",
    "paper_check",
    "paper_check_loops",
    "paper_pairs",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Candidates looked at per detection; enough for spaced fleets (a few fall within epsilon), and it
# keeps the cost linear for fleets of thousands.
_K_CANDIDATES = 8


def eq9_errors(xa: FloatArray, xb: FloatArray) -> FloatArray:
    """Eq. (9) distance error ``|x_a + x_b|`` for rows of (M, 2) relative positions, metres."""
    s = xa + xb
    return np.asarray(np.hypot(s[..., 0], s[..., 1]), dtype=np.float64)


def _meets_eq9(xa: FloatArray, xb: FloatArray, epsilon: float) -> bool:
    ex = xa[0] + xb[0]
    ey = xa[1] + xb[1]
    ed = float(np.hypot(ex, ey))
    return abs(ex) < epsilon and abs(ey) < epsilon and ed < epsilon


def _unique_robot_pairs(pairs: IntArray, owner: IntArray) -> IntArray:
    """Drop every pair whose two robots are paired more than once (ambiguous)."""
    if pairs.shape[0] == 0:
        return pairs
    ri = owner[pairs[:, 0]]
    rk = owner[pairs[:, 1]]
    lo = np.minimum(ri, rk)
    hi = np.maximum(ri, rk)
    key = lo * (int(owner.max()) + 1) + hi
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    keep = counts[inverse] == 1
    out = pairs[keep]
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def paper_check_loops(X: FloatArray, owner: IntArray, epsilon: float) -> IntArray:
    """Algorithm 2 and the re-check pass as the paper writes them: four nested loops, O(D^2).

    Reference implementation for tests; use ``paper_check``. ``X`` (D, 2) detections (metres, fixed
    frames), ``owner`` (D,) observer index of each detection, grouped by observer. Returns (P, 2)
    detection index pairs ``a < b``.
    """
    robots = sorted({int(o) for o in owner})
    members = {r: [int(a) for a in np.flatnonzero(owner == r)] for r in robots}
    choice: dict[int, int] = {}
    for i in robots:  # for i in all the NAOs
        for j in members[i]:  # for j in all the neighbours of NAO-i
            best_err = np.inf
            best_n = -1
            for k in robots:  # for k in all the NAOs
                if k == i:
                    continue
                for n in members[k]:  # for n in neighbours of NAO-k
                    if _meets_eq9(X[j], X[n], epsilon):
                        err = float(np.hypot(X[j, 0] + X[n, 0], X[j, 1] + X[n, 1]))
                        if err < best_err:  # the minimum error wins
                            best_err = err
                            best_n = n
            if best_n >= 0:
                choice[j] = best_n
    # Re-check pass: keep the pairs whose two sides agree and still meet Eq. (9).
    pairs = [
        (a, b)
        for a, b in choice.items()
        if a < b and choice.get(b) == a and _meets_eq9(X[a], X[b], epsilon)
    ]
    arr = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
    return _unique_robot_pairs(arr, np.asarray(owner, dtype=np.int64))


def eq9_candidates(X: FloatArray, owner: IntArray, epsilon: float) -> tuple[IntArray, FloatArray]:
    """Eq. (9) candidates of every detection among other robots' detections.

    Returns ``cand`` (D, K) detection indices (-1 where none) sorted by (error, index) and ``err``
    (D, K) their Eq. (9) errors (inf where none). Each row holds the K nearest candidates; rows
    whose K nearest were all the robot's own detections are completed by a ball query.
    """
    n_det = X.shape[0]
    k = min(_K_CANDIDATES, n_det)
    tree = cKDTree(X)
    # A hair above epsilon, then the exact strict test of Eq. (9) below, as the loops do it.
    _, idx = tree.query(-X, k=k, distance_upper_bound=epsilon * (1.0 + 1e-9) + 1e-12)
    idx = np.asarray(idx, dtype=np.int64).reshape(n_det, k)
    valid = idx < n_det
    full_own = valid.all(axis=1) & (owner[np.where(valid, idx, 0)] == owner[:, None]).all(axis=1)
    rows: list[list[int]] = [[] for _ in range(n_det)]
    for r in np.flatnonzero(full_own):
        rows[r] = [int(b) for b in tree.query_ball_point(-X[r], epsilon * (1.0 + 1e-9) + 1e-12)]
    width = max([k] + [len(r) for r in rows])
    cand = np.full((n_det, width), -1, dtype=np.int64)
    cand[:, :k] = np.where(valid, idx, -1)
    for r in np.flatnonzero(full_own):
        cand[r, : len(rows[r])] = rows[r]
    ok = cand >= 0
    safe = np.where(ok, cand, 0)
    ok &= owner[safe] != owner[:, None]
    s = X[:, None, :] + X[safe]
    ok &= (np.abs(s[..., 0]) < epsilon) & (np.abs(s[..., 1]) < epsilon)
    err = np.hypot(s[..., 0], s[..., 1])
    ok &= err < epsilon
    err = np.where(ok, err, np.inf)
    cand = np.where(ok, cand, -1)
    # Sort each row by (error, index) so ties go to the lowest index, like the loops.
    order = np.lexsort((np.where(ok, cand, np.iinfo(np.int64).max), err), axis=1)
    cand = np.take_along_axis(cand, order, axis=1)
    err = np.take_along_axis(err, order, axis=1)
    return cand, err


def paper_check(X: FloatArray, owner: IntArray, epsilon: float) -> IntArray:
    """Algorithm 2 and the re-check pass (mutual minimum-error pairs) through a k-d tree.

    Parameters
    ----------
    X : (D, 2) array, metres
        Every detection, in its observer's fixed frame, grouped by observer.
    owner : (D,) int array
        Observer index of each detection.
    epsilon : float, metres
        Eq. (9) threshold.

    Returns
    -------
    (P, 2) int array of detection index pairs ``a < b``, sorted; the same as ``paper_check_loops``.
    """
    X = np.asarray(X, dtype=np.float64).reshape(-1, 2)
    owner = np.asarray(owner, dtype=np.int64)
    if X.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    cand, _ = eq9_candidates(X, owner, epsilon)
    return paper_pairs(cand, owner)


def paper_pairs(cand: IntArray, owner: IntArray) -> IntArray:
    """Mutual minimum-error pairs from ``eq9_candidates``' output (see ``paper_check``)."""
    if cand.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    best = cand[:, 0]
    a = np.flatnonzero(best >= 0)
    b = best[a]
    mutual = (best[b] == a) & (a < b)
    pairs = np.column_stack([a[mutual], b[mutual]]).astype(np.int64)
    return _unique_robot_pairs(pairs, owner)


def _neighbourhood_scores(
    X: FloatArray,
    owner: IntArray,
    ea: IntArray,
    eb: IntArray,
    tol: float,
    sensing_range: float | None,
) -> IntArray:
    """Score candidate pairs (ea[m], eb[m]) by how well the two neighbourhoods agree.

    Robot i = owner[a] sees robot k = owner[b] at v = (X[a] - X[b]) / 2. Shifting k's other
    detections by v puts them in i's fixed frame; each that lands within ``tol`` of one of i's other
    detections is a common neighbour (+1). A detection of either robot that lands inside the other's
    sensing range (by a margin ``tol``) and matches nothing there counts -1.
    """
    n_rob = int(owner.max()) + 1
    starts = np.searchsorted(owner, np.arange(n_rob + 1))
    counts = np.diff(starts)
    width = int(counts.max())
    cloud = np.full((n_rob, width, 2), np.nan)
    slot = np.arange(X.shape[0]) - starts[owner]
    cloud[owner, slot] = X
    scores = np.zeros(ea.shape[0], dtype=np.int64)
    if width <= 1:
        return scores
    reach = np.inf if sensing_range is None else sensing_range - tol
    chunk = max(1, 200_000 // (width * width))
    for lo in range(0, ea.shape[0], chunk):
        a = ea[lo : lo + chunk]
        b = eb[lo : lo + chunk]
        i = owner[a]
        k = owner[b]
        v = 0.5 * (X[a] - X[b])
        ci = cloud[i].copy()  # (E, W, 2) i's detections, fixed-i
        ck = cloud[k] + v[:, None, :]  # k's detections moved into fixed-i
        rows = np.arange(a.shape[0])
        ci[rows, slot[a]] = np.nan  # the pair itself is not evidence
        ck[rows, slot[b]] = np.nan
        valid_i = ~np.isnan(ci[..., 0])
        valid_k = ~np.isnan(ck[..., 0])
        diff = ck[:, :, None, :] - ci[:, None, :, :]
        with np.errstate(invalid="ignore"):
            close = np.hypot(diff[..., 0], diff[..., 1]) < tol  # (E, Wk, Wi)
        matched_k = close.any(axis=2) & valid_k
        matched_i = close.any(axis=1) & valid_i
        with np.errstate(invalid="ignore"):
            k_in_i = np.hypot(ck[..., 0], ck[..., 1]) < reach
            i_in_k = np.hypot(ci[..., 0] - v[:, None, 0], ci[..., 1] - v[:, None, 1]) < reach
        missed = (valid_k & ~matched_k & k_in_i).sum(axis=1) + (valid_i & ~matched_i & i_in_k).sum(
            axis=1
        )
        scores[lo : lo + chunk] = matched_k.sum(axis=1) - missed
    return scores


def candidate_edges(X: FloatArray, owner: IntArray, epsilon: float) -> IntArray:
    """Every Eq. (9) candidate pair of detections ``(a, b)``, ``a < b`` (K nearest each)."""
    X = np.asarray(X, dtype=np.float64).reshape(-1, 2)
    owner = np.asarray(owner, dtype=np.int64)
    n_det = X.shape[0]
    if n_det < 2:
        return np.zeros((0, 2), dtype=np.int64)
    cand, _ = eq9_candidates(X, owner, epsilon)
    return edges_from(cand)


def edges_from(cand: IntArray) -> IntArray:
    """Unique candidate pairs ``(a, b)``, ``a < b``, from ``eq9_candidates``' output."""
    n_det = cand.shape[0]
    rows, cols = np.nonzero(cand >= 0)
    ea = rows.astype(np.int64)
    eb = cand[rows, cols]
    lo, hi = np.minimum(ea, eb), np.maximum(ea, eb)
    key = unique_ints(lo * n_det + hi)
    return np.column_stack([key // n_det, key % n_det]).astype(np.int64).reshape(-1, 2)


def consistent_check(
    X: FloatArray,
    owner: IntArray,
    epsilon: float,
    *,
    sensing_range: float | None = None,
    candidates: tuple[IntArray, FloatArray] | None = None,
) -> IntArray:
    """Neighbour-check made robust by neighbourhood consistency and one-to-one matching.

    Parameters
    ----------
    X : (D, 2) array, metres
        Every detection, in its observer's fixed frame, grouped by observer (``owner`` sorted).
    owner : (D,) int array
        Observer index of each detection, sorted.
    epsilon : float, metres
        Eq. (9) threshold; also the tolerance for two detections of one common neighbour to agree.
    sensing_range : float or None, metres
        Range within which a robot sees every other robot; detections that should have been seen and
        were not count against a candidate. None: no such evidence.

    Returns
    -------
    (P, 2) int array of detection index pairs ``a < b``, sorted.
    """
    X = np.asarray(X, dtype=np.float64).reshape(-1, 2)
    owner = np.asarray(owner, dtype=np.int64)
    n_det = X.shape[0]
    if n_det < 2:
        return np.zeros((0, 2), dtype=np.int64)
    cand, err = eq9_candidates(X, owner, epsilon) if candidates is None else candidates
    rows, cols = np.nonzero(cand >= 0)
    ea = rows.astype(np.int64)
    eb = cand[rows, cols]
    ee = err[rows, cols]
    keep = ea < eb
    # An edge found from one side only (beyond the other's K nearest) is still a candidate.
    ea, eb = np.where(keep, ea, eb), np.where(keep, eb, ea)
    key = ea * n_det + eb
    _, first = np.unique(key, return_index=True)
    ea, eb, ee = ea[first], eb[first], ee[first]
    if ea.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # Only edges that compete with another need a score.
    deg = np.bincount(ea, minlength=n_det) + np.bincount(eb, minlength=n_det)
    contested = (deg[ea] > 1) | (deg[eb] > 1)
    score = np.zeros(ea.shape[0], dtype=np.int64)
    if contested.any():
        score[contested] = _neighbourhood_scores(
            X, owner, ea[contested], eb[contested], epsilon, sensing_range
        )
    return _match(ea, eb, score, ee, owner, n_det)


def _match(
    ea: IntArray, eb: IntArray, score: IntArray, ee: FloatArray, owner: IntArray, n_det: int
) -> IntArray:
    """One-to-one matching of detections: greedy by (score, error), then augmenting paths.

    Maximises first the number of matched detections (a true pair left out leaves two detections
    unmatched, a false pair usually strands two others), then prefers high scores and low errors.
    """
    order = np.lexsort((eb, ea, ee, -score))
    A = ea[order].tolist()
    B = eb[order].tolist()
    own = owner.tolist()
    n_edges = len(A)
    mate = [-1] * n_det
    mate_edge = [-1] * n_det
    robot_pairs: set[tuple[int, int]] = set()
    rps = [
        (own[a], own[b]) if own[a] < own[b] else (own[b], own[a]) for a, b in zip(A, B, strict=True)
    ]

    def add(e: int) -> None:
        a, b = A[e], B[e]
        mate[a], mate[b] = b, a
        mate_edge[a] = mate_edge[b] = e
        robot_pairs.add(rps[e])

    def remove(e: int) -> None:
        a, b = A[e], B[e]
        mate[a] = mate[b] = -1
        mate_edge[a] = mate_edge[b] = -1
        robot_pairs.discard(rps[e])

    for e in range(n_edges):
        if mate[A[e]] < 0 and mate[B[e]] < 0 and rps[e] not in robot_pairs:
            add(e)

    # Augmenting paths: a free detection u whose candidate w is taken (by x) gets w when x can move
    # to another free candidate y (a path u-w=x-y: one more pair).
    incident: list[list[int]] = [[] for _ in range(n_det)]
    for e in range(n_edges):
        incident[A[e]].append(e)
        incident[B[e]].append(e)

    def other(e: int, u: int) -> int:
        return B[e] if A[e] == u else A[e]

    improved = True
    rounds = 0
    while improved and rounds < 10:
        improved = False
        rounds += 1
        for u in range(n_det):
            if mate[u] >= 0 or not incident[u]:
                continue
            done = False
            for e1 in incident[u]:
                w = other(e1, u)
                if mate[w] < 0:
                    if rps[e1] not in robot_pairs:
                        add(e1)
                        done = True
                        break
                    continue
                e_wx = mate_edge[w]
                x = mate[w]
                remove(e_wx)
                if rps[e1] in robot_pairs:
                    add(e_wx)
                    continue
                add(e1)
                for e2 in incident[x]:
                    y = other(e2, x)
                    if mate[y] < 0 and y != u and rps[e2] not in robot_pairs:
                        add(e2)
                        done = True
                        break
                if done:
                    break
                remove(e1)
                add(e_wx)
            if done:
                improved = True
    me = np.array(mate_edge, dtype=np.int64)
    sel = np.unique(me[me >= 0])
    pairs = np.column_stack([ea[order][sel], eb[order][sel]]).astype(np.int64).reshape(-1, 2)
    pairs = np.sort(pairs, axis=1)
    if pairs.shape[0]:
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs
