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

Where things live: ``MaskTable`` holds the M-base's tables per mask and scale (read-only, built by
``mask_table``), ``_ResizedMasks`` the resized masks as they are first needed; the acceptance rule
(``accepts``) and the bounds are pure functions in ``vision/_bounds.py``; the best-first search's
heap holds ``_Entry`` values, whose ``_Stage`` says which bound keys them.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleetform.errors import InputError
from fleetform.vision._bounds import (
    CELL_GRID,
    Resized,
    accepts,
    cell_bounds,
    cell_counts,
    correlate,
    match_score,
    needed_correlation,
    pair_key,
    pair_keys,
    profiles,
    tight_bound,
)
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

__all__ = ["Detection", "MaskTable", "Recognizer", "mask_table", "recognize"]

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
    """A group's best mask: its score and lambda, the mask, its scale r_g, the correlation a, the
    placement (x, y) in the group's box and the resized mask's (w, h). Only accepted matches are
    made (``accepts``)."""

    score: float
    confidence: float
    mask: int
    scale: float
    a: float
    offset: tuple[int, int]
    dims: tuple[int, int]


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


class _ResizedMasks:
    """The masks of a ``MaskTable`` resized to its scales, made on first use and kept (a cache of
    at most ``max_size``), and two (K, S) tables filled in as each is first made: ``pixels``, its
    pixel count b (-1: not made yet), and ``cell_counts`` (K, S, CELL_GRID, CELL_GRID), its pixels
    in each cell of ``MaskTable.cell_edges``."""

    def __init__(
        self, masks: tuple[NDArray[np.uint8], ...], table: MaskTable, max_size: int = 12000
    ) -> None:
        self._masks = masks
        self._table = table
        self._max_size = max_size
        self._made: dict[tuple[int, int], Resized] = {}
        self.pixels = np.full(table.widths.shape, -1.0)
        self.cell_counts = np.zeros((*table.widths.shape, CELL_GRID, CELL_GRID), dtype=np.int32)

    def get(self, k: int, n: int) -> Resized:
        """Mask ``k`` at the ``n``-th scale of the grid."""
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
            if self.pixels[k, n] < 0:
                self.cell_counts[k, n] = cell_counts(f)
                self.pixels[k, n] = float(hit.pixels)
        return hit

    def pixels_at(self, n: NDArray[np.int64], wanted: NDArray[np.bool_]) -> NDArray[np.float64]:
        """b of every mask k at the scale index n[g, k] of a (G, K) table, making the resized masks
        the ``wanted`` entries need (the others may be -1)."""
        k = np.arange(n.shape[1])[None, :]
        b = self.pixels[k, n]
        gi, ki = np.nonzero(wanted & (b < 0))
        if gi.size:
            for kk, nn in {(int(a), int(c)) for a, c in zip(ki, n[gi, ki], strict=True)}:
                self.get(kk, nn)
            b = self.pixels[k, n]
        return b


class _Stage(IntEnum):
    """What the key of a best-first heap entry is: an upper bound on the pair's score, from
    better bounds stage by stage, and at last the score itself."""

    CELL_BOUND = 1  # the pixel counts' and the cell bound's (``pair_keys``)
    TIGHT_BOUND = 2  # ``tight_bound``'s (``pair_key``)
    EXACT = 3  # the exact score (``match_score``); the entry carries its match


class _Entry(NamedTuple):
    """A best-first heap entry. Entries compare as tuples, the least popping first: the highest
    key, then the lowest group, mask and stage (one entry per pair and stage, so the scale index
    and match are never compared)."""

    neg_key: float  # minus the key, an upper bound on the pair's score (or the score)
    group: int
    mask: int
    stage: _Stage
    scale_index: int
    match: _Match | None = None


class _FirstStage:
    """Each group's pairs at ``_Stage.CELL_BOUND``, best first (ties: lowest mask). Only a
    group's best pair still at that stage sits in the heap (``heads``; popping it brings the
    next, ``next_of``), so a conflicting group leaves at once.

    Parameters: the pairs' groups, masks, scale indices and keys, (P,) arrays.
    """

    def __init__(
        self,
        group: NDArray[np.int64],
        mask: NDArray[np.int64],
        scale_index: NDArray[np.int64],
        key: NDArray[np.float64],
    ) -> None:
        order = np.lexsort((mask, -key, group))
        self._key = key[order].tolist()
        self._mask = mask[order].tolist()
        self._scale_index = scale_index[order].tolist()
        sorted_group = group[order]
        starts = np.flatnonzero(np.concatenate([[True], sorted_group[1:] != sorted_group[:-1]]))
        self._starts = starts.tolist()
        self._groups = sorted_group[starts].tolist()
        ends = [*self._starts[1:], int(sorted_group.size)]
        # group -> its next pair in the lists above (after its best, which ``heads`` gives), and
        # where its pairs end
        self._next = {g: j + 1 for g, j in zip(self._groups, self._starts, strict=True)}
        self._end = dict(zip(self._groups, ends, strict=True))

    def _entry(self, g: int, j: int) -> _Entry:
        return _Entry(-self._key[j], g, self._mask[j], _Stage.CELL_BOUND, self._scale_index[j])

    def heads(self) -> list[_Entry]:
        """Every group's best pair."""
        return [self._entry(g, j) for g, j in zip(self._groups, self._starts, strict=True)]

    def next_of(self, g: int) -> _Entry | None:
        """Group ``g``'s next pair (call once its previous one is popped), None when it has no
        more."""
        j = self._next[g]
        if j >= self._end[g]:
            return None
        self._next[g] = j + 1
        return self._entry(g, j)


class _GroupImage(NamedTuple):
    """A group's image g (0/1) as the later stages use it."""

    image: NDArray[np.uint8]
    profiles: tuple[NDArray[np.int64], NDArray[np.int64]]  # its row and column pixel counts
    dilated: dict[tuple[int, int], NDArray[np.uint8]]  # its dilations by free range (ny, nx)


class _LaterStages:
    """The best-first search's later stages for one round: a popped pair's tighter bound, then
    its exact correlation."""

    def __init__(
        self,
        params: VisionParams,
        table: MaskTable,
        resized: _ResizedMasks,
        seg: Segmentation,
        groups: list[TupleGroup],
        pixels: NDArray[np.float64],
        counts: NDArray[np.float64],
        min_score: float,
    ) -> None:
        self._params = params
        self._table = table
        self._resized = resized
        self._seg = seg
        self._groups = groups
        self._pixels = pixels  # b per (group, mask)
        self._counts = counts  # c per group
        self._min_score = min_score
        self._lut = np.zeros(int(seg.labels.max()) + 1, dtype=np.uint8)
        self._images: dict[int, _GroupImage] = {}

    def refine(self, entry: _Entry) -> _Entry | None:
        """The pair's entry at its next stage (``TIGHT_BOUND`` only where placements are
        many, else straight to ``EXACT``), or None when it cannot be accepted."""
        g, k, n = entry.group, entry.mask, entry.scale_index
        if g not in self._images:  # made when the group's first pair comes up
            image = _group_mask(self._seg, self._groups[g], self._lut)
            self._images[g] = _GroupImage(image, profiles(image), {})
        image, prof, dilated = self._images[g]
        b, c = float(self._pixels[g, k]), float(self._counts[g])
        p, ms = self._params, self._min_score
        if entry.stage is _Stage.CELL_BOUND:
            placements = (len(prof[0]) - self._table.heights[k, n] + 1) * (
                len(prof[1]) - self._table.widths[k, n] + 1
            )
            if placements > 2:  # else the exact correlation costs no more than the bound
                need = needed_correlation(b, c, p, ms)
                a_ub = tight_bound(image, self._resized.get(k, n), prof, need, dilated)
                key = pair_key(a_ub, b, c, p, ms)
                return None if key is None else _Entry(-key, g, k, _Stage.TIGHT_BOUND, n)
        f = self._resized.get(k, n).mask
        a, loc = correlate(image, f)
        score, lam = match_score(a, b, c, p.two_sided)
        if not accepts(lam, score, p, ms):
            return None
        dims = (int(f.shape[1]), int(f.shape[0]))
        m = _Match(score, lam, k, float(self._table.scales[n]), a, loc, dims)
        return _Entry(-score, g, k, _Stage.EXACT, n, m)


class Recognizer:
    """A recogniser bound to one M-base and one set of parameters (holds a resized-mask cache).

    Parameters
    ----------
    mbase : MBase, optional
        Defaults to the shipped M-base.
    params : VisionParams, optional
    dbase : DistanceModel, optional
        When given, detections carry ``distance_m`` from Eq. (6). It must hold an entry for
        each orientation of the M-base's masks (front and side ones apart), as the D-base made
        for it does; one that lacks any is refused (InputError naming them).
    """

    def __init__(
        self,
        mbase: MBase | None = None,
        params: VisionParams | None = None,
        dbase: DistanceModel | None = None,
    ) -> None:
        if mbase is not None and not isinstance(mbase, MBase):
            raise InputError(
                f"Recognizer: mbase must be an MBase (load_mbase(path) reads a file), got "
                f"{type(mbase).__name__} {mbase!r:.60}"
            )
        self.mbase = mbase if mbase is not None else default_mbase()
        self.params = params or VisionParams()
        if dbase is not None:
            _check_bases(self.mbase, dbase)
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
        A group is kept when for some mask that bound passes the acceptance rule (``accepts``:
        lambda = sqrt(a / b) reaches ``lambda_threshold`` and, ``two_sided``, the score
        a / sqrt(b c) reaches ``score_threshold``, both reach ``min_score``, loosened by
        ``BOUND_SLACK`` against rounding); a dropped group could never be a detection, so
        dropping it changes no decision of either method.
        """
        return self._pair_table(boxes, counts, min_score)[0]

    def _pair_table(
        self, boxes: NDArray[np.int64], counts: NDArray[np.float64], min_score: float = 0.0
    ) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """``pair_bound`` with, per (group, mask), the scale index of the scale rule, b and the
        pair's key from the pixel counts' bound (see ``pair_keys``)."""
        t = self._table
        n = t.scale_rule(boxes[:, 2], boxes[:, 3])  # (G, K)
        idx = np.maximum(n - 1, 0)
        kk = np.arange(t.count)[None, :]
        ok = (n > 0) & (t.widths[kk, idx] >= 1) & (t.heights[kk, idx] >= 1)
        b = self._resized.pixels_at(idx, ok)
        c = counts.astype(np.float64)[:, None]
        ok &= b > 0
        passed, key = pair_keys(np.minimum(b, c), b, c, self.params, min_score)  # a <= min(b, c)
        ok &= passed
        return np.asarray(ok), idx, b, key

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
            score, lam = match_score(a, b, c, self.params.two_sided)
            if accepts(lam, score, self.params) and (best is None or score > best.score):
                best = _Match(score, lam, k, r, a, off, (dw, dh))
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

    def _match_fast(
        self, g: NDArray[np.float32], masks: tuple[int, ...] | None = None
    ) -> _Match | None:
        """The best mask among ``masks`` (default all), exactly as the loop would find it."""
        gh, gw = g.shape
        g8 = g.astype(np.uint8)
        c = float(np.count_nonzero(g8))
        ok, idx, b, key = (
            v[0] for v in self._pair_table(np.array([[0, 0, gw, gh]]), np.array([c]))
        )
        # Masks are tried from the highest bound on their score (the pixel counts': a <= min(b, c))
        # down, and the search stops once no bound can beat the best so far: exactly the decision
        # of the exhaustive loop (ties go to the lowest mask index, as there).
        allowed = ok if masks is None else ok & np.isin(np.arange(ok.size), masks)
        best: _Match | None = None
        for k in sorted(np.flatnonzero(allowed).tolist(), key=lambda k: (-key[k], k)):
            if best is not None:
                if key[k] < best.score:
                    break
                if key[k] == best.score and k > best.mask:
                    continue
            n = int(idx[k])
            f = self._resized.get(k, n).mask
            a, loc = correlate(g8, f)
            score, lam = match_score(a, float(b[k]), c, self.params.two_sided)
            if accepts(lam, score, self.params) and (
                best is None or score > best.score or (score == best.score and k < best.mask)
            ):
                dims = (int(f.shape[1]), int(f.shape[0]))
                best = _Match(score, lam, k, float(self._table.scales[n]), a, loc, dims)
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

        ``masks`` restricts the M-base to some of its masks (to match chosen orientations only);
        the explain-away round is then skipped.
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
            if m is not None and m.score >= min_score and self._central(grp, m):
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
        its score, first the cell bound's (``_Stage.CELL_BOUND``); a popped pair gets the
        tighter bound (``TIGHT_BOUND``), then its exact correlation (``EXACT``), and goes back
        with the new key each time (a bound that cannot pass ``accepts`` drops it). A popped exact
        pair is the best remaining pair of all: its group is taken (its best mask, as the loop's)
        unless it conflicts with a NAO taken before, and pairs of conflicting groups are dropped
        as they come up. Ties are broken as the loop does: by group index, then mask index.
        """
        if not groups:
            return []
        first = self._first_stage(seg, groups, min_score)
        if first is None:
            return []
        queue, pixels, counts = first
        later = _LaterStages(
            self.params, self._table, self._resized, seg, groups, pixels, counts, min_score
        )
        heap = queue.heads()
        heapq.heapify(heap)
        taken: list[TupleGroup] = []
        out: list[tuple[TupleGroup, _Match]] = []
        free: dict[int, int] = {}  # group -> len(taken) when last found free of conflicts
        off_centre: set[int] = set()
        while heap:
            entry = heapq.heappop(heap)
            g = entry.group
            if g in off_centre:
                continue
            if free.get(g) != len(taken):
                if _conflicts(groups[g], taken):
                    continue
                free[g] = len(taken)
            if entry.stage is _Stage.EXACT:
                assert entry.match is not None
                if not self._central(groups[g], entry.match):  # its best mask lies off-centre
                    off_centre.add(g)
                    continue
                taken.append(groups[g])
                out.append((groups[g], entry.match))
                continue
            if entry.stage is _Stage.CELL_BOUND:
                after = queue.next_of(g)
                if after is not None:
                    heapq.heappush(heap, after)
            refined = later.refine(entry)
            if refined is not None:
                heapq.heappush(heap, refined)
        return out

    def _first_stage(
        self, seg: Segmentation, groups: list[TupleGroup], min_score: float
    ) -> tuple[_FirstStage, NDArray[np.float64], NDArray[np.float64]] | None:
        """The pairs the pruning's bound and the cell bound allow, keyed by the lesser of the two
        (``pair_keys``), with b per (group, mask) (G, K) and each group's pixel count c (G,);
        None when no pair is left."""
        boxes = np.array([g.box for g in groups], dtype=np.int64)
        mem = np.array([g.members + (-1,) * (3 - len(g.members)) for g in groups], dtype=np.int64)
        area = np.append(seg.stats[:, 4].astype(np.float64), 0.0)  # -1 -> no tuple
        counts = area[mem].sum(axis=1)
        ok, idx, pixels, _ = self._pair_table(boxes, counts, min_score)
        gi, ki = np.nonzero(ok)
        if gi.size == 0:
            return None
        ni = idx[gi, ki]
        dh, dw = self._table.heights[ki, ni], self._table.widths[ki, ni]
        spare = np.stack([boxes[gi, 2] - dw, boxes[gi, 3] - dh], axis=1)
        # Pairs of one group whose masks have the same dimensions share their stretched cells.
        iw, ih = self.mbase.image_size
        shared = gi * ((ih + 2) * (iw + 2)) + dh * (iw + 2) + dw
        cell = cell_bounds(
            seg,
            mem[gi],
            boxes[gi, :2],
            spare,
            ki,
            ni,
            self._table.cell_edges,
            self._resized.cell_counts,
            shared,
        )
        b, c = pixels[gi, ki], counts[gi]
        keep, key = pair_keys(np.minimum(cell, np.minimum(b, c)), b, c, self.params, min_score)
        if not keep.any():
            return None
        return _FirstStage(gi[keep], ki[keep], ni[keep], key[keep]), pixels, counts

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


def _check_bases(mbase: MBase, dbase: DistanceModel) -> None:
    """Refuse a D-base without an entry for some orientation of the M-base's masks: a D-base of
    another M-base (0, 90, 180, 270 degrees with the shipped 72 masks) would have its nearest
    entry serve the orientations it lacks, what a D-base with gaps is refused for when loaded.
    Side masks take the D-base's side entries, or its front ones when it has none (as
    ``DistanceModel.entry`` does)."""
    from fleetform.vision._distance import _degrees

    lacking: list[str] = []
    for side, kind in ((False, "front"), (True, "side")):
        theta = np.unique(mbase.orientations_deg[mbase.side == side])
        same = dbase.side == side
        have = dbase.theta_deg[same if same.any() or not side else slice(None)]
        off = np.abs((theta[:, None] - have[None, :] + 180.0) % 360.0 - 180.0)
        missing = theta[~(off <= 1e-3).any(axis=1)]
        if missing.size:
            lacking.append(
                f"{missing.size} of the M-base's {theta.size} {kind} orientations "
                f"({_degrees(missing.tolist())})"
            )
    if lacking:
        raise InputError(
            f"Recognizer: the D-base lacks {' and '.join(lacking)}: it was made for another "
            "M-base (`fleetform vision dbase --mbase` makes the one of an M-base)"
        )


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
    """Find the NAOs in one BGR image (see ``Recognizer.recognize``).

    Examples
    --------
    A simulated NAO looks over its left shoulder, where a neighbour stands:

    >>> from fleetform.sim import World, random_scene
    >>> from fleetform.vision import default_dbase, recognize
    >>> with World.from_scene(random_scene(3, seed=1)) as world:
    ...     world.robots[0].set_head_yaw(119.5)
    ...     picture = world.robots[0].capture()
    >>> found = recognize(picture, dbase=default_dbase())
    >>> len(found), round(found[0].distance_m, 1)  # metres from the robot's centre
    (1, 0.8)
    """
    return Recognizer(mbase, params, dbase).recognize(image, method)
