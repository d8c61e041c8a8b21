from __future__ import annotations

import cv2
import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.vision import VisionParams, check_image, segment, tuple_groups

ORANGE = (0, 60, 230)  # BGR: H 7.8 on OpenCV's 0-180 scale


def test_segment_finds_orange_blobs_and_drops_tiny_ones() -> None:
    img = np.full((240, 320, 3), 80, np.uint8)
    cv2.rectangle(img, (20, 20), (60, 50), ORANGE, -1)
    cv2.circle(img, (200, 150), 20, ORANGE, -1)
    cv2.rectangle(img, (300, 10), (302, 12), ORANGE, -1)  # 9 px: below the tiny-blob rule
    cv2.rectangle(img, (100, 100), (140, 140), (200, 40, 40), -1)  # blue: not orange
    seg = segment(img)
    assert seg.count == 2
    assert seg.stats[0, 4] >= seg.stats[1, 4]  # largest first
    boxes = {tuple(int(v) for v in s[:4]) for s in seg.stats}
    assert (20, 20, 41, 31) in boxes


def test_segment_hsv_range_is_the_papers() -> None:
    p = VisionParams()
    assert p.hsv_low == (2, 170, 50) and p.hsv_high == (10, 255, 255)
    hsv = np.zeros((40, 40, 3), np.uint8)
    hsv[:, :20] = (6, 200, 200)  # inside
    hsv[:, 20:] = (20, 200, 200)  # yellow, outside
    img = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    big = cv2.resize(img, (320, 240), interpolation=cv2.INTER_NEAREST)
    seg = segment(big)
    assert seg.count == 1 and seg.stats[0, 0] == 0 and seg.stats[0, 2] == 160


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((0, 0, 3), np.uint8),
        np.zeros((240, 320, 3), np.float64),
        np.zeros((240, 320, 5), np.uint8),
        np.zeros((10, 10, 3), np.uint8),
        "not an image",
    ],
)
def test_bad_images_raise_input_error(bad: object) -> None:
    with pytest.raises(InputError):
        check_image(bad)


def test_grey_and_all_orange_images_have_no_groups() -> None:
    assert segment(np.full((240, 320, 3), 128, np.uint8)).count == 0
    orange = np.zeros((240, 320, 3), np.uint8)
    orange[:] = ORANGE
    seg = segment(orange)
    assert seg.count == 1
    assert tuple_groups(seg, 320) == []


def test_pruning_keeps_only_the_largest_tuples() -> None:
    img = np.full((240, 320, 3), 80, np.uint8)
    for i in range(14):
        cv2.circle(img, (40 + 40 * (i % 7), 60 + 60 * (i // 7)), 4 + i // 3, ORANGE, -1)
    seg = segment(img)
    assert seg.count == 14
    p = VisionParams(max_tuples=6)
    pruned = tuple_groups(seg, 320, p)
    full = tuple_groups(seg, 320, p, prune=False)
    assert len(full) > len(pruned)
    assert all(max(g.members) < 6 for g in pruned)
