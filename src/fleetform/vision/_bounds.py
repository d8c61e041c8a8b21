"""Algorithm 1's acceptance rule and the fast method's bounds, as pure functions.

One (group, mask) pair: the group image g (0/1, the group's box, gh x gw), the mask resized by
the scale rule f (0/1, h x w, no larger than the box) and

    a = max over placements (x, y) of (f * g)[x, y]      Eq. (1), the cross-correlation
    b = (f * f), f's pixel count;   c = g's pixel count
    lambda = sqrt(a / b)                                  the paper's confidence (Section 3.1.3)
    kappa = sqrt(a / c),  score = lambda * kappa          beyond the paper (``two_sided``)

``accepts`` is the rule every method applies, to exact figures and (loosened by
``BOUND_SLACK``) to bounds: lambda reaches ``lambda_threshold`` and the score (lambda * kappa
with ``two_sided``, else lambda) reaches ``score_threshold`` (``lambda_threshold``) and the
round's ``min_score`` (``explain_threshold`` in the round after explaining away).

The fast method computes a only for the pairs that can still matter: lambda and the score grow
with a, so an upper bound a_ub >= a gives upper bounds on both (``pair_key``, ``pair_keys``); a
pair whose bounds fail ``accepts`` can never be a detection, and the bound on its score orders
the best-first search. The bounds on a, each never below it:

* the pixel counts: a <= min(b, c) (a product of 0/1 images has no more pixels than either);
* ``cell_bound``: f split into cells, each covering at most the group pixels in its rectangle
  stretched by the free range (every placement of f keeps the cell inside it);
* ``tight_bound``: the row and column pixel counts (``profile_bound``), and f's pixels on the
  group dilated by the free range.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, NamedTuple, overload

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from fleetform.vision._params import VisionParams
    from fleetform.vision._segment import Segmentation

__all__ = [
    "BOUND_SLACK",
    "CELL_GRID",
    "Resized",
    "accepts",
    "cell_bound",
    "cell_bounds",
    "cell_counts",
    "correlate",
    "match_score",
    "needed_correlation",
    "pair_key",
    "pair_keys",
    "profile_bound",
    "profiles",
    "score_bound",
    "score_bounds",
    "thresholds",
    "tight_bound",
]

#: Cells per side of the grid ``cell_bound`` splits each resized mask into.
CELL_GRID = 4
#: Slack added to every upper bound (against rounding; a looser bound only costs time).
BOUND_SLACK = 1e-9


class Resized(NamedTuple):
    """One mask resized to one grid scale, with what the bounds need of it."""

    mask: NDArray[np.uint8]  # f, (h, w) 0/1
    pixels: int  # b = (f * f), its pixel count
    row_counts: NDArray[np.int64]  # (h,) its pixels in each row
    col_counts: NDArray[np.int64]  # (w,) its pixels in each column


# -- the acceptance rule ---------------------------------------------------------------------
def thresholds(params: VisionParams, min_score: float = 0.0) -> tuple[float, float]:
    """(lambda_min, score_min): what lambda and the score must reach to be accepted.

    lambda_min is ``lambda_threshold``; score_min is ``score_threshold`` with ``two_sided``, else
    ``lambda_threshold`` (the score is lambda), and at least ``min_score``.
    """
    floor = params.score_threshold if params.two_sided else params.lambda_threshold
    return params.lambda_threshold, max(floor, min_score)


@overload
def accepts(
    lam: float, score: float, params: VisionParams, min_score: float = ..., slack: float = ...
) -> bool: ...
@overload
def accepts(
    lam: NDArray[np.float64],
    score: NDArray[np.float64],
    params: VisionParams,
    min_score: float = ...,
    slack: float = ...,
) -> NDArray[np.bool_]: ...
def accepts(
    lam: float | NDArray[np.float64],
    score: float | NDArray[np.float64],
    params: VisionParams,
    min_score: float = 0.0,
    slack: float = 0.0,
) -> bool | NDArray[np.bool_]:
    """The acceptance rule of Algorithm 1 (lambda >= lambda_th) and of the two-sided score:
    lambda >= lambda_min - slack and score >= score_min - slack (see ``thresholds``).

    Exact figures are tested with ``slack`` 0; upper bounds with ``BOUND_SLACK``, so that no
    rounding drops a pair that could pass. Floats give a bool, arrays an array of them.
    """
    lam_min, score_min = thresholds(params, min_score)
    return (lam >= lam_min - slack) & (score >= score_min - slack)


def match_score(a: float, b: float, c: float, two_sided: bool) -> tuple[float, float]:
    """(score, lambda) of a pair with correlation a (Eq. 1), mask pixels b and group pixels c:
    lambda = sqrt(a / b) (Section 3.1.3) and score = lambda * kappa with kappa = sqrt(a / c), or
    lambda (one-sided). A count of 0 gives 0."""
    lam = math.sqrt(a / b) if b > 0 else 0.0  # Section 3.1.3: lambda = sqrt(a / b)
    if not two_sided:
        return lam, lam
    kappa = math.sqrt(a / c) if c > 0 else 0.0
    return lam * kappa, lam


# -- from a bound on a to bounds on lambda and the score ---------------------------------------
def score_bound(a_ub: float, b: float, c: float, two_sided: bool) -> tuple[float, float]:
    """(lambda_ub, score_ub) for a pair whose correlation is at most a_ub: sqrt(a_ub / b) and
    a_ub / sqrt(b c) (= lambda * kappa at a = a_ub), or lambda_ub (one-sided); 0 for a count of
    0. ``score_bounds`` is the same on arrays."""
    lam = math.sqrt(a_ub / b) if b > 0 else 0.0
    if not two_sided:
        return lam, lam
    return lam, a_ub / math.sqrt(b * c) if b > 0 and c > 0 else 0.0


def score_bounds(
    a_ub: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], two_sided: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``score_bound`` on arrays (counts below 1e-300 are taken as 1e-300)."""
    bs = np.maximum(b, 1e-300)
    lam = np.sqrt(a_ub / bs)
    if not two_sided:
        return lam, lam
    return lam, a_ub / np.sqrt(bs * np.maximum(c, 1e-300))


def pair_key(
    a_ub: float, b: float, c: float, params: VisionParams, min_score: float = 0.0
) -> float | None:
    """The best-first search's key of a pair whose correlation is at most a_ub: an upper bound
    on its score (loosened by ``BOUND_SLACK``), or None when even that bound is not accepted."""
    lam, score = score_bound(a_ub, b, c, params.two_sided)
    if not accepts(lam, score, params, min_score, BOUND_SLACK):
        return None
    return score + BOUND_SLACK


def pair_keys(
    a_ub: NDArray[np.float64],
    b: NDArray[np.float64],
    c: NDArray[np.float64],
    params: VisionParams,
    min_score: float = 0.0,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """``pair_key`` on arrays: which pairs' bounds are accepted, and the keys."""
    lam, score = score_bounds(a_ub, b, c, params.two_sided)
    ok = accepts(lam, score, params, min_score, BOUND_SLACK)
    return np.asarray(ok), np.asarray(score + BOUND_SLACK, dtype=np.float64)


def needed_correlation(b: float, c: float, params: VisionParams, min_score: float = 0.0) -> float:
    """The least correlation a that ``accepts`` can pass, loosened against rounding.

    lambda >= lambda_min <=> a >= lambda_min^2 b; the score >= score_min <=> a >= score_min
    sqrt(b c) (two-sided, score = a / sqrt(b c)) or a >= score_min^2 b (one-sided, where
    score_min >= lambda_min).
    """
    lam_min, score_min = thresholds(params, min_score)
    if params.two_sided:
        need = max(lam_min**2 * b, score_min * math.sqrt(b * c))
    else:
        need = score_min**2 * b
    return need * (1.0 - 1e-6) - 1e-6


# -- the exact correlation ---------------------------------------------------------------------
def correlate(g8: NDArray[np.uint8], f: NDArray[np.uint8]) -> tuple[float, tuple[int, int]]:
    """a = the maximum of the cross-correlation of Eq. (1) over the placements of f in g (both
    0/1 uint8, f no larger than g), and the first placement (x, y) reaching it in the loop's
    order (rows, then columns)."""
    import cv2

    dh, dw = f.shape
    gh, gw = g8.shape
    ny, nx = gh - dh + 1, gw - dw + 1
    if ny * nx <= 6:
        a_i, loc = -1, (0, 0)
        for y in range(ny):
            for x in range(nx):
                v = int(np.count_nonzero(f & g8[y : y + dh, x : x + dw]))  # Eq. (1)
                if v > a_i:
                    a_i, loc = v, (x, y)
        return float(a_i), loc
    res = cv2.matchTemplate(g8, f, cv2.TM_CCORR)  # Eq. (1) at every placement
    _, vmax, _, _ = cv2.minMaxLoc(res)
    a = float(round(vmax))
    ys, xs = np.nonzero(np.rint(res) == a)  # the first maximum, as the loop finds it
    return a, (int(xs[0]), int(ys[0]))


# -- the bounds on a -----------------------------------------------------------------------------
def profiles(g8: NDArray[np.uint8]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row and column pixel counts of a 0/1 image."""
    return g8.sum(axis=1, dtype=np.int64), g8.sum(axis=0, dtype=np.int64)


def profile_bound(g: NDArray[np.int64], f: NDArray[np.int64]) -> int:
    """Bound on a from the pixel counts in one direction: max over shifts y of
    sum_r min(f[r], g[r + y]), with f the mask's counts per row (column) and g the group's (row
    r of f, placed at y, covers at most min(f[r], g[r + y]) pixels)."""
    n = g.size - f.size + 1
    if n == 1:  # the usual case in the direction the scale rule fits tightly
        return int(np.minimum(g, f).sum())
    return int(np.minimum(g[_windows(n, f.size)], f).sum(axis=1).max())


@functools.lru_cache(maxsize=4096)
def _windows(n: int, m: int) -> NDArray[np.intp]:
    """(n, m) indices of the n windows of length m of a vector (row y: y, y + 1, ..., y + m - 1)."""
    out = np.arange(n, dtype=np.intp)[:, None] + np.arange(m, dtype=np.intp)[None, :]
    out.flags.writeable = False
    return out


def tight_bound(
    g8: NDArray[np.uint8],
    f: Resized,
    g_profiles: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
    needed: float = 0.0,
    grown_cache: dict[tuple[int, int], NDArray[np.uint8]] | None = None,
) -> float:
    """The fast method's second, tighter bound on a for the resized mask ``f`` in the group
    image ``g8`` (one pair).

    The least of ``profile_bound`` over rows, the same over columns, and the pixels of f on the
    group dilated by the free range (a pixel of f can only ever cover group pixels within that
    range of it). The dilation is skipped when the profiles already bound a below ``needed``
    (the pair is dropped then anyway). ``g_profiles``: the group's ``profiles``, when known;
    ``grown_cache`` keeps the group's dilations by free range (masks of several orientations
    often share their dimensions at a scale).
    """
    import cv2

    dh, dw = f.mask.shape
    gh, gw = g8.shape
    ny, nx = gh - dh + 1, gw - dw + 1
    gr, gc = g_profiles if g_profiles is not None else profiles(g8)
    bound = min(profile_bound(gr, f.row_counts), profile_bound(gc, f.col_counts))
    if ny * nx > 1 and bound >= needed:
        grown = None if grown_cache is None else grown_cache.get((ny, nx))
        if grown is None:
            grown = np.asarray(
                cv2.dilate(
                    g8,
                    np.ones((ny, nx), np.uint8),
                    anchor=(0, 0),
                    borderType=cv2.BORDER_CONSTANT,
                    borderValue=0,
                ),
                dtype=np.uint8,
            )[:dh, :dw]
            if grown_cache is not None:
                grown_cache[(ny, nx)] = grown
        bound = min(bound, int(np.count_nonzero(f.mask & grown)))
    return float(bound)


def cell_counts(f: NDArray[np.uint8]) -> NDArray[np.int32]:
    """(CELL_GRID, CELL_GRID) pixels of f in each cell of its grid (rows i * h // CELL_GRID,
    columns likewise)."""
    import cv2

    h, w = f.shape
    ii = cv2.integral(f)
    r = np.arange(CELL_GRID + 1) * h // CELL_GRID
    c = np.arange(CELL_GRID + 1) * w // CELL_GRID
    cum = ii[r][:, c].astype(np.int64)
    return np.asarray(cum[1:, 1:] - cum[:-1, 1:] - cum[1:, :-1] + cum[:-1, :-1], dtype=np.int32)


def cell_bound(g8: NDArray[np.uint8], f: NDArray[np.uint8]) -> float:
    """The fast method's first bound on a for the mask f in the group image g8 (one pair; the
    reference for ``cell_bounds``, which computes it for many pairs at once).

    f is split into ``CELL_GRID`` x ``CELL_GRID`` cells; over every placement of f in g the pixels
    a cell can cover lie in the cell's rectangle stretched by the free range (g's size minus
    f's), so a <= sum over cells of min(f's pixels in the cell, g's pixels in the stretched
    rectangle).
    """
    import cv2

    (h, w), (gh, gw) = f.shape, g8.shape
    ii = cv2.integral(g8).astype(np.int64)
    r = np.arange(CELL_GRID + 1) * h // CELL_GRID
    c = np.arange(CELL_GRID + 1) * w // CELL_GRID
    r0, r1 = r[:-1, None], r[1:, None] + (gh - h)
    c0, c1 = c[None, :-1], c[None, 1:] + (gw - w)
    stretched = ii[r1, c1] - ii[r0, c1] - ii[r1, c0] + ii[r0, c0]
    return float(np.minimum(cell_counts(f), stretched).sum())


def cell_bounds(
    seg: Segmentation,
    members: NDArray[np.int64],
    origin: NDArray[np.int64],
    free: NDArray[np.int64],
    mask: NDArray[np.int64],
    scale_index: NDArray[np.int64],
    cell_edges: NDArray[np.int32],
    cells: NDArray[np.int32],
    shared: NDArray[np.int64] | None = None,
) -> NDArray[np.float64]:
    """``cell_bound`` for P (group, mask) pairs at once, the group pixels in the stretched cells
    read off the member tuples' integral images.

    Parameters
    ----------
    seg : the segmentation the groups come from
    members : (P, 3) tuple indices of each pair's group, padded with -1
    origin : (P, 2) the group box's top-left corner (x, y), pixels
    free : (P, 2) the free range (box width - f's width, box height - f's height), pixels
    mask, scale_index : (P,) f is mask ``mask`` at scale index ``scale_index`` of the tables:
    cell_edges : (K, S, 2, 2 * CELL_GRID) the cells' edges (``MaskTable.cell_edges``)
    cells : (K, S, CELL_GRID, CELL_GRID) the masks' pixels in each cell (``cell_counts``)
    shared : (P,) optional; pairs with the same value have the same members, origin, free range
        and f's dimensions (the caller's choice: one group, one mask size), so the group's pixels
        in their stretched cells are gathered once (masks of several orientations often share
        their dimensions at a scale).

    Returns (P,) floats.
    """
    n_pairs = len(mask)
    inv: NDArray[np.int64] | None = None
    if shared is not None and n_pairs > 1:
        _, first, inv = np.unique(shared, return_index=True, return_inverse=True)
        members, origin, free = members[first], origin[first], free[first]
        edges = cell_edges[mask[first], scale_index[first]]  # (P, 2, 2B)
    else:
        edges = cell_edges[mask, scale_index]
    flat, slot, corner, width = _member_integrals(seg, members)
    origin = origin - corner
    nb = CELL_GRID
    rows = edges[:, 0] + origin[:, 1:2].astype(np.int32)
    cols = edges[:, 1] + origin[:, 0:1].astype(np.int32)
    rows[:, nb:] += free[:, 1:2].astype(np.int32)
    cols[:, nb:] += free[:, 0:1].astype(np.int32)
    at = (rows * (width + 1))[:, :, None] + cols[:, None, :]  # (P, 2B, 2B)
    start = slot[members]  # -1 -> the empty one
    v = flat.take(at + start[:, 0, None, None])
    v += flat.take(at + start[:, 1, None, None])
    # Pairs of 3-tuple groups usually come first (``tuple_groups`` lists triples first), so
    # the third member is gathered for that prefix only.
    third = members[:, 2] >= 0
    n3 = int(third.sum())
    if third[:n3].all():
        v[:n3] += flat.take(at[:n3] + start[:n3, 2, None, None])
    else:
        v += flat.take(at + start[:, 2, None, None])
    inside = v[:, nb:, nb:] - v[:, :nb, nb:] - v[:, nb:, :nb] + v[:, :nb, :nb]
    if inv is not None:
        inside = inside[inv.ravel()]
    cover = np.minimum(cells[mask, scale_index], inside).reshape(n_pairs, -1).sum(axis=1)
    return np.asarray(cover, dtype=np.float64)


def _member_integrals(
    seg: Segmentation, members: NDArray[np.int64]
) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.int64], int]:
    """The integral image of every tuple in ``members`` (-1 entries ignored) over the box around
    them all, flattened one after the other with an empty one last: (the images, each tuple's
    offset into them (seg.count + 1,; others and -1 point at the empty one), the box's corner
    (x, y), its width)."""
    import cv2

    mark = np.zeros(seg.count + 1, dtype=bool)
    mark[members.ravel()] = True  # (-1 marks the last entry, not a tuple)
    used = np.flatnonzero(mark[:-1])
    st = seg.stats[used]
    x0, y0 = int(st[:, 0].min()), int(st[:, 1].min())
    x1, y1 = int((st[:, 0] + st[:, 2]).max()), int((st[:, 1] + st[:, 3]).max())
    h, w = y1 - y0, x1 - x0
    lab = seg.labels[y0:y1, x0:x1]
    size = (h + 1) * (w + 1)
    flat = np.zeros((used.size + 1) * size, dtype=np.int32)  # the last one is empty
    slot = np.full(seg.count + 1, used.size * size, dtype=np.int32)
    for j, t in enumerate(used.tolist()):
        own = seg.labels_of(t)
        one = (lab == own[0] if len(own) == 1 else np.isin(lab, own)).view(np.uint8)
        flat[j * size : (j + 1) * size] = cv2.integral(one).ravel()
        slot[t] = j * size
    return flat, slot, np.array([x0, y0], dtype=np.int64), w
