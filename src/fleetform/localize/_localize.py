"""From the fleet's reports to one common frame (Section 4.1): who is who, and where everyone is."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from fleetform.errors import DisconnectedFleetError, InputError
from fleetform.localize._check import candidate_edges, consistent_check, paper_check
from fleetform.localize._frame import chain_positions, lsq_positions
from fleetform.localize._report import DEFAULT_SENSING_RANGE, Report, parse_reports

__all__ = [
    "DEFAULT_EPSILON",
    "IDENTIFICATIONS",
    "METHODS",
    "Localization",
    "localize",
    "positions_to_json",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Eq. (9) threshold, metres, for the planner's scale (d_e = 2.0 m) and the paper's noise: a true
#: pair's error is at most 2 * 0.1 d_e = 0.4 m from the position errors plus 2 * 3.625 m * 2 sin(0.5
#: deg) = 0.13 m from +-1 degree compass errors at the full sensing range, so 0.53 m; 0.6 m keeps
#: every true pair.
DEFAULT_EPSILON = 0.6
METHODS = ("lsq", "chain")
IDENTIFICATIONS = ("consistent", "paper")

#: How a detection was identified (``Localization.identified_by``).
BY_PAIR = "neighbor-check"
BY_PREDICTION = "predicted"
NOT_IDENTIFIED = "none"
# Map check: pairs left out one by one before the rest that do not fit go at once.
_MAX_SINGLE_DROPS = 50
# Swap search: rounds, and worst-fitting pairs looked at per round.
_MAX_SWAP_ROUNDS = 10
_MAX_SWAP_PAIRS = 6


@dataclass(frozen=True, slots=True)
class Localization:
    """The result of ``localize``: identities of the detections and the common frame.

    Attributes
    ----------
    ids : (N,) int array
        Robot ids in increasing order; rows of ``positions`` follow it.
    common_frame_robot : int
        Id of the robot whose fixed frame is the common frame (most identified neighbours, ties to
        the lowest id; Section 4.1.3); it sits at the origin.
    neighbor_ids : tuple of tuples of int
        For each robot (``ids`` order), for each neighbour in its report's order, the id of the
        robot that neighbour is, or -1 if unidentified.
    identified_by : tuple of tuples of str
        Same layout: ``"neighbor-check"`` (a two-sided neighbour pair, Eq. 9), ``"predicted"`` (seen
        from one side only, identified afterwards as the only robot near its predicted position) or
        ``"none"``.
    pairs : (P, 2) int array
        Identified neighbour pairs as robot ids ``(i, k)``, ``i < k``, sorted.
    unidentified : tuple of (robot id, neighbour index)
        Detections left unidentified (ambiguous or matching no robot); never guessed.
    must_search : tuple of int
        Robots that must search for neighbours again (the paper's step (2)): those without any
        identified neighbour, and those outside the common frame robot's piece of the pair graph.
    components : tuple of tuples of int
        Robot ids of each connected piece of the pair graph, largest first.
    method, identification : str
        The common-frame method (``"lsq"`` or ``"chain"``) and neighbour-check used.
    epsilon : float
        Eq. (9) threshold used, metres.
    """

    ids: IntArray
    common_frame_robot: int
    neighbor_ids: tuple[tuple[int, ...], ...]
    identified_by: tuple[tuple[str, ...], ...]
    pairs: IntArray
    unidentified: tuple[tuple[int, int], ...]
    must_search: tuple[int, ...]
    components: tuple[tuple[int, ...], ...]
    method: str
    identification: str
    epsilon: float
    _positions: FloatArray = field(repr=False)

    @property
    def ready(self) -> bool:
        """True when every robot has an identified neighbour and the pair graph is in one piece."""
        return not self.must_search and len(self.components) == 1

    @property
    def positions(self) -> FloatArray:
        """(N, 2) array, metres, common frame; rows in ``ids`` order.

        Raises
        ------
        fleetform.errors.DisconnectedFleetError
            If the fleet is not ready; it names the pieces and who must search again.
        """
        if not self.ready:
            pieces = "; ".join("{" + ", ".join(str(i) for i in c) + "}" for c in self.components)
            lonely = [c[0] for c in self.components if len(c) == 1]
            what = (
                f"robot(s) {', '.join(map(str, lonely))} have no identified neighbour; "
                if lonely
                else ""
            )
            raise DisconnectedFleetError(
                f"the fleet is not connected: {what}pair graph in {len(self.components)} pieces "
                f"{pieces}; robots {', '.join(map(str, self.must_search))} must search again",
                components=[list(c) for c in self.components],
                must_search=list(self.must_search),
            )
        return self._positions.copy()

    def partial_positions(self) -> FloatArray:
        """(N, 2) positions of the common frame robot's piece, NaN for everyone else, metres."""
        return self._positions.copy()

    @property
    def one_sided(self) -> tuple[tuple[int, int, int], ...]:
        """Detections identified from predicted positions: (robot id, neighbour index, id seen)."""
        out = []
        for r, (ids, how) in enumerate(zip(self.neighbor_ids, self.identified_by, strict=True)):
            for j, (k, h) in enumerate(zip(ids, how, strict=True)):
                if h == BY_PREDICTION:
                    out.append((int(self.ids[r]), j, k))
        return tuple(out)


def _as_reports(reports: Sequence[Report] | Sequence[dict[str, Any]]) -> list[Report]:
    items = list(reports)
    if not items:
        raise InputError("reports: the list is empty, at least one report is needed")
    if all(isinstance(r, Report) for r in items):
        out = [r for r in items if isinstance(r, Report)]
        seen: set[int] = set()
        for r in out:
            if r.id in seen:
                raise InputError(f"reports: robot id {r.id} appears twice")
            seen.add(r.id)
            if not np.isfinite(r.neighbors).all():
                raise InputError(f"report of robot {r.id}: field 'neighbors': not finite")
        return out
    return parse_reports(items, sensing_range=None)


def localize(
    reports: Sequence[Report] | Sequence[dict[str, Any]],
    *,
    epsilon: float = DEFAULT_EPSILON,
    method: str = "lsq",
    identification: str = "consistent",
    sensing_range: float | None = DEFAULT_SENSING_RANGE,
) -> Localization:
    """Identify every robot's neighbours and build the common frame (Section 4.1).

    Every robot runs this on the same messages and gets the same answer: the result does not depend
    on the order of the reports nor of the neighbours inside a report.

    Parameters
    ----------
    reports : sequence of Report (or of the paper's JSON dicts)
        One per robot; neighbours in metres, each in its robot's fixed frame.
    epsilon : float, metres
        Eq. (9) threshold (default for the planner's scale and the paper's noise).
    method : {"lsq", "chain"}
        ``"chain"``: the paper's breadth-first translation along neighbour pairs, Eq. (10).
        ``"lsq"``: linear least squares over every measurement of the pair graph.
    identification : {"consistent", "paper"}
        ``"paper"``: Algorithm 2 and its re-check pass (mutual minimum Eq. 9 error).
        ``"consistent"``: Eq. (9) candidates checked against the two robots' neighbourhoods and
        chosen by one-to-one matching (beyond the paper; far fewer wrong identities).
    sensing_range : float or None, metres
        Range within which robots see each other; used by ``"consistent"`` as evidence (a robot
        should see what is within its range). None: not used.

    Returns
    -------
    Localization

    Raises
    ------
    fleetform.errors.InputError
        No reports, a robot id twice, a malformed report, bad parameters, or a fleet of two or more
        robots where nobody saw anybody.
    """
    if not (isinstance(epsilon, int | float) and math.isfinite(epsilon) and epsilon > 0):
        raise InputError(f"epsilon: must be a positive number of metres, got {epsilon}")
    if method not in METHODS:
        raise InputError(f"method: must be one of {', '.join(METHODS)}, got {method!r}")
    if identification not in IDENTIFICATIONS:
        raise InputError(
            f"identification: must be one of {', '.join(IDENTIFICATIONS)}, got {identification!r}"
        )
    items = sorted(_as_reports(reports), key=lambda r: r.id)
    n = len(items)
    ids = np.array([r.id for r in items], dtype=np.int64)
    counts = np.array([r.count for r in items], dtype=np.int64)
    if n >= 2 and counts.sum() == 0:
        raise InputError(f"reports: nobody saw anybody ({n} robots, no neighbour in any report)")

    # Canonical order: robots by id, each robot's neighbours by (x, y); `orig` maps back.
    owner = np.repeat(np.arange(n, dtype=np.int64), counts)
    orig = np.zeros(owner.shape[0], dtype=np.int64)
    X = np.zeros((owner.shape[0], 2))
    pos_in = 0
    for r in items:
        nb = r.neighbors
        order = np.lexsort((nb[:, 1], nb[:, 0])) if r.count else np.zeros(0, dtype=np.int64)
        X[pos_in : pos_in + r.count] = nb[order]
        orig[pos_in : pos_in + r.count] = order
        pos_in += r.count

    if identification == "paper":
        det_pairs = paper_check(X, owner, epsilon)
    else:
        det_pairs = consistent_check(X, owner, epsilon, sensing_range=sensing_range)
        det_pairs = _refine(X, owner, n, det_pairs, epsilon)
        edges = candidate_edges(X, owner, epsilon)
        det_pairs = _swap_search(X, owner, n, det_pairs, edges, epsilon)

    n_det = X.shape[0]
    ident = np.full(n_det, -1, dtype=np.int64)
    how = np.zeros(n_det, dtype=np.int8)  # 0 none, 1 pair, 2 predicted
    a, b = det_pairs[:, 0], det_pairs[:, 1]
    ident[a], ident[b] = owner[b], owner[a]
    how[a] = how[b] = 1

    ri, rk = owner[a], owner[b]
    lo, hi = np.minimum(ri, rk), np.maximum(ri, rk)
    n_neigh = np.bincount(np.concatenate([lo, hi]), minlength=n)
    graph = coo_matrix((np.ones(lo.shape[0]), (lo, hi)), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    members = [np.flatnonzero(label == c) for c in range(n_comp)]
    members.sort(key=lambda m: (-m.shape[0], int(m[0])))

    solve = lsq_positions if method == "lsq" else chain_positions
    src = np.concatenate([ri, rk])
    dst = np.concatenate([rk, ri])
    meas = np.concatenate([X[a], X[b]]).reshape(-1, 2)
    # Eq. (10) roots: in every piece the robot with the most identified neighbours, lowest id.
    roots = [int(m[np.argmax(n_neigh[m])]) for m in members]
    root = int(np.argmax(n_neigh))
    pos = np.full((n, 2), np.nan)
    for m, r0 in zip(members, roots, strict=True):
        p, reached = solve(n, src, dst, meas, r0)
        pos[m] = p[m] - p[r0]

    # One-sided detections: identified as the only robot near the predicted position.
    free = np.flatnonzero(how == 0)
    if free.shape[0] and n >= 2:
        tree = cKDTree(pos)
        q = pos[owner[free]] + X[free]
        kq = min(3, n)
        dist, idx = tree.query(q, k=kq)
        dist = np.asarray(dist).reshape(free.shape[0], kq)
        idx = np.asarray(idx).reshape(free.shape[0], kq)
        taken = {(int(owner[x]), int(ident[x])) for x in np.flatnonzero(how == 1)}
        proposals: dict[tuple[int, int], list[int]] = {}
        for row, det in enumerate(free):
            i = int(owner[det])
            cands = [
                (float(dd), int(k))
                for dd, k in zip(dist[row], idx[row], strict=True)
                if k != i and k < n and label[k] == label[i]
            ]
            if not cands or cands[0][0] >= epsilon:
                continue
            if len(cands) > 1 and cands[1][0] < epsilon:
                continue  # two robots fit: ambiguous
            k = cands[0][1]
            if (i, k) in taken:
                continue
            proposals.setdefault((i, k), []).append(int(det))
        for (_, k), dets in proposals.items():
            if len(dets) == 1:
                ident[dets[0]] = k
                how[dets[0]] = 2
        if method == "lsq" and (how == 2).any():
            extra = np.flatnonzero(how == 2)
            src2 = np.concatenate([src, owner[extra]])
            dst2 = np.concatenate([dst, ident[extra]])
            meas2 = np.concatenate([meas, X[extra]]).reshape(-1, 2)
            for m, r0 in zip(members, roots, strict=True):
                p, _ = lsq_positions(n, src2, dst2, meas2, r0)
                pos[m] = p[m] - p[r0]

    root_piece = members[[int(root) in set(m.tolist()) for m in members].index(True)]
    pos_common = np.full((n, 2), np.nan)
    pos_common[root_piece] = pos[root_piece] - pos[root]

    # Back to each report's own neighbour order.
    neighbor_ids: list[tuple[int, ...]] = []
    identified_by: list[tuple[str, ...]] = []
    unidentified: list[tuple[int, int]] = []
    labels = (NOT_IDENTIFIED, BY_PAIR, BY_PREDICTION)
    start = 0
    for r_idx, r in enumerate(items):
        seg = slice(start, start + r.count)
        nid = np.full(r.count, -1, dtype=np.int64)
        nhow = np.zeros(r.count, dtype=np.int8)
        nid[orig[seg]] = np.where(ident[seg] >= 0, ids[np.maximum(ident[seg], 0)], -1)
        nhow[orig[seg]] = how[seg]
        neighbor_ids.append(tuple(int(v) for v in nid))
        identified_by.append(tuple(labels[int(h)] for h in nhow))
        unidentified.extend((int(ids[r_idx]), int(j)) for j in np.flatnonzero(nhow == 0))
        start += r.count

    pair_ids = np.column_stack([ids[lo], ids[hi]]).astype(np.int64).reshape(-1, 2)
    if pair_ids.shape[0]:
        pair_ids = pair_ids[np.lexsort((pair_ids[:, 1], pair_ids[:, 0]))]
    components = tuple(tuple(int(ids[i]) for i in m) for m in members)
    in_root = np.zeros(n, dtype=bool)
    in_root[root_piece] = True
    must = (n_neigh == 0) | ~in_root if n >= 2 else np.zeros(n, dtype=bool)
    return Localization(
        ids=ids,
        common_frame_robot=int(ids[root]),
        neighbor_ids=tuple(neighbor_ids),
        identified_by=tuple(identified_by),
        pairs=pair_ids,
        unidentified=tuple(unidentified),
        must_search=tuple(int(ids[i]) for i in np.flatnonzero(must)),
        components=components,
        method=method,
        identification=identification,
        epsilon=float(epsilon),
        _positions=pos_common,
    )


def _pair_positions(
    n: int, X: FloatArray, owner: IntArray, det_pairs: IntArray
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Least-squares positions of every piece of the pair graph (each in its own frame).

    Returns positions (n, 2), the piece label of each robot, and each pair's residual (metres, the
    larger of its two measurements').
    """
    a, b = det_pairs[:, 0], det_pairs[:, 1]
    ri, rk = owner[a], owner[b]
    graph = coo_matrix((np.ones(a.shape[0]), (ri, rk)), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    src = np.concatenate([ri, rk])
    dst = np.concatenate([rk, ri])
    meas = np.concatenate([X[a], X[b]]).reshape(-1, 2)
    pos = np.zeros((n, 2))
    for c in range(n_comp):
        m = np.flatnonzero(label == c)
        if m.shape[0] > 1:
            p, _ = lsq_positions(n, src, dst, meas, int(m[0]))
            pos[m] = p[m]
    r1 = np.hypot(*(pos[rk] - pos[ri] - X[a]).T)
    r2 = np.hypot(*(pos[ri] - pos[rk] - X[b]).T)
    return pos, np.asarray(label, dtype=np.int64), np.maximum(r1, r2)


def _pairs_from_map(
    X: FloatArray, owner: IntArray, pos: FloatArray, label: IntArray, epsilon: float
) -> IntArray:
    """Re-identify every detection as the only robot near its predicted position; mutual pairs."""
    n = pos.shape[0]
    n_det = X.shape[0]
    if n < 2 or n_det == 0:
        return np.zeros((0, 2), dtype=np.int64)
    tree = cKDTree(pos)
    kq = min(3, n)
    dist, idx = tree.query(pos[owner] + X, k=kq)
    dist = np.asarray(dist).reshape(n_det, kq)
    idx = np.asarray(idx, dtype=np.int64).reshape(n_det, kq)
    ok = (idx != owner[:, None]) & (label[idx] == label[owner][:, None])
    dist = np.where(ok, dist, np.inf)
    order = np.argsort(dist, axis=1, kind="stable")
    dist = np.take_along_axis(dist, order, axis=1)
    idx = np.take_along_axis(idx, order, axis=1)
    unique = dist[:, 0] < epsilon
    if kq > 1:
        unique &= dist[:, 1] >= epsilon
    ident = np.where(unique, idx[:, 0], -1)
    # One detection per (observer, observed); duplicates are ambiguous.
    key = owner * n + ident
    valid = ident >= 0
    _, inv, cnt = np.unique(key[valid], return_inverse=True, return_counts=True)
    dup = np.zeros(n_det, dtype=bool)
    dup[np.flatnonzero(valid)] = cnt[inv] > 1
    ident[dup] = -1
    lookup = {int(owner[d]) * n + int(ident[d]): int(d) for d in np.flatnonzero(ident >= 0)}
    pairs = []
    for d in np.flatnonzero(ident >= 0):
        other = lookup.get(int(ident[d]) * n + int(owner[d]))
        if other is not None and d < other:
            pairs.append((int(d), other))
    return np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)


def _refine(
    X: FloatArray, owner: IntArray, n: int, det_pairs: IntArray, epsilon: float
) -> IntArray:
    """Map check of the identification (beyond the paper).

    A wrong pair (two near-parallel robot pairs swapped) bends the least-squares map where the pair
    graph has cycles. The pairs that do not fit the map within epsilon are left out, the map is
    solved again, and every detection is identified anew as the only robot near its predicted
    position. A new identification replaces the old one only if it pairs more detections, or as
    many with a smaller sum of squared residuals.
    """

    def quality(pairs: IntArray) -> tuple[int, float]:
        if pairs.shape[0] == 0:
            return (0, 0.0)
        _, _, res = _pair_positions(n, X, owner, pairs)
        return (int(pairs.shape[0]), -float(np.sum(res**2)))

    best = det_pairs
    best_q = quality(best)
    current = det_pairs
    for _ in range(4):
        if current.shape[0] == 0:
            break
        # Leave out the worst-fitting pair, one at a time, until every pair fits the map.
        fitting = current
        pos, label, res = _pair_positions(n, X, owner, fitting)
        drops = 0
        while fitting.shape[0] and res.max() > epsilon:
            if drops < _MAX_SINGLE_DROPS:
                keep = np.ones(fitting.shape[0], dtype=bool)
                keep[int(np.argmax(res))] = False
            else:
                keep = res <= epsilon
            fitting = fitting[keep]
            drops += 1
            pos, label, res = _pair_positions(n, X, owner, fitting)
        new = _pairs_from_map(X, owner, pos, label, epsilon)
        if new.shape == current.shape and np.array_equal(new, current):
            break
        q = quality(new)
        if q > best_q:
            best, best_q = new, q
        current = new
    return best


def _ssr(n: int, X: FloatArray, owner: IntArray, pairs: IntArray) -> tuple[float, float]:
    if pairs.shape[0] == 0:
        return 0.0, 0.0
    _, _, res = _pair_positions(n, X, owner, pairs)
    return float(np.sum(res**2)), float(res.max())


def _swap_search(
    X: FloatArray,
    owner: IntArray,
    n: int,
    det_pairs: IntArray,
    edges: IntArray,
    epsilon: float,
) -> IntArray:
    """Swap two pairs for the other two Eq. (9) candidates among their four detections.

    Two near-parallel robot pairs (a parallelogram) can be matched crosswise: both matchings pair
    the same four detections and meet Eq. (9). While some pair does not fit the least-squares map
    within epsilon, try the swaps that involve the worst-fitting pairs and keep the one that lowers
    the sum of squared residuals most (beyond the paper).
    """
    if det_pairs.shape[0] < 2 or edges.shape[0] == 0:
        return det_pairs
    cand = {(int(a), int(b)) for a, b in edges}

    def is_cand(a: int, b: int) -> bool:
        return (min(a, b), max(a, b)) in cand

    current = det_pairs
    ssr, worst = _ssr(n, X, owner, current)
    for _ in range(_MAX_SWAP_ROUNDS):
        if worst <= epsilon:
            break
        _, _, res = _pair_positions(n, X, owner, current)
        mate = {}
        for idx, (a, b) in enumerate(current):
            mate[int(a)] = (int(b), idx)
            mate[int(b)] = (int(a), idx)
        by_edge: dict[int, list[int]] = {}
        for a, b in cand:
            by_edge.setdefault(a, []).append(b)
            by_edge.setdefault(b, []).append(a)
        best: tuple[float, IntArray] | None = None
        tried = 0
        for p in np.argsort(-res, kind="stable")[:_MAX_SWAP_PAIRS]:
            if res[p] <= epsilon:
                break
            a, b = int(current[p, 0]), int(current[p, 1])
            for x, y in ((a, b), (b, a)):
                for c in by_edge.get(x, []):
                    if c not in mate or mate[c][1] == p:
                        continue
                    d, q = mate[c]
                    if not is_cand(y, d) or owner[y] == owner[d]:
                        continue
                    trial = current.copy()
                    trial[p] = sorted((x, c))
                    trial[q] = sorted((y, d))
                    rp = np.sort(owner[trial], axis=1)
                    if np.unique(rp, axis=0).shape[0] != rp.shape[0]:
                        continue
                    tried += 1
                    t_ssr, _ = _ssr(n, X, owner, trial)
                    if t_ssr < ssr and (best is None or t_ssr < best[0]):
                        best = (t_ssr, trial)
        if best is None:
            break
        current = best[1][np.lexsort((best[1][:, 1], best[1][:, 0]))]
        ssr, worst = _ssr(n, X, owner, current)
    return current


def positions_to_json(
    loc: Localization,
    *,
    spacing: float = 2.0,
    angle_deg: float = 30.0,
    radius: float = 0.2,
    obstacles: ArrayLike | None = None,
) -> dict[str, Any]:
    """POSITIONS.json: the planner's INPUT.json plus the common frame robot, ids and pairs.

    ``{"positions": [[x, y], ...], "spacing": ..., "angle_deg": ..., "radius": ...,
    "obstacles": [...] (if any), "common_frame_robot": id, "ids": [...], "pairs": [[i, k], ...]}``,
    positions in metres in the common frame, rows in ``ids`` order. Raises DisconnectedFleetError
    if the fleet is not ready.
    """
    p_common = loc.positions
    out: dict[str, Any] = {
        "positions": [[float(x), float(y)] for x, y in p_common],
        "spacing": float(spacing),
        "angle_deg": float(angle_deg),
        "radius": float(radius),
    }
    if obstacles is not None:
        obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 2)
        out["obstacles"] = [[float(x), float(y)] for x, y in obs]
    out["common_frame_robot"] = int(loc.common_frame_robot)
    out["ids"] = [int(i) for i in loc.ids]
    out["pairs"] = [[int(i), int(k)] for i, k in loc.pairs]
    out["method"] = loc.method
    out["epsilon"] = loc.epsilon
    return out
