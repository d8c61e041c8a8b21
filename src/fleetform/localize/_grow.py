"""Identification of large noisy fleets by growing the map with forced moves only (beyond the paper).

In a fleet of hundreds of robots, a detection has hundreds of Eq. (9) candidates within epsilon
(257 at 1,000 robots of ``random_fleet`` with the paper's noise): the true partner's error is no
smaller than a chance match's, so pairwise choices go wrong. What decides is a robot's whole view.
The map is grown from one robot (placed at the origin of its fixed frame), one robot at a time:

* every detection of a placed robot that is not yet identified is *pending*; its predicted point is
  the placed robot's position plus the detection;
* for a pending detection a of robot i, each unplaced robot k with an Eq. (9) partner detection b
  is tried at ``Q = q_i + (x_a - x_b) / 2`` and kept only if its view agrees with the map: every
  placed robot surely within range of Q (``sensing_range - band``) is seen by k exactly once and
  sees k with a pending detection, the two meeting Eq. (9); in the band around the range either
  both see each other or neither does; every point a placed robot predicts surely within range
  of Q is seen by k; and every other detection of k that points where a placed robot would surely
  have seen a robot is backed by a pending detection of that robot;
* a pending detection is settled only when exactly one robot passes (a *forced* move), and
  one robot passing with two of its detections is not forced. Pending detections are taken most
  constrained first (the most placed robots around the predicted point); one with several
  candidates waits until more robots are placed around it.

A forced move is right when the true robot passes. The tolerances (multiples of epsilon) hold
the simulation's typical noise (no wrong move in about 210 fleets of 100-1,000 robots), but not
the whole noise model: errors at the edge of the bounds (|error| = 0.2 m and 1 degree exactly)
and the drift of the placed positions can push the true robot out of the range band or the
tolerances, and then a wrong robot can be forced (a review found 8 wrong identities in a 150-robot
fleet with such noise, which the map check did not flag). The growth also fails to start in
fleets of about 1,800 robots and more (every root's detections have several candidates). So it
is experimental: ``localize`` uses it only when asked (``identification="grow"``).

Robots that are never forced stay unplaced (unidentified, never guessed). If the growth stalls
near its start, it is started again from the robot with the next most detections (up to
``_MAX_ROOTS``), and the largest map is kept. The caller checks the result against its own
least-squares map (``_localize``), as for every other neighbour-check.
"""

from __future__ import annotations

import heapq
import math
from collections import defaultdict

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = ["grow_pairs"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Tolerances, as multiples of epsilon: how far a detection may point from a robot of the map and
# still be it (the pair's own estimate errs as well as the measurement), and the band around the
# sensing range within which a robot may or may not have been seen.
_TOL = 1.25
_BAND = 0.58
# Restarts from other roots when the growth stalls before placing this share of the robots.
_MAX_ROOTS = 8
_ENOUGH = 0.5

_Cell = tuple[int, int]


class _Growth:
    def __init__(
        self, X: FloatArray, owner: IntArray, n: int, epsilon: float, sensing_range: float
    ) -> None:
        self.X, self.owner, self.n = X, owner, n
        self.eps = epsilon
        self.R = sensing_range
        self.tol = _TOL * epsilon
        self.band = _BAND * epsilon
        self.start = np.searchsorted(owner, np.arange(n + 1)).astype(np.int64)
        self.tree = cKDTree(X)
        self.cell = sensing_range

    def run(self, root: int) -> tuple[IntArray, NDArray[np.bool_]]:
        X, owner, R, eps = self.X, self.owner, self.R, self.eps
        n_det = X.shape[0]
        self.q = np.full((self.n, 2), np.nan)
        self.placed = np.zeros(self.n, dtype=bool)
        self.ident = np.full(n_det, -1, dtype=np.int64)
        self.partner = np.full(n_det, -1, dtype=np.int64)
        self.grid_robot: dict[_Cell, list[int]] = defaultdict(list)
        self.grid_pend: dict[_Cell, list[int]] = defaultdict(list)
        self.heap: list[tuple[int, int]] = []
        self.q[root] = 0.0
        self.placed[root] = True
        self.grid_robot[self._key(self.q[root])].append(root)
        for d in range(self.start[root], self.start[root + 1]):
            self.grid_pend[self._key(self._pred(d))].append(d)
        for d in range(self.start[root], self.start[root + 1]):
            self._push(d)
        waited: dict[int, int] = {}
        while self.heap:
            neg, a = heapq.heappop(self.heap)
            if self.ident[a] >= 0:
                continue
            c_now = self._constraints(a)
            if -neg != c_now:
                heapq.heappush(self.heap, (-c_now, a))
                continue
            if waited.get(a) == c_now:
                continue  # several candidates, and nothing has changed around it since
            found: list[tuple[int, FloatArray, list[tuple[int, int]]]] = []
            for b in self.tree.query_ball_point(-X[a], eps):
                k = int(owner[b])
                if self.placed[k] or self.ident[b] >= 0:
                    continue
                if abs(X[a, 0] + X[b, 0]) >= eps or abs(X[a, 1] + X[b, 1]) >= eps:
                    continue  # Eq. (9) in x and y
                res = self._view(k, int(b), a)
                if res is not None:
                    found.append((k, *res))
                    if len(found) > 1:
                        break  # two robots, or one robot with two detections: not forced
            if len(found) == 1:
                k, _, matches = found[0]
                self._place(k, matches)
                for c in self._near(self.grid_pend, self.q[k], R):
                    if self.ident[c] < 0:
                        self._push(c)
            elif found:
                waited[a] = c_now
        pairs = np.flatnonzero((self.partner >= 0) & (np.arange(n_det) < self.partner))
        out = np.column_stack([pairs, self.partner[pairs]]).astype(np.int64).reshape(-1, 2)
        return out, self.placed.copy()

    # -- helpers -------------------------------------------------------------------------------

    def _key(self, p: FloatArray) -> _Cell:
        return (int(math.floor(p[0] / self.cell)), int(math.floor(p[1] / self.cell)))

    def _near(self, grid: dict[_Cell, list[int]], p: FloatArray, reach: float) -> list[int]:
        cx, cy = self._key(p)
        k = int(math.ceil(reach / self.cell))
        out: list[int] = []
        for dx in range(-k, k + 1):
            for dy in range(-k, k + 1):
                out.extend(grid.get((cx + dx, cy + dy), ()))
        return out

    def _pred(self, d: int) -> FloatArray:
        out: FloatArray = self.q[self.owner[d]] + self.X[d]
        return out

    def _constraints(self, a: int) -> int:
        p = self._pred(a)
        sure = self.R - self.band
        return sum(
            1
            for m in self._near(self.grid_robot, p, self.R)
            if math.hypot(*(self.q[m] - p)) <= sure
        )

    def _push(self, a: int) -> None:
        heapq.heappush(self.heap, (-self._constraints(a), int(a)))

    def _dets(self, r: int) -> IntArray:
        return np.arange(self.start[r], self.start[r + 1], dtype=np.int64)

    def _view(self, k: int, b: int, a: int) -> tuple[FloatArray, list[tuple[int, int]]] | None:
        """Robot k placed by the pair (a of a placed robot, b of k): its position and the
        detection pairs with placed robots, or None when its view disagrees with the map."""
        X, R, band, tol, eps = self.X, self.R, self.band, self.tol, self.eps
        i = int(self.owner[a])
        Q: FloatArray = self.q[i] + 0.5 * (X[a] - X[b])
        dets = self._dets(k)
        U = X[dets]
        others = [m for m in self._near(self.grid_robot, Q, R + band) if m != i]
        if others:
            qm = self.q[others]
            dm = np.hypot(qm[:, 0] - Q[0], qm[:, 1] - Q[1])
            sure = dm <= R - band
            if sure.any():
                # Fast rejection: every placed robot surely in range is seen, exactly once.
                pts = Q + U
                dd = np.hypot(
                    pts[:, None, 0] - qm[None, sure, 0], pts[:, None, 1] - qm[None, sure, 1]
                )
                if ((dd <= tol).sum(axis=0) != 1).any():
                    return None
        used = {b}
        matches = [(b, a)]
        for m in others:
            dmk = math.hypot(*(self.q[m] - Q))
            if dmk > R + band:
                continue
            du = np.hypot(*(Q + U - self.q[m]).T)
            cu = [int(dets[t]) for t in np.flatnonzero(du <= tol) if int(dets[t]) not in used]
            mdets = self._dets(m)
            dx = np.hypot(*(self.q[m] + X[mdets] - Q).T)
            cx = [int(mdets[t]) for t in np.flatnonzero(dx <= tol) if self.ident[mdets[t]] < 0]
            if dmk > R - band and not cu and not cx:
                continue  # in the band: neither saw the other
            if len(cu) != 1 or len(cx) != 1:
                return None
            if abs(X[cu[0], 0] + X[cx[0], 0]) >= eps or abs(X[cu[0], 1] + X[cx[0], 1]) >= eps:
                return None
            used.add(cu[0])
            matches.append((cu[0], cx[0]))
        # Robots the placed ones saw (not yet placed) and that stand surely within k's range.
        for c in self._near(self.grid_pend, Q, R + band):
            if self.ident[c] >= 0 or c == a:
                continue
            P = self._pred(c)
            dq = math.hypot(*(P - Q))
            if dq < 1.0 or dq > R - band:
                continue  # the robot at Q itself, or maybe beyond k's range
            if not (np.hypot(*(Q + U - P).T) <= tol + 0.1).any():
                return None
        # k's other detections, where a placed robot would surely have seen a robot.
        for t in range(U.shape[0]):
            if int(dets[t]) in used:
                continue
            P = Q + U[t]
            for m in self._near(self.grid_robot, P, R):
                dm_p = math.hypot(*(self.q[m] - P))
                if dm_p <= 0.5 * tol:
                    return None  # it points at a placed robot that did not match
                if dm_p <= R - band and m != k:
                    mdets = self._dets(m)
                    dx = np.hypot(*(self.q[m] + X[mdets] - P).T)
                    if not (dx <= tol + 0.1).any():
                        return None
        return Q, matches

    def _place(self, k: int, matches: list[tuple[int, int]]) -> None:
        X, owner = self.X, self.owner
        est = [self.q[owner[do]] + 0.5 * (X[do] - X[dk]) for dk, do in matches]
        self.q[k] = np.mean(est, axis=0)
        self.placed[k] = True
        for dk, do in matches:
            self.ident[dk] = owner[do]
            self.ident[do] = k
            self.partner[dk] = do
            self.partner[do] = dk
        self.grid_robot[self._key(self.q[k])].append(k)
        for d in range(self.start[k], self.start[k + 1]):
            if self.ident[d] < 0:
                self.grid_pend[self._key(self._pred(d))].append(d)
                self._push(d)


def grow_pairs(
    X: FloatArray, owner: IntArray, n: int, epsilon: float, sensing_range: float
) -> tuple[IntArray, NDArray[np.bool_]]:
    """Detection pairs ``a < b`` of the grown map (see module doc) and the robots it placed.

    ``X`` (D, 2) detections grouped by observer, ``owner`` (D,) sorted observer indices.
    """
    if n == 0 or X.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(n, dtype=bool)
    growth = _Growth(X, owner, n, epsilon, sensing_range)
    counts = np.diff(growth.start)
    roots = np.lexsort((np.arange(n), -counts))[:_MAX_ROOTS]
    best: tuple[IntArray, NDArray[np.bool_]] | None = None
    for root in roots.tolist():
        pairs, placed = growth.run(int(root))
        if best is None or placed.sum() > best[1].sum():
            best = (pairs, placed)
        if placed.sum() >= _ENOUGH * n:
            break
    assert best is not None
    return best
