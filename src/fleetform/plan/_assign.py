"""Assignment strategies: which slot each member (robot or obstacle) takes.

Every function takes ``starts`` (M, 2) and ``slots`` (M, 2) in one frame (metres) and returns an (M,)
int array ``a`` with ``a[i]`` the slot of member i, a permutation of range(M).

* ``assign_min_length``: the exact minimum of the total distance, Eq. (11). By Lemma 1 no two of its
  segments properly cross (a crossing pair could be swapped for a strictly shorter total).
* ``assign_min_squared``: the exact minimum of the sum of squared distances. Executed as synchronised
  straight-line motion, robots starting at least Delta apart and going to slots at least Delta apart
  stay at least Delta / sqrt(2) apart (Turpin, Michael and Kumar, CAPT, IJRR 2014).
* ``assign_paper``: Section 4.2's strategy as written (left/right groups by the principal axis,
  sorted top to bottom and left to right, combined sub-groups of one or two, Lemma 1 inside each).
* ``assign_fast``: near-minimum total distance for large fleets in O(M log M)-like time: large fleets
  are first cut into parts by lines that no path needs to cross; in each part a multilevel
  scheme (equal-size clusters of starts and of slots, clusters matched recursively on their centroids,
  exact solves inside matched clusters), exact re-solves on windows of neighbouring robots, and an
  uncrossing pass that swaps any properly crossing pair until none is left.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from fleetform._fields import is_real
from fleetform.errors import InputError
from fleetform.geometry import as_points, least_separation
from fleetform.plan._verify import (
    _SMALL,
    SegmentIndex,
    _properly_cross,
    _synchronised_distance,
    close_pairs,
    crossing_pairs,
)

log = logging.getLogger(__name__)

__all__ = [
    "assign_fast",
    "assign_min_length",
    "assign_min_squared",
    "assign_paper",
    "assign_swap_stable",
    "capt_bound",
    "lemma1_pair",
    "swap_stable",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

# Exact solves below this size in `assign_fast` (a dense M x M problem stays small).
_FAST_EXACT_MAX = 700
# Members per cluster at each level of `assign_fast`.
_FAST_CLUSTER = 8
# Members per window in the exact re-solve passes of `assign_fast`.
_FAST_WINDOW = 64
# The coarsest level of the multilevel scheme is solved exactly up to this size, cut in two above.
_EXACT_SPLIT = 350
# Crossing pieces up to this size are re-solved whole by `uncross`, larger ones by windows.
_UNCROSS_EXACT_MAX = 200
# Fleets above this size are first cut into parts of at most this size (`_cut_into_parts`).
_FAST_PART = 5000
# Directions tried for each cut.
_CUT_DIRECTIONS = 16
# Above twice this many members, `_cut` ranks its directions on a sample of about this many.
_CUT_SAMPLE = 10_000
# Guide clusters per part: the coarse flow that guides the cuts (`_coarse_flow`) resolves each
# part into about this many clusters.
_GUIDE_CLUSTERS_PER_PART = 150

# Axis turn (radians) that orders members tied along a principal axis by their place across it.
_TIE_TURN = 1e-7

# `assign_swap_stable`: swap rounds among members within this many metres of each other at these
# moments of the motion (fractions of it), at most this many rounds.
_NEIGHBOUR_REACH = 2.0
_NEIGHBOUR_TIMES = (0.0, 0.5, 1.0, 0.25, 0.75)
_NEIGHBOUR_ROUNDS = 3
# Before them, exact re-solves on windows of this many members near each other at these moments.
_SQUARED_WINDOW = 128
_WINDOW_TIMES = (0.25, 0.75)
# Its certificate loop: at most this many rounds; when more than this many times sqrt(M) members
# changed in one round, the whole fleet is searched again instead of the changed members' pairs.
_SWAP_ROUNDS_MAX = 10_000
_RESEARCH_SQRT = 1.5
# Member pairs evaluated at once by `_pairs_of` (bounds its memory).
_PAIRS_BLOCK = 2_000_000

# Below this many members the exact solve is so small that shifting its costs (`_assign_local`)
# costs more than it saves.
_LOCAL_SHIFT_MIN = 16


def _solve(cost: FloatArray) -> IntArray:
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(cost.shape[0], dtype=np.intp)
    out[rows] = cols
    return out


def members_and_slots(
    starts: ArrayLike, slots: ArrayLike, *, names: tuple[str, str] = ("starts", "slots")
) -> tuple[FloatArray, FloatArray]:
    """The public assignments' input checked once: two (N, 2) arrays of finite metres, one slot
    per member (a mismatch was an IndexError deep in the fast scheme, NaN a bare ValueError from
    scipy)."""
    s = as_points(starts, names[0])
    q = as_points(slots, names[1])
    if len(q) != len(s):
        raise InputError(
            f"{names[1]}: one per member, got {len(s)} {names[0]} and {len(q)} {names[1]}"
        )
    return s, q


def assign_min_length(starts: FloatArray, slots: FloatArray) -> IntArray:
    """Exact minimum total distance, Eq. (11) (scipy's linear_sum_assignment)."""
    starts, slots = members_and_slots(starts, slots)
    return _solve(cdist(starts, slots))


def _assign_local(starts: FloatArray, slots: FloatArray, squared: bool = False) -> IntArray:
    """`assign_min_length` for a small group moving roughly together, as the fast scheme's
    clusters and windows do.

    Distances are shifted by a potential per row and per column, which changes no assignment's
    rank (every assignment's total moves by the same constant): the first-order part e . (q - s)
    of |q - s| along the group's mean direction e is removed. When all members travel far the
    same way, the plain costs differ little relative to their size and the shortest augmenting
    paths explore nearly every column; without their common linear part they do not.
    """
    if squared:
        # |s + d - q|^2 = |s - q|^2 + 2 d . (s - q) + |d|^2: the same potentials as below, exactly.
        d = slots.mean(axis=0) - starts.mean(axis=0)
        return _solve(cdist(starts + d, slots, "sqeuclidean"))
    cost = cdist(starts, slots)
    if len(starts) < _LOCAL_SHIFT_MIN:
        return _solve(cost)
    d = slots.mean(axis=0) - starts.mean(axis=0)
    norm = float(np.hypot(d[0], d[1]))
    if norm > 0.0:
        e = d / norm
        cost -= (slots @ e)[None, :]
        cost += (starts @ e)[:, None]
    return _solve(cost)


def assign_min_squared(starts: FloatArray, slots: FloatArray) -> IntArray:
    """Exact minimum of the sum of squared distances (the CAPT assignment)."""
    starts, slots = members_and_slots(starts, slots)
    return _solve(cdist(starts, slots, "sqeuclidean"))


def lemma1_pair(p: FloatArray, q: FloatArray, f: FloatArray, g: FloatArray) -> bool:
    """Lemma 1 on two members p, q and two slots f, g: True to keep (p->f, q->g), False to swap.

    The pairing with the smaller total length wins; on equal totals (aligned points, Fig. 12(b)) the
    one with the smaller longest edge.
    """
    d_keep = (float(np.hypot(*(p - f))), float(np.hypot(*(q - g))))
    d_swap = (float(np.hypot(*(p - g))), float(np.hypot(*(q - f))))
    s_keep, s_swap = sum(d_keep), sum(d_swap)
    if not np.isclose(s_keep, s_swap, rtol=1e-12, atol=1e-12):
        return s_keep < s_swap
    return max(d_keep) <= max(d_swap)


def _left_right(x: FloatArray, n_left: int) -> tuple[IntArray, IntArray]:
    # The n_left members nearest the left (smallest x); ties broken by index for determinism.
    order = np.lexsort((np.arange(x.size), x))
    return order[:n_left], order[n_left:]


def _top_bottom_left_right(p: FloatArray, idx: IntArray) -> IntArray:
    # Ranking criterion (ii): top to bottom (y descending), then left to right (x ascending).
    return idx[np.lexsort((p[idx, 0], -p[idx, 1]))]


def assign_paper(starts_pyramid: FloatArray, slots_pyramid: FloatArray) -> IntArray:
    """Section 4.2's strategy as written. Both arrays in the PYRAMID frame (y the principal axis).

    1. The leader: the member nearest to slot 0 (Fig. 14's caption) takes slot 0.
    2. Ranking criterion (i): the other members and slots are split by the principal axis (x = 0) into
       left and right groups with |N_L - N_R| <= 1 and equal counts on both sides; members and slots
       nearest the axis are moved across when the counts do not match.
    3. Ranking criterion (ii): each group sorted top to bottom, then left to right.
    4. Consecutive sub-groups of one or two; sub-groups of the same rank form a combined sub-group,
       matched inside by Lemma 1.
    """
    starts_pyramid, slots_pyramid = members_and_slots(
        starts_pyramid, slots_pyramid, names=("starts_pyramid", "slots_pyramid")
    )
    m = len(starts_pyramid)
    out = np.empty(m, dtype=np.intp)
    leader = int(np.argmin(np.hypot(*(starts_pyramid - slots_pyramid[0]).T)))
    out[leader] = 0
    members = np.delete(np.arange(m), leader)
    targets = np.arange(1, m)
    rest = m - 1
    if rest == 0:
        return out
    n_left_natural = int(np.count_nonzero(starts_pyramid[members, 0] < 0.0))
    n_left = int(np.clip(n_left_natural, rest // 2, rest - rest // 2))
    mem_l, mem_r = _left_right(starts_pyramid[members, 0], n_left)
    slot_l, slot_r = _left_right(slots_pyramid[targets, 0], n_left)
    for mem_side, slot_side in (
        (members[mem_l], targets[slot_l]),
        (members[mem_r], targets[slot_r]),
    ):
        ranked_m = _top_bottom_left_right(starts_pyramid, mem_side)
        ranked_s = _top_bottom_left_right(slots_pyramid, slot_side)
        for k in range(0, ranked_m.size, 2):
            pm, ps = ranked_m[k : k + 2], ranked_s[k : k + 2]
            if pm.size == 1:
                out[pm[0]] = ps[0]
                continue
            keep = lemma1_pair(
                starts_pyramid[pm[0]],
                starts_pyramid[pm[1]],
                slots_pyramid[ps[0]],
                slots_pyramid[ps[1]],
            )
            out[pm[0]], out[pm[1]] = (ps[0], ps[1]) if keep else (ps[1], ps[0])
    return out


def _leaves(points: FloatArray, size: int) -> tuple[IntArray, IntArray]:
    """Split all members recursively along principal axes into leaves of ``size`` (the last leaf
    of a node takes the remainder). Returns (order, bounds): leaf k is order[bounds[k]:bounds[k+1]],
    leaves in tree order (left before right), so the remainder leaf is the last.

    A node of q * size + r members (q >= 2) splits at (q // 2) * size along its principal axis.
    All nodes of one depth split together: per-node moments by segment sums, one sort by (node,
    position along its axis), so the cost is a few array passes per depth, not a call per node.
    """
    n = len(points)
    order = np.arange(n)
    bounds = np.array([0, n], dtype=np.intp)
    while True:
        count = np.diff(bounds)
        q = count // size
        split = q >= 2
        if not split.any():
            return order, bounds
        first = bounds[:-1]
        node = np.repeat(np.arange(count.size), count)
        p = points[order]
        mean = np.add.reduceat(p, first, axis=0) / count[:, None]
        c = p - mean[node]
        sxx = np.add.reduceat(c[:, 0] * c[:, 0], first)
        syy = np.add.reduceat(c[:, 1] * c[:, 1], first)
        sxy = np.add.reduceat(c[:, 0] * c[:, 1], first)
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # principal axis of a 2 x 2 covariance
        # Turned by a hair, so that members tied along the axis (a row of lattice slots) are
        # ordered across it and each side of a split stays in one piece.
        theta += _TIE_TURN
        along = p[:, 0] * np.cos(theta)[node] + p[:, 1] * np.sin(theta)[node]
        # Sort by node, then along: one float key node + position in [0, 1) along its axis.
        lo = np.minimum.reduceat(along, first)
        span = np.maximum.reduceat(along, first) - lo
        scale = 1.0 / np.where(span > 0, span * (1.0 + 1e-9), 1.0)
        key = (along - lo[node]) * scale[node]
        moving = np.flatnonzero(split[node])
        order[moving] = order[moving][np.argsort(node[moving] + key[moving])]
        cuts = first[split] + (q[split] // 2) * size
        bounds = np.sort(np.concatenate([bounds, cuts]))


def _clusters(points: FloatArray, size: int) -> list[IntArray]:
    order, bounds = _leaves(points, size)
    return np.split(order, bounds[1:-1])


def _clusters_and_centroids(points: FloatArray, size: int) -> tuple[list[IntArray], FloatArray]:
    """`_clusters` and the centroids of all of them but the last (the remainder leaf)."""
    order, bounds = _leaves(points, size)
    count = np.diff(bounds)[:-1]
    if count.size == 0:
        return [order], np.zeros((0, 2))
    centroids = np.add.reduceat(points[order[: bounds[-2]]], bounds[:-2], axis=0) / count[:, None]
    return np.split(order, bounds[1:-1]), centroids


def _multilevel(
    starts: FloatArray, slots: FloatArray, exact_max: int = _FAST_EXACT_MAX, squared: bool = False
) -> IntArray:
    m = len(starts)
    if m <= exact_max:
        return _coarsest(starts, slots, squared)
    # All leaves hold exactly _FAST_CLUSTER members except the last of each tree (the remainder);
    # the two remainder leaves are matched to each other, the rest through their centroids.
    c_start, cen_start = _clusters_and_centroids(starts, _FAST_CLUSTER)
    c_slot, cen_slot = _clusters_and_centroids(slots, _FAST_CLUSTER)
    pairing = _multilevel(cen_start, cen_slot, exact_max, squared)
    out = np.empty(m, dtype=np.intp)
    for i, j in enumerate(pairing):
        a, b = c_start[i], c_slot[j]
        out[a] = b[_assign_local(starts[a], slots[b], squared)]
    a, b = c_start[-1], c_slot[-1]
    out[a] = b[_assign_local(starts[a], slots[b], squared)]
    # Exact re-solves on windows of this level: they repair what matching whole clusters got
    # wrong, at this level's scale, before the finer level inherits it. Three partitions (by goal,
    # by start, by midpoint) so that neighbours share a window in at least one pass.
    _resolve_windows(starts, slots, out, slots[out], squared)
    _resolve_windows(starts, slots, out, starts, squared)
    _resolve_windows(starts, slots, out, 0.5 * (starts + slots[out]), squared)
    return out


def _sides(
    starts: FloatArray, slots: FloatArray, line: tuple[FloatArray, float]
) -> tuple[tuple[IntArray, IntArray], tuple[IntArray, IntArray]]:
    """(members, slots) below a `_cut` line and (members, slots) above it, as indices."""
    u, t = line
    low_members = starts @ u < t
    low_slots = slots @ u < t
    return (np.flatnonzero(low_members), np.flatnonzero(low_slots)), (
        np.flatnonzero(~low_members),
        np.flatnonzero(~low_slots),
    )


def _coarsest(starts: FloatArray, slots: FloatArray, squared: bool = False) -> IntArray:
    """The multilevel scheme's coarsest level: exact up to _EXACT_SPLIT members; above, cut in two
    by a `_cut` line (guided by a coarser multilevel solve) and each side solved the same way, since
    one dense exact solve of 600-700 members costs more than all the other levels together."""
    m = len(starts)
    if squared:
        # Squared distances solve several times faster (a 700-member solve takes tens of
        # milliseconds), and a cut would send pairs across it the wrong way: +2 % on a 5,000 grid.
        return _solve(cdist(starts, slots, "sqeuclidean"))
    if m <= _EXACT_SPLIT:
        return _solve(cdist(starts, slots))
    guide = slots[_multilevel(starts, slots, _EXACT_SPLIT // 4)]
    line = _cut(starts, slots, guide)
    if line is None:
        return _solve(cdist(starts, slots))
    out = np.empty(m, dtype=np.intp)
    for members, held in _sides(starts, slots, line):
        out[members] = held[_coarsest(starts[members], slots[held])]
    return out


def _resolve_windows(
    starts: FloatArray,
    slots: FloatArray,
    assignment: IntArray,
    key: FloatArray,
    squared: bool = False,
    size: int = _FAST_WINDOW,
) -> None:
    # Exact re-solve of the members of each window among the slots they already hold: the total can
    # only go down, and no two members of one window cross (or, squared, can gain by a swap) after.
    for idx in _clusters(key, size):
        held = assignment[idx]
        assignment[idx] = held[_assign_local(starts[idx], slots[held], squared)]


def uncross(starts: FloatArray, slots: FloatArray, assignment: IntArray) -> int:
    """Remove every proper crossing, in place; returns the number of rounds it took.

    Each round finds the crossing pairs, groups them into connected pieces and re-solves each piece
    exactly among the slots it holds (a piece of two is Lemma 1's swap). A re-solve never raises the
    total distance and a proper crossing can always be swapped for a strictly shorter total, so the
    total falls strictly every round and the loop ends with no crossing left.
    """
    rounds = 0
    m = len(starts)
    if m < 2:
        return 0
    # A handful of members: all pairs are tested directly, an index would cost more.
    index = SegmentIndex(starts, slots[assignment]) if m > _SMALL else None
    pairs = index.crossings() if index is not None else crossing_pairs(starts, slots[assignment])
    while pairs.size:
        rounds += 1
        log.debug("uncross round %d: %d crossing pairs", rounds, len(pairs))
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
        _, label = connected_components(graph, directed=False)
        involved = np.unique(pairs)
        lab = label[involved]
        order = np.argsort(lab, kind="stable")
        involved, lab = involved[order], lab[order]
        cuts = np.flatnonzero(np.diff(lab)) + 1
        for idx in np.split(involved, cuts):
            if idx.size > _UNCROSS_EXACT_MAX:
                # Too large for one exact solve: exact solves on windows of it, by midpoint.
                held = assignment[idx]
                _resolve_windows(starts[idx], slots, held, 0.5 * (starts[idx] + slots[held]))
                assignment[idx] = held
                # Pairs split between two windows and still crossing: Lemma 1 swaps, disjoint,
                # so the total falls this round even if no window could help.
                inside = pairs[np.isin(pairs[:, 0], idx)]
                g = slots[assignment]
                still = inside[
                    _properly_cross(
                        starts[inside[:, 0]],
                        g[inside[:, 0]],
                        starts[inside[:, 1]],
                        g[inside[:, 1]],
                        0.0,
                    )
                ]
                used = np.zeros(m, dtype=bool)
                for i, j in still.tolist():
                    if not (used[i] or used[j]):
                        assignment[i], assignment[j] = assignment[j], assignment[i]
                        used[i] = used[j] = True
                continue
            held = assignment[idx]
            assignment[idx] = held[_assign_local(starts[idx], slots[held])]
        if index is not None:
            index.update(involved, slots[assignment])
            pairs = index.crossings(involved)
        else:
            pairs = crossing_pairs(starts, slots[assignment])
    return rounds


def _coarse_flow(starts: FloatArray, slots: FloatArray) -> FloatArray:
    """Where each member roughly goes: the centroid of the slot cluster its own cluster is matched
    to by the multilevel scheme (a guide for choosing cuts, not an assignment)."""
    size = min(max(_FAST_PART // _GUIDE_CLUSTERS_PER_PART, 2), 32)
    c_start, cen_start = _clusters_and_centroids(starts, size)
    c_slot, cen_slot = _clusters_and_centroids(slots, size)
    pairing = _multilevel(cen_start, cen_slot)
    guide = np.empty_like(starts)
    for i, j in enumerate(pairing):
        guide[c_start[i]] = cen_slot[j]
    guide[c_start[-1]] = slots[c_slot[-1]].mean(axis=0)
    return guide


def _balanced_cuts(a: FloatArray, b: FloatArray, balance: float) -> tuple[FloatArray, IntArray]:
    """Offsets t along a direction, given members' projections ``a`` and slots' ``b`` on it, that
    leave as many members as slots on each side, strictly between two projections, with between
    ``balance`` and 1 - ``balance`` of the members on the low side; and how many members are there."""
    # A line with k members and k slots below it lies strictly between the larger of the k-th
    # smallest of each and the smaller of the (k+1)-th: two plain sorts, not a merged stable one.
    m = len(a)
    sa, sb = np.sort(a), np.sort(b)
    below = np.maximum(sa[:-1], sb[:-1])
    above = np.minimum(sa[1:], sb[1:])
    k = np.arange(1, m)
    t = 0.5 * (below + above)
    ok = (below < t) & (t < above) & (k >= balance * m) & (k <= (1.0 - balance) * m)
    return t[ok], k[ok]


def _best_line(
    starts: FloatArray, slots: FloatArray, guide: FloatArray, thetas: FloatArray
) -> tuple[FloatArray, float, FloatArray] | None:
    """`_cut`'s choice among the directions ``thetas``: (u, t, [theta]) of the line crossed by the
    fewest guide paths, lines with 30-70 % of the members on either side first, then 10-90 %."""
    m = len(starts)
    best: dict[bool, tuple[float, FloatArray, float, float]] = {}
    for theta in thetas:
        u = np.array([np.cos(theta), np.sin(theta)])
        a, b = starts @ u, slots @ u
        t, low_count = _balanced_cuts(a, b, 0.1)
        if t.size == 0:
            continue
        g = guide @ u
        low, high = np.sort(np.minimum(a, g)), np.sort(np.maximum(a, g))
        crossed = np.searchsorted(low, t) - np.searchsorted(high, t)
        # Fewest guide paths crossed; then the most even split.
        score = crossed + np.abs(low_count - m / 2) / m
        even = (low_count >= 0.3 * m) & (low_count <= 0.7 * m)
        for band in (True, False):
            cand = np.flatnonzero(even) if band else np.arange(t.size)
            if cand.size == 0:
                continue
            i = int(cand[np.argmin(score[cand])])
            if band not in best or score[i] < best[band][0]:
                best[band] = (float(score[i]), u, float(t[i]), float(theta))
    for band in (True, False):
        if band in best:
            _, u, t_best, theta_best = best[band]
            return u, t_best, np.array([theta_best])
    return None


def _cut(
    starts: FloatArray, slots: FloatArray, guide: FloatArray
) -> tuple[FloatArray, float] | None:
    """A line (u, t) with as many members as slots on each side, crossed by as few guide paths
    (start -> rough goal) as _CUT_DIRECTIONS directions allow: near the flow, not across it.
    Lines with 30-70 % of the members on either side come first, then 10-90 %."""
    m = len(starts)
    thetas: FloatArray = np.arange(_CUT_DIRECTIONS, dtype=np.float64) * (np.pi / _CUT_DIRECTIONS)
    if m > 2 * _CUT_SAMPLE:
        # Directions ranked on every k-th member and slot (the same count of each), then the
        # line chosen exactly along the winner: one exact pass instead of _CUT_DIRECTIONS.
        k = m // _CUT_SAMPLE
        rough = _best_line(starts[::k], slots[::k], guide[::k], thetas)
        if rough is not None:
            line = _best_line(starts, slots, guide, rough[2])
            if line is not None:
                return line[0], line[1]
    line = _best_line(starts, slots, guide, thetas)
    if line is not None:
        return line[0], line[1]
    # Starts inside the slots (or the reverse) in every direction: only lines through the middle
    # split both evenly. Find one by bisecting the direction (a ham-sandwich cut): the lower
    # m // 2 members and slots along u, with the gaps after them at the same offset.
    half = m // 2
    if half == 0:
        return None

    def gap_mismatch(theta: float) -> tuple[float, FloatArray]:
        u = np.array([np.cos(theta), np.sin(theta)])
        p = np.partition(starts @ u, (half - 1, half))
        q = np.partition(slots @ u, (half - 1, half))
        return float(p[half - 1] + p[half] - q[half - 1] - q[half]), u

    thetas = np.linspace(0.0, 2.0 * np.pi, 65)
    values = [gap_mismatch(float(th))[0] for th in thetas]
    for i in range(64):
        if (values[i] > 0) == (values[i + 1] > 0):
            continue
        lo, hi, sign = float(thetas[i]), float(thetas[i + 1]), values[i] > 0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if (gap_mismatch(mid)[0] > 0) == sign:
                lo = mid
            else:
                hi = mid
        u = gap_mismatch(0.5 * (lo + hi))[1]
        t, low_count = _balanced_cuts(starts @ u, slots @ u, 0.0)
        t = t[low_count == half]
        if t.size:
            return u, float(t[0])
    return None


def _cut_into_parts(
    starts: FloatArray,
    slots: FloatArray,
    guide: FloatArray,
    members: IntArray,
    held: IntArray,
    out: list[tuple[IntArray, IntArray]],
) -> None:
    """Split (members, slots held) recursively by `_cut` lines into parts of at most _FAST_PART."""
    line = _cut(starts[members], slots[held], guide[members]) if members.size > _FAST_PART else None
    if line is None:
        out.append((members, held))
        return
    for side_members, side_held in _sides(starts[members], slots[held], line):
        _cut_into_parts(starts, slots, guide, members[side_members], held[side_held], out)


def assign_fast(starts: FloatArray, slots: FloatArray) -> IntArray:
    """Near-minimum total distance in O(M log M)-like time; no two segments properly cross.

    Above _FAST_PART members, the fleet is first cut by straight lines, each with as many members
    as slots on either side and chosen along the rough flow (`_coarse_flow`) so that few paths of a
    good assignment would cross it, into parts planned one by one. Every part lies in its own open
    half-plane of each cut above it, so paths of different parts never meet; inside a part the
    multilevel scheme and `uncross` leave no crossing either.
    """
    starts, slots = members_and_slots(starts, slots)
    m = len(starts)
    parts: list[tuple[IntArray, IntArray]] = []
    if m > _FAST_PART:
        guide = _coarse_flow(starts, slots)
        _cut_into_parts(starts, slots, guide, np.arange(m), np.arange(m), parts)
    else:
        parts.append((np.arange(m), np.arange(m)))
    assignment = np.empty(m, dtype=np.intp)
    for members, held in parts:
        p, q = starts[members], slots[held]
        a = _multilevel(p, q)
        uncross(p, q, a)
        assignment[members] = held[a]
    return assignment


def _swap_gain(starts: FloatArray, goals: FloatArray, i: IntArray, j: IntArray) -> FloatArray:
    """Half what swapping the goals of i[k] and j[k] takes off the sum of squared distances:
    -(p_i - p_j) . (g_i - g_j). Positive: the swap lowers the sum (the pair is not swap-stable)."""
    return -np.einsum("ij,ij->i", starts[i] - starts[j], goals[i] - goals[j])


def _swap_disjoint(assignment: IntArray, pairs: IntArray, gain: FloatArray) -> IntArray:
    """Swap the goals of pairs with positive gain, largest gain first, each member at most once
    (so every swap lowers the sum by its own gain). Returns the members that changed."""
    order = np.argsort(-gain, kind="stable")
    used = np.zeros(len(assignment), dtype=bool)
    changed: list[int] = []
    for i, j in pairs[order].tolist():
        if used[i] or used[j]:
            continue
        used[i] = used[j] = True
        assignment[i], assignment[j] = assignment[j], assignment[i]
        changed += (i, j)
    return np.asarray(changed, dtype=np.intp)


def _pairs_of(starts: FloatArray, goals: FloatArray, idx: IntArray, reach: float) -> IntArray:
    """Every pair (i, j), i in ``idx``, j any other member, that comes closer than ``reach`` under
    synchronized motion; each pair once, as (min, max). All pairs of ``idx`` against the fleet,
    in blocks of a bounded size (the index of `close_pairs` costs more for a few members), with
    `close_pairs`' own distance, so that both list the same pairs."""
    m = len(starts)
    distance = _synchronised_distance(starts, goals)
    found: list[IntArray] = []
    block = max(1, _PAIRS_BLOCK // max(m, 1))
    others = np.arange(m)
    for k in range(0, idx.size, block):
        rows = idx[k : k + block]
        i, j = np.repeat(rows, m), np.tile(others, rows.size)
        d, _ = distance(i, j)
        near = (d < reach) & (i != j)
        found.append(np.column_stack([i[near], j[near]]))
    if not found:
        return np.zeros((0, 2), dtype=np.intp)
    pairs = np.sort(np.concatenate(found), axis=1)
    return np.unique(pairs, axis=0) if len(pairs) else pairs


def _neighbour_swaps(starts: FloatArray, slots: FloatArray, assignment: IntArray) -> None:
    """Swap rounds among members near each other at a few moments of the synchronized motion:
    cheap, and they remove most pairs that could gain by a swap before the exhaustive search."""
    for _ in range(_NEIGHBOUR_ROUNDS):
        changed = 0
        for u in _NEIGHBOUR_TIMES:
            goals = slots[assignment]
            where = starts + u * (goals - starts)
            pairs = cKDTree(where).query_pairs(_NEIGHBOUR_REACH, output_type="ndarray")
            gain = _swap_gain(starts, goals, pairs[:, 0], pairs[:, 1])
            better = gain > 0
            if better.any():
                changed += _swap_disjoint(assignment, pairs[better], gain[better]).size
        if changed == 0:
            return


def assign_swap_stable(
    starts: FloatArray, slots: FloatArray, *, reach: float | None = None
) -> IntArray:
    """Near-minimum sum of squared distances, swap-stable for every pair that could come close.

    No pair of members whose synchronized straight paths come closer than ``reach`` can lower the
    sum of squared distances by swapping goals; the pairs are found exhaustively (`close_pairs`).
    ``reach`` defaults to Delta / sqrt(2), Delta the smaller of the least start separation and the
    least slot separation (`capt_bound`); `plan_formation` passes the larger of that and
    2 x radius. A swap-stable pair has (p_i - p_j) . (g_i - g_j) >= 0, so its distance at
    progress u, squared, (1 - u)^2 |dp|^2 + u^2 |dg|^2 + 2 u (1 - u) dp . dg, stays at least
    |dp|^2 |dg|^2 / (|dp|^2 + |dg|^2) >= Delta^2 / 2 (CAPT's argument, pairwise): a pair closer
    than Delta / sqrt(2) cannot be swap-stable, so when none is left unstable, none is that close,
    and the plan keeps CAPT's bound, min clearance >= Delta / sqrt(2), without the exact solve.

    1. The multilevel scheme on squared distances, on the whole fleet; exact re-solves on windows
       of members near each other at two moments of the motion.
    2. `_neighbour_swaps`.
    3. `close_pairs` at ``reach``; the pairs that gain by a swap are swapped (disjoint, largest
       gain first) and only the pairs of the members that changed are searched again, against
       the whole fleet, until no close pair gains. Every swap lowers the sum, so this ends; a
       bound on the rounds (never reached in the benchmarks) stops it regardless, and then the
       plan claims no guarantee (`swap_stable`).
    """
    starts, slots = members_and_slots(starts, slots)
    if reach is not None and not (is_real(reach) and math.isfinite(reach) and reach >= 0):
        raise InputError(f"reach: must be a finite number of metres >= 0 or None, got {reach!r}")
    return swap_stable(starts, slots, reach=reach)[0]


def swap_stable(
    starts: FloatArray, slots: FloatArray, *, reach: float | None = None
) -> tuple[IntArray, bool]:
    """`assign_swap_stable`'s assignment and whether it is proven swap-stable at ``reach``
    (False only when the round bound stopped the certificate loop)."""
    m = len(starts)
    if m <= _FAST_EXACT_MAX:
        # The exact optimum: no pair at all can gain by a swap.
        return _solve(cdist(starts, slots, "sqeuclidean")), True
    assignment = _multilevel(starts, slots, _FAST_EXACT_MAX, squared=True)
    # Exact re-solves on windows of members near each other at a quarter and three quarters of
    # the motion: what the multilevel scheme's clusters got wrong between them (uniform random
    # starts, 2,000 robots: from +1.0 % to +0.5 % over the exact minimum).
    for u in _WINDOW_TIMES:
        key = starts + u * (slots[assignment] - starts)
        _resolve_windows(starts, slots, assignment, key, squared=True, size=_SQUARED_WINDOW)
    _neighbour_swaps(starts, slots, assignment)
    if reach is None:
        reach = _capt(starts, slots)
    if not reach > 0.0:
        return assignment, True  # a bound of 0 holds for any plan
    pairs = close_pairs(starts, slots[assignment], reach)
    # Re-listing the changed members' pairs costs about |changed| x m, a whole new search about
    # m^1.5 (its slices follow the paths' lengths): past about 1.5 sqrt(m) changed members
    # (a few hundred at 100,000) the whole search is cheaper.
    research = _RESEARCH_SQRT * math.sqrt(m)
    for rounds in range(_SWAP_ROUNDS_MAX):
        goals = slots[assignment]
        gain = _swap_gain(starts, goals, pairs[:, 0], pairs[:, 1])
        better = gain > 0
        if not better.any():
            log.debug("swap-stable after %d rounds; %d close pairs left", rounds, len(pairs))
            return assignment, True
        changed = _swap_disjoint(assignment, pairs[better], gain[better])
        goals = slots[assignment]
        if changed.size > research:
            pairs = close_pairs(starts, goals, reach)
        else:
            keep = ~np.isin(pairs, changed).any(axis=1)
            pairs = np.concatenate([pairs[keep], _pairs_of(starts, goals, changed, reach)])
    log.warning("swap-stable: stopped after %d rounds with pairs left", _SWAP_ROUNDS_MAX)
    return assignment, False


def capt_bound(starts: FloatArray, slots: FloatArray) -> float:
    """CAPT's clearance bound Delta / sqrt(2) (Delta: the smaller of the least start separation and
    the least slot separation): what a swap-stable assignment keeps between any two members under
    synchronized straight-line motion."""
    return _capt(*members_and_slots(starts, slots))


def _capt(starts: FloatArray, slots: FloatArray) -> float:
    return min(least_separation(starts)[0], least_separation(slots)[0]) / math.sqrt(2.0)
