"""Verification of a motion plan: proper crossings and exact minimum clearance.

Both scale with the fleet through spatial indexes instead of all pairs:

* Crossings: every segment is cut into chords of the uniform grid cells it passes through (from its
  crossings of the grid lines); two segments can only cross inside a cell they share, and there
  only if their chords' ends interleave around the cell's perimeter. Only interleaving (or
  touching) chords are tested, exactly, so dense bundles of near-parallel paths cost a sort.
* Clearance: motion is piecewise linear in time (each robot stands, moves straight at constant speed,
  stands). The schedule is cut into time slices; at each slice centre a k-d tree returns the pairs
  closer than the current bound plus what two robots can close in half a slice. The bound starts as
  the closest pair at t = 0 (an upper bound of the minimum), so the pair that attains the minimum is
  always among the candidates; on every candidate the minimum over time is solved in closed form on
  each linear piece.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from fleetform.errors import InputError
from fleetform.geometry import as_points, segment_point_distance

__all__ = [
    "SegmentIndex",
    "close_pairs",
    "crossing_pairs",
    "min_clearance",
    "pair_min_distance",
    "verify_motion",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_SMALL = 64  # below this many segments or robots, all pairs are tested directly
_MAX_SLICES = 4096
# Time slices are as long as lets two robots close this many times the first bound (fewer, wider
# searches: a k-d tree per slice costs more than the extra candidate pairs). Synchronized
# schedules have the cheaper exact pair test (one linear piece), so they afford wider slices.
_SLICE_CLOSING = 2.0
_SLICE_CLOSING_SYNCHRONISED = 4.0
# Speed classes of `min_clearance`, each twice as slow as the one before.
_SPEED_CLASSES = 6
# A flowing frame (`_comoving_frame`) is used only when its flow keeps singular values above this
# and its residual paths (scaled by 1 / sigma^3) total less than this fraction of the paths.
_FRAME_MIN_SIGMA = 0.25
_FRAME_GAIN = 0.5
#: From this many members `close_pairs` searches in two threads, and `plan_formation` runs its
#: two checks side by side.
THREADS_MIN = 5000


@lru_cache(maxsize=128)
def _all_pairs(n: int) -> tuple[IntArray, IntArray]:
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def _cross(o: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    # Points on the last axis, so that leading axes broadcast (see `_crossings_of`).
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0]
    )


def _properly_cross(
    a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray, tol: float
) -> NDArray[np.bool_]:
    """Pairwise test (rows) for proper crossings: the interiors meet at one point.

    Collinear overlaps (Fig. 12(b)), touching endpoints and shared endpoints do not count. ``tol`` is
    an area tolerance below which a point counts as on the other line.
    """
    d1 = _cross(b0, b1, a0)
    d2 = _cross(b0, b1, a1)
    d3 = _cross(a0, a1, b0)
    d4 = _cross(a0, a1, b1)
    return (((d1 > tol) & (d2 < -tol)) | ((d1 < -tol) & (d2 > tol))) & (
        ((d3 > tol) & (d4 < -tol)) | ((d3 < -tol) & (d4 > tol))
    )


# Grid offsets in cells: irrational-looking fractions, so that neither the members of a grid-aligned
# fleet nor the crossings of their paths fall on grid lines or corners.
_GRID_SHIFT = np.array([0.5 + 0.1180339887, 0.5 + 0.2360679775])
# Chord ends closer than this along a cell's perimeter (in cell widths) are tested exactly.
_TIE = 1e-7
# At most this many cells along the fleet's span (keeps the packed keys below exact in float64).
_MAX_CELLS_ACROSS = 4096
# Default cell: this fraction of the median path, or the fleet's spacing if larger.
_CELL_PER_PATH = 0.5
# A search for the crossings of k changed segments among n tests them directly when k * n is at
# most this (a chord search costs milliseconds however few segments changed).
_DIRECT_PAIRS = 150_000


def _perimeter(edge: IntArray, along: FloatArray) -> FloatArray:
    """Position on a unit cell's perimeter, counter-clockwise from its lower-left corner, in [0, 4].

    ``edge``: 0 bottom, 1 right, 2 top, 3 left; ``along``: the coordinate along that edge (x for
    bottom and top, y for left and right) relative to the cell, in [0, 1].
    """
    along = np.clip(along, 0.0, 1.0)
    return np.choose(edge, [along, 1.0 + along, 3.0 - along, 4.0 - along])


def _exit(p: FloatArray, w: FloatArray, ij: NDArray[np.int64]) -> tuple[IntArray, FloatArray]:
    """Where the rays p[k] + tau w[k] (tau >= 0, grid units) leave their cells ij[k]: (edge, along)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(w[:, 0] > 0, ij[:, 0] + 1 - p[:, 0], ij[:, 0] - p[:, 0]) / w[:, 0]
        ty = np.where(w[:, 1] > 0, ij[:, 1] + 1 - p[:, 1], ij[:, 1] - p[:, 1]) / w[:, 1]
    tx = np.where(w[:, 0] != 0, tx, np.inf)
    ty = np.where(w[:, 1] != 0, ty, np.inf)
    use_x = tx <= ty
    tau = np.maximum(np.where(use_x, tx, ty), 0.0)
    q = p + tau[:, None] * w
    edge = np.where(use_x, np.where(w[:, 0] > 0, 1, 3), np.where(w[:, 1] > 0, 2, 0))
    along = np.where(use_x, q[:, 1] - ij[:, 1], q[:, 0] - ij[:, 0])
    return edge.astype(np.intp), along


def _chords(
    a: FloatArray, b: FloatArray, cell: float, origin: FloatArray, width: int
) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
    """Every piece of every segment a[k]->b[k] inside one grid cell, as a chord of that cell.

    Returns (segment, cell key, lo, hi): the chord's two ends as positions on the cell's perimeter
    (``_perimeter``), lo <= hi. A piece that ends inside its cell (the segment starts or ends there)
    is extended along its line to the cell's boundary: anything that crosses the piece crosses the
    extension too. Two pieces in one cell properly cross only if their chords' ends interleave
    around the perimeter (or touch). Segments of zero length have no chords.
    """
    ga = (a - origin) / cell
    gb = (b - origin) / cell
    moving = np.flatnonzero(np.any(ga != gb, axis=1))
    ts: list[FloatArray] = [np.zeros(moving.size), np.ones(moving.size)]
    segs: list[IntArray] = [moving, moving]
    # Per event: which grid line it lies on (0: x = const, 1: y = const, -1: an endpoint).
    axes: list[IntArray] = [np.full(moving.size, -1), np.full(moving.size, -1)]
    for axis in (0, 1):
        s, e = ga[moving, axis], gb[moving, axis]
        first = np.floor(np.minimum(s, e)) + 1.0
        count = np.maximum(np.floor(np.maximum(s, e)) - first + 1.0, 0.0).astype(np.intp)
        if count.sum() == 0:
            continue
        rows = np.repeat(np.arange(moving.size), count)
        start = np.repeat(np.cumsum(count) - count, count)
        line = first[rows] + (np.arange(rows.size) - start)
        ts.append((line - s[rows]) / (e[rows] - s[rows]))
        segs.append(moving[rows])
        axes.append(np.full(rows.size, axis))
    t = np.concatenate(ts)
    seg = np.concatenate(segs)
    ax = np.concatenate(axes)
    order = np.argsort(seg * 4.0 + t)  # by segment, then along it (t in [0, 1])
    t, seg, ax = t[order], seg[order], ax[order]
    piece = np.flatnonzero((seg[1:] == seg[:-1]) & (t[1:] > t[:-1]))
    if piece.size == 0:
        empty_i = np.zeros(0, dtype=np.intp)
        empty_f = np.zeros(0)
        return empty_i, empty_i, empty_f, empty_f
    sg = seg[piece]
    d = gb[sg] - ga[sg]
    t0, t1 = t[piece], t[piece + 1]
    ij = np.floor(ga[sg] + (0.5 * (t0 + t1))[:, None] * d).astype(np.int64)
    ends = []
    for tt, ev, sign in ((t0, ax[piece], -1.0), (t1, ax[piece + 1], 1.0)):
        pt = ga[sg] + tt[:, None] * d
        on_x = ev == 0  # on a line x = const: the left or the right edge
        edge = np.where(on_x, np.where(np.rint(pt[:, 0]) > ij[:, 0], 1, 3), 0)
        edge = np.where(ev == 1, np.where(np.rint(pt[:, 1]) > ij[:, 1], 2, 0), edge)
        along = np.where(on_x, pt[:, 1] - ij[:, 1], pt[:, 0] - ij[:, 0])
        inside = ev < 0
        if inside.any():
            e_in, a_in = _exit(pt[inside], sign * d[inside], ij[inside])
            edge[inside] = e_in
            along[inside] = a_in
        ends.append(_perimeter(edge.astype(np.intp), along))
    key = (ij[:, 0] * width + ij[:, 1]).astype(np.intp)
    lo = np.minimum(ends[0], ends[1])
    hi = np.maximum(ends[0], ends[1])
    return sg.astype(np.intp), key, lo, hi


def _unique(x: NDArray[np.int64]) -> NDArray[np.int64]:
    # Sort-based unique: faster than np.unique's hashing on these arrays.
    x = np.sort(x)
    return x[np.concatenate([[True], x[1:] != x[:-1]])] if x.size else x


def _pairs_sharing_keys(seg: IntArray, key: IntArray) -> tuple[IntArray, IntArray]:
    """All pairs of entries with equal keys (as segment ids), from short runs of equal keys."""
    order = np.argsort(key, kind="stable")
    seg, key = seg[order], key[order]
    pi: list[IntArray] = []
    pj: list[IntArray] = []
    offset = 1
    while offset < seg.size:
        same = key[offset:] == key[:-offset]
        if not same.any():
            break  # keys come in runs: no pair at this offset, none further
        pi.append(seg[:-offset][same])
        pj.append(seg[offset:][same])
        offset += 1
    if not pi:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    return np.concatenate(pi), np.concatenate(pj)


def _interleaving(
    seg: IntArray, key: IntArray, lo: FloatArray, hi: FloatArray, n: int
) -> tuple[IntArray, IntArray]:
    """Unique pairs (i < j) of segments with chords in one cell whose ends interleave or touch.

    Chords sorted by (cell, lo): chord p interleaves with the later chords q of its cell that start
    before p ends (lo_q < hi_p) and end after it (hi_q > hi_p). Range maxima of hi (a sparse table)
    find them: a range whose maximum is no partner holds none, one whose maximum is a partner is
    split there, so a family of nested or disjoint chords (no crossing) costs a sort, and every
    partner found costs a few range queries, not a pass over its neighbours.
    """
    if seg.size < 2:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    # One float key per chord (cell, then lo): with keys below 2**25 (_MAX_CELLS_ACROSS) a float64
    # keeps lo to ~1e-8, and ends that close are candidates through the touching test below.
    packed = key.astype(np.float64) * 8.0 + lo
    order = np.argsort(packed)
    seg, key, lo, hi, packed = seg[order], key[order], lo[order], hi[order], packed[order]
    m = seg.size
    end = np.searchsorted(packed, key.astype(np.float64) * 8.0 + hi, side="left")
    span = end - np.arange(m) - 1  # later chords of the cell that start before p ends
    pi: list[IntArray] = []
    pj: list[IntArray] = []
    if span.max(initial=0) > 0:
        # Sparse table of the position of the largest hi over [i, i + 2**k).
        levels = int(span.max()).bit_length()
        arg = np.empty((levels, m), dtype=np.intp)
        arg[0] = np.arange(m)
        for k in range(1, levels):
            h = 1 << (k - 1)
            a, b = arg[k - 1, : m - h], arg[k - 1, h:]
            arg[k, : m - h] = np.where(hi[b] > hi[a], b, a)
            arg[k, m - h :] = arg[k - 1, m - h :]

        def range_argmax(first: IntArray, length: IntArray) -> IntArray:
            k = (np.frexp(length)[1] - 1).astype(np.intp)  # floor(log2(length)), exactly
            a, b = arg[k, first], arg[k, first + length - np.left_shift(1, k)]
            return np.where(hi[b] > hi[a], b, a)

        # Report every q in (p, end_p) with hi_q > hi_p: split each range at its maximum while
        # that maximum is a partner, so the work follows the partners found, not the range.
        p = np.flatnonzero(span > 0)
        first, length = p + 1, span[p]
        while p.size:
            top = range_argmax(first, length)
            hit = hi[top] > hi[p]
            p, first, length, top = p[hit], first[hit], length[hit], top[hit]
            pi.append(seg[p])
            pj.append(seg[top])
            left = top - first
            right = first + length - top - 1
            p = np.concatenate([p[left > 0], p[right > 0]])
            first, length = (
                np.concatenate([first[left > 0], (top + 1)[right > 0]]),
                np.concatenate([left[left > 0], right[right > 0]]),
            )
    # Touching ends (a crossing on a cell's boundary, or rounding): every pair of chord ends of one
    # cell closer than _TIE along the perimeter (0 and 4 are one corner) is a candidate too.
    ends = np.concatenate([lo, hi])
    ends = np.where(ends > 4.0 - _TIE, ends - 4.0, ends)
    eseg = np.concatenate([seg, seg])
    ekey = np.concatenate([key, key])
    o = np.argsort(ekey.astype(np.float64) * 8.0 + ends)
    ends, eseg, ekey = ends[o], eseg[o], ekey[o]
    new_run = np.concatenate([[True], (ekey[1:] != ekey[:-1]) | (np.diff(ends) > _TIE)])
    run = np.cumsum(new_run)
    tied = np.zeros(ends.size, dtype=bool)
    tied[1:] |= ~new_run[1:]
    tied[:-1] |= ~new_run[1:]
    if tied.any():
        ti, tj = _pairs_sharing_keys(eseg[tied], run[tied].astype(np.intp))
        pi.append(ti)
        pj.append(tj)
    if not pi:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    i = np.concatenate(pi)
    j = np.concatenate(pj)
    distinct = i != j
    i, j = i[distinct], j[distinct]
    packed_pairs = _unique(np.minimum(i, j).astype(np.int64) * n + np.maximum(i, j))
    return (packed_pairs // n).astype(np.intp), (packed_pairs % n).astype(np.intp)


class SegmentIndex:
    """A uniform-grid index of straight segments for finding proper crossings, with updates.

    Each segment is cut into chords of the grid cells it passes through (`_chords`); only chords
    whose ends interleave or touch around a cell's perimeter are tested exactly (`_interleaving`).
    ``crossings()`` returns every properly crossing pair; after ``update(changed, goals)`` moves
    some segments' goals, ``crossings(changed)`` returns only the pairs involving a changed segment,
    searching only the cells the changed segments pass through.
    """

    def __init__(self, starts: FloatArray, goals: FloatArray, *, cell: float | None = None) -> None:
        self.starts = np.asarray(starts, dtype=np.float64)
        self.goals = np.array(goals, dtype=np.float64)
        n = len(self.starts)
        self.n = n
        both = np.concatenate([self.starts, self.goals])
        span = float(np.ptp(both, axis=0).max()) if n else 0.0
        self.tol = 1e-12 * max(span, 1.0) ** 2
        if cell is None:
            cell = _default_chord_cell(self.starts, self.goals)
        self.cell = max(cell, max(span, 1.0) / _MAX_CELLS_ACROSS, 1e-9)
        self.origin = (both.min(axis=0) if n else np.zeros(2)) - _GRID_SHIFT * self.cell
        self.width = (
            int(np.ceil((both.max(axis=0)[1] - self.origin[1]) / self.cell)) + 3 if n else 1
        )
        self.seg, self.key, self.lo, self.hi = self._chords(np.arange(n))
        self.stale = np.zeros(n, dtype=bool)

    def _chords(self, idx: IntArray) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
        seg, key, lo, hi = _chords(
            self.starts[idx], self.goals[idx], self.cell, self.origin, self.width
        )
        return idx[seg], key, lo, hi

    def update(self, changed: IntArray, goals: FloatArray) -> None:
        """Give the segments ``changed`` new goals (rows of ``goals`` for all segments).

        Their chords are rebuilt when a chord search next needs them, not here: a few changed
        segments are checked against all directly (`_crossings_of`), with no chords at all.
        """
        changed = np.asarray(changed, dtype=np.intp)
        self.goals[changed] = goals[changed]
        self.stale[changed] = True

    def _refresh(self) -> None:
        if not self.stale.any():
            return
        changed = np.flatnonzero(self.stale)
        self.stale[:] = False
        keep = ~np.isin(self.seg, changed)
        seg, key, lo, hi = self._chords(changed)
        self.seg = np.concatenate([self.seg[keep], seg])
        self.key = np.concatenate([self.key[keep], key])
        self.lo = np.concatenate([self.lo[keep], lo])
        self.hi = np.concatenate([self.hi[keep], hi])

    def crossings(self, changed: IntArray | None = None) -> IntArray:
        """(P, 2) properly crossing pairs (i < j); only those with a member in ``changed`` when
        given."""
        if self.n < 2:
            return np.zeros((0, 2), dtype=np.intp)
        if changed is not None:
            changed = np.unique(np.asarray(changed, dtype=np.intp))
            if changed.size * self.n <= _DIRECT_PAIRS:
                return _crossings_of(self.starts, self.goals, changed, self.tol)
        self._refresh()
        seg, key, lo, hi = self.seg, self.key, self.lo, self.hi
        mark = None
        if changed is not None:
            mark = np.zeros(self.n, dtype=bool)
            mark[np.asarray(changed, dtype=np.intp)] = True
            hot_cells = np.zeros(int(key.max(initial=0)) + 1, dtype=bool)
            hot_cells[key[mark[seg]]] = True
            hot = hot_cells[key]
            seg, key, lo, hi = seg[hot], key[hot], lo[hot], hi[hot]
        i, j = _interleaving(seg, key, lo, hi, self.n)
        if mark is not None and i.size:
            sel = mark[i] | mark[j]
            i, j = i[sel], j[sel]
        a, b = self.starts, self.goals
        hit = _properly_cross(a[i], b[i], a[j], b[j], self.tol)
        return np.column_stack([i[hit], j[hit]]).astype(np.intp)


def _crossings_of(starts: FloatArray, goals: FloatArray, changed: IntArray, tol: float) -> IntArray:
    """(P, 2) properly crossing pairs (i < j) with a member in ``changed``, each of those segments
    tested against every segment at once (a few changed segments cost less this way than any
    index): `_properly_cross` broadcast over (changed, all)."""
    hit = _properly_cross(
        starts[changed][:, None], goals[changed][:, None], starts[None], goals[None], tol
    )
    r, j = np.nonzero(hit)
    i = changed[r]
    mark = np.zeros(len(starts), dtype=bool)
    mark[changed] = True
    once = ~mark[j] | (i < j)  # a pair of two changed segments is found from both sides
    i, j = i[once], j[once]
    out = np.column_stack([np.minimum(i, j), np.maximum(i, j)]).astype(np.intp)
    return out[np.lexsort((out[:, 1], out[:, 0]))] if len(out) else out


def _default_chord_cell(a: FloatArray, b: FloatArray) -> float:
    # About half a typical path, or the fleet's spacing if paths are shorter: fewer, fuller cells
    # cost less when near-parallel chords are not tested pair by pair, while a chord extended from
    # an endpoint inside a much larger cell would meet many others.
    if len(a) < 2:
        return 1.0
    d, _ = cKDTree(a).query(a, k=2)
    return max(float(np.median(d[:, 1])), _CELL_PER_PATH * float(np.median(np.hypot(*(b - a).T))))


def crossing_pairs(starts: FloatArray, goals: FloatArray, *, cell: float | None = None) -> IntArray:
    """All pairs (i, j), i < j, whose straight segments starts[i]->goals[i] and starts[j]->goals[j]
    properly cross. Returns a (P, 2) int array sorted by (i, j).

    Collinear overlaps (Fig. 12(b)) and touching endpoints do not count; segments of zero length
    (members that do not move) never cross.
    """
    a = np.asarray(starts, dtype=np.float64)
    b = np.asarray(goals, dtype=np.float64)
    n = len(a)
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    if n <= _SMALL:
        span = float(np.ptp(np.concatenate([a, b]), axis=0).max())
        tol = 1e-12 * max(span, 1.0) ** 2
        i, j = _all_pairs(n)
        hit = _properly_cross(a[i], b[i], a[j], b[j], tol)
        return np.column_stack([i[hit], j[hit]]).astype(np.intp)
    return SegmentIndex(a, b, cell=cell).crossings()


def _positions(
    starts: FloatArray, goals: FloatArray, t0: FloatArray, t1: FloatArray, t: float | FloatArray
) -> FloatArray:
    dur = t1 - t0
    moving = dur > 0
    u = np.where(moving, (np.asarray(t) - t0) / np.where(moving, dur, 1.0), 1.0)
    u = np.clip(u, 0.0, 1.0)
    return starts + u[..., None] * (goals - starts)


def pair_min_distance(
    starts: FloatArray,
    goals: FloatArray,
    t0: FloatArray,
    t1: FloatArray,
    i: IntArray,
    j: IntArray,
) -> tuple[FloatArray, FloatArray]:
    """Exact minimum over all time of the distance between members i[k] and j[k].

    Returns (distance (P,), time of the minimum (P,)). Each member stands at its start before t0,
    moves straight at constant speed to its goal until t1, and stands there after.
    """
    si, gi, t0i, t1i = starts[i], goals[i], t0[i], t1[i]
    sj, gj, t0j, t1j = starts[j], goals[j], t0[j], t1[j]
    bps = np.column_stack([t0i, t1i, t0j, t1j])
    bps.sort(axis=1)
    # Relative position at each breakpoint; between two consecutive ones the motion is linear.
    # Before the first and after the last both stand still, so the pieces' ends cover them.
    rel = [
        _positions(si, gi, t0i, t1i, bps[:, k]) - _positions(sj, gj, t0j, t1j, bps[:, k])
        for k in range(4)
    ]
    best = np.full(i.size, np.inf)
    best_t = np.zeros(i.size)
    for k in range(3):
        d, u = segment_point_distance(rel[k], rel[k + 1])
        better = d < best
        best = np.where(better, d, best)
        best_t = np.where(better, bps[:, k] + u * (bps[:, k + 1] - bps[:, k]), best_t)
    return best, best_t


def _comoving_frame(
    starts: FloatArray, goals: FloatArray
) -> tuple[FloatArray, FloatArray, float] | None:
    """An affine flow for synchronized straight motion, when searching along it is cheaper.

    Fits goals - starts = starts B^T + c + r by least squares. A member's position at progress
    u in [0, 1] is M(u) s + u c + u r with M(u) = I + u B, so in coordinates y = M(u)^-1 (x - u c)
    it sits at s + u M(u)^-1 r and moves at most |r| / sigma^2 per unit of u, where sigma bounds
    the smallest singular value of M(u) from below on [0, 1] (from 65 values of u, less half a
    step times |B|, as singular values move no faster than the matrix, Weyl); and two members
    within D of each other in the plane are within D / sigma in y. Returns (B, r, sigma), or None
    when M(u) comes near singular or the residual motion is not much less than the motion.
    """
    w = goals - starts
    design = np.column_stack([starts, np.ones(len(starts))])
    coef, *_ = np.linalg.lstsq(design, w, rcond=None)
    flow = coef[:2].T
    rest = w - design @ coef
    u = np.linspace(0.0, 1.0, 65)
    m = np.eye(2)[None] + u[:, None, None] * flow[None]
    sigma = float(np.linalg.svd(m, compute_uv=False)[:, -1].min())
    sigma -= 0.5 * (u[1] - u[0]) * float(np.linalg.norm(flow, 2))
    if not sigma >= _FRAME_MIN_SIGMA:
        return None
    if np.hypot(*rest.T).sum() / sigma**3 >= _FRAME_GAIN * np.hypot(*w.T).sum():
        return None
    return np.asarray(flow, dtype=np.float64), np.asarray(rest, dtype=np.float64), sigma


class _Slices:
    """The time-slice search shared by `min_clearance` and `close_pairs`.

    Yields batches of candidate pairs (i, j) such that every pair that comes within ``bound[0]``
    of each other at some time is in some batch (pairs may repeat across batches). ``bound`` is a
    one-element list the caller may lower between batches; the search widens no further than the
    value it started with. Requires at least one moving member and t_end > 0.
    """

    def __init__(
        self,
        starts: FloatArray,
        goals: FloatArray,
        t0: FloatArray,
        t1: FloatArray,
        synchronised: bool,
        bound: list[float],
    ) -> None:
        self.starts, self.goals, self.t0, self.t1 = starts, goals, t0, t1
        self.bound = bound
        self.t_end = float(t1.max(initial=0.0))
        dur = t1 - t0
        speed = np.where(dur > 0, np.hypot(*(goals - starts).T) / np.where(dur > 0, dur, 1.0), 0.0)
        vmax = float(speed.max(initial=0.0))
        # A synchronized fleet that moves mostly as one affine flow (a rotation, a scaling, a
        # translation) is searched in coordinates that flow with it (`_comoving_frame`): there the
        # members move only by what the flow does not explain.
        self.frame = _comoving_frame(starts, goals) if synchronised and vmax > 0 else None
        self.sigma = 1.0
        if self.frame is not None:
            _, rest, self.sigma = self.frame
            speed = np.hypot(*rest.T) / (self.sigma * self.sigma * float(dur[0]))
            vmax = float(speed.max(initial=0.0))
        self.dur0 = float(dur[0])
        # Speed classes: class c holds members with speed in (vmax / 2^(c+1), vmax / 2^c] (the
        # last class everything slower, standing members too) and cuts time into slices 2^c times
        # longer than class 0's, so every member moves at most `closing` per slice of its own
        # class and stays within closing / 2 of where it is at the slice's middle. Slices nest: a
        # slice of a slower class holds whole slices of the faster ones. Two members within
        # `bound` at some time within a slice of the faster one's class are then within
        # bound + closing at those middles. A pair is looked for in the faster member's slices
        # only, so slow members are indexed rarely: the work follows each member's own path
        # length, not the fastest member's.
        classes = _SPEED_CLASSES if vmax > 0.0 else 1
        span = vmax * self.t_end
        factor = _SLICE_CLOSING_SYNCHRONISED if synchronised else _SLICE_CLOSING
        k0 = min(max(math.ceil(span / (factor * max(bound[0], 1e-9))), 1), _MAX_SLICES)
        step = 1 << (classes - 1)
        self.k0 = -(-k0 // step) * step
        self.closing = span / self.k0
        with np.errstate(divide="ignore", invalid="ignore"):
            level = np.floor(np.log2(vmax / speed))
        level = np.minimum(np.nan_to_num(level, nan=classes - 1, posinf=classes - 1), classes - 1)
        self.members = [np.flatnonzero(level == c) for c in range(classes)]

    def _where(self, idx: IntArray, t: float) -> FloatArray:
        if self.frame is None:
            return _positions(self.starts[idx], self.goals[idx], self.t0[idx], self.t1[idx], t)
        flow, rest, _ = self.frame
        u = min(max((t - float(self.t0[0])) / self.dur0, 0.0), 1.0)
        back = np.linalg.inv(np.eye(2) + u * flow)
        return self.starts[idx] + u * (rest[idx] @ back.T)

    def halves(self) -> list[tuple[int, int]]:
        """The slices cut in two ranges that share no tree (each starts where every class starts a
        slice of its own), for two threads; one range when there is no such cut."""
        step = 1 << (len(self.members) - 1)
        cut = (self.k0 // step // 2) * step
        return [(0, cut), (cut, self.k0)] if cut > 0 else [(0, self.k0)]

    def __iter__(self) -> Iterator[tuple[IntArray, IntArray]]:
        return self.search(0, self.k0)

    def search(self, first: int, end: int) -> Iterator[tuple[IntArray, IntArray]]:
        """The batches of slices first .. end - 1 (``first`` a multiple of the slowest class's
        slice, as `halves` gives)."""
        members = self.members
        classes = len(members)
        trees: list[cKDTree | None] = [None] * classes
        for s0 in range(first, end):
            fresh = [c for c in range(classes) if s0 % (1 << c) == 0 and members[c].size]
            for c in fresh:
                slices = self.k0 >> c
                t = ((s0 >> c) + 0.5) * (self.t_end / slices)
                # Unbalanced, uncompacted trees build about twice as fast and query as fast here.
                trees[c] = cKDTree(
                    self._where(members[c], t), balanced_tree=False, compact_nodes=False
                )
            for c in fresh:
                tree = trees[c]
                assert tree is not None
                # Within `bound` in the plane is within bound / sigma in a flowing frame.
                reach = (self.bound[0] / self.sigma + self.closing) * (1 + 1e-9)
                found = tree.query_pairs(reach, output_type="ndarray")
                left = [members[c][found[:, 0]]]
                right = [members[c][found[:, 1]]]
                for slower in range(c + 1, classes):
                    other = trees[slower]
                    if other is None:
                        continue
                    m = tree.sparse_distance_matrix(other, reach, output_type="ndarray")
                    left.append(members[c][m["i"]])
                    right.append(members[slower][m["j"]])
                i = np.concatenate(left).astype(np.intp)
                j = np.concatenate(right).astype(np.intp)
                if i.size:
                    yield i, j


def _synchronised_distance(
    starts: FloatArray, goals: FloatArray
) -> Callable[[IntArray, IntArray], tuple[FloatArray, FloatArray]]:
    """A function of (i, j) giving the exact minimum distance of members i[k], j[k] moving
    together from starts to goals, and the progress u in [0, 1] where it is reached: the relative
    motion is one linear piece s + u w, least at u = -(s . w) / (w . w). (Coordinates apart and
    contiguous: the candidate pairs are many, and this is most of the search's time.)"""
    sx, sy = np.ascontiguousarray(starts[:, 0]), np.ascontiguousarray(starts[:, 1])
    wx = np.ascontiguousarray(goals[:, 0]) - sx
    wy = np.ascontiguousarray(goals[:, 1]) - sy

    def distance(i: IntArray, j: IntArray) -> tuple[FloatArray, FloatArray]:
        dsx, dsy, dwx, dwy = sx[i] - sx[j], sy[i] - sy[j], wx[i] - wx[j], wy[i] - wy[j]
        den = dwx * dwx + dwy * dwy
        num = -(dsx * dwx + dsy * dwy)
        u = np.clip(num / np.where(den > 0, den, 1.0), 0.0, 1.0)
        return np.hypot(dsx + u * dwx, dsy + u * dwy), u

    return distance


def schedule(
    starts: ArrayLike, goals: ArrayLike, t0: ArrayLike, t1: ArrayLike, names: tuple[str, str]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """A motion schedule checked once: ``starts`` and ``goals`` (N, 2) finite metres, row for
    row, and (N,) finite times with every end ``t1`` at or after its start ``t0`` (``names``:
    the two time arguments as the caller calls them). Plain lists are taken."""
    s = as_points(starts, "starts", allow_empty=True)
    g = as_points(goals, "goals", allow_empty=True)
    if g.shape != s.shape:
        raise InputError(f"goals: one per start, got {len(s)} starts and {len(g)} goals")
    times = []
    for name, value in zip(names, (t0, t1), strict=True):
        try:
            t = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name}: not an array of numbers ({exc})") from None
        if t.shape != (len(s),):
            raise InputError(f"{name}: expected shape ({len(s)},), one per start, got {t.shape}")
        if not np.isfinite(t).all():
            i = int(np.flatnonzero(~np.isfinite(t))[0])
            raise InputError(f"{name}[{i}]: must be finite, got {t[i]}")
        times.append(t)
    late = times[1] < times[0]
    if late.any():
        i = int(np.flatnonzero(late)[0])
        raise InputError(
            f"{names[1]}[{i}]: a motion cannot end before it starts "
            f"({names[0]}[{i}] = {times[0][i]:g}, {names[1]}[{i}] = {times[1][i]:g} s)"
        )
    return s, g, times[0], times[1]


def min_clearance(
    starts: FloatArray, goals: FloatArray, t0: FloatArray, t1: FloatArray
) -> tuple[float, tuple[int, int], float]:
    """Exact minimum centre-to-centre distance between any two members over the whole schedule.

    ``starts``, ``goals``: (N, 2) metres; member i moves straight between them from time
    ``t0[i]`` to ``t1[i]`` (seconds, (N,), ``t1 >= t0``). Returns (distance, (i, j), time). With
    fewer than two members, (inf, (-1, -1), 0.0).

    Raises
    ------
    fleetform.errors.InputError
        Shapes that do not match, NaN or infinite values, or a motion that ends before it starts.
    """
    starts, goals, t0, t1 = schedule(starts, goals, t0, t1, ("t0", "t1"))
    return _min_clearance(starts, goals, t0, t1)


def _min_clearance(
    starts: FloatArray, goals: FloatArray, t0: FloatArray, t1: FloatArray
) -> tuple[float, tuple[int, int], float]:
    n = len(starts)
    if n < 2:
        return math.inf, (-1, -1), 0.0
    synchronised = bool(np.all(t0 == t0[0]) and np.all(t1 == t1[0]))

    together = _synchronised_distance(starts, goals)

    def exact(i: IntArray, j: IntArray) -> tuple[FloatArray, FloatArray]:
        if synchronised:
            d, u = together(i, j)
            return d, t0[0] + u * (t1[0] - t0[0])
        return pair_min_distance(starts, goals, t0, t1, i, j)

    if n <= _SMALL:
        i, j = _all_pairs(n)
        d, tm = exact(i, j)
        k = int(np.argmin(d))
        return float(d[k]), (int(i[k]), int(j[k])), float(tm[k])

    d0, nn0 = cKDTree(starts).query(starts, k=2)
    i0 = int(np.argmin(d0[:, 1]))
    best = float(d0[i0, 1])  # attained at t = 0: an upper bound of the minimum
    best_pair = (min(i0, int(nn0[i0, 1])), max(i0, int(nn0[i0, 1])))
    best_t = 0.0
    moving = bool(np.any((t1 > t0) & np.any(goals != starts, axis=1)))
    if not moving or float(t1.max(initial=0.0)) <= 0.0:
        return best, best_pair, best_t
    bound = [best]
    for i, j in _Slices(starts, goals, t0, t1, synchronised, bound):
        d, tm = exact(i, j)
        k = int(np.argmin(d))
        if d[k] < bound[0]:
            bound[0], best_t = float(d[k]), float(tm[k])
            best_pair = (int(min(i[k], j[k])), int(max(i[k], j[k])))
    return bound[0], best_pair, best_t


def close_pairs(starts: FloatArray, goals: FloatArray, reach: float) -> IntArray:
    """Every pair (i < j) that comes closer than ``reach`` while all members move together
    (synchronized straight-line motion from ``starts`` to ``goals``), as a (P, 2) array sorted by
    i, then j. Exhaustive: the same time-slice search as `min_clearance`, with a fixed bound."""
    n = len(starts)
    if n < 2 or not reach > 0.0:
        return np.zeros((0, 2), dtype=np.intp)
    if n <= _SMALL:
        i, j = _all_pairs(n)
    elif not np.any(goals != starts):
        found = cKDTree(starts).query_pairs(reach, output_type="ndarray")
        i, j = found[:, 0].astype(np.intp), found[:, 1].astype(np.intp)
    else:
        # Candidates are many times the close pairs and repeat across slices: each batch is
        # tested at once, and only the close ones are kept and made unique. Large fleets search
        # the two halves of the slices side by side (numpy and the k-d trees let go of the
        # interpreter, so two cores share the work).
        z = np.zeros(n)
        together = _synchronised_distance(starts, goals)
        slices = _Slices(starts, goals, z, z + 1.0, True, [float(reach)])

        def keys(first: int, end: int) -> list[NDArray[np.int64]]:
            kept: list[NDArray[np.int64]] = []
            for i, j in slices.search(first, end):
                d, _ = together(i, j)
                near = d < reach
                lo, hi = np.minimum(i[near], j[near]), np.maximum(i[near], j[near])
                kept.append(lo.astype(np.int64) * n + hi)
            return kept

        ranges = slices.halves() if n >= THREADS_MIN else [(0, slices.k0)]
        if len(ranges) == 2:
            with ThreadPoolExecutor(1) as pool:
                other = pool.submit(keys, *ranges[1])
                kept = keys(*ranges[0]) + other.result()
        else:
            kept = keys(0, slices.k0)
        key = np.unique(np.concatenate(kept)) if kept else np.zeros(0, dtype=np.int64)
        return np.column_stack([key // n, key % n]).astype(np.intp)
    d, _ = _synchronised_distance(starts, goals)(i, j)
    keep = d < reach
    pairs = np.sort(np.column_stack([i[keep], j[keep]]), axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def verify_motion(
    starts: FloatArray,
    goals: FloatArray,
    start_times: FloatArray,
    durations: FloatArray,
    *,
    obstacles: FloatArray | None = None,
) -> tuple[float, int]:
    """(min centre-to-centre clearance over the schedule, number of properly crossing pairs).

    Robots move straight from ``starts`` to ``goals`` ((N, 2), metres) between ``start_times`` and
    ``start_times + durations`` (seconds); obstacles ((K, 2), metres) stand still. Crossings count
    robot trajectories only.

    Raises
    ------
    fleetform.errors.InputError
        Shapes that do not match (one goal, start time and duration per robot), NaN or infinite
        values, or a negative duration.
    """
    try:
        t0_in = np.asarray(start_times, dtype=np.float64)
        dur = np.asarray(durations, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"start_times, durations: not arrays of numbers ({exc})") from None
    if dur.shape == t0_in.shape and (dur < 0).any():
        i = int(np.flatnonzero(dur < 0)[0])
        raise InputError(f"durations[{i}]: must be >= 0 seconds, got {dur[i]:g}")
    end = t0_in + dur if dur.shape == t0_in.shape else dur
    s, g, t0, t1 = schedule(starts, goals, t0_in, end, ("start_times", "durations"))
    o = as_points(obstacles if obstacles is not None else [], "obstacles", allow_empty=True)
    crossings = int(len(crossing_pairs(s, g)))
    if len(o):
        s = np.concatenate([s, o])
        g = np.concatenate([g, o])
        t0 = np.concatenate([t0, np.zeros(len(o))])
        t1 = np.concatenate([t1, np.zeros(len(o))])
    clearance, _, _ = _min_clearance(s, g, t0, t1)
    return clearance, crossings
