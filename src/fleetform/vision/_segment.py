"""Segmentation of the orange tuples (Section 3.1.1, Fig. 7) and tuple groups (Section 3.1.3)."""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fleetform.vision._image import check_image
from fleetform.vision._params import VisionParams

__all__ = ["Segmentation", "TupleGroup", "segment", "tuple_groups"]

#: Pieces of the tuples the split stage has looked at, by box and pixels (see ``split_merged``).
SplitCache = dict[tuple[int, int, int, int, bytes], list[tuple[NDArray[np.bool_], int]]]


@dataclass(frozen=True, slots=True)
class Segmentation:
    """The orange tuples of one image.

    Attributes
    ----------
    binary : (H, W) uint8
        255 where orange after the Gaussian filter, closing and opening, else 0.
    labels : (H, W) int32
        Connected-component labels; 0 is background, tuple ``k`` has label ``label_ids[k]``.
    stats : (n, 5) int
        One row per kept tuple: x, y, width, height, area (pixels), largest first.
    label_ids : (n,) int
        Label of each kept tuple in ``labels`` (for a tuple split by the split stage, the label of
        its first piece; its pixels are those of all labels in ``parts``).
    parts : tuple of tuple of int, optional
        Labels whose pixels make up each tuple: one label for most tuples; for a merged tuple that
        the split stage cut into pieces, the pieces' labels (each piece is a tuple of its own too).
        Empty: each tuple is its ``label_ids`` entry alone. Two tuples overlap (a group may not
        hold both, two NAOs may not share them) when their parts intersect.
    split_cache : dict
        The split stage's pieces of the tuples it looked at (reused when the same image is
        segmented again with some tuples taken away).
    """

    binary: NDArray[np.uint8]
    labels: NDArray[np.int32]
    stats: NDArray[np.int64]
    label_ids: NDArray[np.int64]
    parts: tuple[tuple[int, ...], ...] = ()
    split_cache: SplitCache = field(default_factory=dict, repr=False, compare=False)

    @property
    def count(self) -> int:
        return int(self.stats.shape[0])

    def labels_of(self, k: int) -> tuple[int, ...]:
        """The labels whose pixels make up tuple ``k``."""
        return self.parts[k] if self.parts else (int(self.label_ids[k]),)

    def overlaps(self) -> NDArray[np.bool_] | None:
        """(n, n) bool: tuples sharing pixels (a merged tuple and its pieces), or None if none do."""
        if not self.parts or all(len(q) == 1 for q in self.parts):
            return None
        owner: dict[int, list[int]] = {}
        for k, q in enumerate(self.parts):
            for lab in q:
                owner.setdefault(lab, []).append(k)
        out = np.zeros((self.count, self.count), dtype=bool)
        for ks in owner.values():
            if len(ks) > 1:
                out[np.ix_(ks, ks)] = True
        np.fill_diagonal(out, False)
        return out


@dataclass(frozen=True, slots=True)
class TupleGroup:
    """A candidate NAO: 3 tuples (or 2 for a "side" posture) and their common bounding box.

    Attributes
    ----------
    members : tuple of int
        Indices into ``Segmentation.stats``.
    box : (x, y, w, h) pixels
    atoms : frozenset of int
        The labels of the group's pixels (``Segmentation.parts`` of its members); two groups share
        pixels when their atoms intersect. Empty: compare ``members`` instead.
    """

    members: tuple[int, ...]
    box: tuple[int, int, int, int]
    atoms: frozenset[int] = frozenset()


def _odd(n: int) -> int:
    return n if n % 2 == 1 else n + 1


def segment(image: NDArray[np.uint8], params: VisionParams | None = None) -> Segmentation:
    """Segment the orange tuples of a BGR image.

    HSV range ``params.hsv_low``-``params.hsv_high`` -> Gaussian filter of the binary image (then
    re-thresholded at half) -> closing -> opening -> connected components with statistics; tuples
    below the tiny-blob rule (``params.min_tuple_fraction`` of the image) are dropped.

    Parameters
    ----------
    image : (H, W, 3) uint8, BGR
    """
    import cv2

    p = params or VisionParams()
    img = check_image(image)
    h, w = img.shape[:2]
    k_scale = max(1.0, w / 320.0)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    binary = cv2.inRange(hsv, np.array(p.hsv_low, np.uint8), np.array(p.hsv_high, np.uint8))
    if p.blur_ksize > 1:
        kb = _odd(int(round(p.blur_ksize * k_scale)))
        binary = cv2.GaussianBlur(binary, (kb, kb), 0)
        _, binary = cv2.threshold(binary, 127, 255, cv2.THRESH_BINARY)
    if p.morph_ksize > 1:
        km = _odd(int(round(p.morph_ksize * k_scale)))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (km, km))
        binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, kernel)
        binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel)
    return tuples_of(np.asarray(binary, dtype=np.uint8), p)


def tuples_of(
    binary: NDArray[np.uint8],
    params: VisionParams | None = None,
    *,
    split_cache: SplitCache | None = None,
) -> Segmentation:
    """The tuples of a binary image (255 = orange): connected components, tiny blobs dropped, and
    (``params.split_merged``) the pieces of merged tuples added (see ``split_merged``; pieces are
    looked up in and added to ``split_cache``, by default the new segmentation's own)."""
    import cv2

    p = params or VisionParams()
    h, w = binary.shape[:2]
    # 16-bit labels are about twice as fast; they suffice while an image cannot hold 65535
    # components (8-connected ones need a free pixel between them in both directions).
    ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        binary, 8, ltype, cv2.CCL_DEFAULT
    )
    stats = stats[1:].astype(np.int64)
    ids = np.arange(1, n, dtype=np.int64)
    min_area = p.min_tuple_fraction * h * w
    keep = stats[:, 4] >= min_area
    stats, ids = stats[keep], ids[keep]
    labels32 = labels.astype(np.int32)
    parts: tuple[tuple[int, ...], ...] = ()
    cache: SplitCache = {} if split_cache is None else split_cache
    if p.split_merged and stats.shape[0]:
        stats, ids, parts = split_merged(labels32, stats, ids, n, min_area, p, cache)
    order = np.argsort(-stats[:, 4], kind="stable")
    return Segmentation(
        binary=np.asarray(binary, dtype=np.uint8),
        labels=labels32,
        stats=stats[order],
        label_ids=ids[order],
        parts=tuple(parts[i] for i in order.tolist()) if parts else (),
        split_cache=cache,
    )


#: Levels of the distance transform (pixels) at which the split stage looks for separate cores.
SPLIT_LEVELS = (1.0, 2.0, 3.0, 4.5, 6.5, 9.0, 13.0, 18.0, 25.0, 35.0, 50.0, 70.0)


#: Tuples covering at least this fraction of their box are taken as convex (never split).
SPLIT_EXTENT = 0.85
#: A tuple with more cores than this is texture or noise, not a few blobs merged: not split (a
#: half-orange noise image would otherwise give hundreds of pieces; the benchmark's merged tuples
#: have 2 or 3).
SPLIT_MAX_PIECES = 4


def split_merged(
    labels: NDArray[np.int32],
    stats: NDArray[np.int64],
    ids: NDArray[np.int64],
    next_label: int,
    min_area: float,
    params: VisionParams,
    cache: SplitCache | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], tuple[tuple[int, ...], ...]]:
    """The split stage (beyond the paper): the pieces of tuples that are two blobs merged.

    A shoulder cap in front of or beside an orange object, or a NAO's parts merged with each other,
    make one connected component, so that no tuple group has the NAO's shape. Such a tuple is not
    convex (its solidity, area over convex hull area, is below ``params.split_solidity``); its
    distance transform then has separate cores: at some level t of ``SPLIT_LEVELS`` the pixels
    farther than t from the background form two or more components that each reach
    ``params.split_persistence`` pixels higher (thin bridges, or the neck where a cap meets a
    cube). Each core is split further the same way (a tuple with more than ``SPLIT_MAX_PIECES``
    cores is left whole: that is texture or noise); the watershed of the distance transform from
    the final cores cuts the tuple at its necks. Every piece covering at least ``min_area`` pixels
    becomes a tuple of its own, and the merged tuple stays too (``parts``: its pieces' labels, and
    its own for the pixels on the watershed lines), so every group of the unsplit image is still
    there. ``labels`` is modified in place (the pieces get labels from ``next_label`` on).
    ``cache`` keeps the pieces of tuples seen before (the explain-away round segments an image
    that mostly holds the same tuples again).

    Returns the new stats and label ids (the kept tuples first, then the pieces) and each tuple's
    parts.
    """
    import cv2

    out_stats = [stats]
    out_ids = [ids]
    parts: list[tuple[int, ...]] = [(int(i),) for i in ids.tolist()]
    nxt = next_label
    for k, (x, y, bw, bh, area) in enumerate(stats.tolist()):
        # Cheap tests first: a blob filling most of its box, or thin everywhere, cannot split.
        if area < 2 * min_area or bw < 4 or bh < 4 or area >= SPLIT_EXTENT * bw * bh:
            continue
        pad = np.zeros((bh + 2, bw + 2), np.uint8)
        pad[1:-1, 1:-1] = labels[y : y + bh, x : x + bw] == ids[k]
        key = (x, y, bw, bh, pad.tobytes())
        pieces = cache.get(key) if cache is not None else None
        if pieces is None:
            pieces = _pieces(pad, area, min_area, params)
            if cache is not None:
                cache[key] = pieces
        if len(pieces) < 2:
            continue
        view = labels[y : y + bh, x : x + bw]
        new_ids = []
        for sel, n_px in pieces:
            view[sel] = nxt
            px, py, pw, ph = cv2.boundingRect(sel.view(np.uint8))
            out_stats.append(np.array([[x + px, y + py, pw, ph, n_px]], dtype=np.int64))
            out_ids.append(np.array([nxt], dtype=np.int64))
            parts.append((nxt,))
            new_ids.append(nxt)
            nxt += 1
        # Pixels on the watershed lines or in pieces too small to be tuples keep the old label.
        rest = (int(ids[k]),) if np.any(view == ids[k]) else ()
        parts[k] = tuple(new_ids) + rest
    if len(out_stats) == 1:
        return stats, ids, tuple(parts)
    return np.concatenate(out_stats), np.concatenate(out_ids), tuple(parts)


def _pieces(
    pad: NDArray[np.uint8], area: int, min_area: float, params: VisionParams
) -> list[tuple[NDArray[np.bool_], int]]:
    """The pieces of one tuple (``pad``: its 0/1 pixels with a free border of one pixel): each
    piece's pixels (without the border) and pixel count; fewer than two means no split."""
    import cv2

    contours, _ = cv2.findContours(pad, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull = cv2.contourArea(cv2.convexHull(np.concatenate(contours)))
    if hull <= 0 or area / hull >= params.split_solidity:
        return []
    dt = np.asarray(cv2.distanceTransform(pad, cv2.DIST_L2, 3), dtype=np.float32)
    seeds = _cores(dt, params.split_persistence)
    if not 2 <= len(seeds) <= SPLIT_MAX_PIECES:
        return []
    markers = np.zeros(pad.shape, np.int32)
    markers[pad == 0] = 1
    for j, seed in enumerate(seeds):
        markers[seed] = j + 2
    relief = (254.0 - dt * (254.0 / float(dt.max()))).astype(np.uint8)
    cv2.watershed(cv2.cvtColor(relief, cv2.COLOR_GRAY2BGR), markers)
    inner = markers[1:-1, 1:-1]
    mine = pad[1:-1, 1:-1] > 0
    pieces = []
    for j in range(len(seeds)):
        sel = mine & (inner == j + 2)
        n_px = int(np.count_nonzero(sel))
        if n_px >= min_area:
            pieces.append((sel, n_px))
    return pieces if len(pieces) >= 2 else []


def _cores(dt: NDArray[np.float32], persistence: float) -> list[NDArray[np.bool_]]:
    """The separate cores of a distance transform: for each, the component of the first level
    (``SPLIT_LEVELS``) at which it stands apart from the others while reaching ``persistence``
    pixels above that level. One level at a time over the whole crop: a component whose parent
    (the component of the level below that holds it) has two or more such children is born; the
    cores are the components born last on each branch."""
    import cv2

    peak = float(dt.max())
    levels = [t for t in SPLIT_LEVELS if t + persistence <= peak]
    if not levels:
        return []
    flat = dt.ravel()
    prev = np.ones(dt.shape, np.int32)  # level -1: the whole tuple, one component
    seed_of = np.array(
        [-1, 0], dtype=np.int64
    )  # component of the level below -> its seed (-1: none)
    seeds: list[tuple[int, int] | None] = [None]  # seed -> (level, component), None: the tuple
    leaf = [True]
    labs: dict[int, NDArray[np.int32]] = {}
    for j, t in enumerate(levels):
        n, lab_any = cv2.connectedComponents(
            (dt > t).view(np.uint8), connectivity=8, ltype=cv2.CV_32S
        )
        lab = np.asarray(lab_any, dtype=np.int32)
        if n <= 1:
            break
        idx = np.flatnonzero(flat >= t + persistence)
        comp = lab.ravel()[idx]
        live = np.zeros(n, dtype=bool)
        live[comp] = True
        live[0] = False
        parent = np.zeros(n, dtype=np.int64)
        parent[comp] = prev.ravel()[idx]
        children: dict[int, list[int]] = {}
        for c in np.flatnonzero(live).tolist():
            sd = int(seed_of[parent[c]])
            if sd >= 0:
                children.setdefault(sd, []).append(c)
        if not children:
            break
        new_seed = np.full(n, -1, dtype=np.int64)
        for sd, cs in children.items():
            if len(cs) == 1:
                new_seed[cs[0]] = sd
                continue
            leaf[sd] = False
            labs[j] = lab
            for c in cs:
                new_seed[c] = len(seeds)
                seeds.append((j, c))
                leaf.append(True)
        prev, seed_of = lab, new_seed
    out = []
    for sd, where in enumerate(seeds):
        if leaf[sd] and where is not None:
            out.append(labs[where[0]] == where[1])
    return out


def in_centre_part(box: tuple[int, int, int, int], width: int, fraction: float) -> bool:
    """True when the centre of ``box`` lies in the middle ``fraction`` of an image's width."""
    cx = box[0] + box[2] / 2.0
    return abs(cx - width / 2.0) <= fraction * width / 2.0


#: Decides which candidate groups can still be recognised: given their boxes (G, 4) and pixel
#: counts (G,), returns a (G,) bool array (False only where no mask can reach the thresholds).
Feasible = Callable[[NDArray[np.int64], NDArray[np.float64]], NDArray[np.bool_]]


def tuple_groups(
    seg: Segmentation,
    width: int,
    params: VisionParams | None = None,
    *,
    feasible: Feasible | None = None,
    prune: bool = True,
    horizon_row: float | None = None,
) -> list[TupleGroup]:
    """All candidate tuple groups of one image: every 3 tuples, and every 2 (a "side" posture; with
    ``params.side_width_ratio`` set, only those with r_w = box width / image width below it).

    Groups whose box centre lies outside the centre part are invalid (Section 3.1.3, remarks).
    With ``horizon_row`` (the row where points at the camera's height project, see
    ``MBase.horizon_row``), so are groups whose box does not span that row: a NAO's head and
    shoulders always do (its head's top is above the camera's height, its shoulders below), its
    lower body and orange objects on the floor do not.
    With ``prune`` (the default) the pruning rule drops groups that cannot change any decision:
    those for which ``feasible`` (the recogniser's bound on the best rank any mask can reach on
    the group, from the pixel counts alone) says no mask can reach the thresholds. A safety cap
    bounds the work on pathological images: only the ``params.max_tuples`` largest tuples take
    part (40 by default; the benchmark's frames have at most 12 tuples, so it never binds there).

    Returns the groups in a fixed order (by member indices, triples first).
    """
    p = params or VisionParams()
    n = seg.count
    m = min(n, p.max_tuples) if prune else n
    out: list[TupleGroup] = []
    if m < 2:
        return out
    st = seg.stats
    x0, y0 = st[:m, 0], st[:m, 1]
    x1, y1 = x0 + st[:m, 2], y0 + st[:m, 3]
    area = st[:m, 4].astype(np.float64)
    mem = [c for c in (_combinations(m, 3), _combinations(m, 2)) if c.size]
    overlap = seg.overlaps()
    if overlap is not None:  # a merged tuple and its own pieces never share a group
        ov = overlap[:m, :m]
        mem = [
            c[
                ~np.any(
                    [ov[c[:, i], c[:, j]] for i, j in itertools.combinations(range(c.shape[1]), 2)],
                    axis=0,
                )
            ]
            for c in mem
        ]
    for c in mem:
        bx0, by0 = x0[c].min(axis=1), y0[c].min(axis=1)
        bw, bh = x1[c].max(axis=1) - bx0, y1[c].max(axis=1) - by0
        cx = bx0 + bw / 2.0
        keep = np.abs(cx - width / 2.0) <= p.centre_fraction * width / 2.0
        if horizon_row is not None:
            keep &= (by0 <= horizon_row) & (by0 + bh >= horizon_row)
        if c.shape[1] == 2 and p.side_width_ratio is not None:
            keep &= bw / width < p.side_width_ratio
        boxes = np.stack([bx0, by0, bw, bh], axis=1)
        if prune and p.link_gap is not None:
            linked = _links(st[:m], p.link_gap)
            n_links = sum(
                linked[c[:, i], c[:, j]].astype(np.int64)
                for i, j in itertools.combinations(range(c.shape[1]), 2)
            )
            keep &= n_links >= c.shape[1] - 1
        if prune and p.aspect_limits is not None:
            aspect = bw / np.maximum(bh, 1)
            keep &= (aspect >= p.aspect_limits[0]) & (aspect <= p.aspect_limits[1])
        if prune and feasible is not None and keep.any():
            sel = np.nonzero(keep)[0]
            keep[sel] = feasible(boxes[sel], area[c[sel]].sum(axis=1))
        sel = np.nonzero(keep)[0]
        if seg.parts:
            out.extend(
                TupleGroup(
                    members=tuple(mm),
                    box=tuple(bb),
                    atoms=frozenset(lab for i in mm for lab in seg.parts[i]),
                )
                for mm, bb in zip(
                    c[sel].tolist(), boxes[sel].astype(np.int64).tolist(), strict=True
                )
            )
        else:
            out.extend(
                TupleGroup(members=tuple(mm), box=tuple(bb))
                for mm, bb in zip(
                    c[sel].tolist(), boxes[sel].astype(np.int64).tolist(), strict=True
                )
            )
    return out


@functools.lru_cache(maxsize=256)
def _combinations(m: int, size: int) -> NDArray[np.int64]:
    """All ``size``-subsets of range(m) in itertools' order, as a read-only (C, size) array."""
    out = np.array(list(itertools.combinations(range(m), size)), dtype=np.int64).reshape(-1, size)
    out.flags.writeable = False
    return out


def _links(stats: NDArray[np.int64], gap: float) -> NDArray[np.bool_]:
    """Pairs of tuples close enough to belong to one NAO: the gap between their boxes (the larger
    of the horizontal and the vertical one) is at most ``gap`` times the taller one's height."""
    x0, y0 = stats[:, 0].astype(np.float64), stats[:, 1].astype(np.float64)
    x1, y1 = x0 + stats[:, 2], y0 + stats[:, 3]
    gx = np.maximum(0.0, np.maximum(x0[:, None] - x1[None, :], x0[None, :] - x1[:, None]))
    gy = np.maximum(0.0, np.maximum(y0[:, None] - y1[None, :], y0[None, :] - y1[:, None]))
    tall = np.maximum(stats[:, 3][:, None], stats[:, 3][None, :]).astype(np.float64)
    return np.asarray(np.maximum(gx, gy) <= gap * tall)


def group_image(seg: Segmentation, group: TupleGroup) -> NDArray[np.float32]:
    """The tuple group g[x, y]: its box cut from the image, 1 on its member tuples, 0 elsewhere."""
    x, y, w, h = group.box
    lab = seg.labels[y : y + h, x : x + w]
    ids = [lab_id for i in group.members for lab_id in seg.labels_of(i)]
    return np.isin(lab, ids).astype(np.float32)
