from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleetform.errors import InputError
from fleetform.vision import MBase, Recognizer, VisionParams, default_mbase, recognize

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


def test_the_fast_methods_bounds_never_undercut_the_correlation(synth_mbase: MBase) -> None:
    """Both upper bounds of the best-first search are admissible: never below the exact a."""
    from fleetform.vision._bounds import cell_bounds, correlate, tight_bound
    from fleetform.vision._recognize import _group_mask
    from fleetform.vision._segment import TupleGroup, tuples_of

    rec = Recognizer(synth_mbase)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(60):
        binary = np.zeros((240, 320), np.uint8)
        for _ in range(int(rng.integers(1, 4))):  # blobs, as tuples are
            cx, cy = int(rng.integers(40, 280)), int(rng.integers(30, 210))
            ax = (int(rng.integers(2, 50)), int(rng.integers(2, 40)))
            cv2.ellipse(binary, (cx, cy), ax, 0, 0, 360, 255, -1)
        seg = tuples_of(binary, VisionParams(min_tuple_fraction=0.0))
        members = tuple(range(min(3, seg.count)))
        st_ = seg.stats[list(members)]
        x0, y0 = int(st_[:, 0].min()), int(st_[:, 1].min())
        x1, y1 = int((st_[:, 0] + st_[:, 2]).max()), int((st_[:, 1] + st_[:, 3]).max())
        grp = TupleGroup(members=members, box=(x0, y0, x1 - x0, y1 - y0))
        g = _group_mask(seg, grp)
        gh, gw = g.shape
        n_fit = rec._table.scale_rule(np.array([gw]), np.array([gh]))[0]
        for k in range(rec.mbase.count):
            n = int(n_fit[k]) - 1
            if n < 0 or rec._table.widths[k, n] < 1 or rec._table.heights[k, n] < 1:
                continue
            f = rec._resized.get(k, n).mask
            dh, dw = f.shape
            exact = max(
                int(np.count_nonzero(f & g[y : y + dh, x : x + dw]))
                for y in range(gh - dh + 1)
                for x in range(gw - dw + 1)
            )
            a, (x, y) = correlate(g, f)
            assert a == exact
            assert np.count_nonzero(f & g[y : y + dh, x : x + dw]) == exact
            mem = np.full((1, 3), -1, dtype=np.int64)
            mem[0, : len(members)] = members
            cell = cell_bounds(
                seg,
                mem,
                np.array([[x0, y0]]),
                np.array([[gw - dw, gh - dh]]),
                rec._table.cell_edges[[k], [n]],
                rec._resized.cell_counts[[k], [n]],
            )[0]
            assert cell >= exact
            assert tight_bound(g, rec._resized.get(k, n)) >= exact
            checked += 1
    assert checked > 100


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
    import math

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


def test_shared_bound_work_gives_each_pairs_own_bound(synth_mbase: MBase) -> None:
    """The fast method's shortcuts change no bound: the first bound gathered once per (group,
    mask dimensions), each group's dilations kept by free range, and the window indices of the
    profile bound give exactly the figures computed pair by pair."""
    from fleetform.vision._bounds import cell_bounds, profile_bound, profiles, tight_bound
    from fleetform.vision._recognize import _group_mask
    from fleetform.vision._segment import tuple_groups, tuples_of

    rec = Recognizer(synth_mbase)
    rng = np.random.default_rng(5)
    compared = 0
    for _ in range(6):
        binary = np.zeros((240, 320), np.uint8)
        for _ in range(int(rng.integers(3, 6))):
            cx, cy = int(rng.integers(100, 220)), int(rng.integers(60, 180))
            ax = (int(rng.integers(4, 30)), int(rng.integers(4, 25)))
            cv2.ellipse(binary, (cx, cy), ax, 0, 0, 360, 255, -1)
        seg = tuples_of(binary, VisionParams(min_tuple_fraction=0.0))
        groups = tuple_groups(seg, 320, VisionParams(), prune=False)
        if not groups:
            continue
        boxes = np.array([g.box for g in groups], dtype=np.int64)
        mem = np.array([g.members + (-1,) * (3 - len(g.members)) for g in groups], np.int64)
        counts = np.append(seg.stats[:, 4], 0)[mem].sum(axis=1).astype(np.float64)
        ok, idx, _, _ = rec._pair_table(boxes, counts, 0.0)
        gi, ki = np.nonzero(ok | (idx >= 0))
        ni = idx[gi, ki]
        w, h = rec._table.widths[ki, ni], rec._table.heights[ki, ni]
        fits = (w >= 1) & (h >= 1)
        gi, ki, ni, w, h = gi[fits], ki[fits], ni[fits], w[fits], h[fits]
        spare = np.stack([boxes[gi, 2] - w, boxes[gi, 3] - h], 1)
        edges, cells = rec._table.cell_edges[ki, ni], rec._resized.cell_counts[ki, ni]
        args = (seg, mem[gi], boxes[gi, :2], spare, edges, cells)
        shared = cell_bounds(*args, gi * 100_000 + h * 1000 + w)
        assert np.array_equal(shared, cell_bounds(*args))
        for g in range(len(groups)):
            g8 = _group_mask(seg, groups[g])
            prof = profiles(g8)
            cache: dict[tuple[int, int], np.ndarray] = {}
            for k, n in zip(ki[gi == g].tolist(), ni[gi == g].tolist(), strict=True):
                f = rec._resized.get(k, n)
                assert tight_bound(g8, f, prof, 0.0, cache) == tight_bound(g8, f)
                fr = f.row_counts
                naive = max(
                    int(np.minimum(prof[0][y : y + fr.size], fr).sum())
                    for y in range(prof[0].size - fr.size + 1)
                )
                assert profile_bound(prof[0], fr) == naive
                compared += 1
    assert compared > 200
