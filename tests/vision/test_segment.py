from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.vision import VisionParams, check_image, segment, tuple_groups

FLAGS = ("two_sided", "explain_away", "central_detections", "horizon_rule", "split_merged")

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


@pytest.mark.parametrize(
    ("bad", "name"),
    [
        ({"hsv_low": (10, 170, 50), "hsv_high": (2, 255, 255)}, "hsv_low"),
        ({"hsv_low": (2, 170, 50), "hsv_high": (10, 160, 255)}, "hsv_low"),
        ({"hsv_high": (181, 255, 255)}, "hsv_high"),  # OpenCV's H is 0-180
        ({"hsv_low": (-1, 170, 50)}, "hsv_low"),
        ({"hsv_high": (10, 256, 255)}, "hsv_high"),
        ({"score_threshold": float("nan")}, "score_threshold"),
        ({"score_threshold": 5.0}, "score_threshold"),
        ({"score_threshold": -1.0}, "score_threshold"),
        ({"explain_threshold": float("nan")}, "explain_threshold"),
        ({"min_tuple_fraction": -1.0}, "min_tuple_fraction"),
        ({"min_tuple_fraction": 1.5}, "min_tuple_fraction"),
        ({"min_tuple_fraction": float("nan")}, "min_tuple_fraction"),
        ({"aspect_limits": (3.0, 1.0)}, "aspect_limits"),
        ({"aspect_limits": (0.0, 0.0)}, "aspect_limits"),
        ({"link_gap": -1.0}, "link_gap"),
        ({"link_gap": float("nan")}, "link_gap"),
        ({"max_tuples": 2.5}, "max_tuples"),
        ({"max_tuples": True}, "max_tuples"),
        ({"blur_ksize": 4}, "blur_ksize"),
        ({"morph_ksize": 2}, "morph_ksize"),
        ({"morph_ksize": 2.5}, "morph_ksize"),
        ({"blur_ksize": 3.0}, "blur_ksize"),
        ({"hsv_low": (2.5, 170, 50)}, "hsv_low"),
        ({"hsv_high": (10, 255.0, 255)}, "hsv_high"),
        ({"hsv_high": ("10", 255, 255)}, "hsv_high"),
        ({"split_solidity": float("nan")}, "split_solidity"),
        ({"split_solidity": -0.5}, "split_solidity"),
        ({"split_persistence": float("nan")}, "split_persistence"),
        ({"side_width_ratio": -0.2}, "side_width_ratio"),
        ({"side_width_ratio": float("nan")}, "side_width_ratio"),
        ({"scale_step": float("nan")}, "scale_step"),
    ],
)
def test_settings_that_can_never_find_a_nao_are_refused_by_name(bad: dict, name: str) -> None:
    """Each was accepted and found nothing (max_tuples 2.5: a TypeError on the first image), or
    something else than asked: an even kernel was made odd by the segmentation, not by the
    explain-away round (morph_ksize 2.5: a TypeError there), an HSV value of 2.5 was cut to 2, a
    NaN split_solidity split every tuple, a negative side_width_ratio kept no side candidate."""
    with pytest.raises(InputError, match=f"VisionParams.*{name}"):
        VisionParams(**bad)


@pytest.mark.parametrize("name", FLAGS)
@pytest.mark.parametrize("bad", ["no", "false", 0, 1, None, np.array([True])])
def test_a_flag_that_is_not_true_or_false_is_refused_by_name(name: str, bad: object) -> None:
    """two_sided="no" was accepted, and ran two-sided ("no" is truthy)."""
    with pytest.raises(InputError, match=rf"^VisionParams\.{name}: must be True or False, got "):
        VisionParams(**{name: bad})


def test_every_flag_of_vision_params_is_checked() -> None:
    flags = [f.name for f in dataclasses.fields(VisionParams) if f.type in ("bool", bool)]
    assert flags == list(FLAGS)  # (a new flag: add it to VisionParams' check and to FLAGS)


def test_numpy_booleans_are_taken_as_flags() -> None:
    p = VisionParams(two_sided=np.bool_(False), split_merged=np.True_)
    assert p.two_sided is False and p.split_merged is True


@pytest.mark.parametrize(
    "good",
    [
        {},
        {"link_gap": 1.5, "aspect_limits": (0.42, 2.58), "max_tuples": 10},  # the lossy pruning
        {"link_gap": 0.0, "aspect_limits": (0.0, float("inf"))},
        {"min_tuple_fraction": 0.0},  # no tiny-blob rule
        {"min_tuple_fraction": 0.9},  # strict, but a NAO filling the view passes
        {"hsv_low": (0, 0, 0), "hsv_high": (180, 255, 255)},
        {"score_threshold": 0.0, "explain_threshold": 1.0},
        {"max_tuples": np.int64(6)},
        {"blur_ksize": 1, "morph_ksize": np.int64(5)},  # 1: no filter
        {"hsv_low": (np.uint8(2), 170, 50)},
        {"split_solidity": 0.0, "split_persistence": 0.0, "side_width_ratio": 0.225},
        {"split_solidity": 1.5},  # a small convex tuple's solidity passes 1 (pixels over hull)
    ],
)
def test_settings_that_are_merely_strict_are_kept(good: dict) -> None:
    VisionParams(**good)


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


def test_split_stage_cuts_two_blobs_joined_by_a_bridge() -> None:
    """A merged tuple (two blobs joined by a thin bridge) gets its pieces as tuples of their own;
    the merged tuple stays, and no tuple group holds it together with one of its pieces."""
    img = np.full((240, 320, 3), 80, np.uint8)
    cv2.rectangle(img, (60, 80), (90, 110), ORANGE, -1)
    cv2.rectangle(img, (130, 70), (180, 130), ORANGE, -1)
    cv2.line(img, (90, 95), (130, 95), ORANGE, 3)
    cv2.circle(img, (250, 60), 12, ORANGE, -1)
    assert segment(img, VisionParams(split_merged=False)).count == 2
    seg = segment(img)
    assert seg.count == 4
    areas = sorted(int(a) for a in seg.stats[:, 4])
    merged = int(np.argmax(seg.stats[:, 4]))
    pieces = [k for k in range(seg.count) if set(seg.labels_of(k)) < set(seg.labels_of(merged))]
    assert len(pieces) == 2

    # One piece is each square (the bridge cut somewhere along it), the merged tuple all of it.
    def holds(k: int, u: int, v: int) -> bool:
        x, y, w, h, _ = (int(c) for c in seg.stats[k])
        return x <= u < x + w and y <= v < y + h

    assert sorted((holds(k, 75, 95), holds(k, 155, 100)) for k in pieces) == [
        (False, True),
        (True, False),
    ]
    assert sum(int(seg.stats[k, 4]) for k in pieces) <= areas[-1]
    whole = np.isin(seg.labels, seg.labels_of(merged))
    assert np.count_nonzero(whole) == seg.stats[merged, 4]
    overlap = seg.overlaps()
    assert overlap is not None and overlap[merged, pieces].all()
    groups = tuple_groups(seg, 320, VisionParams(centre_fraction=1.0))
    assert groups
    assert not any(merged in g.members and set(pieces) & set(g.members) for g in groups)


@pytest.mark.parametrize(
    "draw_blob",
    [
        lambda im: cv2.circle(im, (160, 120), 40, ORANGE, -1),
        lambda im: cv2.rectangle(im, (100, 60), (220, 180), ORANGE, -1),
        lambda im: cv2.ellipse(im, (160, 120), (70, 20), 30, 0, 360, ORANGE, -1),
        lambda im: cv2.fillPoly(im, [np.array([[100, 60], [220, 90], [160, 200]])], ORANGE),
    ],
)
def test_split_stage_leaves_convex_blobs_whole(draw_blob) -> None:  # type: ignore[no-untyped-def]
    img = np.full((240, 320, 3), 80, np.uint8)
    draw_blob(img)
    seg = segment(img)
    assert seg.count == 1 and seg.overlaps() is None


def test_split_stage_leaves_texture_whole() -> None:
    """Half the pixels orange at random: one huge tuple with countless cores is texture, not a
    few blobs merged, so it is not split (the work stays bounded)."""
    img = np.where(np.random.default_rng(0).random((240, 320, 1)) < 0.5, ORANGE, 0).astype(np.uint8)
    assert segment(img).count == segment(img, VisionParams(split_merged=False)).count
