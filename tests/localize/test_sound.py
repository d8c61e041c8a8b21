"""The sound identification (issue 17): never a wrong identity while the reports obey the bounds.

Every draw here is at the edge of the noise model on purpose: every relative position off by
exactly rho (in a random direction, or straight along the line of sight: ranges all short or all
long), every compass off by exactly gamma; fleets from random to lattices, where every
neighbourhood looks like every other.
"""

import math

import numpy as np
import pytest

from fleetform.localize import (
    DEFAULT_SENSING_RANGE,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
)
from fleetform.localize._feasible import DEFAULT_NOISE, NoiseBounds
from fleetform.localize._sound import sound_pairs

RHO = DEFAULT_NOISE.position_noise
GAMMA = DEFAULT_NOISE.orientation_noise_deg


def edge_reports(p, mode, rng, rho=RHO, gamma=GAMMA):
    """Reports of fleet ``p`` with every error at its bound (``simulate_reports``' draws "edge":
    random direction, "short" or "long": along the line of sight), and who sees whom."""
    reports = simulate_reports(
        p, position_noise=rho, orientation_noise_deg=gamma, rng=rng, draw=mode
    )
    return reports, neighbours_in_range(p, DEFAULT_SENSING_RANGE)


def test_the_edge_draws_are_at_the_bounds():
    p = random_fleet(50, rng=0)
    truth = neighbours_in_range(p, DEFAULT_SENSING_RANGE)
    for mode in ("edge", "short", "long"):
        reports, _ = edge_reports(p, mode, 1)
        for i, r in enumerate(reports):
            d = p[truth[i]] - p[i]
            # undo the compass (one angle per robot, +-gamma exactly) and measure the error
            ang = np.arctan2(r.neighbors[:, 1], r.neighbors[:, 0]) - np.arctan2(d[:, 1], d[:, 0])
            rng_err = np.hypot(*r.neighbors.T) - np.hypot(*d.T)
            if mode == "short":
                assert np.allclose(rng_err, -RHO)
            if mode == "long":
                assert np.allclose(rng_err, RHO)
            if mode != "edge":
                turned = (np.degrees(ang) + 180) % 360 - 180
                assert np.allclose(np.abs(turned), GAMMA)


def square_lattice(side, spacing=2.0, jitter=0.0, rng=0):
    g = np.arange(side, dtype=float) * spacing
    p = np.array([(x, y) for x in g for y in g])
    return p + np.random.default_rng(rng).uniform(-jitter, jitter, p.shape)


def hex_lattice(side, spacing=2.0):
    pts = [
        (spacing * (x + 0.5 * (y % 2)), spacing * math.sqrt(3) / 2 * y)
        for y in range(side)
        for x in range(side)
    ]
    return np.array(pts)


def _wrong_and_identified(loc, truth):
    wrong = identified = 0
    for i, ids in enumerate(loc.neighbor_ids):
        for j, k in enumerate(ids):
            if k >= 0:
                identified += 1
                wrong += k != truth[i][j]
    return wrong, identified


def _true_pairs_survive(reports, truth, noise):
    """Rules 1 and 2 (and their cell tests) never drop the true pair of a detection."""
    X = np.vstack([r.neighbors for r in reports])
    counts = [r.count for r in reports]
    owner = np.repeat(np.arange(len(reports)), counts)
    start = np.concatenate([[0], np.cumsum(counts)])
    res = sound_pairs(X, owner, len(reports), noise, DEFAULT_SENSING_RANGE)
    kept = {tuple(sorted(map(int, ab))) for ab in res.candidates}
    for i, js in enumerate(truth):
        for slot, k in enumerate(js):
            a, b = start[i] + slot, start[k] + list(truth[k]).index(i)
            assert (min(a, b), max(a, b)) in kept, f"true pair of robots {i} and {k} dropped"


def _check(p, reports, truth, **kw):
    _true_pairs_survive(reports, truth, kw.get("noise", DEFAULT_NOISE))
    loc = localize(reports, identification="sound", **kw)
    wrong, identified = _wrong_and_identified(loc, truth)
    assert wrong == 0
    # what is left open is named: every robot with an unidentified detection must search
    open_robots = {i for i, ids in enumerate(loc.neighbor_ids) if min(ids, default=0) < 0}
    assert open_robots <= set(loc.must_search)
    return loc, identified / max(1, sum(len(t) for t in truth))


@pytest.mark.parametrize("mode", ["edge", "short", "long"])
@pytest.mark.parametrize("seed", range(3))
def test_random_fleets_with_every_error_at_its_bound(mode, seed):
    p = random_fleet(300, rng=seed)
    reports, truth = edge_reports(p, mode, seed + 10)
    _, rate = _check(p, reports, truth)
    assert rate > 0.9  # and most of them are still settled


@pytest.mark.parametrize(
    "mode",
    [
        "edge",
        pytest.param("short", marks=pytest.mark.slow),
        pytest.param("long", marks=pytest.mark.slow),
    ],
)
def test_lattices_where_every_neighbourhood_looks_alike(mode):
    for p in (square_lattice(15), hex_lattice(15), square_lattice(15, jitter=0.05, rng=3)):
        reports, truth = edge_reports(p, mode, 7)
        _check(p, reports, truth)


def test_near_parallelograms_an_error_apart():
    # pairs of robots shifted by less than the noise: two neighbourhoods that the bounds cannot
    # tell apart (a parallelogram of four robots, twice over)
    base = square_lattice(12, spacing=2.2)
    twin = base[::7] + np.array([0.0, 1.55])
    p = np.vstack([base, twin])
    p = p[
        np.min(np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) + np.eye(len(p)) * 9, 0) > 1.0
    ]
    reports, truth = edge_reports(p, "edge", 3)
    _check(p, reports, truth)


def test_the_papers_noise_identifies_nearly_everyone_and_nobody_wrongly():
    p = random_fleet(1000, rng=4)
    reports = simulate_reports(p, position_noise=RHO, orientation_noise_deg=GAMMA, rng=5)
    loc, rate = _check(p, reports, neighbours_in_range(p, DEFAULT_SENSING_RANGE))
    assert rate > 0.999 and loc.identification == "sound"


def test_auto_is_sound_above_the_search_and_unchanged_below():
    p = random_fleet(41, rng=2)
    reports = simulate_reports(p, position_noise=RHO, orientation_noise_deg=GAMMA, rng=3)
    assert localize(reports).identification == "sound"
    p = random_fleet(12, rng=2)
    reports = simulate_reports(p, position_noise=RHO, orientation_noise_deg=GAMMA, rng=3)
    assert localize(reports).identification == "search"


@pytest.mark.parametrize("rho, gamma", [(0.05, 0.2), (0.1, 0.5), (0.3, 1.5)])
def test_other_bounds_are_used_as_given(rho, gamma):
    # the cells of rule 2's grid are finer than a 0.05 m bound: a test of that size once dropped
    # true pairs (their tolerance was counted from the cell of f, not from f)
    p = random_fleet(200, rng=1)
    reports, truth = edge_reports(p, "edge", 2, rho=rho, gamma=gamma)
    bounds = NoiseBounds(position_noise=rho, orientation_noise_deg=gamma)
    _, rate = _check(p, reports, truth, noise=bounds)
    assert rate > (0.99 if rho < 0.2 else 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["edge", "short", "long"])
def test_two_thousand_robots_at_the_edge_of_the_bounds(mode):
    p = random_fleet(2000, rng=11)
    reports, truth = edge_reports(p, mode, 12)
    _check(p, reports, truth)


@pytest.mark.slow
def test_a_large_lattice_at_the_edge_of_the_bounds():
    p = square_lattice(30, jitter=0.02, rng=1)  # 900 robots (1,600 took 5 minutes: every
    # detection of a lattice has a candidate in every translate, N^2 pairs in all)
    reports, truth = edge_reports(p, "edge", 4)
    _check(p, reports, truth)


@pytest.mark.parametrize("draw", ["short", "long"])
def test_a_rescan_and_steps_aside_settle_what_the_bounds_left_open(draw):
    """Two leaves an error apart stay open whatever a rescan measures (the same spot, the same
    geometry), so a large fleet steps aside first; that settles them, and nobody comes closer
    than the clearance."""
    from fleetform.localize import simulate_searches

    p = random_fleet(100, rng=2)
    out = simulate_searches(
        p,
        position_noise=RHO,
        orientation_noise_deg=GAMMA,
        rescan_rounds=1,
        step_rounds=1,
        rng=2,
        draw=draw,
    )
    assert out.steps  # the precondition: there was something to settle
    truth = neighbours_in_range(out.positions, DEFAULT_SENSING_RANGE)
    wrong, identified = _wrong_and_identified(out.localization, truth)
    assert wrong == 0 and out.localization.ready
    q = out.positions
    gaps = np.hypot(*(q[:, None] - q[None]).transpose(2, 0, 1)) + 9 * np.eye(len(q))
    assert gaps.min() >= 1.0


def test_a_robot_exactly_at_the_range_need_not_be_seen():
    """A convoy at half the range puts every second robot exactly at R, where rounding decides
    whether it is seen: rule 2 must not require it (its slack sat on the wrong side)."""
    d = np.array([math.cos(0.2), math.sin(0.2)])
    p = np.arange(45)[:, None] * (DEFAULT_SENSING_RANGE / 2) * d
    reports, truth = edge_reports(p, "short", 3)
    _check(p, reports, truth)


def test_a_rescan_is_never_matched_crosswise():
    """Two neighbours 0.5 m apart, each measured off by 0.35 m towards the other in the first
    search and away from it in the rescan: each rescan row lies within epsilon (0.6 m) of the
    other neighbour's row only. Matched within epsilon the two rows swap, and the swapped
    measurements are no longer within the bounds of the truth; the sound identification matches
    within the bounds' spread (0.84 m here) instead, where both rows are near both: left out."""
    p = random_fleet(50, rng=3)
    far = int(np.argmax(np.hypot(*p.T)))  # a robot at the edge, with room around it
    out = p[far] / np.hypot(*p[far])
    side = np.array([-out[1], out[0]])
    j = p[far] + 2.0 * out
    p = np.vstack([p, j, j + 0.5 * side])
    assert np.hypot(*(p[:-2] - p[-1]).T).min() > 1.0 and np.hypot(*(p[:-2] - j).T).min() > 1.0
    rho = 0.35
    noise = NoiseBounds(position_noise=rho, orientation_noise_deg=1.0)
    reports = simulate_reports(p)  # exact, but for the two measurements below
    row = {
        k: int(np.argmin(np.hypot(*(reports[far].neighbors - (p[k] - p[far])).T))) for k in (50, 51)
    }
    first = reports[far].neighbors.copy()
    again = first.copy()
    for k, toward in ((50, side), (51, -side)):
        first[row[k]] = p[k] - p[far] + rho * toward
        again[row[k]] = p[k] - p[far] - rho * toward
    reports[far] = type(reports[far])(id=far, neighbors=first)
    rescan = type(reports[far])(id=far, neighbors=again)
    truth = neighbours_in_range(p, DEFAULT_SENSING_RANGE)
    loc = localize(reports, identification="sound", noise=noise, rescans=[rescan])
    assert far in loc.rescans_unmatched
    assert _wrong_and_identified(loc, truth)[0] == 0


def test_compass_bounds_beyond_a_right_angle_keep_the_true_pairs():
    """Two compasses 2 gamma apart turn by at most 180 degrees: past 90 degrees the tolerances
    keep growing (sin(gamma) would shrink them again and drop true pairs). Compasses drawn
    uniformly within 120 degrees: many pairs of them are 120-180 degrees apart."""
    p = random_fleet(45, rng=5)
    reports = simulate_reports(p, position_noise=0.1, orientation_noise_deg=120.0, rng=6)
    truth = neighbours_in_range(p, DEFAULT_SENSING_RANGE)
    _true_pairs_survive(
        reports, truth, NoiseBounds(position_noise=0.1, orientation_noise_deg=120.0)
    )


def test_movers_never_step_into_twins():
    """A step must break twin leaves (two robots seeing a leaf along nearly the same vector, or
    opposite ones), never make them: after the steps, every mover's unidentified detections are
    more than the bounds' spread from every other mover's and every leaf's, either way round."""
    from fleetform.localize import steps_aside

    p = random_fleet(1000, rng=13)
    reports = simulate_reports(
        p, position_noise=RHO, orientation_noise_deg=GAMMA, rng=10_013, draw="short"
    )
    loc = localize(reports)
    moves = steps_aside(loc, reports)
    assert len(moves) >= 2  # the precondition: movers that could step alike
    spread = DEFAULT_NOISE.spread(DEFAULT_SENSING_RANGE)
    open_ = {(i, j) for i, j in loc.unidentified}
    moved = {}
    for robot, vec in moves:
        ids = loc.neighbor_ids[robot]
        moved[robot] = np.array(
            [reports[robot].neighbors[j] - vec for j in range(len(ids)) if (robot, j) in open_]
        ).reshape(-1, 2)
    leaves = [r.neighbors[0] for r in reports if r.count == 1 and r.id not in moved]
    for robot, vecs in moved.items():
        others = [v for k, w in moved.items() if k != robot for v in w] + leaves
        others = np.array(others).reshape(-1, 2)
        for v in vecs:
            for sign in (1, -1):
                assert np.hypot(*(others - sign * v).T).min() > spread


def test_searches_older_than_the_last_step_are_never_reused(monkeypatch):
    """After a step, a large fleet keeps the searches of the robots that stayed, made since the
    step before; older ones may no longer describe where anyone stands (two steps that nearly
    cancel, a robot in another's old spot) and could match a changed view."""
    import fleetform.localize._resolve as resolve

    draws: list[set[int]] = []  # the reports of every search, in order (full and rescans)
    alive: list[object] = []  # every search's reports, held so that no id() is reused
    full: list[int] = []  # which of them were searches of the whole fleet
    calls: list[tuple[int, list[int]]] = []  # (full search used, draw of every rescan passed)
    real_reports, real_localize = resolve.simulate_reports, resolve.localize

    def reports(*args, **kw):
        out = real_reports(*args, **kw)
        if kw.get("robots") is None:
            full.append(len(draws))
        alive.append(out)
        draws.append({id(r) for r in out})
        return out

    def draw_of(report):
        return next(k for k, d in enumerate(draws) if id(report) in d)

    def localize_(reps, **kw):
        calls.append((draw_of(reps[0]), [draw_of(r) for r in kw.get("rescans") or []]))
        return real_localize(reps, **kw)

    monkeypatch.setattr(resolve, "simulate_reports", reports)
    monkeypatch.setattr(resolve, "localize", localize_)
    out = resolve.simulate_searches(
        random_fleet(1000, rng=13),
        position_noise=RHO,
        orientation_noise_deg=GAMMA,
        rng=10_013,
        draw="short",
        step_rounds=3,
        rescan_rounds=1,
    )
    assert len(full) >= 3 and out.steps  # the precondition: two steps aside at least
    for main, used in calls:
        before = max((f for f in full if f < main), default=main)  # the search before the step
        assert all(d >= before for d in used)


def test_rule_3_in_chunks_on_two_cores_settles_the_same_pairs(monkeypatch):
    """Rule 3 looks its triples up in chunks, on two cores for a large fleet: the pairs settled,
    the ambiguous detections and the candidates are those of one chunk on one core."""
    import sys
    import threading

    import fleetform.localize._sound as sound

    # a jittered lattice, every error at its bound: here rule 3 decides most of what is settled
    reports, _ = edge_reports(square_lattice(12, jitter=0.3), "edge", 303)
    X = np.vstack([r.neighbors for r in reports])
    owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
    args = (X, owner, len(reports), DEFAULT_NOISE, DEFAULT_SENSING_RANGE)
    whole = sound_pairs(*args, workers=1)
    starts: list[int] = []
    real = sound._rule3_chunk

    def chunk(c0):
        starts.append(c0)
        return real(c0)

    with monkeypatch.context() as m:
        m.setattr(sound, "_rule3", lambda *a, **k: np.ones(a[3].shape[0], dtype=bool))
        without = sound_pairs(*args, workers=1)
    assert whole.pairs.shape[0] > 5 * without.pairs.shape[0]  # the precondition: rule 3 matters
    monkeypatch.setattr(sound, "_TRIPLE_CHUNK", 997)
    monkeypatch.setattr(sound, "_rule3_chunk", chunk)
    split = sound_pairs(*args, workers=1)
    first_round = starts[1:].index(0) + 1 if 0 in starts[1:] else len(starts)
    assert first_round > 10  # the precondition: the first round took many chunks
    monkeypatch.setattr(sound, "_rule3_chunk", real)  # (a worker process needs it by name)
    assert sys.platform != "linux" or threading.active_count() == 1  # so the workers fork
    parallel = sound_pairs(*args, workers=2)
    for other in (split, parallel):
        assert np.array_equal(other.pairs, whole.pairs)
        assert np.array_equal(other.ambiguous, whole.ambiguous)
        assert np.array_equal(other.candidates, whole.candidates)


def _crowd(n, seed):
    """Everyone sees everyone (the 2D study's setting): every robot far more than rule 2 tests
    whole, and far more than it compares one by one."""
    p = random_fleet(n, rng=seed)
    reach = float(np.hypot(*np.ptp(p, axis=0))) + 1.0
    reports = simulate_reports(
        p,
        sensing_range=reach,
        position_noise=RHO,
        orientation_noise_deg=GAMMA,
        rng=seed,
        draw="edge",
    )
    return p, reports, neighbours_in_range(p, reach), reach


def test_a_crowd_where_everyone_sees_everyone_is_identified_rightly():
    """150 robots seeing 149 each (it took 14 GB and 70 s when rule 2 tested every neighbour,
    and 300 ran out of memory): nobody wrong, everyone identified."""
    from fleetform.localize import _sound

    p, reports, truth, reach = _crowd(150, 4)
    assert min(r.count for r in reports) > max(_sound._NEAR + 1, _sound._DENSE)
    from fleetform.localize import eq9_bound

    eps = eq9_bound(RHO, GAMMA, reach) * 1.05  # Eq. (9)'s check over the whole crowd's reach
    loc = localize(reports, identification="sound", sensing_range=reach, epsilon=eps)
    wrong, identified = _wrong_and_identified(loc, truth)
    assert wrong == 0 and identified == 150 * 149 and loc.ready


def test_the_tree_finds_what_comparing_every_detection_finds(monkeypatch):
    """Rule 2's look-up of a crowded robot's detections in a k-d tree keeps exactly the pairs
    and triples the one-by-one comparison keeps (a dense fleet: 20-50 seen by each robot)."""
    from fleetform.localize import _sound

    p = random_fleet(120, min_separation=0.8, max_nearest=1.2, rng=5)
    reports, _ = edge_reports(p, "edge", 6)
    X = np.vstack([r.neighbors for r in reports])
    owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
    assert max(r.count for r in reports) > 20

    def run(dense):
        monkeypatch.setattr(_sound, "_DENSE", dense)
        return sound_pairs(X, owner, len(reports), DEFAULT_NOISE, DEFAULT_SENSING_RANGE)

    one_by_one, tree = run(10_000), run(0)
    assert tree.counts == one_by_one.counts
    for name in ("pairs", "ambiguous", "candidates"):
        assert np.array_equal(getattr(tree, name), getattr(one_by_one, name))


def _die(chunk):
    import os

    os._exit(1)  # a worker killed, e.g. for memory


def test_a_worker_that_dies_raises_instead_of_hanging():
    import threading

    from fleetform.localize._sound import _map_chunks

    if threading.active_count() > 1:
        pytest.skip("chunks run in this process while other threads run")
    with pytest.raises(MemoryError, match="worker process"):
        _map_chunks(_die, [0, 1, 2], 2)


@pytest.mark.slow
def test_two_threads_identifying_at_once_get_what_each_gets_alone():
    """The chunk functions read their work from a module dictionary: two threads at once used
    to overwrite each other's (one lock now makes them take turns)."""
    import threading

    def inputs(seed):
        p = random_fleet(150, min_separation=0.8, max_nearest=1.2, rng=seed)
        reports, _ = edge_reports(p, "edge", seed + 1)
        X = np.vstack([r.neighbors for r in reports])
        owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
        return X, owner, len(reports)

    fleets = [inputs(s) for s in (11, 13)]  # (about a second each: they overlap throughout)
    alone = [sound_pairs(*f, DEFAULT_NOISE, DEFAULT_SENSING_RANGE) for f in fleets]
    together: list = [None] * len(fleets)

    def run(k):
        together[k] = sound_pairs(*fleets[k], DEFAULT_NOISE, DEFAULT_SENSING_RANGE)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(fleets))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    for a, t in zip(alone, together, strict=True):
        assert t is not None
        assert np.array_equal(a.pairs, t.pairs) and np.array_equal(a.candidates, t.candidates)
        assert np.array_equal(a.ambiguous, t.ambiguous)


@pytest.mark.parametrize("blocks", [False, True])
def test_the_first_cut_keeps_every_pair_the_tests_one_by_one_keep(monkeypatch, blocks):
    """The bit sets' first cut (rule 1's box, the fine cells one way) and the tests after it
    leave exactly the pairs that rule 1 and the cell tests, pair by pair over every pair of
    detections of two robots, leave: a superset, never a pair less. ``blocks``: bit sets so
    small that a cell of theirs is a block of the fine grid's cells."""
    from fleetform.localize import _sound

    if blocks:
        monkeypatch.setattr(_sound, "_BITS_BYTES", 4_000)
    p = random_fleet(90, min_separation=0.8, max_nearest=1.2, rng=9)  # 7-36 seen by each
    reports, _ = edge_reports(p, "short", 10)
    X = np.vstack([r.neighbors for r in reports])
    owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
    n, D = len(reports), X.shape[0]
    b = _sound._Bounds(DEFAULT_NOISE, DEFAULT_SENSING_RANGE)
    near = _sound._nearest(X, owner)
    cells = _sound._CellTest(X, owner, n, b)
    coarse = _sound._CoarseTest(X, owner, n, near, b)
    first = _sound._FirstCut(X, owner, cells, b)
    assert (first.k > 1) == blocks
    A, B = np.triu_indices(D, 1)  # every pair of detections, one by one
    keep = (owner[A] != owner[B]) & _sound._rule1(X[A], X[B], b)
    A, B = A[keep], B[keep]
    fine_one_way = cells.passes(A, B, X, near, owner, b)
    assert fine_one_way.sum() < 0.5 * A.shape[0]  # the precondition: the cells cut
    found = first.pairs(0, D, X, near, b)
    got = set(zip(found[0].tolist(), found[1].tolist(), strict=True))
    assert set(zip(A[fine_one_way].tolist(), B[fine_one_way].tolist(), strict=True)) <= got
    keep = coarse.passes(A, B, owner)
    A, B = A[keep], B[keep]
    keep = cells.passes(A, B, X, near, owner, b)
    A, B = A[keep], B[keep]
    keep = cells.passes(B, A, X, near, owner, b)
    cand_a, cand_b, counts = _sound._candidates(X, owner, n, near, b, workers=1)
    assert np.array_equal(cand_a, A[keep]) and np.array_equal(cand_b, B[keep])
    assert counts["fine cells"] == int(keep.sum()) > 0


@pytest.mark.parametrize("units", [1.0, 1000.0])
def test_bounds_and_units_at_the_extremes_keep_the_true_pairs_cheaply(units):
    """rho = R / 2 (no robot is surely seen: rule 2 needs nothing) divided by zero in the coarse
    test; a fleet in millimetres asked the first cut for 17 GB (its squares were 0.15 of any
    unit). Both keep every true pair, without a warning, in a few seconds."""
    import warnings

    p = random_fleet(60, rng=5) * units
    reach = DEFAULT_SENSING_RANGE * units
    rho = reach / 2 if units == 1.0 else RHO * units
    reports = simulate_reports(
        p, sensing_range=reach, position_noise=rho, orientation_noise_deg=GAMMA, rng=2, draw="edge"
    )
    X = np.vstack([r.neighbors for r in reports])
    owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        found = sound_pairs(X, owner, len(reports), NoiseBounds(rho, GAMMA), reach, workers=1)
    truth = neighbours_in_range(p, reach)
    start = np.concatenate([[0], np.cumsum([r.count for r in reports])])
    true_pairs = {
        (start[i] + slot, start[k] + list(truth[k]).index(i))
        for i, seen in enumerate(truth)
        for slot, k in enumerate(seen)
        if i < k
    }
    assert true_pairs <= set(map(tuple, found.candidates.tolist()))


def test_one_far_measurement_does_not_widen_every_box():
    """A Report built in Python is not held to the range: one detection 1e8 m away made the first
    cut's squares 100 m wide, and every box then held every detection (x 30 the pairs)."""
    p = random_fleet(300, rng=6)
    reports, _ = edge_reports(p, "edge", 7)
    X = np.vstack([r.neighbors for r in reports])
    owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
    args = (len(reports), DEFAULT_NOISE, DEFAULT_SENSING_RANGE)
    plain = sound_pairs(X, owner, *args, workers=1)
    far = X.copy()
    far[0] = [1e8, 0.0]
    with_far = sound_pairs(far, owner, *args, workers=1)
    assert with_far.counts["first cut"] <= plain.counts["first cut"] * 1.01


@pytest.mark.parametrize("fault", ["stranger", "compass off", "missed sighting"])
def test_one_report_beyond_the_model_stays_where_it_is(fault):
    """One robot's fault (a detection of a NAO not in the fleet, its compass 10 degrees off, a
    robot in range its camera missed) left 1-5 % of a 300-robot fleet identified: its detections
    had no candidate left, rule 3 removed the true pairs of every robot that saw it, and theirs
    had none in turn, round after round. A detection with no candidate is of no fleet robot
    under the bounds, and rule 3's test of it is no condition; the rest of the fleet is
    identified, the faulty robot among those that must search again. (Beyond the bounds
    nothing is vouched for: this only asks that the damage stays near the fault.)"""
    from fleetform.geometry import turn
    from fleetform.localize import Report

    p = random_fleet(300, rng=7)
    reports = simulate_reports(p, position_noise=RHO, orientation_noise_deg=GAMMA, rng=7)
    seen = neighbours_in_range(p, DEFAULT_SENSING_RANGE)
    bad = 123
    mine = np.asarray(reports[bad].neighbors, dtype=float)
    if fault == "stranger":
        mine = np.vstack([mine, [[0.3, 2.9]]])  # (nobody of the fleet stands there)
    elif fault == "compass off":
        mine = turn(mine, math.radians(10.0))
    else:
        mine = mine[1:]
        seen[bad] = seen[bad][1:]
    reports[bad] = Report(id=bad, neighbors=mine)
    loc = localize(reports)
    got = [x for ids in loc.neighbor_ids for x in ids]
    assert sum(x >= 0 for x in got) / len(got) > 0.95  # it was 0.01-0.05
    # (a missed robot leaves the detections of it unsettled: their robots search again)
    must = set(map(int, loc.must_search))
    assert not loc.ready and 0 < len(must) < 60  # it was 287-298 of 300
    assert fault == "missed sighting" or bad in must
    # beyond the bounds nothing is vouched for, but a wrong identity (the compass case holds 2)
    # is only ever on a robot that must search again, in a fleet that is not ready
    wrong = {
        int(r)
        for r, ids in zip(loc.ids, loc.neighbor_ids, strict=True)
        for got, true in zip(ids, seen[int(r)], strict=False)
        if got >= 0 and got != true
    }
    assert wrong <= must, wrong - must


def test_a_lattice_nobody_can_tell_apart_is_said_to_be_one():
    """A 10 x 10 lattice with the paper's noise: every detection ambiguous, nobody identified,
    and the summary only said to search again (which measures the same geometry)."""
    from fleetform._cli.localize import summary_lines

    p = square_lattice(10, jitter=0.02, rng=1)
    reports = simulate_reports(p, position_noise=RHO, orientation_noise_deg=GAMMA, rng=2)
    loc = localize(reports)
    assert not loc.ready and not len(loc.pairs)
    lines = summary_lines(loc, len(reports))
    assert any(line.strip().startswith("nobody was identified: within the noise bounds every")
               for line in lines), lines  # fmt: skip
    # a fleet with a few ambiguous detections, not ready, is not told so
    p = random_fleet(100, rng=2)
    reports, _ = edge_reports(p, "long", 12)
    loc = localize(reports)
    assert loc.ambiguous and len(loc.pairs) and not loc.ready  # (what the case is)
    assert not any("nobody was identified" in s for s in summary_lines(loc, 100))
