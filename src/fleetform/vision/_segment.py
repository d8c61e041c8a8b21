"""Segmentation of the orange tuples (Section 3.1.1, Fig. 7) and tuple groups (Section 3.1.3)."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fleetform.vision._image import check_image
from fleetform.vision._params import VisionParams

__all__ = ["Segmentation", "TupleGroup", "segment", "tuple_groups"]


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
        Label of each kept tuple in ``labels``.
    """

    binary: NDArray[np.uint8]
    labels: NDArray[np.int32]
    stats: NDArray[np.int64]
    label_ids: NDArray[np.int64]

    @property
    def count(self) -> int:
        return int(self.stats.shape[0])


@dataclass(frozen=True, slots=True)
class TupleGroup:
    """A candidate NAO: 3 tuples (or 2 for a "side" posture) and their common bounding box.

    Attributes
    ----------
    members : tuple of int
        Indices into ``Segmentation.stats``.
    box : (x, y, w, h) pixels
    """

    members: tuple[int, ...]
    box: tuple[int, int, int, int]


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


def tuples_of(binary: NDArray[np.uint8], params: VisionParams | None = None) -> Segmentation:
    """The tuples of a binary image (255 = orange): connected components, tiny blobs dropped."""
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
    keep = stats[:, 4] >= p.min_tuple_fraction * h * w
    stats, ids = stats[keep], ids[keep]
    order = np.argsort(-stats[:, 4], kind="stable")
    return Segmentation(
        binary=np.asarray(binary, dtype=np.uint8),
        labels=labels.astype(np.int32),
        stats=stats[order],
        label_ids=ids[order],
    )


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
) -> list[TupleGroup]:
    """All candidate tuple groups of one image: every 3 tuples, and every 2 (a "side" posture; with
    ``params.side_width_ratio`` set, only those with r_w = box width / image width below it).

    Groups whose box centre lies outside the centre part are invalid (Section 3.1.3, remarks).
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
    combos = [
        np.array(list(itertools.combinations(range(m), size)), dtype=np.int64).reshape(-1, size)
        for size in (3, 2)
    ]
    mem = [c for c in combos if c.size]
    for c in mem:
        bx0, by0 = x0[c].min(axis=1), y0[c].min(axis=1)
        bw, bh = x1[c].max(axis=1) - bx0, y1[c].max(axis=1) - by0
        cx = bx0 + bw / 2.0
        keep = np.abs(cx - width / 2.0) <= p.centre_fraction * width / 2.0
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
        out.extend(
            TupleGroup(members=tuple(mm), box=tuple(bb))
            for mm, bb in zip(c[sel].tolist(), boxes[sel].astype(np.int64).tolist(), strict=True)
        )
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
    hit = np.zeros(lab.shape, dtype=bool)
    for i in group.members:
        hit |= lab == seg.label_ids[i]
    return hit.astype(np.float32)
