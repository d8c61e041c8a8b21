"""Sound identification of large noisy fleets: every candidate but the truth ruled out by the bounds.

Beyond the paper. In a fleet of thousands, a detection has thousands of Eq. (9) candidates (2,200 at
10,000 robots with the paper's noise), and no tolerance picks the true partner from a pairwise
error. Here a detection is identified only when the noise bounds (``NoiseBounds``: every relative
position within rho of the truth, one compass error per robot within gamma, a robot sees exactly
the robots within the sensing range R) exclude every other robot. Every rule below is a necessary
condition of the true pair, derived from the bounds alone, so the true pair always passes and a
detection left with one candidate is identified rightly (whenever the reports obey the bounds).
With ``X_a = Rot(c_i)(p_k - p_i + n_a)`` (Eq. 8), ``|n| <= rho``, ``|c| <= gamma``, ``s = sin gamma``:

1. *Both directions.* k sees i as well (the range is the same for both), at ``X_b`` with
   ``|X_a + X_b| <= 2 rho + 2 s min(R, |X_a| + rho)`` and ``| |X_a| - |X_b| | <= 2 rho``.
2. *What i sees, k must see.* For another detection e of i, ``X_e - X_a`` is robot j as seen from
   k, turned by i's compass only: ``|p_j - p_k| <= |X_e - X_a| + 2 rho``. When that is within R, k
   sees j: some other detection f of k has ``|X_f - (X_e - X_a)| <= 3 rho + 2 s (|X_e - X_a| + 2
   rho)``. The same from k's side (``X_f - X_b`` against i's detections).
3. *Triangles.* The j of rule 2 is the same robot for both: some candidate of e and some candidate
   of f belong to one robot. Pairs without such support are removed, round after round, until
   every pair left is supported (arc consistency; the true pairs always are). A detection left
   with no candidate is of no robot of the fleet (a NAO not in it; or a report beyond the
   bounds), and its j asks nothing: a fault stays near its robot, where it removed the true
   pairs of everyone who saw that robot, and theirs in turn, through the whole fleet.
4. *Each robot once.* A robot sees each other robot once: a detection whose candidates all belong
   to robot k takes k away from the robot's other detections, and a detection with one partner
   takes that partner away from everyone else.

5. *The map.* The settled pairs make a map: along a path of settled pairs from i to k their
   measurements add up to p_k - p_i within the sum of their bounds (``rho + 2 sin(gamma / 2)
   (|X| + rho)`` each); a pair left open must agree with it. A wrong candidate is usually a robot
   far away that merely looks alike, and the map rules it out. The paths are those of a few
   shortest-path trees of the map (every open pair at once, by binary lifting).

Searches made again from the same spot (``ExtraScans``) are further reports of the same geometry
with fresh noise and one compass error per search: rules 1 and 2 must hold for every combination
of the two robots' searches, so a wrong candidate that one search left standing falls to another.

Cost: rule 1 and rule 2 one way are cut first for a run of detections at once, as bit sets
(``_FirstCut``: the detections sorted by their vector, one bit set per cell of rule 2's grid, a
word for 64 detections), in chunks on both cores; at 10,000 robots this leaves 290 pairs per
detection where rule 1 alone leaves 1,760, which were tested one by one before (about 2.5 times
the work). Two cell tests (rule 2 on a grid, a superset of it) and the exact rule 2 cut them to 3
per detection at 1,000 robots, 22 at 10,000; rule 2 hands its matches to rule 3, whose rounds
are local (the look-ups in chunks on both cores: the first round at 10,000 robots has 5 million
triples, held as a group per (pair, e) and a (group, f) per triple, in int32).
In a crowd (each robot seeing hundreds: everyone sees everyone in the 2D study) rule 2 tests the
32 neighbours nearest the seen robot (a subset of necessary conditions is one) and looks the other
robot's detections up in a k-d tree, in pieces of bounded work: 1,000 robots that all see each
other (a million detections) take 60-80 s and 1.5 GB, where 300 ran out of memory before.
Work per robot still grows with the fleet (0.47 ms at 1,000 robots, 2.2 ms at 10,000; 0.57 and
3.2 ms before the first cut). Rule 1 compares relative vectors only, and about 0.18 N robots
anywhere have seen one like it. The exact rule 2, which tests two reports against each other,
still leaves 0.002 N wrong candidates per detection at every size: a pair test's false-pass rate
does not fall as the fleet grows, and rules 3-5 have to see those candidates to remove them. The
first cut tests 64 of rule 1's candidates at once, and a key of more vectors cuts them by a
constant factor (``bench/localize_growth.py``, docs/benchmarks.md): both lower the work's slope,
neither makes it flat. Work that stays flat needs information that is local by nature (radio
range, visible identities, rough positions), which the paper's setting lacks.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fleetform._arrays import unique_ints
from fleetform._parallel import map_in_processes, may_fork
from fleetform.localize._feasible import ExtraScans, NoiseBounds

__all__ = ["SoundResult", "sound_pairs"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_C = TypeVar("_C")
_R = TypeVar("_R")

_SLACK = 1e-9  # metres: floating point, never noise
_CHUNK = 2_000  # detections queried at once (memory of the candidate lists)
_CELL = 0.1  # metres: grid of the cell test (finer leaves the exact rule 2 fewer pairs)
_MASK_CELLS = 100_000_000  # ... coarser when its masks would take more cells (bytes) than this
_TEST_CHUNK = 100_000  # candidate pairs tested at once by the exact rule 2
_MAX_ROUNDS = 30  # rounds of rules 3-5 (a fixpoint comes after a handful)
_MAX_ROBOTS = 24  # rule 3 looks up a detection's robots only when it may be at most this many
_MAX_CHECKED = 96  # ... and checks a pair only when each side has at most this many candidates
_TREES = 8  # rule 5: shortest-path trees of the map tried, rooted far apart
_TRIPLE_CHUNK = 500_000  # rule 3: triples looked up at once
# Rule 2 needs at most this many of a detection's neighbours e (the nearest to the seen robot,
# whose tolerances are the smallest): a subset of necessary conditions is one, so a dense crowd
# (hundreds seen by each robot) costs what a sparse fleet costs per detection, with fewer
# removals and never a wrong one. Robots spaced as in the paper see fewer, and are tested whole.
_NEAR = 32
_WORK = 16_000_000  # rule 2: (e, f) tests at once, each way (memory of a chunk)
_DENSE = 48  # rule 2 looks f up in a k-d tree when the other robot saw more than this many
_BOX_SQUARE = 0.3  # the first cut's squares, in rule 1's largest tolerance (0.16 m in the paper's)
_BOX_SQUARES = 1_000_000_000  # ... at most this many to a side of the extent (keys fit int64)
_BOX_SLACK = 1e-12  # the first cut's box is wider than rule 1 by this, per metre of the extent
_BITS_BYTES = 256_000_000  # the first cut's bit sets at most (coarser cells beyond)
_BITS_PER_PLACE = 100  # ... and cells times places at most this many times the boxes' places
_BUILD_BYTES = 64_000_000  # ... built this many bytes (cells x places) at a time
_WORD = np.dtype("<u8")  # the first cut's words: place 64 w + i is bit i, byte i // 8 of word w
_ALL = np.uint64(0xFFFF_FFFF_FFFF_FFFF)
_CUT_STAGES = ("first cut", "rule 1", "coarse cells", "fine cells")


@dataclass(frozen=True, slots=True)
class SoundResult:
    """``pairs`` (P, 2): detection pairs ``a < b`` left alone with each other; ``ambiguous`` (D,)
    bool: detections the bounds could not settle (several candidates); ``counts``: candidate
    pairs left after each stage, in order (``"rule 1"`` counts what rule 1 leaves of the first
    cut's pairs, not every pair rule 1 alone would leave), ``seconds``: time in each stage (for
    the benchmark);
    ``candidates``: the pairs rules 1 and 2 left (the true pairs are always among them)."""

    pairs: IntArray
    ambiguous: NDArray[np.bool_]
    counts: dict[str, int]
    seconds: dict[str, float]
    candidates: IntArray  # (C, 2) the pairs rules 1 and 2 left, before rules 3 and 4


class _Bounds:
    def __init__(self, noise: NoiseBounds, sensing_range: float) -> None:
        self.rho = float(noise.position_noise)
        # two compasses differ by at most 2 gamma, a turn of at most 180 degrees
        self.gamma = min(math.radians(float(noise.orientation_noise_deg)), math.pi)
        self.s = math.sin(min(self.gamma, math.pi / 2))
        self.R = float(sensing_range)

    def pair_tol(self, na: FloatArray, nb: FloatArray) -> FloatArray:
        """Rule 1's bound on |X_a + X_b|."""
        d = np.minimum(self.R, np.minimum(na, nb) + self.rho)
        out: FloatArray = 2 * self.rho + 2 * self.s * d + _SLACK
        return out

    def view_tol(self, du: FloatArray) -> FloatArray:
        """Rule 2's bound for a point ``du`` metres from the seen robot."""
        out: FloatArray = 3 * self.rho + 2 * self.s * (du + 2 * self.rho) + _SLACK
        return out

    def required(self, du: FloatArray) -> NDArray[np.bool_]:
        """Rule 2: the robot at that point is surely within the seen robot's range."""
        # the slack on the safe side: a robot at R plus a rounding error need not be seen
        out: NDArray[np.bool_] = du + 2 * self.rho <= self.R - _SLACK
        return out


def _pieces(Y: FloatArray, size: int) -> list[FloatArray]:
    """Consecutive pieces of the rows of ``Y``, ``size`` rows each (the last fewer)."""
    return [Y[c0 : c0 + size] for c0 in range(0, Y.shape[0], size)]


def _starts(owner: IntArray, n: int) -> IntArray:
    """(n + 1,) where each robot's detections start in rows grouped by observer."""
    out: IntArray = np.searchsorted(owner, np.arange(n + 1)).astype(np.int64)
    return out


def _apart(*Ys: FloatArray) -> float:
    """A separation, metres, larger than any two measurements of ``Ys`` differ by (robots this
    far apart in a third coordinate of a k-d tree)."""
    return 4.0 * (max(float(np.nanmax(np.abs(Y))) for Y in Ys) + 1.0)


def _nearest(X: FloatArray, owner: IntArray) -> IntArray:
    """(D, M) the other detections of each detection's robot, nearest first: all of them when
    the robot saw at most ``_NEAR + 1``, else the ``_NEAR`` nearest; -1 pads a row."""
    D = X.shape[0]
    if D < 2:
        return np.full((D, 0), -1, dtype=np.int64)
    counts = np.bincount(owner)
    m = min(_NEAR, int(counts.max()) - 1)
    pts = np.column_stack([X, owner * _apart(X)])
    tree = cKDTree(pts)
    out = np.full((D, m), -1, dtype=np.int64)
    k = min(m + 1, D)
    for c0 in range(0, D, 100_000):
        rows = np.arange(c0, min(D, c0 + 100_000))
        _, j = tree.query(pts[rows], k=k)
        j = j.reshape(rows.shape[0], k).astype(np.int64)
        ok = (j < D) & (j != rows[:, None])
        ok &= owner[np.minimum(j, D - 1)] == owner[rows][:, None]
        order = np.argsort(~ok, axis=1, kind="stable")[:, :m]  # the valid ones first, in order
        picked = np.take_along_axis(j, order, axis=1)
        out[rows] = np.where(np.take_along_axis(ok, order, axis=1), picked, -1)
    return out


# Work shared with forked worker processes (set before the fork, read by the chunk functions).
_SHARED: dict[str, Any] = {}
_SHARED_LOCK = threading.Lock()


def _map_chunks(fn: Callable[[_C], _R], chunks: list[_C], workers: int) -> list[_R]:
    """``fn`` over ``chunks``, in ``workers`` forked processes when that is safe and helps
    (``may_fork``); results in chunk order either way. A worker that dies (killed for memory)
    raises ``MemoryError`` here instead of leaving the others waiting."""
    if may_fork(workers, len(chunks)):
        return list(map_in_processes(fn, chunks, workers, what="the sound identification"))
    return [fn(c) for c in chunks]


def _rule1(
    Xa: FloatArray,
    Xb: FloatArray,
    b: _Bounds,
    na: FloatArray | None = None,
    nb: FloatArray | None = None,
) -> NDArray[np.bool_]:
    """Rule 1 for pairs of measurements ``Xa``, ``Xb`` (norms ``na``, ``nb`` when known)."""
    na = np.hypot(Xa[:, 0], Xa[:, 1]) if na is None else na
    nb = np.hypot(Xb[:, 0], Xb[:, 1]) if nb is None else nb
    s = Xa + Xb
    out: NDArray[np.bool_] = (np.hypot(s[:, 0], s[:, 1]) <= b.pair_tol(na, nb)) & (
        np.abs(na - nb) <= 2 * b.rho + _SLACK
    )
    return out


def _candidate_chunk(c0: int) -> tuple[IntArray, IntArray, dict[str, int]]:
    """Rule 1 and the cell tests for the detections c0 .. c0 + _CHUNK and every later one."""
    X, owner, near = _SHARED["X"], _SHARED["owner"], _SHARED["near"]
    b, coarse, cells, norms = _SHARED["b"], _SHARED["coarse"], _SHARED["cells"], _SHARED["norms"]
    counts = dict.fromkeys(_CUT_STAGES, 0)
    first = _SHARED["first"]
    A, B = first.pairs(c0, min(X.shape[0], c0 + _CHUNK), X, near, b)
    keep = (A < B) & (owner[A] != owner[B])  # pairs a < b of two robots
    A, B = A[keep], B[keep]
    counts["first cut"] += int(A.shape[0])
    keep = _rule1(X[A], X[B], b, norms[A], norms[B])
    A, B = A[keep], B[keep]
    counts["rule 1"] += int(A.shape[0])
    keep = coarse.passes(A, B, owner)
    A, B = A[keep], B[keep]
    counts["coarse cells"] += int(A.shape[0])
    if first.k > 1:  # (on the fine grid itself, the first cut did this way exactly)
        keep = cells.passes(A, B, X, near, owner, b)
        A, B = A[keep], B[keep]
    keep = cells.passes(B, A, X, near, owner, b)
    counts["fine cells"] += int(keep.sum())
    return A[keep], B[keep], counts


def _candidates(
    X: FloatArray,
    owner: IntArray,
    n: int,
    near: IntArray,
    b: _Bounds,
    workers: int,
) -> tuple[IntArray, IntArray, dict[str, int]]:
    """Every pair a < b of two robots meeting rule 1 and the cell tests of rule 2 both ways
    (sorted by a, then b), and how many pairs each stage left."""
    cells = _CellTest(X, owner, n, b)
    _SHARED.update(
        X=X,
        owner=owner,
        near=near,
        b=b,
        coarse=_CoarseTest(X, owner, n, near, b),
        cells=cells,
        first=_FirstCut(X, owner, cells, b),
        norms=np.hypot(X[:, 0], X[:, 1]),
    )
    try:
        parts = _map_chunks(_candidate_chunk, list(range(0, X.shape[0], _CHUNK)), workers)
    finally:
        _SHARED.clear()
    counts = dict.fromkeys(_CUT_STAGES, 0)
    for _, _, c in parts:
        for key, v in c.items():
            counts[key] += v
    if not parts:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), counts
    A = np.concatenate([p[0] for p in parts])
    B = np.concatenate([p[1] for p in parts])
    order = np.lexsort((B, A))
    return A[order], B[order], counts


class _FirstCut:
    """Rule 1's box and the fine cells of rule 2 one way (``_CellTest``), for a run of detections
    at once, as bit sets: a superset of both tests, which the exact tests then cut.

    The detections are sorted by the square of their vector (rows of squares ``_BOX_SQUARE``
    times rule 1's largest tolerance wide, whatever the units): the detections b within that
    tolerance of ``-X_a`` lie in a few runs of consecutive places, one per row of squares. The
    places of the detections whose robot may see one of a's needed points (rule 2, ``near``) are
    a bit set, one per cell of the fine grid (a bit per place, set where the robot's
    ``_CellTest`` mask holds that cell), and those that may see every one are the AND of a's
    cells' bit sets. So a detection's work is a few words per needed point, 64 detections to a
    word, where testing rule 1's pairs one by one took 0.18 N pairs. When the bit sets would take
    more than ``_BITS_BYTES``, or cost more to build than they save, a cell of theirs is a block
    of the fine grid's cells (any of the block: still a superset).
    """

    def __init__(self, X: FloatArray, owner: IntArray, cells: _CellTest, b: _Bounds) -> None:
        D = X.shape[0]
        extent = float(np.ptp(X, axis=0).max())
        # rule 1's largest tolerance, and a margin for the rounding of the squares' edges
        self.reach = 2 * b.rho + 2 * b.s * b.R + _SLACK + _BOX_SLACK * (1.0 + extent)
        self.cells = cells
        # squares in proportion to the box (a few rows to a box, whatever the units), never so
        # small that the extent holds more than _BOX_SQUARES to a side
        self.square = max(_BOX_SQUARE * self.reach, extent / _BOX_SQUARES)
        self.lo = X.min(axis=0) - self.square
        c = np.floor((X - self.lo) / self.square).astype(np.int64)
        self.nx, self.ny = int(c[:, 0].max()) + 2, int(c[:, 1].max()) + 2
        key = c[:, 1] * self.nx + c[:, 0]
        self.order: IntArray = np.argsort(key, kind="stable").astype(np.int64)  # place -> row
        self.keys: IntArray = key[self.order]  # each place's square, ascending
        # Bit sets as fine as pays: building them costs a byte per cell and place, and each
        # place a box holds saved from the tests one by one is worth about _BITS_PER_PLACE.
        held = sum(int((p1 - p0).sum()) for _, p0, p1 in map(self._runs, _pieces(-X, 100_000)))
        words = (D + 63) // 64
        g = cells.g
        k = 1  # the fine grid's cells to a side of a block
        while k < g and (
            math.ceil(g / k) ** 2 * words * 8 > _BITS_BYTES
            or math.ceil(g / k) ** 2 * D > _BITS_PER_PLACE * held
        ):
            k += 1
        self.k, self.side = k, math.ceil(g / k)
        mask: NDArray[np.bool_] = cells.mask
        if k > 1:
            pad = self.side * k - g
            blocks = np.pad(mask, ((0, 0), (0, pad), (0, pad)))
            mask = np.asarray(blocks.reshape(-1, self.side, k, self.side, k).any(axis=(2, 4)))
        by_cell = np.ascontiguousarray(mask.reshape(mask.shape[0], self.side**2).T)
        seer = owner[self.order]
        self.bits = np.zeros((self.side**2, words), dtype=_WORD)
        as_bytes = self.bits.view(np.uint8)
        rows = max(1, _BUILD_BYTES // max(D, 1))  # cells at a time: rows x D bytes at most
        for c0 in range(0, self.side**2, rows):
            row = np.take(by_cell[c0 : c0 + rows], seer, axis=1)
            packed = np.packbits(row, axis=1, bitorder="little")
            as_bytes[c0 : c0 + rows, : packed.shape[1]] = packed

    def _squares(self, v: FloatArray, axis: int, size: int) -> tuple[IntArray, IntArray]:
        lo = np.floor((v - self.reach - self.lo[axis]) / self.square).astype(np.int64)
        hi = np.floor((v + self.reach - self.lo[axis]) / self.square).astype(np.int64)
        return np.clip(lo, 0, size - 1), np.clip(hi, 0, size - 1)

    def _runs(self, q: FloatArray) -> tuple[IntArray, IntArray, IntArray]:
        """The runs of places p0 .. p1 - 1 of the box around each point of ``q``, one per row of
        squares, and the point of each (``rep``); empty runs left out."""
        x0, x1 = self._squares(q[:, 0], 0, self.nx)
        y0, y1 = self._squares(q[:, 1], 1, self.ny)
        rep, off = _ragged(y1 - y0 + 1)
        row = y0[rep] + off
        p0 = np.searchsorted(self.keys, row * self.nx + x0[rep], side="left")
        p1 = np.searchsorted(self.keys, row * self.nx + x1[rep], side="right")
        full = p1 > p0
        return rep[full], p0[full], p1[full]

    def pairs(
        self, c0: int, c1: int, X: FloatArray, near: IntArray, b: _Bounds
    ) -> tuple[IntArray, IntArray]:
        """(a, b) for every detection a in c0 .. c1 - 1 and every detection b (of any robot, a's
        own included) within the box around ``-X_a`` whose robot's mask holds a's needed points."""
        a = np.arange(c0, c1, dtype=np.int64)
        rep, p0, p1 = self._runs(-X[a])
        w0, w1 = p0 // 64, (p1 - 1) // 64
        item, off = _ragged(w1 - w0 + 1)  # every word of every run
        w = w0[item] + off
        ia = rep[item]
        acc = np.full(w.shape[0], _ALL, dtype=_WORD)
        first, last = off == 0, w == w1[item]
        acc[first] &= _ALL << (p0[item[first]] % 64).astype(np.uint64)
        acc[last] &= _ALL >> (63 - (p1[item[last]] - 1) % 64).astype(np.uint64)
        # the fine cells of a's needed points, as _CellTest.passes finds them
        E = near[a]
        u = X[np.maximum(E, 0)] - X[a][:, None, :]
        need = (E >= 0) & b.required(np.hypot(u[..., 0], u[..., 1]))
        cx, cy = self.cells._cells(u)
        cell = np.where(need, (cx // self.k) * self.side + cy // self.k, -1)
        for t in range(E.shape[1] if self.side > 1 else 0):  # (one cell: the box alone)
            c = cell[ia, t]
            sel = np.flatnonzero(c >= 0)
            acc[sel] &= self.bits[c[sel], w[sel]]
        nz = np.flatnonzero(acc)
        bits = np.unpackbits(acc[nz].view(np.uint8).reshape(-1, 8), axis=1, bitorder="little")
        r, j = np.nonzero(bits)
        return a[ia[nz[r]]], self.order[w[nz[r]] * 64 + j]


class _CoarseTest:
    """Rule 2 on a 16 x 16 grid as bit sets: one AND of four words per pair and direction.

    A detection's *core* is the cells of the points rule 2 needs its robot to see; a robot's
    *reach* is every cell within rule 2's largest tolerance of one of its detections. The true
    pair always has core within reach (a superset of the exact test).
    """

    side = 16

    def __init__(self, X: FloatArray, owner: IntArray, n: int, near: IntArray, b: _Bounds):
        # a needed point is at most this far from the seen robot (none at all from rho = R / 2:
        # any positive half then serves, with empty cores)
        self.half = max(b.R - 2 * b.rho, _SLACK)
        g = self.side
        self.cell = 2 * self.half / g
        edges = -self.half + self.cell * np.arange(g + 1)
        lo, hi = edges[:-1], edges[1:]
        tol = float(b.view_tol(np.array(self.half)))
        D = X.shape[0]
        reach = np.zeros((n, g * g), dtype=bool)
        core = np.zeros((D, g * g), dtype=bool)
        for c0 in range(0, D, 50_000):  # in pieces: (D, g, g) at once is a crowd's gigabytes
            x = X[c0 : c0 + 50_000]
            # reach: distance from each detection to each cell rectangle
            dx = np.maximum(0.0, np.maximum(lo[None, :] - x[:, :1], x[:, :1] - hi[None, :]))
            dy = np.maximum(0.0, np.maximum(lo[None, :] - x[:, 1:], x[:, 1:] - hi[None, :]))
            close = (dx[:, :, None] ** 2 + dy[:, None, :] ** 2) <= tol * tol  # (d, g, g)
            np.logical_or.at(reach, owner[c0 : c0 + 50_000], close.reshape(x.shape[0], g * g))
            # core: the cells of each detection's needed points
            e = near[c0 : c0 + 50_000]
            U = X[e] - x[:, None, :]
            du = np.hypot(U[..., 0], U[..., 1])
            need = (e >= 0) & b.required(du)
            c = np.clip(np.floor((U + self.half) / self.cell).astype(np.int64), 0, g - 1)
            rows, cols = np.nonzero(need)
            core[c0 + rows, c[rows, cols, 0] * g + c[rows, cols, 1]] = True
        self.reach = self._pack(reach)
        self.core = self._pack(core)

    @staticmethod
    def _pack(bits: NDArray[np.bool_]) -> NDArray[np.uint64]:
        packed = np.packbits(bits, axis=1, bitorder="little")
        out: NDArray[np.uint64] = np.ascontiguousarray(packed).view(np.uint64)
        return out

    def passes(self, A: IntArray, B: IntArray, owner: IntArray) -> NDArray[np.bool_]:
        ok = ((self.core[A] & ~self.reach[owner[B]]) == 0).all(axis=1)
        idx = np.flatnonzero(ok)
        ok[idx] = ((self.core[B[idx]] & ~self.reach[owner[A[idx]]]) == 0).all(axis=1)
        return ok


class _CellTest:
    """Rule 2 on a grid: a superset of the exact test, one table look-up per point.

    A robot's mask holds every cell with a point that one of its detections f may stand for:
    for a point u within the tolerance of f, and c the centre of u's cell (``h`` half a
    diagonal away at most), ``|f - c| <= view_tol(|c| + h) + h``.
    """

    def __init__(self, X: FloatArray, owner: IntArray, n: int, b: _Bounds) -> None:
        self.half = b.R + b.rho
        side = max(2.0, math.sqrt(_MASK_CELLS / max(n, 1)) - 1)  # cells along a side at most
        self.cell = cell = max(_CELL, 2 * self.half / side)
        self.g = int(math.ceil(2 * self.half / cell)) + 1
        h = cell * math.sqrt(0.5)
        reach = float(b.view_tol(np.array(b.R))) + h  # the largest, for the offsets tried
        r = int(math.ceil(reach / cell)) + 1
        oy, ox = np.mgrid[-r : r + 1, -r : r + 1]
        near = np.hypot(ox, oy) * cell <= reach + 2 * h
        ox, oy = ox[near], oy[near]
        self.mask = np.zeros((n, self.g, self.g), dtype=bool)
        rob, f = owner, X
        cx, cy = self._cells(f)
        for dx, dy in zip(ox.tolist(), oy.tolist(), strict=True):
            x, y = cx + dx, cy + dy
            ok = (x >= 0) & (x < self.g) & (y >= 0) & (y < self.g)
            centre = np.column_stack([x, y]) * cell - self.half + cell / 2
            dc = np.hypot(centre[:, 0], centre[:, 1])
            ok &= np.hypot(*(f - centre).T) <= b.view_tol(dc + h) + h
            self.mask[rob[ok], x[ok], y[ok]] = True

    def _cells(self, p: FloatArray) -> tuple[IntArray, IntArray]:
        c = np.floor((p + self.half) / self.cell).astype(np.int64)
        c = np.clip(c, 0, self.g - 1)
        return c[..., 0], c[..., 1]

    def passes(
        self,
        seen: IntArray,
        seer: IntArray,
        X: FloatArray,
        near: IntArray,
        owner: IntArray,
        b: _Bounds,
    ) -> NDArray[np.bool_]:
        """For each pair (detection ``seen`` of one robot, detection ``seer`` of the robot it may
        be): every point rule 2 needs (of ``near``) falls in a cell the seer's robot may see."""
        ok = np.ones(seen.shape[0], dtype=bool)
        other = owner[seer]
        for t in range(near.shape[1]):
            e = near[seen, t]
            idx = np.flatnonzero(ok & (e >= 0))
            if not idx.shape[0]:
                continue
            u = X[e[idx]] - X[seen[idx]]
            du = np.hypot(u[:, 0], u[:, 1])
            need = b.required(du)
            idx, u = idx[need], u[need]
            cx, cy = self._cells(u)
            ok[idx] = self.mask[other[idx], cx, cy]
        return ok


def _ragged(counts: IntArray) -> tuple[IntArray, IntArray]:
    """For rows with ``counts`` items each: the row of every item and its index in the row."""
    rep = np.repeat(np.arange(counts.shape[0], dtype=np.int64), counts)
    first = np.cumsum(counts) - counts
    return rep, np.arange(rep.shape[0], dtype=np.int64) - first[rep]


def _rule2(
    P: IntArray,
    Q: IntArray,
    Yp: FloatArray,
    Yq: FloatArray,
    owner: IntArray,
    start: IntArray,
    near: IntArray,
    tree: _Tree,
    b: _Bounds,
) -> tuple[NDArray[np.bool_], tuple[IntArray, IntArray, IntArray, IntArray]]:
    """Exact rule 2 in one direction: what owner(P) sees, owner(Q) must see.

    ``Yp`` and ``Yq`` hold the two robots' measurements (rows of X, one search each); ``near``
    the detections e of owner(P) tested (``_nearest``), ``tree`` Yq's crowded robots. Returns
    which pairs pass, and rule 3's triples as ``_Triples``: a group per (pair, required e) that
    found a match, and every match (group, f), f a detection of owner(Q) that may stand for e.
    """
    E = near[P]
    row, col = np.nonzero(E >= 0)  # every detection e of i tested, for every pair
    e = E[row, col]
    u = Yp[e] - Yp[P[row]]
    du = np.hypot(u[:, 0], u[:, 1])
    need = b.required(du)
    row, e, u, du = row[need], e[need], u[need], du[need]
    m, f = _views_of(u, b.view_tol(du), owner[Q][row], Q[row], Yq, start, tree)
    seen = np.zeros(row.shape[0], dtype=bool)
    seen[m] = True
    bad = np.zeros(P.shape[0], dtype=bool)
    bad[row[~seen]] = True
    group = np.cumsum(seen) - 1  # the (pair, e) asked for, among those that found a match
    return ~bad, (row[seen], e[seen], group[m], f)


class _Tree:
    """One search's detections of the robots that saw more than ``_DENSE``, in a k-d tree with
    the robot as a third coordinate ``big`` metres apart (a look-up seldom reaches another robot;
    when a tolerance is that large, ``_views_of``'s ownership test drops what it reached)."""

    def __init__(self, Y: FloatArray, owner: IntArray, counts: IntArray, big: float) -> None:
        self.big = big
        self.rows = np.flatnonzero((counts[owner] > _DENSE) & np.isfinite(Y[:, 0]))
        pts = np.column_stack([Y[self.rows], owner[self.rows] * big])
        self.tree = cKDTree(pts.reshape(-1, 3))


def _views_of(
    u: FloatArray,
    tol: FloatArray,
    k: IntArray,
    not_f: IntArray,
    Yq: FloatArray,
    start: IntArray,
    tree: _Tree,
) -> tuple[IntArray, IntArray]:
    """Every match (query, f): a detection f of robot ``k[query]`` within ``tol[query]`` of the
    point ``u[query]``, other than ``not_f[query]``. Robots that saw few are compared with each
    of their detections; crowded ones (more than ``_DENSE``) are looked up in ``tree``."""
    counts = np.diff(start)
    crowd = counts[k] > _DENSE
    q = np.flatnonzero(~crowd)
    sub, off = _ragged(counts[k[q]])  # every detection f of k, for every needed e
    q = q[sub]
    f = start[k[q]] + off
    d = Yq[f] - u[q]
    hit = (np.hypot(d[:, 0], d[:, 1]) <= tol[q]) & (f != not_f[q])
    ms, fs = [q[hit]], [f[hit]]
    qd = np.flatnonzero(crowd)
    if qd.shape[0]:
        r = float(tol[qd].max()) * (1 + 1e-9) + 1e-12  # a superset; the exact test below
        pts = np.column_stack([u[qd], k[qd] * tree.big])
        res = cKDTree(pts).sparse_distance_matrix(tree.tree, r, output_type="ndarray")
        q = qd[res["i"].astype(np.int64)]
        f = tree.rows[res["j"].astype(np.int64)]
        d = Yq[f] - u[q]
        hit = (np.hypot(d[:, 0], d[:, 1]) <= tol[q]) & (f != not_f[q])
        hit &= (f >= start[k[q]]) & (f < start[k[q] + 1])
        ms.append(q[hit])
        fs.append(f[hit])
    return np.concatenate(ms), np.concatenate(fs)


# Rule 3's triples (pair, e, f), grouped: a group per (pair, direction, required detection e),
# as (pair, e) rows, and a row (group, f) per detection f that may stand for e. Indices are the
# narrowest integers that hold them (``_narrow``): a crowd has hundreds of millions of triples.
_Triples = tuple[NDArray[np.integer], NDArray[np.integer], NDArray[np.integer], NDArray[np.integer]]


def _index_type(most: int) -> type[np.integer]:
    """int32 when it holds the values 0 .. most, else int64."""
    return np.int32 if most < 2**31 else np.int64


def _narrow(a: NDArray[np.integer], most: int) -> NDArray[np.integer]:
    """``a`` (values in 0 .. most) in ``_index_type(most)``."""
    return a.astype(_index_type(most), copy=False)


def _no_triples() -> _Triples:
    z = np.zeros(0, dtype=np.int32)
    return z, z, z, z


def _rule2_chunk(chunk: tuple[int, int]) -> tuple[NDArray[np.bool_], _Triples]:
    """Rule 2, exact, both ways and for every two searches, for candidate pairs c0 .. c1;
    and the first searches' matches of the pairs that pass (rule 3's triples, pair index local)."""
    A, B, owner, start, b = (_SHARED[k] for k in ("A", "B", "owner", "start", "b"))
    near = _SHARED["near"]
    c0, c1 = chunk
    a, bb = A[c0:c1], B[c0:c1]
    ok = np.ones(a.shape[0], dtype=bool)
    found: list[tuple[IntArray, IntArray, IntArray, IntArray]] = []
    layers = list(zip(_SHARED["searches"], _SHARED["has"], strict=True))
    trees = _SHARED["trees"]
    for si, (Yi, hi) in enumerate(layers):
        for sk, (Yk, hk) in enumerate(layers):
            idx = np.flatnonzero(ok & hi[owner[a]] & hk[owner[bb]])
            if not idx.shape[0]:
                continue
            p, q = a[idx], bb[idx]
            if si or sk:  # rule 1 for these two searches (the first two: done already)
                close = _rule1(Yi[p], Yk[q], b)
                ok[idx[~close]] = False
                idx, p, q = idx[close], p[close], q[close]
            good, (m1, e1, g1, f1) = _rule2(p, q, Yi, Yk, owner, start, near, trees[sk], b)
            back = np.flatnonzero(good)
            good[back], (m2, e2, g2, f2) = _rule2(
                q[back], p[back], Yk, Yi, owner, start, near, trees[si], b
            )
            ok[idx[~good]] = False
            if si == sk == 0:
                found = [(idx[m1], e1, g1, f1), (idx[back[m2]], e2, g2 + m1.shape[0], f2)]
    if not found:  # (no pair had both robots' first searches: never, the first is everyone's)
        return ok, _no_triples()
    g_pair, g_e, t_g, t_f = (np.concatenate([t[j] for t in found]) for j in range(4))
    del found
    # only the groups of the pairs that passed, renumbered
    g_keep = ok[g_pair]
    t_keep = g_keep[t_g]
    D = int(owner.shape[0])
    return ok, (
        _narrow(g_pair[g_keep], c1 - c0),
        _narrow(g_e[g_keep], D),
        _narrow((np.cumsum(g_keep) - 1)[t_g[t_keep]], t_g.shape[0]),
        _narrow(t_f[t_keep], D),
    )


def _work_chunks(work: IntArray, budget: int, most: int) -> list[tuple[int, int]]:
    """Consecutive (c0, c1) pieces of the items, each at most ``most`` items and, unless one
    item alone is more, at most ``budget`` work."""
    cum = np.cumsum(work)
    out: list[tuple[int, int]] = []
    c0 = 0
    while c0 < work.shape[0]:
        before = int(cum[c0 - 1]) if c0 else 0
        c1 = int(np.searchsorted(cum, before + budget, side="right"))
        c1 = min(max(c1, c0 + 1), c0 + most)
        out.append((c0, c1))
        c0 = c1
    return out


def _checked(A: IntArray, B: IntArray, D: int) -> NDArray[np.bool_]:
    """The pairs rule 3 checks: those whose two detections may each be few robots. In a
    lattice every detection may be hundreds (every translate), and its pairs are then kept
    (never removed by rule 3, so never a wrong removal) at no cost."""
    n_cand = np.bincount(np.concatenate([A, B]), minlength=D)
    out: NDArray[np.bool_] = (n_cand[A] <= _MAX_CHECKED) & (n_cand[B] <= _MAX_CHECKED)
    return out


def _kept_triples(
    chunks: list[int], parts: list[_Triples], keep: NDArray[np.bool_], checked: NDArray[np.bool_]
) -> _Triples:
    """The chunks' triples of the pairs ``keep`` keeps and rule 3 checks (``checked``, one per
    pair kept), in one set (emptying ``parts`` as it goes, to hold them once): their pairs
    renumbered among the pairs kept, their groups numbered across the chunks."""
    if not parts:
        return _no_triples()
    kept = np.cumsum(keep) - 1
    sel_g = [checked[kept[t[0].astype(np.int64) + c0]] for c0, t in zip(chunks, parts, strict=True)]
    n_g = sum(int(g.sum()) for g in sel_g)
    n_t = sum(int(g[t[2]].sum()) for g, t in zip(sel_g, parts, strict=True))
    g_pair = np.empty(n_g, dtype=_index_type(int(keep.shape[0])))
    g_e = np.empty(n_g, dtype=parts[0][1].dtype)
    t_g = np.empty(n_t, dtype=_index_type(n_g))
    t_f = np.empty(n_t, dtype=parts[0][3].dtype)
    g0 = t0 = 0
    for c0, g_sel in zip(chunks, sel_g, strict=True):
        cp, ce, cg, cf = parts.pop(0)
        t_sel = g_sel[cg]
        g1 = g0 + int(g_sel.sum())
        t1 = t0 + int(t_sel.sum())
        g_pair[g0:g1] = kept[cp[g_sel].astype(np.int64) + c0]
        g_e[g0:g1] = ce[g_sel]
        t_g[t0:t1] = (np.cumsum(g_sel) - 1)[cg[t_sel]] + g0
        t_f[t0:t1] = cf[t_sel]
        g0, t0 = g1, t1
    return g_pair, g_e, t_g, t_f


def _views(X: FloatArray, owner: IntArray, n: int, extra: ExtraScans | None) -> list[FloatArray]:
    """Every search of the fleet in layers of full sets of rows: the first searches, then every
    robot's first further search, its second, ... (rows of robots without one keep NaN). A robot's
    rows of one search share one compass."""
    out = [X]
    if extra is None or extra.det.shape[0] == 0:
        return out
    done = np.zeros(n, dtype=np.int64)  # further searches of each robot placed so far
    for v in range(extra.n_views):
        sel = extra.view == v
        rows = extra.det[sel]
        robot = int(owner[rows[0]])
        done[robot] += 1
        if done[robot] == len(out):
            out.append(np.full_like(X, np.nan))
        out[int(done[robot])][rows] = extra.Y[sel]
    return out


def sound_pairs(
    X: FloatArray,
    owner: IntArray,
    n: int,
    noise: NoiseBounds,
    sensing_range: float,
    extra: ExtraScans | None = None,
    workers: int = 1,
) -> SoundResult:
    """The detection pairs the bounds leave no alternative to (see the module doc).

    ``X`` (D, 2) first-search detections grouped by observer, ``owner`` (D,) sorted observer
    indices, ``extra`` further searches of some robots (rows of X they measure again).
    """
    D = X.shape[0]
    z = np.zeros((0, 2), dtype=np.int64)
    none = SoundResult(z, np.zeros(D, dtype=bool), {}, {}, z)
    if D < 2 or n < 2:
        return none
    with _SHARED_LOCK:  # one identification at a time uses _SHARED (threads would mix theirs)
        return _sound_pairs(X, owner, n, _Bounds(noise, sensing_range), extra, workers)


def _sound_pairs(
    X: FloatArray,
    owner: IntArray,
    n: int,
    b: _Bounds,
    extra: ExtraScans | None,
    workers: int,
) -> SoundResult:
    start = _starts(owner, n)
    near = _nearest(X, owner)
    t0 = time.perf_counter()
    A, B, counts = _candidates(X, owner, n, near, b, workers)
    seconds = {"rule 1 and cells": time.perf_counter() - t0}
    t0 = time.perf_counter()

    # the exact rule 2, both directions, for every combination of the two robots' searches
    searches = _views(X, owner, n, extra)
    # a robot's further search takes part only where it measured everything again
    has = [np.ones(n, dtype=bool)] + [
        np.bincount(owner, weights=np.isfinite(Y[:, 0]), minlength=n) == np.diff(start)
        for Y in searches[1:]
    ]
    seen = np.diff(start)
    big = _apart(*searches)
    trees = [_Tree(Y, owner, seen, big) for Y in searches]
    _SHARED.update(A=A, B=B, searches=searches, has=has, owner=owner, start=start, b=b)
    _SHARED.update(near=near, trees=trees)
    tested = np.count_nonzero(near >= 0, axis=1)
    looked = np.minimum(seen, _DENSE)
    work = tested[A] * looked[owner[B]] + tested[B] * looked[owner[A]] + 1
    chunks = _work_chunks(work, _WORK, _TEST_CHUNK)
    try:
        parts = _map_chunks(_rule2_chunk, chunks, workers)
    finally:
        _SHARED.clear()
    keep = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, dtype=bool)
    found = [p[1] for p in parts]
    del parts  # (the triples are held once, in ``found``, which _kept_triples empties)
    A, B = A[keep], B[keep]
    triples = _kept_triples([c0 for c0, _ in chunks], found, keep, _checked(A, B, X.shape[0]))
    counts["rule 2"] = int(A.shape[0])
    seconds["rule 2"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pairs, ambiguous = _settle(X, owner, n, A, B, b, triples, workers)
    seconds["triangles"] = time.perf_counter() - t0
    counts["settled pairs"] = int(pairs.shape[0])
    return SoundResult(pairs, ambiguous, counts, seconds, np.column_stack([A, B]))


def _path_rule(
    X: FloatArray,
    owner: IntArray,
    n: int,
    A: IntArray,
    B: IntArray,
    alive: NDArray[np.bool_],
    b: _Bounds,
) -> NDArray[np.bool_]:
    """Rule 5: pairs left open that the settled pairs' map rules out (the ones to remove).

    A settled pair's detection ``X_h`` measures the vector between its robots ``t`` within
    ``e_h = rho + 2 sin(gamma / 2) (|X_h| + rho)`` (the disc, and the compass turning ``t``). Along
    any path of settled pairs from i to k the measured vectors add up to ``S``, within the sum ``E``
    of their bounds, of ``p_k - p_i``; a candidate pair (a of i, c of k) needs ``|S - X_a| <= E +
    e_a``. The paths tried are those of ``_TREES`` shortest-path trees of the map, rooted far
    apart (each root the robot farthest from the roots before it): i to k through the tree, for
    every open pair at once. No path, no conclusion.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, dijkstra

    out = np.zeros(A.shape[0], dtype=bool)
    a, c = A[alive], B[alive]
    n_part = np.bincount(np.concatenate([a, c]), minlength=X.shape[0])
    done = (n_part[a] == 1) & (n_part[c] == 1)
    open_ = np.flatnonzero(alive & ((n_part[A] > 1) | (n_part[B] > 1)))
    if not open_.shape[0] or not done.any():
        return out
    half = math.sin(b.gamma / 2.0)

    def err(v: FloatArray) -> FloatArray:
        out_: FloatArray = b.rho + 2 * half * (np.hypot(v[..., 0], v[..., 1]) + b.rho) + _SLACK
        return out_

    sa, sc = a[done], c[done]
    u, v = owner[sa], owner[sc]
    w = np.maximum(err(X[sa]), err(X[sc]))
    graph = coo_matrix(
        (np.concatenate([w, w]), (np.concatenate([u, v]), np.concatenate([v, u]))), shape=(n, n)
    ).tocsr()  # (two settled pairs of the same robots add up: a larger bound, still a bound)
    # the measured vector from robot x to robot y, for every settled (x, y): sorted keys x * n + y
    keys = np.concatenate([u * n + v, v * n + u])
    vecs = np.concatenate([X[sa], X[sc]])
    order = np.argsort(keys, kind="stable")
    keys, vecs = keys[order], vecs[order]
    _, label = connected_components(graph, directed=False)
    i, k = owner[A[open_]], owner[B[open_]]
    same = label[i] == label[k]
    m, i, k = open_[same], i[same], k[same]
    if not m.shape[0]:
        return out
    ea, ec = err(X[A[m]]), err(X[B[m]])
    far = np.full(n, np.inf)
    roots = np.unique(label, return_index=True)[1]  # one root per piece of the map
    for _ in range(_TREES):
        dist, pred, _src = dijkstra(
            graph, directed=True, indices=roots, return_predecessors=True, min_only=True
        )
        S, E = _tree_paths(dist, pred, keys, vecs, n, i, k)
        gone = (np.hypot(*(S - X[A[m]]).T) > E + ea) | (np.hypot(*(S + X[B[m]]).T) > E + ec)
        out[m[gone]] = True
        # the next roots: in each piece, the robot farthest from every root so far
        far = np.minimum(far, dist)
        pick = np.lexsort((far, label))
        last = np.r_[label[pick][1:] != label[pick][:-1], True]
        roots = pick[last]
    return out


def _tree_paths(
    dist: FloatArray,
    pred: IntArray,
    keys: IntArray,
    vecs: FloatArray,
    n: int,
    i: IntArray,
    k: IntArray,
) -> tuple[FloatArray, FloatArray]:
    """Along a shortest-path forest (``dist``, ``pred`` from Dijkstra): for each pair (i, k) of one
    tree, the measured vectors summed from i to k through the tree, and the sum of their bounds.

    ``S = pos_k - pos_i`` with ``pos`` the sum from the root (what i and k share cancels exactly),
    ``E = dist_i + dist_k - 2 dist_lca``. Binary lifting: ``up[j]`` is the ancestor 2^j levels up.
    """
    node = np.arange(n, dtype=np.int64)
    parent = np.where(pred >= 0, pred, node).astype(np.int64)
    step = np.zeros((n, 2))
    child = np.flatnonzero(pred >= 0)
    step[child] = vecs[np.searchsorted(keys, parent[child] * n + child)]
    depth = (pred >= 0).astype(np.int64)
    pos = step.copy()
    up = [parent]
    anc = parent
    while True:
        # pos and depth from anc(v) down to v -> from anc(anc(v)); a root's are zero throughout
        nxt = anc[anc]
        pos += pos[anc]
        depth = depth + depth[anc]
        if np.array_equal(nxt, anc):
            break
        up.append(nxt)
        anc = nxt
    x, y = np.where(depth[i] >= depth[k], i, k), np.where(depth[i] >= depth[k], k, i)
    diff = depth[x] - depth[y]
    for j, upj in enumerate(up):
        sel = ((diff >> j) & 1).astype(bool)
        x = np.where(sel, upj[x], x)
    for upj in reversed(up):
        ux, uy = upj[x], upj[y]
        moved = ux != uy
        x, y = np.where(moved, ux, x), np.where(moved, uy, y)
    lca = np.where(x == y, x, parent[x])
    S: FloatArray = pos[k] - pos[i]
    E: FloatArray = dist[i] + dist[k] - 2 * dist[lca]
    return S, E


def _memberships(A: IntArray, B: IntArray, owner: IntArray, n: int) -> IntArray:
    """Who each detection may be: the sorted keys ``detection * n + robot`` of the pairs."""
    dets = np.concatenate([A, B])
    robs = np.concatenate([owner[B], owner[A]])
    keys: IntArray = unique_ints(dets * n + robs)
    return keys


def _rule3(
    keys: IntArray,
    n: int,
    D: int,
    g_e: NDArray[np.integer],
    t_g: NDArray[np.integer],
    t_f: NDArray[np.integer],
    workers: int = 1,
) -> NDArray[np.bool_]:
    """Rule 3: the groups (required detections ``g_e``) with a triple (group ``t_g``, ``t_f``)
    whose e and f may be one robot (``keys`` the memberships). A detection that may still be
    more than _MAX_ROBOTS robots (a lattice: every neighbourhood alike) supports anything this
    round: fewer removals, never a wrong one. Many triples (the first round of a large fleet)
    are looked up in chunks, on ``workers`` cores."""
    m_det = keys // n
    ptr = np.searchsorted(m_det, np.arange(D + 1))
    _SHARED.update(keys=keys, m_rob=keys % n, ptr=ptr, deg=np.diff(ptr), n=n)
    _SHARED.update(g_e=g_e, t_g=t_g, t_f=t_f)
    chunks = list(range(0, t_g.shape[0], _TRIPLE_CHUNK))
    try:
        parts = _map_chunks(_rule3_chunk, chunks, workers)
    finally:
        _SHARED.clear()
    group_ok = np.zeros(g_e.shape[0], dtype=bool)
    for c0, ok in zip(chunks, parts, strict=True):
        group_ok[t_g[c0 : c0 + _TRIPLE_CHUNK][ok]] = True
    return group_ok


def _rule3_chunk(c0: int) -> NDArray[np.bool_]:
    """Rule 3's look-up for the triples c0 .. c0 + _TRIPLE_CHUNK: which may be one robot."""
    keys, m_rob, ptr, deg, n = (_SHARED[k] for k in ("keys", "m_rob", "ptr", "deg", "n"))
    te = _SHARED["g_e"][_SHARED["t_g"][c0 : c0 + _TRIPLE_CHUNK]].astype(np.int64)
    tf = _SHARED["t_f"][c0 : c0 + _TRIPLE_CHUNK].astype(np.int64)
    # look the robots of the side with fewer up among the other side's
    swap = deg[tf] < deg[te]
    x = np.where(swap, tf, te)
    y = np.where(swap, te, tf)
    # e or f may be no robot of the fleet (no candidate left: a NAO not in the fleet, or a
    # report beyond the bounds): the j they see is none of the fleet's robots, and rule 3's
    # test of j is no condition on the pair (without this, one such robot removed the true
    # pairs around it, whose detections then had none, round after round through the fleet)
    open_ = (deg[x] > _MAX_ROBOTS) | (deg[x] == 0)
    rep, offs = _ragged(np.where(open_, 0, deg[x]))
    want = y[rep] * n + m_rob[ptr[x[rep]] + offs]
    pos = np.minimum(np.searchsorted(keys, want), keys.shape[0] - 1)
    triple_ok: NDArray[np.bool_] = open_
    triple_ok[rep[keys[pos] == want]] = True
    return triple_ok


def _rule4(A: IntArray, B: IntArray, owner: IntArray, n: int, D: int) -> NDArray[np.bool_]:
    """Rule 4: the pairs each robot being seen once rules out (the ones to remove)."""
    gone = np.zeros(A.shape[0], dtype=bool)
    # a detection all of whose candidates are robot k keeps k to itself
    keys = _memberships(A, B, owner, n)
    m_det, m_rob = keys // n, keys % n
    fixed = np.flatnonzero(np.bincount(m_det, minlength=D) == 1)
    claim = owner[fixed] * n + m_rob[np.searchsorted(m_det, fixed)]
    order = np.argsort(claim, kind="stable")
    claim, holder = claim[order], fixed[order]
    if claim.shape[0]:
        for x, y in ((A, B), (B, A)):
            want = owner[x] * n + owner[y]
            pos = np.minimum(np.searchsorted(claim, want), claim.shape[0] - 1)
            gone |= (claim[pos] == want) & (holder[pos] != x)
    # ... and a detection with one partner keeps that partner to itself
    a, c = A[~gone], B[~gone]
    dets = np.concatenate([a, c])
    part = np.concatenate([c, a])
    uniq = np.bincount(dets, minlength=D)[dets] == 1
    partner_of = np.full(D, -1, dtype=np.int64)
    partner_of[part[uniq]] = dets[uniq]  # partner -> the detection it must pair with
    for x, y in ((A, B), (B, A)):
        gone |= (partner_of[x] >= 0) & (partner_of[x] != y)
    return gone


def _live_groups(
    live: NDArray[np.bool_],
    g_pair: NDArray[np.integer],
    g_e: NDArray[np.integer],
    t_g: NDArray[np.integer],
    t_f: NDArray[np.integer],
) -> _Triples:
    """The groups of the ``live`` pairs and their triples, the groups renumbered (the pairs
    keep their numbers)."""
    g_live = live[g_pair]
    t_live = g_live[t_g]
    t_g = _narrow((np.cumsum(g_live) - 1)[t_g[t_live]], int(g_live.sum()))
    return g_pair[g_live], g_e[g_live], t_g, t_f[t_live]


def _settle(
    X: FloatArray,
    owner: IntArray,
    n: int,
    A: IntArray,
    B: IntArray,
    b: _Bounds,
    triples: _Triples,
    workers: int = 1,
) -> tuple[IntArray, NDArray[np.bool_]]:
    """Rules 3-5 to a fixpoint; the pairs left alone, and the detections still unsettled.

    ``triples``: rule 2's matches of the pairs rule 3 checks (``_checked``), both ways
    (``_rule2_chunk``, ``_Triples``): one group of triples per (pair, direction, required
    detection e); f runs over the detections of the other robot that may stand for e.

    Every rule only removes pairs, each by a necessary condition of the true pair (rule 5's from
    settled pairs, which are true by the same argument), so no order of the rules removes a true
    one. Rules 3 and 4 remove more the fewer pairs are left; rule 5's trees change with the
    settled pairs, so the order and the round limit may change what is left open, never what is
    settled wrongly. The dead pairs are dropped as they go, to keep rounds cheap.
    """
    D = X.shape[0]
    g_pair, g_e, t_g, t_f = triples
    del triples
    alive = np.ones(A.shape[0], dtype=bool)
    for _ in range(_MAX_ROUNDS):
        if alive.sum() < 0.75 * alive.shape[0]:
            # drop the dead pairs, their groups and their triples
            g_pair, g_e, t_g, t_f = _live_groups(alive, g_pair, g_e, t_g, t_f)
            g_pair = _narrow((np.cumsum(alive) - 1)[g_pair], int(alive.sum()))
            A, B = A[alive], B[alive]
            alive = np.ones(A.shape[0], dtype=bool)
        before = int(alive.sum())
        # rule 3 (the triples of dead pairs are ignored)
        keys = _memberships(A[alive], B[alive], owner, n)
        t_live = alive[g_pair][t_g]
        group_ok = _rule3(keys, n, D, g_e, t_g[t_live], t_f[t_live], workers)
        del t_live
        alive[g_pair[~group_ok]] = False
        # rule 4
        live = np.flatnonzero(alive)
        alive[live[_rule4(A[live], B[live], owner, n, D)]] = False
        # rule 5: the map of the settled pairs
        alive &= ~_path_rule(X, owner, n, A, B, alive, b)
        if int(alive.sum()) == before:
            break
    a, c = A[alive], B[alive]
    dets = np.concatenate([a, c])
    n_part = np.bincount(dets, minlength=D)
    alone = (n_part[a] == 1) & (n_part[c] == 1)
    out = np.column_stack([a[alone], c[alone]]).astype(np.int64).reshape(-1, 2)
    settled = np.zeros(D, dtype=bool)
    settled[out.ravel()] = True
    return out, ~settled
