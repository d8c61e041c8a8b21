import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fleetform.plan._verify as verify_module
from fleetform.plan import (
    close_pairs,
    crossing_pairs,
    min_clearance,
    verify_motion,
)
from fleetform.plan._verify import (
    SegmentIndex,
    _properly_cross,
    pair_min_distance,  # an internal, checked here
)


def _brute_crossings(a, b):
    n = len(a)
    i, j = np.triu_indices(n, 1)
    hit = _properly_cross(a[i], b[i], a[j], b[j], 1e-12)
    return {(int(x), int(y)) for x, y in zip(i[hit], j[hit], strict=True)}


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("n", [10, 200])
def test_grid_crossings_equal_all_pairs(seed, n):
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 30, (n, 2))
    b = a + rng.normal(scale=4.0, size=(n, 2))
    b[::7] = a[::7]  # some members stand still
    got = {tuple(map(int, r)) for r in crossing_pairs(a, b)}
    assert got == _brute_crossings(a, b)


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 120),
    kind=st.sampled_from(["uniform", "lattice", "bundle", "scale"]),
    cell=st.one_of(st.none(), st.floats(0.05, 20.0)),
)
def test_chord_search_finds_exactly_the_crossings(seed, n, kind, cell):
    # Lattice points put crossings on grid lines and corners, shared endpoints and collinear
    # overlaps; bundles are near-parallel long paths (the planner's case); scale spans 1e-4..1e5.
    rng = np.random.default_rng(seed)
    if kind == "lattice":
        a = rng.integers(0, 5, (n, 2)) * 0.5
        b = rng.integers(0, 5, (n, 2)) * 0.5
    elif kind == "bundle":
        a = rng.uniform(0, 40, (n, 2))
        b = a + np.array([30.0, 2.0]) + rng.normal(0, 0.4, (n, 2))
    else:
        s = 10 ** rng.uniform(-4, 5) if kind == "scale" else 10.0
        a = rng.uniform(0, s, (n, 2))
        b = rng.uniform(0, s, (n, 2))
    span = float(np.ptp(np.concatenate([a, b]), axis=0).max())
    i, j = np.triu_indices(n, 1)
    hit = _properly_cross(a[i], b[i], a[j], b[j], 1e-12 * max(span, 1.0) ** 2)
    expect = {(int(x), int(y)) for x, y in zip(i[hit], j[hit], strict=True)}
    assert {tuple(map(int, r)) for r in SegmentIndex(a, b, cell=cell).crossings()} == expect


def test_collinear_overlap_and_shared_endpoint_do_not_count():
    a = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    b = np.array([[2.0, 0.0], [3.0, 0.0], [2.0, 1.0], [2.0, 1.0]])
    assert len(crossing_pairs(a, b)) == 0
    x = np.array([[0.0, 0.0], [0.0, 2.0]])
    y = np.array([[2.0, 2.0], [2.0, 0.0]])
    assert crossing_pairs(x, y).tolist() == [[0, 1]]


@pytest.mark.parametrize("direct", [True, False])
def test_segment_index_updates_find_new_crossings(direct, monkeypatch):
    # A few changed segments are tested against all directly; forcing 0 takes the chord search.
    if not direct:
        monkeypatch.setattr(verify_module, "_DIRECT_PAIRS", 0)
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 50, (300, 2))
    b = a + rng.normal(scale=2.0, size=(300, 2))
    idx = SegmentIndex(a, b)
    new_b = b.copy()
    changed = np.arange(0, 300, 10)
    new_b[changed] = rng.uniform(0, 50, (changed.size, 2))
    idx.update(changed, new_b)
    expect = {p for p in _brute_crossings(a, new_b) if p[0] in changed or p[1] in changed}
    assert {tuple(map(int, r)) for r in idx.crossings(changed)} == expect
    assert {tuple(map(int, r)) for r in idx.crossings()} == _brute_crossings(a, new_b)


def _sampled_min(starts, goals, t0, t1, steps=4001):
    t_end = t1.max()
    ts = np.linspace(0, t_end, steps)
    best = math.inf
    for t in ts:
        u = np.clip(np.where(t1 > t0, (t - t0) / np.where(t1 > t0, t1 - t0, 1), 1), 0, 1)
        p = starts + u[:, None] * (goals - starts)
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        best = min(best, d.min())
    return best


@pytest.mark.parametrize("n", [8, 90])
@pytest.mark.parametrize("seed", range(3))
def test_min_clearance_is_exact_for_staggered_schedules(n, seed):
    rng = np.random.default_rng(seed)
    starts = rng.uniform(0, 3 * math.sqrt(n), (n, 2))
    goals = rng.uniform(0, 3 * math.sqrt(n), (n, 2))
    t0 = rng.uniform(0, 5, n)
    t1 = t0 + rng.uniform(1, 10, n)
    d, (i, j), _ = min_clearance(starts, goals, t0, t1)
    sampled = _sampled_min(starts, goals, t0, t1)
    assert d <= sampled + 1e-12
    # the reported pair and value agree with the closed form, and sampling cannot beat it by much
    dd, _ = pair_min_distance(starts, goals, t0, t1, np.array([i]), np.array([j]))
    assert dd[0] == pytest.approx(d)
    assert sampled - d < 0.05


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(65, 220),
    seed=st.integers(0, 2**31 - 1),
    staggered=st.booleans(),
)
def test_min_clearance_equals_all_pairs_with_speeds_over_many_octaves(n, seed, staggered):
    # Past 64 members the search slices time per speed class; path lengths here span e^-6 to
    # e^4 metres and a tenth of the members stand still, so every class and their nesting is used.
    rng = np.random.default_rng(seed)
    starts = rng.uniform(0, 3 * math.sqrt(n), (n, 2))
    heading = rng.normal(size=(n, 2))
    length = np.exp(rng.uniform(-6, 4, n)) * (rng.random(n) > 0.1)
    goals = starts + heading / np.linalg.norm(heading, axis=1)[:, None] * length[:, None]
    if staggered:
        t0 = rng.uniform(0, 5, n)
        t1 = t0 + rng.uniform(0.5, 10, n)
    else:
        t0, t1 = np.zeros(n), np.ones(n)
    d, (i, j), _ = min_clearance(starts, goals, t0, t1)
    a, b = np.triu_indices(n, 1)
    every, _ = pair_min_distance(starts, goals, t0, t1, a, b)
    assert d == pytest.approx(every.min(), rel=1e-12, abs=1e-12)
    dd, _ = pair_min_distance(starts, goals, t0, t1, np.array([i]), np.array([j]))
    assert dd[0] == pytest.approx(d, rel=1e-12, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(65, 200),
    seed=st.integers(0, 2**31 - 1),
    angle=st.floats(-3.0, 3.0),
    scale=st.floats(0.3, 3.0),
    wobble=st.floats(0.0, 1.0),
)
def test_min_clearance_equals_all_pairs_for_a_fleet_moving_as_one_flow(
    n, seed, angle, scale, wobble
):
    # A rotated, scaled, shifted fleet plus small own motions: the search runs in coordinates
    # that flow with it (when the flow stays far from singular), and must stay exact.
    rng = np.random.default_rng(seed)
    starts = rng.uniform(0, 1.5 * math.sqrt(n), (n, 2))
    c, s = math.cos(angle), math.sin(angle)
    goals = starts @ (scale * np.array([[c, s], [-s, c]])) + [30.0, -12.0]
    goals += rng.normal(scale=wobble, size=(n, 2))
    z = np.zeros(n)
    d, _, _ = min_clearance(starts, goals, z, z + 7.0)
    a, b = np.triu_indices(n, 1)
    every, _ = pair_min_distance(starts, goals, z, z + 7.0, a, b)
    assert d == pytest.approx(every.min(), rel=1e-12, abs=1e-12)


def test_head_on_pair_is_caught_mid_motion():
    starts = np.array([[0.0, 0.0], [10.0, 0.05]])
    goals = np.array([[10.0, 0.0], [0.0, 0.05]])
    clearance, crossings = verify_motion(starts, goals, np.zeros(2), np.full(2, 10.0))
    assert clearance == pytest.approx(0.05)
    assert crossings == 0  # parallel, they never cross, yet they collide


def test_obstacles_count_as_standing_discs():
    starts = np.array([[0.0, 0.0]])
    goals = np.array([[10.0, 0.0]])
    clearance, _ = verify_motion(starts, goals, [0.0], [5.0], obstacles=np.array([[5.0, 0.3]]))
    assert clearance == pytest.approx(0.3)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 220),
    seed=st.integers(0, 2**31 - 1),
    reach=st.floats(0.05, 3.0),
    flow=st.booleans(),
)
def test_close_pairs_are_exactly_the_pairs_closer_than_reach(n, seed, reach, flow):
    # Synchronized motion, path lengths over many octaves, or one rotating, scaling flow with
    # small own motions: every pair that comes closer than `reach` is listed, and no other.
    rng = np.random.default_rng(seed)
    starts = rng.uniform(0, 1.5 * math.sqrt(n), (n, 2))
    if flow:
        c, s = math.cos(1.1), math.sin(1.1)
        goals = starts @ (1.7 * np.array([[c, s], [-s, c]])) + [30.0, -12.0]
        goals += rng.normal(scale=0.3, size=(n, 2))
    else:
        heading = rng.normal(size=(n, 2))
        length = np.exp(rng.uniform(-6, 4, n)) * (rng.random(n) > 0.1)
        goals = starts + heading / np.linalg.norm(heading, axis=1)[:, None] * length[:, None]
    found = close_pairs(starts, goals, reach)
    a, b = np.triu_indices(n, 1)
    z = np.zeros(n)
    every, _ = pair_min_distance(starts, goals, z, z + 1.0, a, b)
    expected = np.column_stack([a, b])[every < reach]
    assert found.tolist() == expected.tolist()


def test_close_pairs_of_a_fleet_standing_still_are_its_near_pairs():
    starts = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]] + [[10.0 + i, 0.0] for i in range(70)])
    assert close_pairs(starts, starts, 0.5).tolist() == [[0, 1]]


@pytest.mark.parametrize("seed", range(4))
def test_close_pairs_in_two_threads_find_the_same_pairs(seed, monkeypatch):
    # Large fleets search the two halves of the time slices side by side; forced here on 300
    # members whose long paths need more than one slice of the slowest class.
    rng = np.random.default_rng(seed)
    n = 300
    starts = rng.uniform(0, 25, (n, 2))
    heading = rng.normal(size=(n, 2))
    length = np.exp(rng.uniform(-4, 5, n))
    goals = starts + heading / np.linalg.norm(heading, axis=1)[:, None] * length[:, None]
    z = np.zeros(n)
    slices = verify_module._Slices(starts, goals, z, z + 1.0, True, [0.3])
    assert len(slices.halves()) == 2
    alone = close_pairs(starts, goals, 0.3)
    monkeypatch.setattr(verify_module, "THREADS_MIN", 0)
    assert close_pairs(starts, goals, 0.3).tolist() == alone.tolist()
    a, b = np.triu_indices(n, 1)
    every, _ = pair_min_distance(starts, goals, z, z + 1.0, a, b)
    assert alone.tolist() == np.column_stack([a, b])[every < 0.3].tolist()
