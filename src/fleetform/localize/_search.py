"""Identification by building the map robot by robot, with backtracking (beyond the paper).

The neighbour-check of Eq. (9) looks at one pair of detections at a time. In a fleet laid out almost
like a lattice many robot pairs have nearly the same relative position, every robot's view looks like
its neighbours' views, and pairwise scores (``consistent_check``) can settle on a wrong
identification whose map disagrees with the reports. The reports still pin the identification down:
robot k placed where robot i saw it must see every placed robot within its range where it says it
does, and nobody else. This module searches for every identification that passes those tests.

The map is grown from the robot with the most detections, at the origin of its fixed frame (all
fixed frames are parallel, so a map is a set of translations). Each step takes the pending
detection (of a placed robot, not yet identified) with the fewest candidates -- the unplaced robots
with an Eq. (9) partner detection -- and tries each candidate in turn (lowest Eq. 9 error first):

* robot k goes to ``q = p_i + (x_ij - x_ki) / 2`` (the mean of the two measurements);
* every placed robot j near q must agree with it: a detection of k that points at j (within
  epsilon) needs a detection of j that points back at q and meets Eq. (9) with it, and the other
  way round; two robots closer than ``sensing_range - epsilon`` must have seen each other; a
  detection that points at a robot already identified as somebody else, or two robots within
  epsilon of each other, rule the placement out.

Placements that pass are kept and the search goes on; when nothing is pending and robots remain
unplaced, the next piece starts from the lowest-index unplaced robot with detections in its own
frame. A complete identification is a solution; the search goes on to find others, so that two
identifications the reports cannot tell apart are both found (and the caller leaves their
differences unidentified instead of guessing). Detections seen from one side only and robots that
should have seen each other and did not are allowed only in a second round (``max_faults``), one
fault each. Everything is bounded by a budget of placements tried.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["SearchResult", "search_maps"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class SearchResult:
    """Identifications found by ``search_maps``.

    Attributes
    ----------
    solutions : list of (P, 2) int arrays
        Detection index pairs ``a < b`` (sorted) of each identification found, best first (fewest
        faults, then the order of the search: lowest Eq. (9) errors first).
    complete : bool
        True when the search ran to the end within its budget: the list holds every identification
        with that many faults (up to ``max_solutions``).
    faults : int
        Faults (one-sided detections, missed sightings) each solution has.
    """

    solutions: list[IntArray]
    complete: bool
    faults: int


# How far (times epsilon) a detection may point from a placed robot's estimated position and still
# be paired with it (the pair must meet Eq. 9 as well): the estimates err too.
_LOOSE = 1.5
# Largest growing piece whose positions are re-solved by least squares after every placement.
_MAX_SOLVED_PIECE = 200


class _Budget(Exception):
    pass


class _Enough(Exception):
    pass


def search_maps(
    X: FloatArray,
    owner: IntArray,
    n: int,
    edges: IntArray,
    epsilon: float,
    sensing_range: float | None,
    *,
    max_solutions: int = 64,
    budget: int = 20_000,
    max_faults: int = 1,
    faults_from: int = 0,
) -> SearchResult:
    """Every identification consistent with the reports, by growing the map (see module doc).

    Parameters
    ----------
    X : (D, 2) array, metres
        Every detection in its observer's fixed frame, grouped by observer (``owner`` sorted).
    owner : (D,) int array
        Observer index (0..n-1) of each detection, sorted.
    n : int
        Number of robots.
    edges : (E, 2) int array
        Eq. (9) candidate pairs of detections ``(a, b)`` (``edges_from``).
    epsilon : float, metres
        Eq. (9) threshold; also how far a detection may point from the robot it is.
    sensing_range : float or None, metres
        Robots closer than ``sensing_range - epsilon`` must have seen each other (None: no check).
    max_solutions : int
        Stop after this many identifications.
    budget : int
        Placements tried, in all.
    max_faults : int
        Faults allowed if no identification without any exists.
    faults_from : int
        Faults allowed in the first search (each identification found has at most that many);
        ``faults_from = max_faults`` lists every identification with up to that many.

    Returns
    -------
    SearchResult
    """
    n_det = X.shape[0]
    if n_det == 0 or n < 2:
        return SearchResult([np.zeros((0, 2), dtype=np.int64)], True, 0)
    best: SearchResult | None = None
    for faults in range(faults_from, max_faults + 1):
        grower = _Grower(X, owner, n, edges, epsilon, sensing_range, max_solutions, budget, faults)
        complete = grower.run()
        result = SearchResult(grower.solutions, complete, faults)
        if grower.solutions or not complete:
            return result
        best = result
        budget = max(budget - grower.tried, 0)
        if budget == 0:
            break
    assert best is not None
    return best


class _Grower:
    """State of one depth-first search (see ``search_maps``)."""

    def __init__(
        self,
        X: FloatArray,
        owner: IntArray,
        n: int,
        edges: IntArray,
        epsilon: float,
        sensing_range: float | None,
        max_solutions: int,
        budget: int,
        faults: int,
    ) -> None:
        self.X = X
        self.xs = X.tolist()
        self.owner = owner.tolist()
        self.n = n
        self.eps = float(epsilon)
        self.must_see = None if sensing_range is None else float(sensing_range) - float(epsilon)
        self.max_solutions = max_solutions
        self.budget = budget
        self.faults_left = faults
        self.tried = 0
        starts = np.searchsorted(owner, np.arange(n + 1))
        self.dets: list[list[int]] = [
            list(range(int(starts[r]), int(starts[r + 1]))) for r in range(n)
        ]
        n_det = X.shape[0]
        self.partners: list[list[int]] = [[] for _ in range(n_det)]
        for a, b in edges.tolist():
            self.partners[a].append(b)
            self.partners[b].append(a)
        xs = self.xs
        for a in range(n_det):
            errs = {b: _eq9(xs[a], xs[b]) for b in self.partners[a]}
            self.partners[a].sort(key=lambda b: (errs[b], b))
        self.mate = [-1] * n_det
        self.skipped = [False] * n_det
        self.placed = [False] * n
        self.pos = [(0.0, 0.0)] * n
        self.in_piece: list[list[int]] = []
        self.piece_pairs: list[list[tuple[int, int]]] = []
        self.saved: list[list[tuple[float, float]]] = []
        self.solutions: list[IntArray] = []
        self.seen_keys: set[bytes] = set()

    # -- search ------------------------------------------------------------------------------
    def run(self) -> bool:
        order = sorted(range(self.n), key=lambda r: (-len(self.dets[r]), r))
        if not self.dets[order[0]]:
            return True
        limit = sys.getrecursionlimit()
        sys.setrecursionlimit(max(limit, 4 * self.X.shape[0] + 200))
        try:
            self._start_piece(order[0])
        except _Budget:
            return False
        except _Enough:
            return True
        finally:
            sys.setrecursionlimit(limit)
        return True

    def _start_piece(self, r: int) -> None:
        self.placed[r] = True
        self.in_piece.append([r])
        self.piece_pairs.append([])
        self.pos[r] = (0.0, 0.0)
        self._step()
        self.piece_pairs.pop()
        self.in_piece.pop()
        self.placed[r] = False

    def _pending(self) -> tuple[int, list[tuple[int, int]]] | None:
        """The pending detection with the fewest candidates (robot, detection) of the last piece."""
        best: tuple[int, list[tuple[int, int]]] | None = None
        for i in self.in_piece[-1]:
            for a in self.dets[i]:
                if self.mate[a] >= 0 or self.skipped[a]:
                    continue
                cands = [
                    (self.owner[b], b)
                    for b in self.partners[a]
                    if self.mate[b] < 0 and not self.skipped[b] and not self.placed[self.owner[b]]
                ]
                if best is None or len(cands) < len(best[1]):
                    best = (a, cands)
                    if not cands:
                        return best
        return best

    def _step(self) -> None:
        pend = self._pending()
        if pend is None:
            nxt = [r for r in range(self.n) if not self.placed[r] and self.dets[r]]
            if nxt:
                self._start_piece(nxt[0])
            else:
                self._record()
            return
        a, cands = pend
        for k, b in cands:
            self.tried += 1
            if self.tried > self.budget:
                raise _Budget
            placement = self._check(a, k, b)
            if placement is None:
                continue
            q, matches, one_sided, cost = placement
            self._place(k, q, matches, one_sided)
            self.faults_left -= cost
            self._step()
            self.faults_left += cost
            self._unplace(k, matches, one_sided)
        if self.faults_left > 0:
            # The detection is one-sided (nobody placed later claims it): one fault.
            self.skipped[a] = True
            self.faults_left -= 1
            self._step()
            self.faults_left += 1
            self.skipped[a] = False

    def _record(self) -> None:
        pairs = sorted((a, m) for a, m in enumerate(self.mate) if m > a)
        arr = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        key = arr.tobytes()
        if key not in self.seen_keys:
            self.seen_keys.add(key)
            self.solutions.append(arr)
        if len(self.solutions) >= self.max_solutions:
            raise _Enough

    # -- one placement -----------------------------------------------------------------------
    def _check(
        self, a: int, k: int, b: int
    ) -> tuple[tuple[float, float], list[tuple[int, int]], list[int], int] | None:
        """Where robot k goes if detection a (of a placed robot) is k's detection b's partner.

        Returns the position, the pairs (placed robot's detection, k's detection) it implies, the
        detections it leaves one-sided and its faults; None if it is ruled out (or has more faults
        than are left).
        """
        xs, eps = self.xs, self.eps
        i = self.owner[a]
        pi = self.pos[i]
        qx = pi[0] + 0.5 * (xs[a][0] - xs[b][0])
        qy = pi[1] + 0.5 * (xs[a][1] - xs[b][1])
        matches = [(a, b)]
        used_k: set[int] = set()
        loose = _LOOSE * eps
        one_sided: list[int] = []
        faults = 0
        kdets = [d for d in self.dets[k] if d != b]
        # where k's detections point from q: one that points at another placed robot, nearer
        # than at j and well within epsilon, is that robot's detection, not j's
        q_tips = {e: (qx + xs[e][0], qy + xs[e][1]) for e in kdets}
        for j in self.in_piece[-1]:
            pj = self.pos[j]
            dx, dy = qx - pj[0], qy - pj[1]
            dist = (dx * dx + dy * dy) ** 0.5
            if dist < eps:
                return None  # two robots in one place
            if j == i:
                # Robot i may not have a second detection pointing at k.
                for d in self.dets[i]:
                    if d != a and _near(xs[d], dx, dy, eps):
                        return None
                for d in kdets:
                    if _near(xs[d], -dx, -dy, eps):
                        return None
                continue
            # A pair of detections (j's of q, k's of j) that meets Eq. (9) and points roughly at
            # the other robot (within ``loose``: the positions placed so far are estimates).
            best: tuple[float, int, int] | None = None
            taken = False
            for d in self.dets[j]:
                if not _near(xs[d], dx, dy, loose):
                    continue
                if self.mate[d] >= 0 or self.skipped[d]:
                    taken = taken or _near(xs[d], dx, dy, eps)
                    continue
                for e in kdets:
                    if e in used_k or not _near(xs[e], -dx, -dy, loose):
                        continue
                    miss_e = _miss(xs[e], -dx, -dy)
                    if self._points_at_another(q_tips[e], j, miss_e):
                        continue  # (in a lattice it can meet Eq. 9 with j's view of a third)
                    err = _eq9(xs[d], xs[e])
                    if err < eps:
                        # the pair pointing nearest to where the two robots are, then Eq. 9:
                        # in a lattice, a detection of another robot can meet Eq. 9 as well
                        miss = _miss(xs[d], dx, dy) + miss_e
                        if best is None or (miss + err, d, e) < best:
                            best = (miss + err, d, e)
            if taken:
                return None  # j already said who is there
            jd = [d for d in self.dets[j] if _near(xs[d], dx, dy, eps) and self.mate[d] < 0]
            kd = [e for e in kdets if e not in used_k and _near(xs[e], -dx, -dy, eps)]
            if best is not None:
                _, d, e = best
                if any(x != d for x in jd) or any(x != e for x in kd):
                    return None  # a second detection of the same robot
                matches.append((d, e))
                used_k.add(e)
            elif jd or kd:
                if len(jd) + len(kd) > 1:
                    return None
                faults += 1  # seen from one side only
                one_sided.append(jd[0] if jd else kd[0])
            elif self.must_see is not None and dist < self.must_see:
                faults += 1  # should have seen each other
            if faults > self.faults_left:
                return None
        if len(matches) > 1:
            # The mean of every pair's measurement, then each must still point within epsilon.
            sx = sy = 0.0
            for d, e in matches:
                pj = self.pos[self.owner[d]]
                sx += pj[0] + 0.5 * (xs[d][0] - xs[e][0])
                sy += pj[1] + 0.5 * (xs[d][1] - xs[e][1])
            qx, qy = sx / len(matches), sy / len(matches)
            for d, e in matches:
                pj = self.pos[self.owner[d]]
                if not _near(xs[d], qx - pj[0], qy - pj[1], loose):
                    return None
                if not _near(xs[e], pj[0] - qx, pj[1] - qy, loose):
                    return None
        return (qx, qy), matches, one_sided, faults

    def _points_at_another(self, tip: tuple[float, float], j: int, miss_j: float) -> bool:
        """Whether a detection whose tip is ``tip`` (map frame) points within epsilon / 2 of a
        placed robot of the piece other than j, and nearer to it than to j (``miss_j``)."""
        reach = min(0.5 * self.eps, miss_j)
        for m in self.in_piece[-1]:
            if m == j:
                continue
            pm = self.pos[m]
            ex, ey = tip[0] - pm[0], tip[1] - pm[1]
            if ex * ex + ey * ey < reach * reach:
                return True
        return False

    def _place(
        self, k: int, q: tuple[float, float], matches: list[tuple[int, int]], one_sided: list[int]
    ) -> None:
        self.placed[k] = True
        self.in_piece[-1].append(k)
        self.pos[k] = q
        for d, e in matches:
            self.mate[d], self.mate[e] = e, d
        for d in one_sided:
            self.skipped[d] = True
        self.piece_pairs[-1].extend(matches)
        self.saved.append(self.pos.copy())
        self._solve_piece()

    def _unplace(self, k: int, matches: list[tuple[int, int]], one_sided: list[int]) -> None:
        self.pos = self.saved.pop()
        del self.piece_pairs[-1][len(self.piece_pairs[-1]) - len(matches) :]
        for d, e in matches:
            self.mate[d] = self.mate[e] = -1
        for d in one_sided:
            self.skipped[d] = False
        self.in_piece[-1].pop()
        self.placed[k] = False

    def _solve_piece(self) -> None:
        """Least-squares positions of the growing piece (its first robot fixed), so that the
        estimates do not drift along the growth and every consistent placement is recognised."""
        piece = self.in_piece[-1]
        m = len(piece)
        if m < 3 or m > _MAX_SOLVED_PIECE:
            return  # beyond, the pair means only (a dense solve per step would cost too much)
        local = {r: t for t, r in enumerate(piece)}
        pairs = self.piece_pairs[-1]
        i = np.array([local[self.owner[d]] for d, _ in pairs])
        k = np.array([local[self.owner[e]] for _, e in pairs])
        d_idx = np.array([d for d, _ in pairs])
        e_idx = np.array([e for _, e in pairs])
        # Both measurements of p_k - p_i: X[d] and -X[e].
        meas = 0.5 * (self.X[d_idx] - self.X[e_idx])
        lap = np.zeros((m, m))
        np.add.at(lap, (i, i), 1.0)
        np.add.at(lap, (k, k), 1.0)
        np.add.at(lap, (i, k), -1.0)
        np.add.at(lap, (k, i), -1.0)
        rhs = np.zeros((m, 2))
        np.add.at(rhs, k, meas)
        np.add.at(rhs, i, -meas)
        sol = np.linalg.solve(lap[1:, 1:], rhs[1:])
        origin = self.pos[piece[0]]
        for t, r in enumerate(piece[1:]):
            self.pos[r] = (origin[0] + float(sol[t, 0]), origin[1] + float(sol[t, 1]))


def _eq9(xa: list[float], xb: list[float]) -> float:
    """Eq. (9) distance error of two detections, metres."""
    ex, ey = xa[0] + xb[0], xa[1] + xb[1]
    return float((ex * ex + ey * ey) ** 0.5)


def _miss(x: list[float], dx: float, dy: float) -> float:
    """How far the detection x points from the offset (dx, dy), metres."""
    ex, ey = x[0] - dx, x[1] - dy
    return float((ex * ex + ey * ey) ** 0.5)


def _near(x: list[float], dx: float, dy: float, eps: float) -> bool:
    """Whether the detection x points within eps of the offset (dx, dy)."""
    ex, ey = x[0] - dx, x[1] - dy
    return ex * ex + ey * ey < eps * eps


# Directions of the polygon that stands in for a disc in the linear programme of ``map_residual``.
_N_DIRECTIONS = 16


def map_residual(X: FloatArray, owner: IntArray, n: int, pairs: IntArray) -> float:
    """Smallest possible largest residual of an identification, metres (a lower bound).

    min over positions p of max over paired detections a (robot i saw robot k) of
    ``|p_k - p_i - X[a]|``: how far the best map must be from some detection. Solved as a linear
    programme with the disc replaced by a regular polygon of ``_N_DIRECTIONS`` sides around it, so
    the value returned is at most the true one and at least ``cos(pi / 16) = 0.98`` times it.
    Returns 0.0 for no pairs.
    """
    from scipy.optimize import linprog
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if pairs.shape[0] == 0:
        return 0.0
    a = np.concatenate([pairs[:, 0], pairs[:, 1]])
    b = np.concatenate([pairs[:, 1], pairs[:, 0]])
    src, dst = owner[a], owner[b]
    meas = X[a]
    m = _N_DIRECTIONS
    ang = 2.0 * np.pi * np.arange(m) / m
    nx, ny = np.cos(ang), np.sin(ang)
    n_meas = a.shape[0]
    rows = np.arange(n_meas * m)
    e = np.repeat(np.arange(n_meas), m)
    cx, cy = np.tile(nx, n_meas), np.tile(ny, n_meas)
    # n . (p_dst - p_src) - t <= n . meas; variables x0, y0, x1, y1, ..., t.
    r = np.concatenate([rows] * 5)
    c = np.concatenate(
        [2 * dst[e], 2 * dst[e] + 1, 2 * src[e], 2 * src[e] + 1, np.full(rows.shape, 2 * n)]
    )
    v = np.concatenate([cx, cy, -cx, -cy, -np.ones(rows.shape)])
    A = coo_matrix((v, (r, c)), shape=(rows.shape[0], 2 * n + 1)).tocsr()
    rhs = cx * meas[e, 0] + cy * meas[e, 1]
    graph = coo_matrix((np.ones(n_meas), (src, dst)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    bounds: list[tuple[float | None, float | None]] = [(None, None)] * (2 * n) + [(0.0, None)]
    first = np.unique(label, return_index=True)[1]
    for robot in first.tolist():  # one robot of every piece at its origin
        bounds[2 * robot] = bounds[2 * robot + 1] = (0.0, 0.0)
    cost = np.zeros(2 * n + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=A, b_ub=rhs, bounds=bounds, method="highs")
    if res.status != 0:
        return float("inf")
    return float(res.x[-1])
