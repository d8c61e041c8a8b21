"""Recognition of NAOs: Algorithm 1 of Section 3.1.3, as written and fast.

Both methods take the same tuple groups, the same masks, the same scale for each (group, mask) pair
and the same confidence, and so make the same decisions:

* scale: the last scale of the grid [0.01, 1.5] by 0.01 at which the resized mask still fits inside
  the group's box (Algorithm 1's break; its text says "smaller", which would stop at the first
  scale, so we read it as "no longer fits");
* a = max over placements of the cross-correlation of Eq. (1) between the resized mask f and the
  group g, b = (f * f) (the mask's pixel count), the paper's confidence lambda = sqrt(a / b);
* beyond the paper (``VisionParams.two_sided``, on by default): kappa = sqrt(a / c) with c the
  group's pixel count enters the rank lambda * kappa (the binary cosine a / sqrt(b c)), which must
  reach ``score_threshold``; the one-sided lambda alone calls any solid orange blob a NAO.

``method="paper"`` runs the loops literally (every group, every mask, the scale loop with its break,
the correlation summed placement by placement). ``method="fast"`` reads the scale off a table
precomputed per mask, caches resized masks, and finds the same decisions by a best-first (branch
and bound) search over the (group, mask) pairs: upper bounds on each pair's rank that can never be
below the exact one (a cell-grid bound for all pairs at once, then a tighter one for the pairs that
come up) decide which pairs need their exact correlation (``cv2.matchTemplate`` or a direct count),
so a pair is skipped only when it provably cannot change a decision.
"""

from __future__ import annotations

import functools
import heapq
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleetform.errors import InputError
from fleetform.vision._image import check_image
from fleetform.vision._mbase import MBase, default_mbase
from fleetform.vision._params import VisionParams
from fleetform.vision._segment import (
    Segmentation,
    TupleGroup,
    group_image,
    segment,
    tuple_groups,
    tuples_of,
)

if TYPE_CHECKING:
    from fleetform.vision._distance import DistanceModel

__all__ = ["Detection", "Recognizer", "recognize"]

#: Cells per side of the grid the fast method's first bound splits each resized mask into.
CELL_GRID = 4
#: Slack added to every upper bound (against rounding; a looser bound only costs time).
BOUND_SLACK = 1e-9

Method = Literal["fast", "paper"]


@dataclass(frozen=True, slots=True)
class Detection:
    """One recognised NAO in one image.

    Attributes
    ----------
    orientation_deg : float
        Orientation theta of the seen NAO relative to the observer's line of sight (the matched
        mask's), degrees: 0 when it faces away from the observer, counter-clockwise.
    scale : float
        r_g, the scale of the matched mask (1 at the M-base distance 0.6 m).
    confidence : float
        The paper's lambda = sqrt(a / b), in [0, 1].
    score : float
        The rank used to choose (lambda * kappa with ``two_sided``, else lambda).
    box : (x, y, w, h) int
        The placed mask in image pixels.
    centre : (u, v) float
        Pixel column of the NAO's body axis and row of the box centre.
    side : bool
        Matched one of the supplementary side masks.
    mask_index : int
        Index of the matched mask in the M-base.
    members : tuple of int
        Tuples of the group (indices into the segmentation of the round that found it: the image's,
        or for a NAO found after explaining away, the residual's).
    distance_m : float or None
        Distance from the D-base (Eq. 6), metres, when a distance model was given.
    """

    orientation_deg: float
    scale: float
    confidence: float
    score: float
    box: tuple[int, int, int, int]
    centre: tuple[float, float]
    side: bool
    mask_index: int
    members: tuple[int, ...]
    distance_m: float | None = None

    def to_json(self) -> dict[str, object]:
        return {
            "orientation_deg": self.orientation_deg,
            "scale": self.scale,
            "confidence": round(self.confidence, 4),
            "score": round(self.score, 4),
            "box": list(self.box),
            "centre": [round(self.centre[0], 2), round(self.centre[1], 2)],
            "side": self.side,
            "distance_m": None if self.distance_m is None else round(self.distance_m, 4),
        }


@dataclass(frozen=True, slots=True)
class _Match:
    score: float
    confidence: float
    mask: int
    scale: float
    a: float
    offset: tuple[int, int]
    dims: tuple[int, int]
    ok: bool


def _dim(length: int, s: float) -> int:
    return int(math.floor(length * s + 0.5))


def _resize(mask: NDArray[np.uint8], w: int, h: int) -> NDArray[np.float32]:
    import cv2

    if (h, w) == mask.shape:
        return mask.astype(np.float32)
    small = cv2.resize(mask.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    return (small >= 0.5).astype(np.float32)


@dataclass(frozen=True, slots=True)
class MaskTable:
    """The M-base's masks at every scale of Algorithm 1's grid: read-only tables over (mask k,
    scale index n), for K masks, S scales and boxes of up to W x H pixels (the image).

    Attributes
    ----------
    scales : (S,) float
        The grid of scales r_g (``VisionParams.scales``).
    widths, heights : (K, S) int
        Pixels of mask k resized to scale n, rounded as Algorithm 1's loop does (floor(x r + 0.5));
        they grow with n.
    fit_widths : (K, W + 1) int
        How many grid scales give mask k a width of at most w pixels, for w = 0 .. W.
    fit_heights : (K, H + 1) int
        The same for heights. The scale rule's n_fit for a w x h box is the lesser of the two (as
        widths and heights grow with the scale), its scale the n_fit-th (``scale_rule``).
    cell_edges : (K, S, 2, 2 * CELL_GRID) int32
        The ``CELL_GRID`` x ``CELL_GRID`` cells of each resized mask (rows i * h // CELL_GRID,
        columns likewise): row edges, then column edges, each the cells' start edges, then their
        end edges.
    """

    scales: NDArray[np.float64]
    widths: NDArray[np.int64]
    heights: NDArray[np.int64]
    fit_widths: NDArray[np.int64]
    fit_heights: NDArray[np.int64]
    cell_edges: NDArray[np.int32]

    @property
    def count(self) -> int:
        """K, the number of masks."""
        return int(self.widths.shape[0])

    def scale_rule(self, box_w: NDArray[np.int64], box_h: NDArray[np.int64]) -> NDArray[np.int64]:
        """n_fit for boxes of these widths and heights (G,): how many grid scales of each mask
        fit the box, (G, K); the scale rule takes the n_fit-th (none when 0)."""
        # (np.minimum / np.maximum: np.clip costs more on these small arrays)
        gw = np.minimum(np.maximum(box_w, 0), self.fit_widths.shape[1] - 1)
        gh = np.minimum(np.maximum(box_h, 0), self.fit_heights.shape[1] - 1)
        return np.asarray(np.minimum(self.fit_widths[:, gw], self.fit_heights[:, gh]).T)


def mask_table(
    masks: tuple[NDArray[np.uint8], ...], scales: list[float], image_size: tuple[int, int]
) -> MaskTable:
    """The ``MaskTable`` of ``masks`` at ``scales`` for images of ``image_size`` (W, H) pixels."""
    grid = np.array(scales)
    shapes = np.array([m.shape for m in masks], dtype=np.float64)
    widths = np.floor(shapes[:, 1:2] * grid[None, :] + 0.5).astype(np.int64)
    heights = np.floor(shapes[:, 0:1] * grid[None, :] + 0.5).astype(np.int64)
    iw, ih = image_size
    fit_widths = np.stack([np.searchsorted(r, np.arange(iw + 1), "right") for r in widths])
    fit_heights = np.stack([np.searchsorted(r, np.arange(ih + 1), "right") for r in heights])
    cells = np.arange(CELL_GRID + 1)
    redge = cells[None, None, :] * heights[:, :, None] // CELL_GRID
    cedge = cells[None, None, :] * widths[:, :, None] // CELL_GRID
    cell_edges = np.stack(
        [
            np.concatenate([redge[..., :-1], redge[..., 1:]], axis=-1),
            np.concatenate([cedge[..., :-1], cedge[..., 1:]], axis=-1),
        ],
        axis=2,
    ).astype(np.int32)
    for a in (grid, widths, heights, fit_widths, fit_heights, cell_edges):
        a.flags.writeable = False
    return MaskTable(grid, widths, heights, fit_widths, fit_heights, cell_edges)


class Resized(NamedTuple):
    """One mask resized to one grid scale, with what the bounds need of it."""

    mask: NDArray[np.uint8]  # f, (h, w) 0/1
    pixels: int  # b = (f * f), its pixel count
    row_counts: NDArray[np.int64]  # (h,) pixels in each row
    col_counts: NDArray[np.int64]  # (w,) pixels in each column


class _ResizedMasks:
    """The masks of a ``MaskTable`` resized to its scales, made on first use and kept (a cache of
    at most ``max_size``), and two (K, S) tables filled in as each is first made: ``counts``, its
    pixel count b (-1: not made yet), and ``cell_counts`` (K, S, CELL_GRID, CELL_GRID), its pixels
    in each cell of ``MaskTable.cell_edges``."""

    def __init__(
        self, masks: tuple[NDArray[np.uint8], ...], table: MaskTable, max_size: int = 12000
    ) -> None:
        self._masks = masks
        self._table = table
        self._max_size = max_size
        self._made: dict[tuple[int, int], Resized] = {}
        self.counts = np.full(table.widths.shape, -1.0)
        self.cell_counts = np.zeros((*table.widths.shape, CELL_GRID, CELL_GRID), dtype=np.int32)

    def get(self, k: int, n: int) -> Resized:
        """Mask ``k`` at the ``n``-th scale of the grid."""
        import cv2

        key = (k, n)
        hit = self._made.get(key)
        if hit is None:
            w, h = int(self._table.widths[k, n]), int(self._table.heights[k, n])
            f = (_resize(self._masks[k], w, h) > 0).astype(np.uint8)
            hit = Resized(
                f,
                int(np.count_nonzero(f)),
                f.sum(axis=1, dtype=np.int64),
                f.sum(axis=0, dtype=np.int64),
            )
            if len(self._made) >= self._max_size:
                self._made.clear()
            self._made[key] = hit
            if self.counts[k, n] < 0:
                ii = cv2.integral(f)
                r = np.arange(CELL_GRID + 1) * h // CELL_GRID
                c = np.arange(CELL_GRID + 1) * w // CELL_GRID
                cum = ii[r][:, c].astype(np.int64)
                self.cell_counts[k, n] = cum[1:, 1:] - cum[:-1, 1:] - cum[1:, :-1] + cum[:-1, :-1]
                self.counts[k, n] = float(hit.pixels)
        return hit

    def pixel_counts(
        self, k: NDArray[np.int64], n: NDArray[np.int64], wanted: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        """b of mask ``k[i]`` at scale index ``n[i]`` (arrays of one shape), making the resized
        masks the ``wanted`` entries need (the others may be -1)."""
        b = self.counts[k, n]
        missing = np.nonzero(wanted & (b < 0))
        if missing[0].size:
            for kk, nn in {(int(a), int(c)) for a, c in zip(k[missing], n[missing], strict=True)}:
                self.get(kk, nn)
            b = self.counts[k, n]
        return b


class Recognizer:
    """A recogniser bound to one M-base and one set of parameters (holds a resized-mask cache).

    Parameters
    ----------
    mbase : MBase, optional
        Defaults to the shipped M-base.
    params : VisionParams, optional
    dbase : DistanceModel, optional
        When given, detections carry ``distance_m`` from Eq. (6).
    """

    def __init__(
        self,
        mbase: MBase | None = None,
        params: VisionParams | None = None,
        dbase: DistanceModel | None = None,
    ) -> None:
        self.mbase = mbase if mbase is not None else default_mbase()
        self.params = params or VisionParams()
        self.dbase = dbase
        self._table = mask_table(self.mbase.masks, self.params.scales(), self.mbase.image_size)
        self._resized = _ResizedMasks(self.mbase.masks, self._table)
        self._horizon = self.mbase.horizon_row if self.params.horizon_rule else None

    # -- shared steps ------------------------------------------------------------------------
    def prepare(self, image: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], float]:
        """Bring an image to the M-base's resolution; returns it and the factor back."""
        import cv2

        img = check_image(image)
        h, w = img.shape[:2]
        mw, mh = self.mbase.image_size
        if (w, h) == (mw, mh):
            return img, 1.0
        if abs(w / h - mw / mh) > 0.02:
            raise InputError(
                f"image: {w} x {h} pixels does not have the M-base's aspect ratio ({mw} x {mh})"
            )
        small = np.asarray(cv2.resize(img, (mw, mh), interpolation=cv2.INTER_AREA), np.uint8)
        return small, w / mw

    def groups(
        self, seg: Segmentation, *, prune: bool = True, min_score: float = 0.0
    ) -> list[TupleGroup]:
        """The tuple groups of ``seg``; with ``prune``, only those some mask could accept."""
        return tuple_groups(
            seg,
            self.mbase.image_size[0],
            self.params,
            feasible=lambda boxes, counts: self.feasible(boxes, counts, min_score),
            prune=prune,
            horizon_row=self._horizon,
        )

    def feasible(
        self, boxes: NDArray[np.int64], counts: NDArray[np.float64], min_score: float = 0.0
    ) -> NDArray[np.bool_]:
        """The pruning rule: True for the groups (boxes (G, 4), pixel counts (G,)) some mask
        could accept (see ``pair_bound``)."""
        return np.asarray(self.pair_bound(boxes, counts, min_score).any(axis=1))

    def pair_bound(
        self, boxes: NDArray[np.int64], counts: NDArray[np.float64], min_score: float = 0.0
    ) -> NDArray[np.bool_]:
        """Can mask k accept a group with this box and pixel count? (G, K) bool.

        For every mask the scale rule fixes the resized mask f from the box alone, and the
        correlation a of two 0/1 images is at most min(b, c) (b = f's pixel count, c = the group's).
        A group is kept when for some mask that bound lets lambda = sqrt(a / b) reach
        ``lambda_threshold`` and (``two_sided``) the rank a / sqrt(b c) reach ``score_threshold``
        and ``min_score``; a dropped group could never be a detection, so dropping it changes no
        decision of either method. The comparisons are loosened by 1e-9 against rounding.
        """
        return self._pair_table(boxes, counts, min_score)[0]

    def _pair_table(
        self, boxes: NDArray[np.int64], counts: NDArray[np.float64], min_score: float = 0.0
    ) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.float64]]:
        """``pair_bound`` with, per (group, mask), the scale index of the scale rule and b."""
        t = self._table
        n = t.scale_rule(boxes[:, 2], boxes[:, 3])  # (G, K)
        idx = np.maximum(n - 1, 0)
        kk = np.arange(t.count)[None, :]
        ok = (n > 0) & (t.widths[kk, idx] >= 1) & (t.heights[kk, idx] >= 1)
        b = self._resized.pixel_counts(np.broadcast_to(kk, idx.shape), idx, ok)
        c = counts.astype(np.float64)[:, None]
        ok &= b > 0
        ok &= self._rank_bound(np.minimum(b, c), b, c, min_score)[0]
        return np.asarray(ok), idx, b

    def _rank_bound(
        self,
        a_ub: NDArray[np.float64],
        b: NDArray[np.float64],
        c: NDArray[np.float64],
        min_score: float,
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """From an upper bound on the correlation a: can lambda and the rank still reach their
        thresholds (and ``min_score``), and an upper bound on the rank (both loosened by
        ``BOUND_SLACK`` against rounding)."""
        p = self.params
        eps = BOUND_SLACK
        bs = np.maximum(b, 1e-300)
        lam = np.sqrt(a_ub / bs)
        if p.two_sided:
            rank = a_ub / np.sqrt(bs * np.maximum(c, 1e-300))
            ok = (lam >= p.lambda_threshold - eps) & (
                rank >= max(p.score_threshold, min_score) - eps
            )
        else:
            rank = lam
            ok = rank >= max(p.lambda_threshold, min_score) - eps
        return np.asarray(ok), np.asarray(rank + eps, dtype=np.float64)

    def _needed(self, b: float, c: float, min_score: float) -> float:
        """A correlation below this cannot reach the thresholds (loosened against rounding)."""
        p = self.params
        if p.two_sided:
            need = max(
                p.lambda_threshold**2 * b, max(p.score_threshold, min_score) * math.sqrt(b * c)
            )
        else:
            need = max(p.lambda_threshold, min_score) ** 2 * b
        return need * (1.0 - 1e-6) - 1e-6

    def _rank_bound_one(self, a_ub: float, b: float, c: float, min_score: float) -> float | None:
        """``_rank_bound`` for one pair: the rank's upper bound, or None when it cannot reach."""
        p = self.params
        eps = BOUND_SLACK
        lam = math.sqrt(a_ub / b) if b > 0 else 0.0
        if p.two_sided:
            rank = a_ub / math.sqrt(b * c) if b > 0 and c > 0 else 0.0
            if lam < p.lambda_threshold - eps or rank < max(p.score_threshold, min_score) - eps:
                return None
        else:
            rank = lam
            if rank < max(p.lambda_threshold, min_score) - eps:
                return None
        return rank + eps

    def _rank(self, a: float, b: float, c: float) -> tuple[float, float, bool]:
        th = self.params.lambda_threshold
        lam = math.sqrt(a / b) if b > 0 else 0.0
        if not self.params.two_sided:
            return lam, lam, lam >= th
        kap = math.sqrt(a / c) if c > 0 else 0.0
        score = lam * kap
        return score, lam, lam >= th and score >= self.params.score_threshold

    # -- Algorithm 1, literally --------------------------------------------------------------
    def _match_paper(
        self, g: NDArray[np.float32], masks: tuple[int, ...] | None = None
    ) -> _Match | None:
        # A group's evaluation is its best mask among those passing the threshold.
        gh, gw = g.shape
        c = float(g.sum())
        best: _Match | None = None
        for k in masks if masks is not None else range(self.mbase.count):
            mask = self.mbase.masks[k]
            mh, mw = mask.shape
            r = None
            for s in self._table.scales.tolist():
                dw, dh = _dim(mw, s), _dim(mh, s)
                if dw > gw or dh > gh:
                    break
                r = s
            if r is None:
                continue
            dw, dh = _dim(mw, r), _dim(mh, r)
            if dw < 1 or dh < 1:
                continue
            f = _resize(mask, dw, dh)
            b = float((f * f).sum())
            a, off = -1.0, (0, 0)
            for y in range(gh - dh + 1):
                for x in range(gw - dw + 1):
                    v = float((f * g[y : y + dh, x : x + dw]).sum())  # Eq. (1)
                    if v > a:
                        a, off = v, (x, y)
            score, lam, ok = self._rank(a, b, c)
            if ok and (best is None or score > best.score):
                best = _Match(score, lam, k, r, a, off, (dw, dh), ok)
        return best

    # -- the fast method ---------------------------------------------------------------------
    def warm(self, scale_lo: float = 0.3, scale_hi: float = 1.5) -> None:
        """Resize every mask to every grid scale in [scale_lo, scale_hi] ahead of time."""
        t = self._table
        for n, s in enumerate(t.scales.tolist()):
            if scale_lo <= s <= scale_hi:
                for k in range(t.count):
                    if t.widths[k, n] >= 1 and t.heights[k, n] >= 1:
                        self._resized.get(k, n)

    def _cell_bound(
        self,
        seg: Segmentation,
        members: NDArray[np.int64],
        origin: NDArray[np.int64],
        free: NDArray[np.int64],
        ki: NDArray[np.int64],
        ni: NDArray[np.int64],
        group: NDArray[np.int64] | None = None,
    ) -> NDArray[np.float64]:
        """First upper bound on the correlation a of each (group, mask) pair, all pairs at once.

        The resized mask f (mask ``ki`` at scale index ``ni``) is split into a ``CELL_GRID`` x
        ``CELL_GRID`` grid of cells. Over every placement of f in the group's box the pixels a cell
        can cover lie in the cell's rectangle stretched by the free range (the box minus f, in each
        direction), so a <= sum over cells of min(f's pixels in the cell, the group's pixels in the
        stretched rectangle); the latter are read off the member tuples' integral images.

        Parameters
        ----------
        members : (P, 3) tuple indices of each pair's group, padded with -1
        origin : (P, 2) the group box's top-left corner (x, y), pixels
        free : (P, 2) the free range (box width - f's width, box height - f's height)
        group : (P,) optional, each pair's group (pairs with the same members, origin and free
            range): the group's pixels in the stretched cells depend on the group and f's
            dimensions alone, so they are gathered once per distinct (group, width, height)
            (masks of several orientations often share their dimensions at a scale).

        Returns (P,) floats.
        """
        import cv2

        n_pairs = len(ki)
        inv: NDArray[np.int64] | None = None
        if group is not None and n_pairs > 1:
            iw, ih = self.mbase.image_size
            dims = self._table.heights[ki, ni] * (iw + 2) + self._table.widths[ki, ni]
            _, first, inv = np.unique(
                group * ((ih + 2) * (iw + 2)) + dims, return_index=True, return_inverse=True
            )
            members, origin, free = members[first], origin[first], free[first]
            ki_u, ni_u = ki[first], ni[first]
        else:
            ki_u, ni_u = ki, ni

        mark = np.zeros(seg.count + 1, dtype=bool)
        mark[members.ravel()] = True  # (-1 marks the last entry, not a tuple)
        used = np.flatnonzero(mark[:-1])
        # The integral images cover the box around all tuples used (origins relative to it).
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
        origin = origin - np.array([x0, y0], dtype=np.int64)
        edges = self._table.cell_edges[ki_u, ni_u]  # (P, 2, 2B)
        nb = CELL_GRID
        rows = edges[:, 0] + origin[:, 1:2].astype(np.int32)
        cols = edges[:, 1] + origin[:, 0:1].astype(np.int32)
        rows[:, nb:] += free[:, 1:2].astype(np.int32)
        cols[:, nb:] += free[:, 0:1].astype(np.int32)
        at = (rows * (w + 1))[:, :, None] + cols[:, None, :]  # (P, 2B, 2B)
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
        cover = (
            np.minimum(self._resized.cell_counts[ki, ni], inside).reshape(n_pairs, -1).sum(axis=1)
        )
        return np.asarray(cover, dtype=np.float64)

    def _tight_bound(
        self,
        g8: NDArray[np.uint8],
        k: int,
        n: int,
        profiles: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
        needed: float = 0.0,
        grown_cache: dict[tuple[int, int], NDArray[np.uint8]] | None = None,
    ) -> float:
        """Second, tighter upper bound on the correlation a of mask ``k`` at scale index ``n``
        placed in the group image ``g8`` (one pair).

        The least of: the best over vertical placements of the row pixel counts (each row of f
        covers at most min(its count, the group row's count)), the same for columns, and the
        pixels of f on the group dilated by the free range (a pixel of f can only ever cover
        group pixels inside that range). ``grown_cache`` keeps the group's dilations by free
        range (masks of several orientations often share their dimensions at a scale).
        """
        import cv2

        f, b, fr, fc = self._resized.get(k, n)
        dh, dw = f.shape
        gh, gw = g8.shape
        ny, nx = gh - dh + 1, gw - dw + 1
        gr, gc = profiles if profiles is not None else _profiles(g8)
        bound = min(_best_overlap(gr, fr), _best_overlap(gc, fc))
        if ny * nx > 1 and bound >= needed:  # (below ``needed`` the pair is dropped anyway)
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
            bound = min(bound, int(np.count_nonzero(f & grown)))
        return float(bound)

    def _correlate(
        self, g8: NDArray[np.uint8], f: NDArray[np.uint8]
    ) -> tuple[float, tuple[int, int]]:
        """a = the maximum of the cross-correlation of Eq. (1) over the placements of f in g, and
        the first placement (x, y) reaching it in the loop's order (rows, then columns)."""
        import cv2

        dh, dw = f.shape
        gh, gw = g8.shape
        ny, nx = gh - dh + 1, gw - dw + 1
        if ny * nx <= 6:
            a_i, loc = -1, (0, 0)
            for y in range(ny):
                for x in range(nx):
                    v = int(np.count_nonzero(f & g8[y : y + dh, x : x + dw]))
                    if v > a_i:
                        a_i, loc = v, (x, y)
            return float(a_i), loc
        res = cv2.matchTemplate(g8, f, cv2.TM_CCORR)
        _, vmax, _, _ = cv2.minMaxLoc(res)
        a = float(round(vmax))
        ys, xs = np.nonzero(np.rint(res) == a)  # the first maximum, as the loop finds it
        return a, (int(xs[0]), int(ys[0]))

    def _match_fast(
        self, g: NDArray[np.float32], masks: tuple[int, ...] | None = None
    ) -> _Match | None:
        """The best mask among ``masks`` (default all), exactly as the loop would find it."""
        gh, gw = g.shape
        g8 = g.astype(np.uint8)
        c = float(np.count_nonzero(g8))
        th2 = self.params.lambda_threshold**2
        t = self._table
        fits = (t.widths <= gw) & (t.heights <= gh)
        n_fit = fits.sum(axis=1)
        # The pixel counts bound the rank (a <= min(b, c)); masks are tried from the highest bound
        # down and the search stops once no bound can beat the best so far: exactly the decision of
        # the exhaustive loop (ties go to the lowest mask index, as there).
        cands: list[tuple[float, int, int, int]] = []
        for k in masks if masks is not None else range(self.mbase.count):
            n = int(n_fit[k])
            if n == 0 or t.widths[k, n - 1] < 1 or t.heights[k, n - 1] < 1:
                continue
            b = self._resized.get(k, n - 1).pixels
            lo = min(b, c)
            if self.params.two_sided:
                bound = lo / math.sqrt(b * c)
                if lo < th2 * b or bound < self.params.score_threshold:
                    continue  # lambda or the rank cannot reach its threshold
            else:
                bound = math.sqrt(lo / b)
                if bound < self.params.lambda_threshold:
                    continue
            cands.append((-bound, k, n, b))
        cands.sort()
        best: _Match | None = None
        for neg_bound, k, n, b in cands:
            if best is not None:
                if -neg_bound < best.score:
                    break
                if -neg_bound == best.score and k > best.mask:
                    continue
            f = self._resized.get(k, n - 1).mask
            dh, dw = f.shape
            a, loc = self._correlate(g8, f)
            score, lam, ok = self._rank(a, b, c)
            if ok and (
                best is None or score > best.score or (score == best.score and k < best.mask)
            ):
                best = _Match(score, lam, k, float(t.scales[n - 1]), a, loc, (dw, dh), ok)
        return best

    # -- the whole image ---------------------------------------------------------------------
    def recognize(
        self, image: NDArray[np.uint8], method: Method = "fast", *, prune: bool = True
    ) -> list[Detection]:
        """Find the NAOs in one BGR image.

        Every valid tuple group is matched against every mask (its best mask kept); groups are then
        taken greedily by rank, skipping any that shares a tuple with one already taken or lies
        under it or above it (the lower body of a NAO is orange too), while their confidence passes
        ``lambda_threshold``. Algorithm 1 stops after the first (one NAO per
        image); the greedy continuation finds several.

        Parameters
        ----------
        image : (H, W, 3) uint8, BGR, any resolution with the M-base's aspect ratio
        method : "fast" (default) or "paper"
        prune : apply the tuple-group pruning rule (see ``tuple_groups``)

        Returns
        -------
        list of Detection, best first, in the input image's pixel coordinates.
        """
        if method not in ("fast", "paper"):
            raise InputError(f"method: expected 'fast' or 'paper', got {method!r}")
        img, back = self.prepare(image)
        seg = segment(img, self.params)
        return self.recognize_segmented(seg, method, prune=prune, back=back)

    def recognize_segmented(
        self,
        seg: Segmentation,
        method: Method = "fast",
        *,
        prune: bool = True,
        back: float = 1.0,
        masks: tuple[int, ...] | None = None,
    ) -> list[Detection]:
        """``recognize`` on an image already segmented at the M-base's resolution.

        ``masks`` restricts the M-base to some of its masks (the D-base calibration uses this to
        take the scale of the true orientation's mask).
        """
        found = self._pass(seg, method, prune, masks, [], 0.0)
        if found and masks is None and self.params.explain_away:
            # Beyond the paper: take away the pixels the NAOs found explain and look again, so a
            # NAO partly hidden behind a nearer one (their tuples merged) can still be found.
            residual = seg.binary.copy()
            for grp, m in found:
                x, y = grp.box[0] + m.offset[0], grp.box[1] + m.offset[1]
                f = self._resized.get(m.mask, self._scale_index(m.scale)).mask
                h, w = f.shape
                region = residual[y : y + h, x : x + w]
                region[f > 0] = 0
            residual = _open(residual, self.params.morph_ksize)
            seg2 = tuples_of(residual, self.params, split_cache=seg.split_cache)
            # A second round can only change anything where the residual has tuples the first round
            # did not have (opening is idempotent: untouched tuples stay exactly as they were).
            old = set(map(tuple, seg.stats.tolist()))
            if any(row not in old for row in map(tuple, seg2.stats.tolist())):
                found += self._pass(
                    seg2, method, prune, None, list(found), self.params.explain_threshold
                )
        return [self._detection(grp, m, back) for grp, m in found]

    def _scale_index(self, scale: float) -> int:
        return int(np.argmin(np.abs(self._table.scales - scale)))

    def _pass(
        self,
        seg: Segmentation,
        method: Method,
        prune: bool,
        masks: tuple[int, ...] | None,
        prior: list[tuple[TupleGroup, _Match]],
        min_score: float,
        new: set[int] | None = None,
    ) -> list[tuple[TupleGroup, _Match]]:
        """One round of Algorithm 1 and the greedy selection; ``prior`` NAOs block their area;
        detections must also rank at least ``min_score``; with ``new``, only groups holding one of
        those tuples take part."""
        fast = method == "fast" and masks is None
        if fast:
            # The best-first search applies the pruning's bound to every (group, mask) pair
            # itself (a group none of whose pairs pass never comes up), so it is not run twice.
            groups = tuple_groups(
                seg, self.mbase.image_size[0], self.params, prune=prune, horizon_row=self._horizon
            )
        else:
            groups = self.groups(seg, prune=prune, min_score=min_score)
        if new is not None:
            groups = [g for g in groups if new.intersection(g.members)]
        if prior:
            boxes = [_placed(g, m) for g, m in prior]
            groups = [g for g in groups if not _blocked(g, boxes)]
        if fast:
            return self._best_first(seg, groups, min_score)
        match = self._match_fast if method == "fast" else self._match_paper
        cands: list[tuple[float, int, TupleGroup, _Match]] = []
        for gi, grp in enumerate(groups):
            m = match(group_image(seg, grp), masks)
            if m is not None and m.ok and m.score >= min_score and self._central(grp, m):
                cands.append((m.score, gi, grp, m))
        cands.sort(key=lambda t: (-t[0], t[1]))
        taken: list[TupleGroup] = []
        out: list[tuple[TupleGroup, _Match]] = []
        for _, _, grp, m in cands:
            if _conflicts(grp, taken):
                continue
            taken.append(grp)
            out.append((grp, m))
        return out

    def _best_first(
        self, seg: Segmentation, groups: list[TupleGroup], min_score: float = 0.0
    ) -> list[tuple[TupleGroup, _Match]]:
        """The fast method's round: the decisions of the exhaustive loop and greedy selection,
        found best-first (branch and bound) over the (group, mask) pairs.

        Every pair the pruning's bound allows enters a priority queue keyed by an upper bound on
        its rank, first ``_cell_bound``'s; a popped pair gets the tighter ``_tight_bound``, then
        its exact correlation, and goes back with the new key each time (a bound that cannot reach
        the thresholds drops it). A popped exact pair is the best remaining pair of all: its group
        is taken (its best mask, as the loop's) unless it conflicts with a NAO taken before, and
        pairs of conflicting groups are dropped as they come up. Ties are broken as the loop does:
        by group index, then mask index.
        """
        if not groups:
            return []
        boxes = np.array([g.box for g in groups], dtype=np.int64)
        mem = np.array([g.members + (-1,) * (3 - len(g.members)) for g in groups], dtype=np.int64)
        area = np.append(seg.stats[:, 4].astype(np.float64), 0.0)  # -1 -> no tuple
        counts = area[mem].sum(axis=1)
        ok, idx, btab = self._pair_table(boxes, counts, min_score)
        gi, ki = np.nonzero(ok)
        if gi.size == 0:
            return []
        ni = idx[gi, ki]
        dh, dw = self._table.heights[ki, ni], self._table.widths[ki, ni]
        spare = np.stack([boxes[gi, 2] - dw, boxes[gi, 3] - dh], axis=1)
        cell = self._cell_bound(seg, mem[gi], boxes[gi, :2], spare, ki, ni, gi)
        b = btab[gi, ki]
        c = counts[gi]
        a_ub = np.minimum(cell, np.minimum(b, c))
        # Group images are made when a group's pair first needs its tighter bound.
        lut = np.zeros(int(seg.labels.max()) + 1, dtype=np.uint8)
        imgs: dict[int, NDArray[np.uint8]] = {}
        keep, key = self._rank_bound(a_ub, b, c, min_score)
        # Each group's pairs by their first bound, best first (ties: lowest mask); only a group's
        # best pair still at that stage sits in the heap, so a conflicting group leaves at once.
        sel = np.nonzero(keep)[0]
        if sel.size == 0:
            return []
        sel = sel[np.lexsort((ki[sel], -key[sel], gi[sel]))]
        q_key, q_k, q_n = key[sel].tolist(), ki[sel].tolist(), ni[sel].tolist()
        q_g = gi[sel]
        first = np.flatnonzero(np.concatenate([[True], q_g[1:] != q_g[:-1]]))
        ends = [*first[1:].tolist(), int(q_g.size)]
        nxt: dict[int, int] = {}  # group -> its next pair in the queue lists, and where it ends
        end: dict[int, int] = {}
        heap: list[tuple[float, int, int, int, int, _Match | None]] = []
        for j, e in zip(first.tolist(), ends, strict=True):
            g = int(q_g[j])
            nxt[g], end[g] = j + 1, e
            heap.append((-q_key[j], g, q_k[j], 1, q_n[j], None))
        heapq.heapify(heap)
        taken: list[TupleGroup] = []
        out: list[tuple[TupleGroup, _Match]] = []
        free: dict[int, int] = {}  # group -> len(taken) when last found free of conflicts
        profiles: dict[int, tuple[NDArray[np.int64], NDArray[np.int64]]] = {}
        dilated: dict[int, dict[tuple[int, int], NDArray[np.uint8]]] = {}
        off_centre: set[int] = set()
        while heap:
            neg, g, k, level, n, m = heapq.heappop(heap)
            if g in off_centre:
                continue
            if free.get(g) != len(taken):
                if _conflicts(groups[g], taken):
                    continue
                free[g] = len(taken)
            bb, cc = float(btab[g, k]), float(counts[g])
            if level == 1:
                j = nxt[g]
                if j < end[g]:
                    nxt[g] = j + 1
                    heapq.heappush(heap, (-q_key[j], g, q_k[j], 1, q_n[j], None))
                prof = profiles.get(g)
                if prof is None:
                    imgs[g] = _group_mask(seg, groups[g], lut)
                    prof = profiles[g] = _profiles(imgs[g])
                    dilated[g] = {}
                spots = (len(prof[0]) - self._table.heights[k, n] + 1) * (
                    len(prof[1]) - self._table.widths[k, n] + 1
                )
                if spots > 2:  # else the exact correlation costs no more than the bound
                    a2 = self._tight_bound(
                        imgs[g], k, n, prof, self._needed(bb, cc, min_score), dilated[g]
                    )
                    key2 = self._rank_bound_one(a2, bb, cc, min_score)
                    if key2 is not None:
                        heapq.heappush(heap, (-key2, g, k, 2, n, None))
                    continue
            if level <= 2:
                f = self._resized.get(k, n).mask
                a, loc = self._correlate(imgs[g], f)
                score, lam, accept = self._rank(a, bb, cc)
                if accept and score >= min_score:
                    dims = (int(f.shape[1]), int(f.shape[0]))
                    m = _Match(score, lam, k, float(self._table.scales[n]), a, loc, dims, accept)
                    heapq.heappush(heap, (-score, g, k, 3, n, m))
            else:
                assert m is not None
                if not self._central(groups[g], m):  # the group's best mask lies off-centre
                    off_centre.add(g)
                    continue
                taken.append(groups[g])
                out.append((groups[g], m))
        return out

    def _central(self, grp: TupleGroup, m: _Match) -> bool:
        """Is the NAO a group's best mask places there in the centre part (the column of its body
        axis)? Always True with ``VisionParams.central_detections`` off."""
        p = self.params
        if not p.central_detections:
            return True
        width = self.mbase.image_size[0]
        u = grp.box[0] + m.offset[0] + float(self.mbase.axis_frac[m.mask]) * m.dims[0]
        return abs(u - width / 2.0) <= p.centre_fraction * width / 2.0

    def _detection(self, grp: TupleGroup, m: _Match, back: float) -> Detection:
        gx, gy = grp.box[0], grp.box[1]
        x, y = gx + m.offset[0], gy + m.offset[1]
        w, h = m.dims
        k = m.mask
        u = x + float(self.mbase.axis_frac[k]) * w
        v = y + h / 2.0
        det = Detection(
            orientation_deg=float(self.mbase.orientations_deg[k]),
            scale=m.scale,
            confidence=m.confidence,
            score=m.score,
            box=(
                int(round(x * back)),
                int(round(y * back)),
                int(round(w * back)),
                int(round(h * back)),
            ),
            centre=(u * back, v * back),
            side=bool(self.mbase.side[k]),
            mask_index=k,
            members=grp.members,
        )
        if self.dbase is not None:
            det = replace(
                det, distance_m=self.dbase.distance(det.orientation_deg, det.scale, det.side)
            )
        return det


def _group_mask(
    seg: Segmentation, grp: TupleGroup, lut: NDArray[np.uint8] | None = None
) -> NDArray[np.uint8]:
    """``group_image`` as 0/1 uint8 (``lut``: a zeroed scratch table, one entry per label)."""
    if lut is None:
        lut = np.zeros(int(seg.labels.max()) + 1, dtype=np.uint8)
    x, y, w, h = grp.box
    ids = [lab for i in grp.members for lab in seg.labels_of(i)]
    lut[ids] = 1
    out = lut[seg.labels[y : y + h, x : x + w]]
    lut[ids] = 0
    return out


def _best_overlap(g: NDArray[np.int64], f: NDArray[np.int64]) -> int:
    """max over shifts y of sum_r min(f[r], g[r + y]): the pixel counts' bound in one direction."""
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


def _profiles(g8: NDArray[np.uint8]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row and column pixel counts of a group image."""
    return g8.sum(axis=1, dtype=np.int64), g8.sum(axis=0, dtype=np.int64)


#: A NAO's body below its head and shoulders reaches about this many mask heights further down.
BODY_BELOW = 3.0


def _below(inner: tuple[int, int, int, int], outer: tuple[int, int, int, int]) -> bool:
    """``inner``'s centre lies under ``outer``, where the rest of that NAO's body is."""
    cx, cy = inner[0] + inner[2] / 2.0, inner[1] + inner[3] / 2.0
    x, y, w, h = outer
    return x <= cx <= x + w and y + h <= cy <= y + h + BODY_BELOW * h


def _open(binary: NDArray[np.uint8], ksize: int) -> NDArray[np.uint8]:
    """The segmentation's opening, which also removes the thin slivers a placed mask leaves."""
    import cv2

    if ksize <= 1:
        return binary
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (ksize, ksize))
    return np.asarray(cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel), dtype=np.uint8)


def _placed(grp: TupleGroup, m: _Match) -> tuple[int, int, int, int]:
    return grp.box[0] + m.offset[0], grp.box[1] + m.offset[1], m.dims[0], m.dims[1]


def _blocked(grp: TupleGroup, boxes: list[tuple[int, int, int, int]]) -> bool:
    """A group of the second round is not a new NAO when its centre lies on a NAO already found
    (what is left of its head and shoulders) or under it (its lower body)."""
    cx, cy = grp.box[0] + grp.box[2] / 2.0, grp.box[1] + grp.box[3] / 2.0
    for x, y, w, h in boxes:
        if x <= cx <= x + w and y <= cy <= y + h + BODY_BELOW * h:
            return True
    return False


def _conflicts(grp: TupleGroup, taken: list[TupleGroup]) -> bool:
    """A group conflicts with a NAO already taken when it shares a tuple with it, or when one of
    the two lies under the other (the chest plate, shins and toes of a NAO are orange too)."""
    for t in taken:
        if grp.atoms and t.atoms:
            if grp.atoms & t.atoms:
                return True
        elif set(grp.members).intersection(t.members):
            return True
        if _below(grp.box, t.box) or _below(t.box, grp.box):
            return True
    return False


def recognize(
    image: NDArray[np.uint8],
    mbase: MBase | None = None,
    params: VisionParams | None = None,
    *,
    method: Method = "fast",
    dbase: DistanceModel | None = None,
) -> list[Detection]:
    """Find the NAOs in one BGR image (see ``Recognizer.recognize``)."""
    return Recognizer(mbase, params, dbase).recognize(image, method)
