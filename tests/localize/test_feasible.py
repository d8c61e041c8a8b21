"""localize: ruling identifications out with the noise model (``_feasible``, issue 3)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetform.localize import (
    DEFAULT_SENSING_RANGE,
    NoiseBounds,
    Report,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
)
from fleetform.localize._feasible import possible, required_noise

PAPER_NOISE = {"position_noise": 0.2, "orientation_noise_deg": 1.0}


def _stack(reports):
    owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
    X = np.concatenate([r.neighbors for r in reports]).reshape(-1, 2)
    return X, owner


def _true_pairs(p_world, reports):
    """Detection index pairs of the true identification (neighbours are listed by id)."""
    n = p_world.shape[0]
    X, owner = _stack(reports)
    det_id = np.zeros(X.shape[0], dtype=np.int64)
    starts = np.searchsorted(owner, np.arange(n + 1))
    for i, seen in enumerate(neighbours_in_range(p_world)):
        det_id[starts[i] : starts[i + 1]] = seen
    where = {(int(owner[a]), int(det_id[a])): a for a in range(X.shape[0])}
    pairs = sorted((a, where[(k, i)]) for (i, k), a in where.items() if where[(k, i)] > a)
    return X, owner, np.array(pairs, dtype=np.int64).reshape(-1, 2)


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(2, 12),
    seed=st.integers(0, 10_000),
    radius=st.sampled_from([0.0, 0.1, 0.2]),
    compass=st.sampled_from([0.0, 0.5, 1.0]),
)
def test_the_truth_is_never_ruled_out(n, seed, radius, compass):
    # Reports drawn within the bounds: the true identification must stay possible (a False from
    # ``possible`` is meant as a proof), and the noise it needs is within the bound.
    p_world = random_fleet(n, rng=seed)
    reps = simulate_reports(
        p_world, position_noise=radius, orientation_noise_deg=compass, rng=seed + 1
    )
    X, owner, pairs = _true_pairs(p_world, reps)
    bounds = NoiseBounds(position_noise=radius, orientation_noise_deg=compass)
    assert possible(X, owner, n, pairs, bounds, DEFAULT_SENSING_RANGE)
    assert required_noise(X, owner, n, pairs, compass, DEFAULT_SENSING_RANGE) <= radius + 1e-6


def test_measurements_that_disagree_are_ruled_out():
    # Robot 0 sees 1 at (2, 0); robot 1 sees 0 at (-2.5, 0): 0.5 m apart, so each is off by
    # 0.25 m at least (0.1 m of compass error at this range cannot make up for it).
    X = np.array([[2.0, 0.0], [-2.5, 0.0]])
    owner = np.array([0, 1])
    pairs = np.array([[0, 1]])
    assert not possible(X, owner, 2, pairs, NoiseBounds(0.2, 1.0), None)
    assert possible(X, owner, 2, pairs, NoiseBounds(0.26, 0.0), None)
    assert abs(required_noise(X, owner, 2, pairs, 0.0) - 0.25) < 0.25 * 0.01
    # Turned by 20 degrees: only a compass error explains it.
    t = np.radians(20.0)
    X2 = np.array([[2.0, 0.0], [-2.0 * np.cos(t), -2.0 * np.sin(t)]])
    assert not possible(X2, owner, 2, pairs, NoiseBounds(0.2, 1.0), None)
    assert possible(X2, owner, 2, pairs, NoiseBounds(0.0, 20.0), None)


def test_a_pair_nobody_identified_inside_the_range_is_ruled_out():
    # A line 0 - 1 - 2 with 2.0 m steps: 0 and 2 are 4.0 m apart and saw nothing of each other.
    # With a range of 3.625 m that is possible; with a range of 4.5 m they would have.
    p_world = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    reps = simulate_reports(p_world, sensing_range=3.0)
    X, owner = _stack(reps)
    pairs = np.array([[0, 1], [2, 3]])  # 0-1 and 1-2
    sharp = NoiseBounds(0.2, 1.0)
    assert possible(X, owner, 3, pairs, sharp, 3.625)
    assert not possible(X, owner, 3, pairs, sharp, 4.5)
    assert possible(X, owner, 3, pairs, NoiseBounds(0.2, 1.0, sharp_range=False), 4.5)
    # An identified pair farther apart than the range is ruled out too.
    assert not possible(X, owner, 3, pairs, sharp, 1.5)


def test_benchmark_fleet_resolved_by_what_robots_did_not_see():
    # 10-robot benchmark fleet 709: leaves 5 (seen by 3) and 6 (seen by 2) sit at offsets 0.27 m
    # apart, so both identifications meet Eq. (9) everywhere and fit every measurement within
    # the noise. But swapped, robot 5 would stand 3.41 m from robot 0, inside its 3.625 m range,
    # and robot 0 did not see it: no fleet within the noise bounds gives these reports that way.
    p_world = random_fleet(10, rng=709)
    reps = simulate_reports(p_world, rng=10_709, **PAPER_NOISE)
    loc = localize(reps)
    assert loc.ready and not loc.ambiguous and not loc.unidentified
    assert [list(got) for got in loc.neighbor_ids] == neighbours_in_range(p_world)
    # Without the noise model, the older rule leaves the two leaves unidentified.
    old = localize(reps, noise=None)
    assert set(old.ambiguous) == {(2, 3), (3, 1), (5, 0), (6, 0)}
    # The leaves and the robots that saw them must search again.
    assert not old.ready and set(old.must_search) == {2, 3, 5, 6}


def test_a_real_ambiguity_is_not_guessed():
    # 8-robot benchmark fleet 977: leaves 6 and 7 can be swapped between robots 2 and 5, and
    # both identifications are possible within the noise bounds (a non-convex solver finds
    # fleets and compass errors for each). The smaller least-squares residual would pick the
    # wrong one here (0.064 vs 0.073 m^2): both are left unidentified.
    p_world = random_fleet(8, rng=977)
    loc = localize(simulate_reports(p_world, rng=10_977, **PAPER_NOISE))
    assert set(loc.ambiguous) == {(2, 1), (5, 1), (6, 0), (7, 0)}
    assert set(loc.unidentified) == set(loc.ambiguous)
    assert not loc.ready and set(loc.must_search) == {2, 5, 6, 7}
    for got, truth in zip(loc.neighbor_ids, neighbours_in_range(p_world), strict=True):
        assert all(k in (-1, t) for k, t in zip(got, truth, strict=True))


def test_noise_bounds_in_localize_do_not_change_clear_fleets():
    p_world = random_fleet(12, rng=3)
    reps = simulate_reports(p_world, rng=4, **PAPER_NOISE)
    a = localize(reps)
    b = localize(reps, noise=None)
    assert a.neighbor_ids == b.neighbor_ids and np.array_equal(a.pairs, b.pairs)
    single = localize([Report(id=0, neighbors=np.zeros((0, 2)))], noise=NoiseBounds())
    assert single.ready


@settings(max_examples=20, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 10_000), searches=st.integers(1, 3))
def test_the_truth_stays_possible_with_further_searches(n, seed, searches):
    # Every robot searches again (each search with its own compass error): the true
    # identification must stay possible with every measurement held to the bounds.
    from fleetform.localize._feasible import ExtraScans

    p_world = random_fleet(n, rng=seed)
    reps = simulate_reports(p_world, rng=seed + 1, **PAPER_NOISE)
    X, owner, pairs = _true_pairs(p_world, reps)
    det, ys, views = [], [], []
    for k in range(searches):
        again = simulate_reports(p_world, rng=[seed, k], **PAPER_NOISE)
        Y, _ = _stack(again)  # neighbours listed by id: the same rows as X
        det.append(np.arange(X.shape[0]))
        ys.append(Y)
        views.append(k * n + owner)
    extra = ExtraScans(det=np.concatenate(det), Y=np.concatenate(ys), view=np.concatenate(views))
    assert possible(X, owner, n, pairs, NoiseBounds(0.2, 1.0), DEFAULT_SENSING_RANGE, extra)


def test_every_search_has_its_own_compass_error():
    # Robot 0 sees robot 1 turned by -0.9 degrees in its first search and by +0.9 in its second
    # (no position error at all): possible within +-1 degree only with one compass error per
    # search; with +-0.5 degrees it is not.
    from fleetform.localize._feasible import ExtraScans

    def turned(deg):
        t = np.radians(deg)
        return [2.0 * np.cos(t), 2.0 * np.sin(t)]

    X = np.array([turned(-0.9), [-2.0, 0.0]])
    owner = np.array([0, 1])
    pairs = np.array([[0, 1]])
    extra = ExtraScans(det=np.array([0]), Y=np.array([turned(0.9)]), view=np.array([0]))
    assert possible(X, owner, 2, pairs, NoiseBounds(0.0, 1.0), None, extra)
    assert not possible(X, owner, 2, pairs, NoiseBounds(0.0, 0.5), None, extra)
    assert possible(X, owner, 2, pairs, NoiseBounds(0.0, 0.5), None)
