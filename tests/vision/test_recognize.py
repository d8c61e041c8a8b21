from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from fleetform.errors import InputError
from fleetform.vision import (
    DistanceModel,
    MBase,
    Recognizer,
    VisionParams,
    default_dbase,
    default_mbase,
    recognize,
)
from fleetform.vision._bounds import (
    Resized,
    accepts,
    cell_bound,
    cell_bounds,
    cell_counts,
    correlate,
    match_score,
    needed_correlation,
    pair_key,
    pair_keys,
    profile_bound,
    profiles,
    score_bound,
    score_bounds,
    tight_bound,
)
from fleetform.vision._recognize import mask_table

ORANGE = (0, 60, 230)


@pytest.mark.parametrize("theta", [0.0, 20.0, 40.0, 60.0, 80.0])
@pytest.mark.parametrize("scale", [0.5, 0.8, 1.1])
def test_cartoon_nao_orientation_and_scale(synth_mbase: MBase, nao_image, theta, scale) -> None:  # type: ignore[no-untyped-def]
    img = nao_image(cx=165, top=60, scale=scale, theta=theta)
    dets = recognize(img, synth_mbase)
    assert len(dets) == 1
    det = dets[0]
    assert abs(det.orientation_deg - theta) <= 10.0
    assert det.scale == pytest.approx(scale, abs=0.04)
    assert abs(det.centre[0] - 165) < 4
    assert det.confidence >= 0.6


def test_fast_and_paper_agree_on_a_fixed_set(synth_mbase: MBase, nao_image) -> None:  # type: ignore[no-untyped-def]
    rec = Recognizer(synth_mbase)
    rng = np.random.default_rng(3)
    for _ in range(8):
        img = nao_image(
            cx=float(rng.uniform(130, 190)),
            top=float(rng.uniform(40, 90)),
            scale=float(rng.uniform(0.45, 1.2)),
            theta=float(rng.uniform(0, 90)),
        )
        for _ in range(int(rng.integers(0, 4))):  # orange clutter
            x, y = int(rng.integers(0, 320)), int(rng.integers(0, 240))
            cv2.circle(img, (x, y), int(rng.integers(3, 12)), ORANGE, -1)
        assert rec.recognize(img, "fast") == rec.recognize(img, "paper")


def test_two_naos_are_both_found(synth_mbase: MBase, draw) -> None:  # type: ignore[no-untyped-def]
    img = np.full((240, 320, 3), 90, np.uint8)
    draw(img, 118, 80, 0.45, 10.0)
    draw(img, 205, 70, 0.6, 50.0)
    dets = Recognizer(synth_mbase).recognize(img)
    assert sorted(round(d.centre[0] / 10) for d in dets) == [12, 20]


def test_a_nao_outside_the_centre_part_is_ignored(synth_mbase: MBase, nao_image) -> None:  # type: ignore[no-untyped-def]
    assert recognize(nao_image(cx=50, scale=0.5), synth_mbase) == []
    wide = VisionParams(centre_fraction=1.0)
    assert len(recognize(nao_image(cx=50, scale=0.5), synth_mbase, wide)) == 1


@pytest.mark.parametrize(
    "make",
    [
        lambda rng: np.full((240, 320, 3), 128, np.uint8),  # grey
        lambda rng: np.zeros((240, 320, 3), np.uint8),  # black
        lambda rng: np.full((240, 320, 3), ORANGE, np.uint8),  # all orange
        lambda rng: rng.integers(0, 256, (240, 320, 3), dtype=np.uint8),  # noise
        lambda rng: np.where(rng.random((240, 320, 1)) < 0.5, ORANGE, 0).astype(np.uint8),
    ],
)
def test_garbage_gives_no_detection(make) -> None:  # type: ignore[no-untyped-def]
    img = make(np.random.default_rng(0))
    assert recognize(img) == []


def test_garbage_gives_no_detection_with_the_paper_method() -> None:
    for img in (np.full((240, 320, 3), ORANGE, np.uint8), np.full((240, 320, 3), 128, np.uint8)):
        assert recognize(img, method="paper") == []


def test_random_orange_blobs_give_no_detection() -> None:
    rng = np.random.default_rng(1)
    rec = Recognizer()
    for _ in range(10):
        img = np.full((240, 320, 3), 100, np.uint8)
        for _ in range(int(rng.integers(1, 9))):
            x, y = int(rng.integers(60, 260)), int(rng.integers(40, 200))
            if rng.random() < 0.5:
                cv2.circle(img, (x, y), int(rng.integers(4, 30)), ORANGE, -1)
            else:
                w, h = int(rng.integers(5, 60)), int(rng.integers(5, 60))
                cv2.rectangle(img, (x, y), (x + w, y + h), ORANGE, -1)
        assert rec.recognize(img) == []


def test_images_of_other_sizes(synth_mbase: MBase, nao_image) -> None:  # type: ignore[no-untyped-def]
    img = nao_image(cx=160, top=60, scale=0.8, theta=30)
    big = cv2.resize(img, (640, 480), interpolation=cv2.INTER_NEAREST)
    (d_small,) = recognize(img, synth_mbase)
    (d_big,) = recognize(big, synth_mbase)
    assert d_big.orientation_deg == d_small.orientation_deg
    assert d_big.scale == pytest.approx(d_small.scale, abs=0.02)
    assert d_big.centre[0] == pytest.approx(2 * d_small.centre[0], abs=3)
    with pytest.raises(InputError, match="aspect ratio"):
        recognize(np.zeros((240, 240, 3), np.uint8), synth_mbase)
    with pytest.raises(InputError):
        recognize(np.zeros((240, 320), np.float32), synth_mbase)


def test_shipped_mbase_loads_into_a_recogniser() -> None:
    rec = Recognizer(default_mbase())
    assert rec.mbase.count == 74
    with pytest.raises(InputError):
        rec.recognize(np.zeros((240, 320, 3), np.uint8), "other")  # type: ignore[arg-type]


def _cut(db: DistanceModel, keep: np.ndarray) -> DistanceModel:
    return DistanceModel(
        db.theta_deg[keep], db.side[keep], db.a[keep], db.b[keep], db.rmse_m[keep], db.n[keep]
    )


def test_a_d_base_without_an_orientation_of_the_m_base_is_refused_naming_it() -> None:
    """A D-base of 0/90/180/270 degrees worked with the shipped 72-orientation M-base, its nearest
    entry serving the 68 orientations it lacks (what a D-base with gaps is refused for)."""
    mb, db = default_mbase(), default_dbase()
    Recognizer(mb, dbase=db)  # the shipped pair
    four = _cut(db, np.isin(db.theta_deg, [0.0, 90.0, 180.0, 270.0]))
    with pytest.raises(InputError, match=r"lacks 68 of the M-base's 72 front orientations \(5, "):
        Recognizer(mb, dbase=four)
    with pytest.raises(InputError, match="lacks"):
        recognize(np.zeros((240, 320, 3), np.uint8), mb, dbase=four)
    # a finer D-base than the M-base serves it, and one without side entries too (the front
    # entries serve the side masks, as DistanceModel.entry does)
    coarse = dataclasses.replace(
        mb,
        masks=tuple(m for m, t in zip(mb.masks, mb.orientations_deg, strict=True) if t % 10 == 0),
        **{
            name: getattr(mb, name)[mb.orientations_deg % 10 == 0]
            for name in ("orientations_deg", "head_yaw_deg", "side", "axis_frac")
        },
    )
    Recognizer(coarse, dbase=db)
    Recognizer(mb, dbase=_cut(db, ~db.side))


def test_pruning_drops_only_groups_no_mask_can_accept(synth_mbase: MBase, nao_image) -> None:  # type: ignore[no-untyped-def]
    from fleetform.vision import segment
    from fleetform.vision._segment import group_image

    rec = Recognizer(synth_mbase)
    rng = np.random.default_rng(5)
    dropped = 0
    for _ in range(6):
        img = nao_image(
            cx=float(rng.uniform(130, 190)),
            top=float(rng.uniform(40, 90)),
            scale=float(rng.uniform(0.45, 1.2)),
            theta=float(rng.uniform(0, 90)),
        )
        for _ in range(int(rng.integers(2, 6))):  # orange clutter
            x, y = int(rng.integers(60, 260)), int(rng.integers(0, 240))
            cv2.circle(img, (x, y), int(rng.integers(3, 12)), ORANGE, -1)
        seg = segment(img)
        kept = {g.members for g in rec.groups(seg)}
        for grp in rec.groups(seg, prune=False):
            if grp.members not in kept:
                dropped += 1
                assert rec._match_paper(group_image(seg, grp)) is None
        assert rec.recognize(img) == rec.recognize(img, prune=False)
    assert dropped > 0


@st.composite
def _pairs(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """A group image g and a mask f no larger than it (0/1 uint8): random pixels, or (half the
    time) f cut from g with some pixels flipped, so that many pairs pass the thresholds."""
    gh, gw = draw(st.integers(1, 40)), draw(st.integers(1, 40))
    dh, dw = draw(st.integers(1, gh)), draw(st.integers(1, gw))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    g = (rng.random((gh, gw)) < draw(st.floats(0.05, 1.0))).astype(np.uint8)
    if draw(st.booleans()):
        y, x = int(rng.integers(0, gh - dh + 1)), int(rng.integers(0, gw - dw + 1))
        flip = rng.random((dh, dw)) < draw(st.floats(0.0, 0.3))
        f = g[y : y + dh, x : x + dw] ^ flip.astype(np.uint8)
    else:
        f = (rng.random((dh, dw)) < draw(st.floats(0.05, 1.0))).astype(np.uint8)
    return g, np.ascontiguousarray(f)


def _exact(g: np.ndarray, f: np.ndarray) -> tuple[int, tuple[int, int]]:
    """Eq. (1) placement by placement: a and its first placement (x, y), rows first."""
    (dh, dw), (gh, gw) = f.shape, g.shape
    a, first = -1, (0, 0)
    for y in range(gh - dh + 1):
        for x in range(gw - dw + 1):
            v = int(np.count_nonzero(f & g[y : y + dh, x : x + dw]))
            if v > a:
                a, first = v, (x, y)
    return a, first


def _resized(f: np.ndarray) -> Resized:
    return Resized(f, int(np.count_nonzero(f)), *profiles(f))


@settings(max_examples=300, deadline=None)
@given(pair=_pairs())
def test_every_bound_on_the_correlation_is_never_below_it(pair) -> None:  # type: ignore[no-untyped-def]
    """The fast method's bounds on a (pixel counts, cell grid, row and column counts, dilation)
    are admissible on any pair of images, and its exact correlation is the loop's."""
    g, f = pair
    exact, first = _exact(g, f)
    assert correlate(g, f) == (float(exact), first)
    (gr, gc), (fr, fc) = profiles(g), profiles(f)
    assert min(int(f.sum()), int(g.sum())) >= exact
    assert profile_bound(gr, fr) >= exact
    assert profile_bound(gc, fc) >= exact
    assert cell_bound(g, f) >= exact
    tight = tight_bound(g, _resized(f))
    assert exact <= tight <= min(profile_bound(gr, fr), profile_bound(gc, fc))
    # the search's shortcuts give the same figure: the group's profiles and dilations handed in
    dilations: dict[tuple[int, int], np.ndarray] = {}
    assert tight_bound(g, _resized(f), (gr, gc), 0.0, dilations) == tight
    assert tight_bound(g, _resized(f), (gr, gc), 0.0, dilations) == tight


@settings(max_examples=300, deadline=None)
@given(pair=_pairs(), two_sided=st.booleans(), min_score=st.sampled_from([0.0, 0.7]))
def test_a_bounds_key_is_never_below_the_score(pair, two_sided: bool, min_score: float) -> None:  # type: ignore[no-untyped-def]
    """From any bound on a, the search key bounds the exact score, and a pair the key drops (or
    whose a falls short of ``needed_correlation``) is one ``accepts`` rejects."""
    g, f = pair
    params = VisionParams(two_sided=two_sided)
    a = float(_exact(g, f)[0])
    b, c = float(np.count_nonzero(f)), float(np.count_nonzero(g))
    assume(b > 0 and c > 0)  # the search keys only such pairs (b > 0, a group has pixels)
    score, lam = match_score(a, b, c, two_sided)
    accepted = accepts(lam, score, params, min_score)
    assert accepted <= (a >= needed_correlation(b, c, params, min_score))
    for a_ub in (a, min(b, c), cell_bound(g, f), tight_bound(g, _resized(f))):
        key = pair_key(a_ub, b, c, params, min_score)
        assert accepted <= (key is not None)
        assert key is None or key >= score
        keep, keys = pair_keys(np.array([a_ub]), np.array([b]), np.array([c]), params, min_score)
        assert keep.tolist() == [key is not None]
        assert key is None or keys.tolist() == [key]


@settings(max_examples=200, deadline=None)
@given(
    lam=st.floats(0.0, 1.0),
    score=st.floats(0.0, 1.0),
    two_sided=st.booleans(),
    min_score=st.floats(0.0, 1.0),
)
def test_accepts_is_the_threshold_rule(
    lam: float, score: float, two_sided: bool, min_score: float
) -> None:
    p = VisionParams(two_sided=two_sided)
    floor = p.score_threshold if two_sided else p.lambda_threshold
    want = lam >= p.lambda_threshold and score >= floor and score >= min_score
    assert accepts(lam, score, p, min_score) == want
    assert accepts(np.array([lam]), np.array([score]), p, min_score).tolist() == [want]


@settings(max_examples=200, deadline=None)
@given(
    a=st.integers(0, 5000), b=st.integers(0, 5000), c=st.integers(0, 5000), two_sided=st.booleans()
)
def test_score_bounds_on_arrays_are_score_bound(a: int, b: int, c: int, two_sided: bool) -> None:
    """The vectorised bound is the scalar one, and at a_ub = a both are the exact figures."""
    assume(a <= min(b, c) and b > 0 and c > 0)
    one = score_bound(float(a), float(b), float(c), two_sided)
    lam, score = score_bounds(
        np.array([a], float), np.array([b], float), np.array([c], float), two_sided
    )
    assert (lam.tolist(), score.tolist()) == ([one[0]], [one[1]])
    exact_score, exact_lam = match_score(float(a), float(b), float(c), two_sided)
    assert one == pytest.approx((exact_lam, exact_score), rel=1e-12, abs=1e-15)


@settings(max_examples=200, deadline=None)
@given(
    g=st.lists(st.integers(0, 50), min_size=1, max_size=30),
    f=st.lists(st.integers(0, 50), min_size=1, max_size=30),
)
def test_the_profile_bound_is_the_best_shift(g: list[int], f: list[int]) -> None:
    assume(len(f) <= len(g))
    naive = max(
        sum(min(fr, gr) for fr, gr in zip(f, g[y:], strict=False))
        for y in range(len(g) - len(f) + 1)
    )
    assert profile_bound(np.array(g, np.int64), np.array(f, np.int64)) == naive


def test_cell_bounds_for_many_pairs_are_each_pairs_cell_bound() -> None:
    """The cell bound read off the member tuples' integral images, for all pairs at once and with
    the stretched cells gathered once per (group, mask size), is each pair's ``cell_bound``."""
    from fleetform.vision._segment import group_image, tuple_groups, tuples_of

    rng = np.random.default_rng(5)
    compared = 0
    for _ in range(8):
        binary = np.zeros((240, 320), np.uint8)
        for _ in range(int(rng.integers(3, 6))):
            cx, cy = int(rng.integers(100, 220)), int(rng.integers(60, 180))
            ax = (int(rng.integers(4, 30)), int(rng.integers(4, 25)))
            cv2.ellipse(binary, (cx, cy), ax, 0, 0, 360, 255, -1)
        seg = tuples_of(binary, VisionParams(min_tuple_fraction=0.0))
        groups = tuple_groups(seg, 320, VisionParams(), prune=False)
        assert groups
        pairs, masks, refs = [], [], []
        for gi, grp in enumerate(groups):
            g8 = group_image(seg, grp).astype(np.uint8)
            gh, gw = g8.shape
            for _ in range(3):  # three mask sizes per group, two masks of each
                h, w = int(rng.integers(1, gh + 1)), int(rng.integers(1, gw + 1))
                for _ in range(2):
                    f = (rng.random((h, w)) < 0.6).astype(np.uint8)
                    pairs.append((gi, grp, (gw - w, gh - h), gi * 10**6 + h * 1000 + w))
                    masks.append(f)
                    refs.append(cell_bound(g8, f))
        # one table of all the pairs' masks at scale 1: pair i is mask i at scale index 0
        edges = mask_table(tuple(masks), [1.0], (320, 240)).cell_edges
        cells = np.stack([cell_counts(f) for f in masks])[:, None]
        mem = np.array([g.members + (-1,) * (3 - len(g.members)) for _, g, *_ in pairs], np.int64)
        origin = np.array([g.box[:2] for _, g, *_ in pairs], np.int64)
        free = np.array([p[2] for p in pairs], np.int64)
        shared = np.array([p[3] for p in pairs])
        index = np.arange(len(pairs)), np.zeros(len(pairs), np.int64)
        args = (seg, mem, origin, free, *index, edges, cells)
        assert cell_bounds(*args).tolist() == refs
        assert cell_bounds(*args, shared).tolist() == refs
        compared += len(refs)
    assert compared > 200


def test_the_mask_tables_scale_rule_is_algorithm_1s(synth_mbase: MBase) -> None:
    """n_fit read off the table is the number of scales Algorithm 1's loop passes before its
    break (the resized mask no longer fits the box), for every mask and box size."""
    p = VisionParams()
    scales = p.scales()
    table = mask_table(synth_mbase.masks, scales, synth_mbase.image_size)
    rng = np.random.default_rng(2)
    box_w, box_h = rng.integers(0, 321, 300), rng.integers(0, 241, 300)
    n_fit = table.scale_rule(box_w, box_h)
    assert n_fit.shape == (300, synth_mbase.count)
    for k, mask in enumerate(synth_mbase.masks):
        mh, mw = mask.shape
        dims = [(math.floor(mw * s + 0.5), math.floor(mh * s + 0.5)) for s in scales]
        assert [d[0] for d in dims] == table.widths[k].tolist()
        assert [d[1] for d in dims] == table.heights[k].tolist()
        for i in range(300):
            passed = 0
            for dw, dh in dims:
                if dw > box_w[i] or dh > box_h[i]:
                    break
                passed += 1
            assert n_fit[i, k] == passed


# ``draw`` holds no state, so sharing it between examples is safe.
@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    naos=st.lists(
        st.tuples(st.floats(120, 200), st.floats(30, 110), st.floats(0.4, 1.2), st.floats(0, 90)),
        min_size=0,
        max_size=2,
    ),
    blobs=st.lists(
        st.tuples(st.integers(60, 260), st.integers(0, 239), st.integers(3, 20)),
        max_size=4,
    ),
)
def test_fast_makes_the_paper_methods_decisions_on_generated_frames(
    synth_mbase: MBase, draw, naos, blobs
) -> None:  # type: ignore[no-untyped-def]
    """Property: on any frame of cartoon NAOs (overlapping ones too) and orange clutter, the
    best-first search decides exactly as the exhaustive loop."""
    img = np.full((240, 320, 3), 90, np.uint8)
    for cx, top, scale, theta in naos:
        draw(img, cx, top, scale, theta)
    for x, y, r in blobs:
        cv2.circle(img, (x, y), r, ORANGE, -1)
    rec = Recognizer(synth_mbase)
    assert rec.recognize(img, "fast") == rec.recognize(img, "paper")


@pytest.mark.parametrize(("theta", "scale"), [(0.0, 1.0), (20.0, 0.8), (40.0, 0.6), (60.0, 0.7)])
def test_a_shoulder_merged_with_an_orange_object_is_found(
    synth_mbase: MBase, draw, theta: float, scale: float
) -> None:  # type: ignore[no-untyped-def]
    """A shoulder cap joined in the image to an orange object beside it (one tuple for both): the
    split stage gives the cap back as a tuple, so the NAO is found, by both methods alike."""
    img = np.full((240, 320, 3), 90, np.uint8)
    draw(img, 150, 60, scale, theta)
    cx = int(150 + 55 * scale * abs(math.cos(math.radians(theta))) + 8 * scale)
    cy = int(60 + 55 * scale)
    x = cx + int(18 * scale) + 8
    cv2.rectangle(img, (x, cy - 30), (x + 40, cy + 35), ORANGE, -1)
    cv2.line(img, (cx, cy), (x + 2, cy), ORANGE, 3)  # the bridge that merges them
    assert recognize(img, synth_mbase, VisionParams(split_merged=False)) == []
    rec = Recognizer(synth_mbase)
    dets = rec.recognize(img)
    assert len(dets) == 1
    assert abs(dets[0].orientation_deg - theta) <= 10.0
    assert dets[0].scale == pytest.approx(scale, abs=0.04)
    assert dets[0] == rec.recognize(img, "paper")[0]


def test_the_horizon_rule_drops_groups_that_do_not_span_the_cameras_height(
    synth_mbase: MBase, nao_image
) -> None:  # type: ignore[no-untyped-def]
    """With an M-base that knows its horizon row, a group must span it: the same cartoon NAO is
    found where its head and shoulders span that row, and not when drawn wholly below it (where
    only a NAO's lower body or things on the floor can be)."""
    from dataclasses import replace

    mb = replace(synth_mbase, horizon_row=100.0)
    spanning = nao_image(cx=165, top=70, scale=0.8, theta=30)  # rows about 70-127
    below = nao_image(cx=165, top=130, scale=0.8, theta=30)  # rows about 130-187
    assert len(recognize(spanning, mb)) == 1
    assert recognize(below, mb) == []
    assert len(recognize(below, synth_mbase)) == 1  # no horizon row known: no such rule
    assert len(recognize(below, mb, VisionParams(horizon_rule=False))) == 1
    with pytest.raises(InputError):
        replace(synth_mbase, horizon_row=-5.0)


def test_detections_lie_in_the_centre_part_and_fast_still_decides_as_paper(
    synth_mbase: MBase, draw
) -> None:  # type: ignore[no-untyped-def]
    """A group's box can have its centre in the centre part while its best mask sits outside
    (a NAO near the border with a blob in the middle): such groups are no NAO, in both methods."""
    from dataclasses import replace

    mb = replace(synth_mbase, horizon_row=100.0)
    rng = np.random.default_rng(5)
    off = 0
    rec, loose = Recognizer(mb), Recognizer(mb, VisionParams(central_detections=False))
    for _ in range(10):
        img = np.full((240, 320, 3), 90, np.uint8)
        cx = float(rng.choice([60.0, 70.0, 250.0, 260.0]))
        draw(
            img,
            cx,
            float(rng.uniform(55, 80)),
            float(rng.uniform(0.45, 0.7)),
            float(rng.uniform(0, 90)),
        )
        for _ in range(int(rng.integers(1, 3))):
            x, y = int(rng.integers(120, 200)), int(rng.integers(80, 130))
            cv2.circle(img, (x, y), int(rng.integers(4, 10)), ORANGE, -1)
        dets = rec.recognize(img)
        assert all(abs(d.centre[0] - 160) <= 80 for d in dets)
        assert dets == rec.recognize(img, "paper")
        off += sum(abs(d.centre[0] - 160) > 80 for d in loose.recognize(img))
    assert off > 0  # the frames do hold such groups
