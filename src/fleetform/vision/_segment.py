"""Segmentation of the orange tuples (Section 3.1.1, Fig. 7) and tuple groups (Section 3.1.3)."""

from __future__ import annotations

import itertools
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
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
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


def _union_box(stats: NDArray[np.int64], members: tuple[int, ...]) -> tuple[int, int, int, int]:
    s = stats[list(members)]
    x0 = int(s[:, 0].min())
    y0 = int(s[:, 1].min())
    x1 = int((s[:, 0] + s[:, 2]).max())
    y1 = int((s[:, 1] + s[:, 3]).max())
    return x0, y0, x1 - x0, y1 - y0


def in_centre_part(box: tuple[int, int, int, int], width: int, fraction: float) -> bool:
    """True when the centre of ``box`` lies in the middle ``fraction`` of an image's width."""
    cx = box[0] + box[2] / 2.0
    return abs(cx - width / 2.0) <= fraction * width / 2.0


def tuple_groups(
    seg: Segmentation,
    width: int,
    params: VisionParams | None = None,
    *,
    aspect_range: tuple[float, float] | None = None,
    prune: bool = True,
) -> list[TupleGroup]:
    """All candidate tuple groups of one image: every 3 tuples, and every 2 (a "side" posture; with
    ``params.side_width_ratio`` set, only those with r_w = box width / image width below it).

    Groups whose box centre lies outside the centre part are invalid (Section 3.1.3, remarks).
    With ``prune`` (the default) three more rules keep the count small when noise makes many tuples:
    only the ``params.max_tuples`` largest tuples take part; a group's tuples must be linked (each
    close to another: the gap between two boxes at most ``params.link_gap`` times the taller one's
    height, as a NAO's head band and shoulder caps are); and a group's box aspect ratio must lie
    within ``aspect_range`` (the M-base's range of mask aspect ratios) widened by
    ``params.aspect_slack``.

    Returns the groups in a fixed order (by member indices, triples first).
    """
    p = params or VisionParams()
    n = seg.count
    idx = list(range(min(n, p.max_tuples) if prune else n))
    lo, hi = (0.0, np.inf)
    if prune and aspect_range is not None:
        lo, hi = aspect_range[0] / p.aspect_slack, aspect_range[1] * p.aspect_slack
    out: list[TupleGroup] = []
    linked = _links(seg.stats[idx], p.link_gap) if prune else None
    for size in (3, 2):
        for members in itertools.combinations(idx, size):
            if linked is not None and not _connected(members, linked):
                continue
            box = _union_box(seg.stats, members)
            if not in_centre_part(box, width, p.centre_fraction):
                continue
            if (
                size == 2
                and p.side_width_ratio is not None
                and box[2] / width >= p.side_width_ratio
            ):
                continue
            aspect = box[2] / max(box[3], 1)
            if not lo <= aspect <= hi:
                continue
            out.append(TupleGroup(members=members, box=box))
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


def _connected(members: tuple[int, ...], linked: NDArray[np.bool_]) -> bool:
    if len(members) == 2:
        return bool(linked[members[0], members[1]])
    a, b, c = members
    n_links = int(linked[a, b]) + int(linked[a, c]) + int(linked[b, c])
    return n_links >= 2


def group_image(seg: Segmentation, group: TupleGroup) -> NDArray[np.float32]:
    """The tuple group g[x, y]: its box cut from the image, 1 on its member tuples, 0 elsewhere."""
    x, y, w, h = group.box
    lab = seg.labels[y : y + h, x : x + w]
    ids = seg.label_ids[list(group.members)]
    return np.isin(lab, ids).astype(np.float32)
