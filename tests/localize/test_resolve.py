"""localize: settling ambiguous identifications by searching again (issue 3, beyond the paper)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetform.errors import InputError
from fleetform.localize import (
    DEFAULT_SENSING_RANGE,
    Report,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
    simulate_searches,
    step_aside,
)
from fleetform.localize._feasible import ExtraScans, NoiseBounds, possible
from fleetform.profile import PROFILES

PAPER_NOISE = {"position_noise": 0.2, "orientation_noise_deg": 1.0}


def _never_wrong(loc, p_world) -> bool:
    return all(
        k in (-1, t)
        for got, truth in zip(loc.neighbor_ids, neighbours_in_range(p_world), strict=True)
        for k, t in zip(got, truth, strict=True)
    )


def _all_right(loc, p_world) -> bool:
    return loc.ready and [list(g) for g in loc.neighbor_ids] == neighbours_in_range(p_world)


def test_further_measurements_rule_out_what_one_could_not():
    # Robot 0 sees 1 at (2, 0) and robot 1 sees 0 at (-2.35, 0): the offset p_1 - p_0 = (x, 0)
    # needs x in [2.15, 2.2] (0.2 m discs). Robot 1 searching again sees 0 at (-1.95, 0): x in
    # [1.75, 2.15] as well, so x = 2.15 still fits. Robot 0 searching again sees 1 at (1.7, 0):
    # x <= 1.9, so no offset fits every measurement any more.
    X = np.array([[2.0, 0.0], [-2.35, 0.0]])
    owner = np.array([0, 1])
    pairs = np.array([[0, 1]])
    bounds = NoiseBounds(0.2, 0.0)
    assert possible(X, owner, 2, pairs, bounds, None)
    two = ExtraScans(det=np.array([1]), Y=np.array([[-1.95, 0.0]]), view=np.array([0]))
    assert possible(X, owner, 2, pairs, bounds, None, two)
    three = ExtraScans(
        det=np.array([1, 0]), Y=np.array([[-1.95, 0.0], [1.7, 0.0]]), view=np.array([0, 1])
    )
    assert not possible(X, owner, 2, pairs, bounds, None, three)
    # A measurement of a detection that is in no pair adds nothing.
    stray = ExtraScans(det=np.array([1]), Y=np.array([[-9.0, 0.0]]), view=np.array([0]))
    assert possible(X, owner, 2, np.zeros((0, 2), dtype=np.int64), bounds, None, stray)


@settings(max_examples=15, deadline=None)
@given(n=st.integers(2, 10), seed=st.integers(0, 10_000), searches=st.integers(1, 3))
def test_searching_again_never_makes_an_identity_wrong(n, seed, searches):
    p_world = random_fleet(n, rng=seed)
    reps = simulate_reports(p_world, rng=seed + 1, **PAPER_NOISE)
    again = []
    for k in range(searches):
        again += simulate_reports(p_world, rng=[seed, k], robots=list(range(n)), **PAPER_NOISE)
    loc = localize(reps, rescans=again)
    assert loc.rescans_used == n * searches - sum(r.count == 0 for r in again)
    assert loc.rescans_unmatched == ()
    assert _never_wrong(loc, p_world)


def test_searching_again_settles_a_benchmark_ambiguity():
    # 15-robot benchmark fleet 252: leaves 9 and 13 fit both ways after the first search; the
    # robots involved search again twice and the wrong identification is ruled out.
    p_world = random_fleet(15, rng=252)
    reps = simulate_reports(p_world, rng=10_252, **PAPER_NOISE)
    first = localize(reps)
    assert first.ambiguous and not first.ready
    assert set(first.must_search) == {i for i, _ in first.ambiguous}
    out = simulate_searches(p_world, rng=10_252, **PAPER_NOISE)
    assert out.rescans > 0 and not out.steps
    assert _all_right(out.localization, out.positions)


def test_a_step_aside_settles_what_searches_from_the_same_spot_cannot():
    # 15-robot benchmark fleet 29: leaves 9 (seen by 8) and 13 (seen by 10) sit at offsets only
    # 0.09 m apart; searches from the same spot leave it ambiguous, so a robot with an
    # ambiguous detection steps aside: 8, the one that sees the most.
    p_world = random_fleet(15, rng=29)
    out = simulate_searches(p_world, rng=10_029, **PAPER_NOISE)
    assert [r for r, _ in out.steps] == [8]
    assert np.isclose(np.hypot(*out.steps[0][1]), 1.3)
    assert np.allclose(np.delete(out.positions, 8, axis=0), np.delete(p_world, 8, axis=0))
    assert _all_right(out.localization, out.positions)
    # The step keeps robot 8 clear of everyone and in sight of a neighbour.
    d = np.delete(np.hypot(*(out.positions - out.positions[8]).T), 8)
    assert d.min() >= 1.0 - 0.2
    assert d.min() <= DEFAULT_SENSING_RANGE - 0.5


def _row(n: int, spacing: float, rng: int) -> np.ndarray:
    g = np.random.default_rng(rng)
    return np.c_[np.arange(n) * spacing, np.zeros(n)] + g.uniform(-0.02, 0.02, (n, 2))


@pytest.mark.parametrize("n", [5, 6, 7])
def test_a_row_of_evenly_spaced_robots_is_settled_by_steps_across_it(n):
    # Every inner robot of an evenly spaced row has a twin (its neighbours seen along the same
    # two vectors), which no search from the same spot can break. An end robot stepping out
    # along the row (the one that sees the fewest) settled only itself: rows of 5 or more stayed
    # ambiguous. Inner robots step across the row, each unlike the steps before. The loop is the
    # mission's (NAO profile: steps of half d_e, 0.5 m clear, 0.2 m inside the range).
    nao = PROFILES["nao"]
    p_world = _row(n, 0.8, rng=n)  # each robot sees its two neighbours only
    kw = {"sensing_range": nao.sensing_range, "position_noise": nao.position_noise}
    taken: list[np.ndarray] = []
    movers = []
    for k in range(4):
        reps = simulate_reports(
            p_world, orientation_noise_deg=nao.orientation_noise_deg, rng=[n, k], **kw
        )
        loc = localize(reps, **nao.localize_kwargs())
        if loc.ready or len(taken) == 3:
            break
        robot, vec = step_aside(
            loc,
            reps,
            step=0.4,
            clearance=0.5,
            sensing_range=nao.sensing_range,
            margin=0.2,
            taken=taken,
        )
        p_world[robot] += vec
        taken.append(vec)
        movers.append(robot)
    assert loc.ready
    assert [list(g) for g in loc.neighbor_ids] == neighbours_in_range(p_world, nao.sensing_range)
    assert 1 <= len(taken) <= 3
    assert all(0 < r < n - 1 for r in movers)  # inner robots
    assert all(abs(v[1]) > abs(v[0]) for v in taken)  # across the row
    for a in range(len(taken)):
        for b in range(a):
            assert np.hypot(*(taken[a] - taken[b])) > 0.2  # each unlike the steps before


def test_a_step_aside_keeps_clear_of_a_robot_the_map_places_and_the_mover_does_not_see():
    # A camera misses robots in range (one behind another, one nearer than 0.4 m): the step,
    # planned from the mover's own detections, could head at one. Given the map's positions,
    # it keeps clear of every robot placed there.
    p_world = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 3.0], [6.0, 3.0], [3.0, 0.0]])
    reps = simulate_reports(p_world)
    loc = localize(reps)
    robot, vec = step_aside(loc, reps)
    where = p_world - p_world[0]
    other = next(k for k in range(5) if k != robot)
    where[other] = where[robot] + vec  # someone unseen stands where it would have stepped
    robot2, vec2 = step_aside(loc, reps, where=where)
    assert robot2 == robot and not np.allclose(vec2, vec)
    assert np.hypot(*(where[robot] + vec2 - where[other])) >= 1.0
    # unknown positions (NaN: another piece of the map) constrain nothing
    assert np.allclose(step_aside(loc, reps, where=np.full((5, 2), np.nan))[1], vec)


def test_step_aside_is_none_without_ambiguity():
    p_world = random_fleet(10, rng=3)
    reps = simulate_reports(p_world, rng=4, **PAPER_NOISE)
    loc = localize(reps)
    assert step_aside(loc, reps) is None
    out = simulate_searches(p_world, rng=4, **PAPER_NOISE)
    assert out.rescans == 0 and not out.steps
    assert out.localization.neighbor_ids == loc.neighbor_ids
    # A sequence of ints is a seed too: different seeds, different noise.
    a = simulate_searches(p_world, rng=[1, 2], **PAPER_NOISE).reports[0].neighbors
    b = simulate_searches(p_world, rng=[7, 9], **PAPER_NOISE).reports[0].neighbors
    assert not np.allclose(a, b)


def test_the_order_of_rescans_and_of_their_neighbours_does_not_matter():
    # The ambiguous fleet 252 with two rescans by each robot that must search again: shuffled
    # rescans, shuffled neighbours inside them and reversed reports give the same result.
    p_world = random_fleet(15, rng=252)
    reps = simulate_reports(p_world, rng=10_252, **PAPER_NOISE)
    must = list(localize(reps).must_search)
    again = []
    for k in (1, 2):
        again += simulate_reports(p_world, rng=[252, k], robots=must, **PAPER_NOISE)
    a = localize(reps, rescans=again)
    assert a.ready and a.rescans_used == len(again)
    gen = np.random.default_rng(0)
    shuffled = [
        Report(id=r.id, neighbors=r.neighbors[gen.permutation(r.count)])
        for r in (again[i] for i in gen.permutation(len(again)))
    ]
    b = localize(reps[::-1], rescans=shuffled)
    assert b.ready and a.common_frame_robot == b.common_frame_robot
    assert np.allclose(a.positions, b.positions, atol=1e-9)
    # Rows follow the ids, neighbours each report's own order (the same reports).
    assert a.neighbor_ids == b.neighbor_ids


def test_bad_rescans():
    reps = [Report(id=0, neighbors=[[2.0, 0.0]]), Report(id=1, neighbors=[[-2.0, 0.0]])]
    with pytest.raises(InputError, match="robot 5 has no report"):
        localize(reps, rescans=[Report(id=5, neighbors=[[1.0, 0.0]])])
    with pytest.raises(InputError, match="rescans\\[0\\].*must be finite"):
        localize(reps, rescans=[Report(id=0, neighbors=[[np.nan, 0.0]])])
    with pytest.raises(InputError, match="rescans\\[1\\]"):
        localize(reps, rescans=[{"id": 0, "count": 1, "neighbors": [[2, 0]]}, {"id": 1}])
    # Another number of detections, or one too far from the report's: left out, and said so.
    loc = localize(
        reps,
        rescans=[
            Report(id=0, neighbors=[[2.0, 0.0], [0.0, 2.0]]),
            Report(id=1, neighbors=[[-1.0, 0.0]]),
            Report(id=1, neighbors=[[-2.1, 0.0]]),
        ],
    )
    assert loc.rescans_used == 1 and loc.rescans_unmatched == (0, 1)
    assert loc.ready
    with pytest.raises(InputError, match="step"):
        step_aside(loc, reps, step=0.0)


def test_positions_of_a_connected_but_ambiguous_fleet_say_why():
    import dataclasses

    from fleetform.errors import DisconnectedFleetError

    p_world = random_fleet(6, rng=3)
    loc = localize(simulate_reports(p_world, rng=4, **PAPER_NOISE))
    odd = dataclasses.replace(loc, ambiguous=((2, 0),), must_search=(2, 4))
    assert len(odd.components) == 1 and not odd.ready
    with pytest.raises(DisconnectedFleetError, match="fit two identifications.*robots 2, 4"):
        _ = odd.positions
