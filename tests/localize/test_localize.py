"""localize: observations -> fixed frame, reports, neighbour-check, common frame (issue 3)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.errors import DisconnectedFleetError, InputError
from fleetform.geometry import jittered_fleet
from fleetform.localize import (
    DEFAULT_SENSING_RANGE,
    NoiseBounds,
    Report,
    fixed_from_observation,
    fixed_from_observations,
    localize,
    neighbours_in_range,
    paper_check,
    parse_reports,
    random_fleet,
    report_from_observations,
    reports_to_json,
    simulate_observations,
    simulate_reports,
)
from fleetform.localize._check import paper_check_loops  # an internal, checked here
from fleetform.types import Observation

PAPER_NOISE = {"position_noise": 0.2, "orientation_noise_deg": 1.0}


def truth_ids(p_world: np.ndarray, i: int) -> list[int]:
    return neighbours_in_range(p_world, DEFAULT_SENSING_RANGE)[i]


def test_angle_model_and_rotation():
    # Straight ahead of a north-facing robot is north; head yaw +90 (left) is west.
    assert_allclose(fixed_from_observations([2.0], [0.0], [0.0]), [[0.0, 2.0]], atol=1e-12)
    assert_allclose(fixed_from_observations([2.0], [90.0], [0.0]), [[-2.0, 0.0]], atol=1e-12)
    # A robot turned 90 deg left (facing west) sees straight ahead to the west, Eq. (8).
    assert_allclose(fixed_from_observations([1.0], [0.0], [90.0]), [[-1.0, 0.0]], atol=1e-12)
    # Facing south (180), the robot's right (head yaw -90) is west.
    assert_allclose(fixed_from_observations([1.0], [-90.0], [180.0]), [[-1.0, 0.0]], atol=1e-12)
    p = fixed_from_observation(Observation(1.5, 30.0, 45.0))
    assert_allclose(p, 1.5 * np.array([-np.sin(np.radians(75)), np.cos(np.radians(75))]))


def test_observations_round_trip_to_reports():
    p_world = random_fleet(8, rng=4)
    obs = simulate_observations(p_world, rng=7, **PAPER_NOISE)
    reps = simulate_reports(p_world, rng=7, **PAPER_NOISE)
    for r in reps:
        assert_allclose(report_from_observations(r.id, obs[r.id]).neighbors, r.neighbors, atol=1e-9)


@pytest.mark.parametrize("n", [2, 3, 5, 10, 20, 50])
@pytest.mark.parametrize("noisy", [False, True])
@pytest.mark.parametrize("method", ["lsq", "chain"])
def test_round_trip(n, noisy, method):
    p_world = random_fleet(n, rng=n)
    reps = simulate_reports(p_world, rng=100 + n, **(PAPER_NOISE if noisy else {}))
    loc = localize(reps, method=method)
    assert loc.ready and not loc.unidentified and not loc.must_search
    assert loc.disagreements == 0
    for i, got in enumerate(loc.neighbor_ids):
        assert list(got) == truth_ids(p_world, i)
    ref = p_world - p_world[loc.common_frame_robot]
    err = np.hypot(*(loc.positions - ref).T)
    if not noisy:
        assert err.max() < 1e-9
        return
    # Within what the noise model allows, robot by robot (``_error_bounds``; for 20 and 50
    # robots the worst case passes 1 m, the bound this test had before). The bound counts the
    # pairs' measurements only: every detection was identified by the neighbour-check.
    assert all(by == "neighbor-check" for row in loc.identified_by for by in row)
    bound = _error_bounds(p_world, loc, method, **PAPER_NOISE)
    assert (err <= bound + 1e-9).all()
    assert (err[bound > 0] > 0).all()  # the noise was applied


@pytest.mark.parametrize("n", [10, 20, 50])
def test_least_squares_is_nearer_the_truth_than_the_chain(n):
    # The worst-case bounds above hold for both; what least squares buys is the typical error:
    # each position averages many paths' errors where the chain adds one path's. Over 5 draws
    # the least-squares median is below the chain's every time (0.24-0.51 of it when written).
    p_world = random_fleet(n, rng=n)
    for seed in range(5):
        reps = simulate_reports(p_world, rng=[n, seed], **PAPER_NOISE)
        median = {}
        for method in ("lsq", "chain"):
            loc = localize(reps, method=method)
            ref = p_world - p_world[loc.common_frame_robot]
            median[method] = np.median(np.hypot(*(loc.positions - ref).T))
        assert median["lsq"] < median["chain"], (n, seed, median)


def _error_bounds(
    p_world: np.ndarray,
    loc,
    method: str,
    position_noise: float,
    orientation_noise_deg: float,
) -> np.ndarray:
    """The most each localized position can be off, from the noise model alone.

    A measurement of v = p_k - p_i is off by at most b = rho + 2 |v| sin(gamma / 2) (its disc,
    then its observer's compass turning it). The chain (Eq. 10) adds one measurement per step of
    a breadth-first path, as many steps as the robot is hops away from the root: at most
    hops x max b. Least squares is linear in the measurements: p = C meas with C the grounded
    Laplacian's inverse times the incidence matrix's transpose, so robot i is off by at most
    sum_e |C_ie| b_e.
    """
    from scipy.sparse.csgraph import shortest_path

    ids = list(map(int, loc.ids))
    row = {r: k for k, r in enumerate(ids)}
    pairs = [(row[int(i)], row[int(k)]) for i, k in loc.pairs]
    p = p_world[ids]
    n = len(ids)
    edges = pairs + [(k, i) for i, k in pairs]  # both directions were measured
    length = np.array([np.hypot(*(p[k] - p[i])) for i, k in edges])
    b = position_noise + 2.0 * length * np.sin(np.radians(orientation_noise_deg) / 2.0)
    root = row[int(loc.common_frame_robot)]
    if method == "chain":
        adj = np.zeros((n, n))
        for i, k in pairs:
            adj[i, k] = adj[k, i] = 1.0
        hops = shortest_path(adj, unweighted=True, indices=root)
        return hops * b.max()
    A = np.zeros((len(edges), n))
    for e, (i, k) in enumerate(edges):
        A[e, k], A[e, i] = 1.0, -1.0
    keep = np.arange(n) != root
    C = np.zeros((n, len(edges)))
    C[keep] = np.linalg.solve((A.T @ A)[np.ix_(keep, keep)], A[:, keep].T)
    return np.abs(C) @ b


def test_identification_exact_at_paper_noise_over_seeds():
    for seed in range(40):
        n = 3 + seed % 13
        p_world = random_fleet(n, rng=seed)
        reps = simulate_reports(p_world, rng=seed + 1, **PAPER_NOISE)
        loc = localize(reps)
        for i, got in enumerate(loc.neighbor_ids):
            assert list(got) == truth_ids(p_world, i), seed


def test_common_frame_robot_most_neighbours_lowest_id():
    # A line 0 - 1 - 2: robot 1 has two neighbours.
    p_world = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    loc = localize(simulate_reports(p_world, sensing_range=2.5))
    assert loc.common_frame_robot == 1
    assert_allclose(loc.positions, p_world - p_world[1], atol=1e-12)
    # Two robots: tie, lowest id.
    loc2 = localize(simulate_reports(p_world[:2], sensing_range=2.5))
    assert loc2.common_frame_robot == 0


def test_invariance_to_order_of_reports_and_neighbours():
    p_world = random_fleet(15, rng=3)
    reps = simulate_reports(p_world, rng=5, **PAPER_NOISE)
    base = localize(reps)
    rng = np.random.default_rng(0)
    for _ in range(5):
        shuffled = []
        perms = {}
        for r in [reps[i] for i in rng.permutation(len(reps))]:
            perm = rng.permutation(r.count)
            perms[r.id] = perm
            shuffled.append(Report(id=r.id, neighbors=r.neighbors[perm]))
        loc = localize(shuffled)
        assert loc.common_frame_robot == base.common_frame_robot
        assert_allclose(loc.positions, base.positions, atol=1e-9)
        assert np.array_equal(loc.pairs, base.pairs)
        for i, rid in enumerate(loc.ids):
            assert list(loc.neighbor_ids[i]) == [base.neighbor_ids[i][j] for j in perms[int(rid)]]


def test_ids_need_not_be_contiguous():
    p_world = random_fleet(6, rng=2)
    reps = simulate_reports(p_world, rng=2, **PAPER_NOISE)
    renamed = [Report(id=10 * r.id + 7, neighbors=r.neighbors) for r in reps]
    loc = localize(renamed)
    assert list(loc.ids) == [10 * i + 7 for i in range(6)]
    for i, got in enumerate(loc.neighbor_ids):
        assert list(got) == [10 * j + 7 for j in truth_ids(p_world, i)]


@pytest.mark.parametrize("seed", range(12))
def test_paper_check_tree_equals_nested_loops(seed):
    p_world = random_fleet(4 + seed, rng=seed)
    reps = simulate_reports(p_world, rng=seed, **PAPER_NOISE)
    owner = np.repeat(np.arange(len(reps)), [r.count for r in reps])
    X = np.concatenate([r.neighbors for r in reps])
    for eps in (0.3, 0.6, 1.0):
        assert np.array_equal(paper_check(X, owner, eps), paper_check_loops(X, owner, eps))


def test_lsq_never_worse_than_chain_on_average():
    worse = 0
    ratios = []
    for seed in range(30):
        p_world = random_fleet(12, rng=seed)
        reps = simulate_reports(p_world, rng=seed + 50, **PAPER_NOISE)
        errs = {}
        for method in ("lsq", "chain"):
            loc = localize(reps, method=method)
            ref = p_world - p_world[loc.common_frame_robot]
            errs[method] = float(np.mean(np.hypot(*(loc.positions - ref).T)))
        ratios.append(errs["lsq"] / errs["chain"])
        worse += errs["lsq"] > errs["chain"]
    assert np.mean(ratios) < 0.8
    assert worse <= 3


def test_one_sided_detection_identified_from_prediction():
    p_world = random_fleet(10, rng=8)
    reps = simulate_reports(p_world, rng=9, **PAPER_NOISE)
    # Robot 0 does not report its first neighbour j; j's detection of 0 becomes one-sided.
    j = truth_ids(p_world, 0)[0]
    cut = [Report(id=0, neighbors=reps[0].neighbors[1:])] + list(reps[1:])
    loc = localize(cut)
    k = truth_ids(p_world, j).index(0)
    assert loc.neighbor_ids[j][k] == 0
    assert loc.identified_by[j][k] == "predicted"
    assert (j, k, 0) in loc.one_sided


def test_spurious_detection_left_unidentified():
    p_world = random_fleet(6, rng=1)
    reps = simulate_reports(p_world, rng=1)
    extra = np.vstack([reps[0].neighbors, [[0.05, -3.5]]])  # nobody is there
    loc = localize([Report(id=0, neighbors=extra)] + list(reps[1:]))
    assert (0, extra.shape[0] - 1) in loc.unidentified
    assert loc.neighbor_ids[0][-1] == -1
    assert loc.ready


def test_not_ready_lonely_robot_and_pieces():
    p_world = np.array([[0.0, 0.0], [2.0, 0.0], [20.0, 0.0], [30.0, 0.0], [31.0, 1.8]])
    loc = localize(simulate_reports(p_world))
    assert not loc.ready
    assert loc.components == ((0, 1), (3, 4), (2,))
    assert 2 in loc.must_search and set(loc.must_search) == {2, 3, 4}
    with pytest.raises(DisconnectedFleetError, match=r"robot\(s\) 2 have no identified") as ei:
        _ = loc.positions
    assert ei.value.components == [[0, 1], [3, 4], [2]]
    assert np.isnan(loc.partial_positions()[2]).all()


def test_a_large_fleets_pieces_are_summed_up_in_the_message_and_listed_in_the_error():
    # 120 robots in two groups far apart and 25 robots alone: the message names a piece's first
    # robots and its size, not every id (a 10,000-robot fleet's message was 50,000 characters)
    groups = [random_fleet(60, rng=0), random_fleet(60, rng=1) + [500.0, 0.0]]
    alone = np.column_stack([np.arange(25) * 50.0, np.full(25, -300.0)])
    loc = localize(simulate_reports(np.vstack([*groups, alone])))
    assert len(loc.components) == 27 and not loc.ready
    with pytest.raises(DisconnectedFleetError) as ei:
        _ = loc.positions
    message = str(ei.value)
    assert "{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, ... (60 in all)}" in message
    assert "... (7 more)" in message  # pieces beyond the first 20
    lonely = ", ".join(map(str, range(120, 145)))
    assert f"robot(s) {lonely} have no identified neighbour" in message  # 25 <= 40: all named
    assert len(message) < 1_000
    assert sorted(map(len, ei.value.components))[-2:] == [60, 60]
    # the error itself lists everyone outside the common frame's piece
    assert len(ei.value.must_search) == 85 and "... (85 in all) must search again" in message


def test_the_not_ready_text_is_the_errors_and_may_end_otherwise():
    """A mission with no search left ends the explanation with what became of the robots, not
    with a search that will not come."""
    loc = localize(simulate_reports(np.array([[0.0, 0.0], [1.0, 0.0], [50.0, 0.0]])))
    with pytest.raises(DisconnectedFleetError) as ei:
        _ = loc.positions
    assert loc.not_ready_text() == str(ei.value)
    assert str(ei.value).endswith("; robots 2 must search again")
    then = loc.not_ready_text(then="robot 2 was not localized")
    assert then == str(ei.value).replace("robots 2 must search again", "robot 2 was not localized")
    assert localize(simulate_reports(np.array([[0.0, 0.0], [1.0, 0.0]]))).not_ready_text() == ""


def test_single_robot_is_its_own_frame():
    loc = localize([Report(id=5, neighbors=np.zeros((0, 2)))])
    assert loc.ready and loc.common_frame_robot == 5
    assert_allclose(loc.positions, [[0.0, 0.0]])


def test_json_round_trip():
    reps = simulate_reports(random_fleet(5, rng=0), rng=0, **PAPER_NOISE)
    doc = reports_to_json(reps)
    assert doc[0].keys() == {"id", "count", "neighbors"}
    back = parse_reports(doc)
    for a, b in zip(reps, back, strict=True):
        assert a.id == b.id and a.count == b.count
        assert_allclose(a.neighbors, b.neighbors)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ([], "empty"),
        ({"id": 0}, "expected a JSON list"),
        ([{"id": 0, "count": 2, "neighbors": [[1.0, 0.0]]}], r"robot 0\): field 'count'"),
        ([{"id": 1, "count": 1, "neighbors": [[float("nan"), 0.0]]}], "robot 1.*finite"),
        ([{"id": 1, "count": 1, "neighbors": [[float("inf"), 0.0]]}], "robot 1.*neighbors.0"),
        ([{"id": 2, "count": 1, "neighbors": [[9.0, 0.0]]}], "robot 2.*beyond the sensing"),
        (
            [
                {"id": 3, "count": 0, "neighbors": []},
                {"id": 3, "count": 0, "neighbors": []},
            ],
            "robot id 3 appears twice",
        ),
        ([{"id": -1, "count": 0, "neighbors": []}], "field 'id'"),
        ([{"id": 0, "count": 1, "neighbors": [[1.0]]}], "robot 0.*neighbors"),
        ([{"id": 0, "count": 0}], "field 'neighbors'"),
        ([{"id": 0, "count": 0, "neighbors": [], "extra": 1}], "extra"),
        # the docs' British spelling: the typo is named, not a missing 'neighbors'
        (
            [{"id": 0, "count": 1, "neighbours": [[1.0, 0.0]]}],
            r"robot 0\): unknown field 'neighbours' \(did you mean 'neighbors'\?\)",
        ),
        (["nope"], r"reports\[0\]"),
        ([{"id": True, "count": 0, "neighbors": []}], "field 'id': must be a number, not bool"),
        ([{"id": 0, "count": 1, "neighbors": [["1.5", 0.0]]}], "neighbors.0.0': must be a number"),
    ],
)
def test_bad_reports(data, match):
    with pytest.raises(InputError, match=match):
        parse_reports(data)


def test_numpy_numbers_are_numbers():
    data = [
        {"id": np.int64(0), "count": np.int64(1), "neighbors": [[np.float32(1.5), np.int64(0)]]},
        {"id": 1, "count": 1, "neighbors": [[-1.5, 0.0]]},
    ]
    reps = parse_reports(data)
    assert reps[0].id == 0 and reps[0].neighbors.tolist() == [[1.5, 0.0]]


def test_sensing_range_configurable():
    data = [{"id": 0, "count": 1, "neighbors": [[1.4, 0.0]]}]
    parse_reports(data, sensing_range=1.45)
    parse_reports(data, sensing_range=1.3)  # within 10 %: a noisy measurement, not an absurd one
    with pytest.raises(InputError, match="beyond the sensing range 1.2"):
        parse_reports(data, sensing_range=1.2)
    parse_reports([{"id": 0, "count": 1, "neighbors": [[40.0, 0.0]]}], sensing_range=None)


def test_bad_localize_input():
    with pytest.raises(InputError, match="empty"):
        localize([])
    lonely = [Report(id=i, neighbors=np.zeros((0, 2))) for i in range(3)]
    with pytest.raises(InputError, match="nobody saw anybody"):
        localize(lonely)
    twice = [Report(id=1, neighbors=np.zeros((0, 2)))] * 2
    with pytest.raises(InputError, match="appears twice"):
        localize(twice)
    reps = simulate_reports(random_fleet(3, rng=0))
    with pytest.raises(InputError, match="epsilon"):
        localize(reps, epsilon=-1.0)
    with pytest.raises(InputError, match="method"):
        localize(reps, method="bfs")
    with pytest.raises(InputError, match="identification"):
        localize(reps, identification="magic")


def test_simulation_noise_is_within_the_disc_and_seeded():
    p_world = random_fleet(10, rng=0)
    a = simulate_reports(p_world, position_noise=0.2, rng=3)
    b = simulate_reports(p_world, position_noise=0.2, rng=3)
    exact = simulate_reports(p_world)
    for ra, rb, re in zip(a, b, exact, strict=True):
        assert_allclose(ra.neighbors, rb.neighbors)
        err = np.hypot(*(ra.neighbors - re.neighbors).T)
        assert (err <= 0.2 + 1e-12).all()
    all_err = np.concatenate(
        [np.hypot(*(ra.neighbors - re.neighbors).T) for ra, re in zip(a, exact, strict=True)]
    )
    # Uniform in a disc: P(r < R/sqrt(2)) = 1/2.
    assert 0.3 < np.mean(all_err < 0.2 / np.sqrt(2)) < 0.7


def test_random_fleet_spacing():
    p = random_fleet(40, rng=1)
    d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 1.5 - 1e-12
    assert d.min(axis=1).max() <= 3.0 + 1e-12


def test_ambiguous_parallel_pairs_are_left_unidentified():
    # Two far-apart pairs with the same relative position: 0-1 and 2-3 could be 0-3 and 2-1.
    p_world = np.array([[0.0, 0.0], [2.0, 0.0], [30.0, 0.0], [32.0, 0.0]])
    loc = localize(simulate_reports(p_world))
    assert loc.pairs.shape[0] == 0
    assert set(loc.unidentified) == {(0, 0), (1, 0), (2, 0), (3, 0)}
    assert not loc.ready and set(loc.must_search) == {0, 1, 2, 3}


@pytest.mark.parametrize("identification", ["auto", "search", "paper", "consistent"])
def test_every_identification_is_exact_without_noise(identification):
    p_world = random_fleet(30, rng=6)
    loc = localize(simulate_reports(p_world), identification=identification)
    assert loc.identification == ("search" if identification == "auto" else identification)
    for i, got in enumerate(loc.neighbor_ids):
        assert list(got) == truth_ids(p_world, i)


def test_auto_falls_back_to_consistent_when_the_paper_check_fails():
    # Seeds where Algorithm 2 alone pairs wrongly at the paper's noise: auto must not keep it.
    fell_back = 0
    for seed in range(15):
        p_world = random_fleet(15, rng=seed)
        reps = simulate_reports(p_world, rng=seed + 1, **PAPER_NOISE)
        paper = localize(reps, identification="paper")
        wrong = any(
            k not in (-1, t)
            for i, got in enumerate(paper.neighbor_ids)
            for k, t in zip(got, truth_ids(p_world, i), strict=True)
        )
        auto = localize(reps)
        if wrong:
            assert auto.identification != "paper"
            fell_back += 1
    assert fell_back > 0


def test_auto_uses_the_sound_identification_when_the_search_runs_out_on_a_lattice():
    # A jittered lattice of 39 robots (what plan --random draws): the map search runs out of
    # budget, and "consistent", auto's fallback, left it not ready with 125 disagreements and
    # wrong identities. The sound identification pairs every detection, rightly.
    p_world = jittered_fleet(39, rng=19)
    reps = simulate_reports(p_world, rng=19, **PAPER_NOISE)
    loc = localize(reps)
    assert loc.identification == "sound"
    assert loc.ready and _wrong_ids(loc, p_world) == 0
    assert not localize(reps, identification="consistent").ready


def _hexagon_hidden_across(seed: int | None = None) -> tuple[np.ndarray, list]:
    """Seven NAOs, one at the centre of a hexagon 0.45 m across (noise-free, or the NAO
    profile's noise drawn with ``seed``): each outer one sees every other but the one opposite
    (0.9 m away, behind the centre)."""
    import math

    from fleetform.localize import Report
    from fleetform.profile import PROFILES

    nao = PROFILES["nao"]
    p = np.array(
        [[0.0, 0.0]]
        + [[0.45 * math.cos(k * math.pi / 3), 0.45 * math.sin(k * math.pi / 3)] for k in range(6)]
    )
    noise = (
        {}
        if seed is None
        else {
            "position_noise": nao.position_noise,
            "orientation_noise_deg": nao.orientation_noise_deg,
            "rng": seed,
        }
    )
    reps = simulate_reports(p, sensing_range=1.45, **noise)
    near = neighbours_in_range(p, 0.8)
    seen = neighbours_in_range(p, 1.45)
    return p, [
        Report(r.id, [v for v, k in zip(r.neighbors, seen[r.id], strict=True) if k in near[r.id]])
        for r in reps
    ]


def test_a_dense_hexagon_whose_opposite_robots_are_hidden_is_identified():
    # The map search ruled out the true map, noise-free: a detection of the lattice (robot 1's
    # of 5) met Eq. 9 with robot 4's of 2 (the same vector), pointing within 1.5 epsilon of 4,
    # and was taken for their pair. A detection that points at another placed robot, nearer
    # and well within epsilon, is now that robot's.
    from fleetform.profile import PROFILES

    p, reps = _hexagon_hidden_across()
    loc = localize(reps, **PROFILES["nao"].localize_kwargs())
    assert loc.ready  # (the paper's pairs, which the occlusion-aware map check lets stand)
    assert [list(g) for g in loc.neighbor_ids] == neighbours_in_range(p, 0.8)


def test_an_unseen_pair_with_a_robot_between_them_is_said_so():
    # A mission's hint for such a fleet asked whether the reports were made with a shorter
    # sensing range: robots with cameras made them, with the range they have; the centre hides
    # them. (With the NAO's noise, 24 of 40 draws stay not ready, none wrong; draw 1 is one.)
    from fleetform.profile import PROFILES

    _p, reps = _hexagon_hidden_across(seed=1)
    loc = localize(reps, **PROFILES["nao"].localize_kwargs())
    assert not loc.ready and loc.unseen
    text = loc.unseen_text(near_m=0.4)
    assert "robot 0 stands between them" in text and "shorter sensing range" not in text


def _wrong_ids(loc, p_world):
    return sum(
        k not in (-1, t)
        for i, got in enumerate(loc.neighbor_ids)
        for k, t in zip(got, truth_ids(p_world, i), strict=True)
    )


def test_near_lattice_fleet_identified_exactly():
    # 15-robot benchmark fleet 446: a near-lattice where many robot pairs have nearly the same
    # relative position. The pairwise neighbourhood scores settle on 14 wrong identities whose map
    # disagrees with the reports; the map search finds the only consistent identification.
    p_world = random_fleet(15, rng=446)
    reps = simulate_reports(p_world, rng=10_446, **PAPER_NOISE)
    loc = localize(reps)
    assert loc.identification == "search"
    assert loc.ready and loc.disagreements == 0 and not loc.unidentified
    for i, got in enumerate(loc.neighbor_ids):
        assert list(got) == truth_ids(p_world, i)
    # The older neighbour-check fails here; a map that disagrees is not ready.
    old = localize(reps, identification="consistent")
    assert old.disagreements > 0 and _wrong_ids(old, p_world) > 0
    assert not old.ready and old.must_search
    with pytest.raises(DisconnectedFleetError, match="disagrees with its map"):
        _ = old.positions


def test_two_leaves_with_the_same_view_are_ambiguous():
    # Robots 2 and 3 each see only their hub (0 and 1), from the same offset: swapping them fits
    # the reports exactly as well, so neither is identified and both must search again.
    p_world = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 3.0], [6.0, 3.0], [3.0, 0.0]])
    loc = localize(simulate_reports(p_world))
    assert set(loc.ambiguous) == {(0, 0), (1, 0), (2, 0), (3, 0)}
    assert set(loc.unidentified) == set(loc.ambiguous)
    assert _wrong_ids(loc, p_world) == 0
    assert not loc.ready and {2, 3} <= set(loc.must_search)


def test_never_a_wrong_identity_on_other_seeds():
    # Seeds outside the benchmark's: identities are right or, if ambiguous, left out.
    for seed in range(5000, 5026):
        n = 3 + seed % 13
        p_world = random_fleet(n, rng=seed)
        loc = localize(simulate_reports(p_world, rng=20_000 + seed, **PAPER_NOISE))
        assert _wrong_ids(loc, p_world) == 0, seed
        assert loc.disagreements == 0, seed
        ambiguous = set(loc.ambiguous)
        assert all(d in ambiguous for d in loc.unidentified), seed


@pytest.mark.parametrize("seed", range(40))
def test_simulated_reports_always_parse(seed):
    # Robots just inside the sensing range are reported with the position noise, so a measured
    # distance can pass the range; reports made by the simulator must still load.
    # (`fleetform localize --simulate 12 --seed 3` once wrote reports that it then refused.)
    p_world = random_fleet(30, min_separation=1.5, max_nearest=3.0, rng=seed)
    reports = simulate_reports(p_world, position_noise=0.2, rng=seed + 1)
    assert len(parse_reports(reports_to_json(reports))) == 30


@pytest.mark.parametrize("rid", [-1, 2**63, 10**30])
def test_a_report_id_outside_int64_is_an_input_error(rid):
    from fleetform.localize import MAX_ROBOT_ID, Report

    assert MAX_ROBOT_ID == 2**63 - 1
    with pytest.raises(InputError, match="robot id must be in 0..2"):
        Report(id=rid, neighbors=[[1.0, 0.0]])
    with pytest.raises(InputError, match="field 'id'"):
        localize(
            [{"id": rid, "count": 1, "neighbors": [[1, 0]]}, {"id": 0, "count": 0, "neighbors": []}]
        )


def test_a_neighbour_measured_past_the_range_by_the_bound_is_accepted_as_json():
    """With rho > 0.1 R, a neighbour just inside the range is measured up to R + rho: such
    reports were refused as JSON (beyond 1.1 R) and accepted as Report objects."""
    R, rho = DEFAULT_SENSING_RANGE, 0.5
    p = random_fleet(20, rng=3)
    reports = simulate_reports(p, position_noise=rho, rng=4, draw="long")  # every range long
    farthest = max(float(np.hypot(*r.neighbors.T).max()) for r in reports if r.count)
    assert 1.1 * R < farthest <= R + rho  # the precondition: past the old slack, within the bound
    noise = NoiseBounds(position_noise=rho, orientation_noise_deg=1.0)
    as_objects = localize(reports, sensing_range=R, noise=noise)
    as_json = localize(reports_to_json(reports), sensing_range=R, noise=noise)
    assert np.array_equal(as_json.pairs, as_objects.pairs) and len(as_json.pairs) > 0
    far = reports_to_json([Report(id=0, neighbors=np.array([[0.0, R + rho + 0.01]]))])
    with pytest.raises(InputError, match="beyond the sensing range"):  # past R + rho: refused
        localize(far, sensing_range=R, noise=noise)


def test_a_fallback_the_noise_bounds_cannot_explain_is_not_ready():
    """Robot 3 is seen by robots 0, 2 and 5 and sends no report: the search finds no
    identification (three one-sided detections), and "consistent" matched robot 3's detections
    to robot 5, put robot 5 2 m from where it stands and called the fleet ready."""
    p = random_fleet(8, rng=14)
    reports = simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=15)
    assert localize(reports).ready  # with every report: right, as always
    loc = localize([r for r in reports if r.id != 3])
    assert loc.identification == "consistent" and loc.unexplained and not loc.ready
    assert loc.must_search == (0, 1, 2, 4, 5, 6, 7)
    with pytest.raises(DisconnectedFleetError, match="sent no report"):
        loc.positions  # noqa: B018
    # Asked for by name, "consistent" is what it was: the paper's kind of neighbour-check.
    assert not localize([r for r in reports if r.id != 3], identification="consistent").unexplained


def _reports_without(points, hidden_pairs, sensing_range=1.45):
    """Noiseless reports of ``points`` (all facing north): every robot within range seen,
    but for ``hidden_pairs``."""
    pts = np.asarray(points, dtype=float)
    out = []
    for i, p in enumerate(pts):
        seen = [
            (q - p).tolist()
            for k, q in enumerate(pts)
            if k != i
            and np.hypot(*(q - p)) <= sensing_range
            and tuple(sorted((i, k))) not in hidden_pairs
        ]
        out.append({"id": i, "count": len(seen), "neighbors": seen})
    return out


@pytest.mark.parametrize("between", [0.05, 0.5])
def test_two_robots_hidden_from_each_other_by_a_third_are_not_a_disagreement(between):
    """A dense fleet of NAOs failed in localize with every detection identified rightly: robot 1
    stood 4.6 cm from the line between robots 0 and 6, which did not see each other, and the
    map check took that for a wrong identity ("were the reports made with a shorter sensing
    range?"). A camera does not see through a robot: the pair is explained when a third robot
    stands within the body's radius (the nao profile's 0.2 m) of the line between them; not when
    it stands 0.5 m off it, and never under a sharp range (the 2D simulation: no occlusion)."""
    from fleetform.profile import PROFILES

    points = [(0, 0), (0.45, between), (0.9, 0), (0.45, 0.8), (-0.3, 0.7)]
    reports = _reports_without(points, {(0, 2)})
    nao = PROFILES["nao"]
    loc = localize(reports, **nao.localize_kwargs())
    hidden = between < nao.radius
    assert loc.ready == hidden, (loc.disagreements, loc.unseen)
    if hidden:
        assert_allclose(loc.positions - loc.positions[0], np.asarray(points, float), atol=1e-6)
    else:
        assert loc.unseen and loc.unseen[0][:2] == (0, 2)
    sharp = dataclasses.replace(nao.noise_bounds(), sharp_range=True)
    kwargs = {**nao.localize_kwargs(), "noise": sharp}
    assert not localize(reports, **kwargs).ready  # no occlusion in a sharp range


@pytest.mark.parametrize(("seed", "n"), [(252, 4), (424, 5)])
def test_a_chain_whose_views_along_it_are_hidden_is_never_identified_wrongly(seed, n):
    """Letting a body hide a robot lets other maps pass too: chains of NAOs about 0.5 m apart
    with the views along them hidden fit several orders, and these two fleets were ready with
    wrong identities (2 of 984 ready dense fleets). The exemption now stands only when the map
    search shows that no other identification passes."""
    from fleetform.localize import neighbours_in_range, random_fleet, simulate_reports
    from fleetform.localize._localize import _hidden
    from fleetform.profile import PROFILES

    nao = PROFILES["nao"]
    pos = random_fleet(n, min_separation=0.4, max_nearest=0.6, rng=seed)
    full = simulate_reports(
        pos,
        sensing_range=nao.sensing_range,
        position_noise=nao.position_noise,
        orientation_noise_deg=nao.orientation_noise_deg,
        rng=10_000 + seed,
    )
    seen = neighbours_in_range(pos, nao.sensing_range)
    links = np.array([(i, k) for i in range(n) for k in seen[i] if i < k]).reshape(-1, 2)
    hidden = {tuple(p) for p in links[_hidden(pos, links, 0.1)].tolist()}
    assert hidden  # the camera's view along the chain is blocked
    reports, truth = [], []
    for i, report in enumerate(full):
        keep = [j for j, k in enumerate(seen[i]) if tuple(sorted((i, k))) not in hidden]
        reports.append({"id": i, "count": len(keep), "neighbors": report.neighbors[keep].tolist()})
        truth.append([seen[i][j] for j in keep])
    loc = localize(reports, **nao.localize_kwargs())
    wrong = [
        (i, k, truth[i][j])
        for i, row in enumerate(loc.neighbor_ids)
        for j, k in enumerate(row)
        if k >= 0 and k != truth[i][j]
    ]
    assert not (loc.ready and wrong), wrong


def test_a_robot_of_another_piece_of_the_map_hides_nobody():
    """Each piece of a map has a frame of its own, its lowest robot at the origin: robot 5 of a
    far pair landed between robots 2 and 3 of the other piece and "hid" them from each other."""
    from fleetform.profile import PROFILES

    points = [(0, 0), (1, 0), (0.5, 0.4), (0.5, -0.4), (10, 10), (10.5, 10)]
    loc = localize(_reports_without(points, {(2, 3)}), **PROFILES["nao"].localize_kwargs())
    assert len(loc.components) == 2 and not loc.ready
    assert [u[:2] for u in loc.unseen] == [(2, 3)]


def test_a_report_from_observations_checks_the_id_and_the_observations_as_report_does():
    """``report_from_observations(1.5, obs)`` was robot 1 (int() truncated it: two robots
    merged), "a" a raw ValueError, and tuples an AttributeError."""
    from fleetform.errors import InputError
    from fleetform.localize import report_from_observations
    from fleetform.types import Observation

    obs = [Observation(distance_m=1.0, head_yaw_deg=10.0, orientation_deg=0.0)]
    assert report_from_observations(2, obs).id == 2
    for bad in (1.5, "a"):
        with pytest.raises(InputError, match="robot id must be a whole number"):
            report_from_observations(bad, obs)
    with pytest.raises(InputError, match="observation 0 is \\(1.0, 10.0, 0.0\\), not a"):
        report_from_observations(1, [(1.0, 10.0, 0.0)])


def test_a_report_from_observations_within_a_range_leaves_out_what_localize_would_refuse():
    """The recognizer finds NAOs out to 2.3 m, and a search's report went to ``localize
    --profile nao`` refused whole ("neighbour at 1.64 m is beyond the sensing range 1.45 m");
    only the mission left such observations out. With ``sensing_range`` the report leaves out
    what lies beyond the range and its slack, and the fleet localizes."""
    from fleetform.errors import InputError
    from fleetform.localize import parse_reports, report_from_observations
    from fleetform.types import Observation

    near = Observation(distance_m=1.2, head_yaw_deg=10.0, orientation_deg=0.0)
    edge = Observation(distance_m=1.45 * 1.1, head_yaw_deg=-40.0, orientation_deg=0.0)
    beyond = Observation(distance_m=1.64, head_yaw_deg=100.0, orientation_deg=0.0)
    whole = report_from_observations(0, [near, edge, beyond])
    kept = report_from_observations(0, [near, edge, beyond], sensing_range=1.45)
    assert len(whole.neighbors) == 3
    assert_allclose(kept.neighbors, whole.neighbors[:2])
    with pytest.raises(InputError, match="beyond the sensing range"):
        parse_reports([whole.to_json()], sensing_range=1.45)
    assert len(parse_reports([kept.to_json()], sensing_range=1.45)[0].neighbors) == 2
    assert len(report_from_observations(3, [beyond], sensing_range=1.45).neighbors) == 0
    with pytest.raises(InputError, match="sensing_range"):
        report_from_observations(0, [near], sensing_range=-1.0)


def test_a_list_of_reports_and_json_dicts_localizes_as_either_alone():
    """A Report among the paper's dicts was refused: "reports[1]: expected an object with id,
    count, neighbors"."""
    p = random_fleet(5, rng=1)
    reports = simulate_reports(p, rng=2)
    mixed = localize([reports[0].to_json(), *reports[1:]])
    assert mixed.ready
    assert np.array_equal(mixed.partial_positions(), localize(reports).partial_positions())


def test_simulate_searches_refuses_a_step_that_is_no_distance_even_if_nobody_steps():
    from fleetform.errors import InputError
    from fleetform.localize import simulate_searches

    for step in (0.0, float("nan"), "1"):
        with pytest.raises(InputError, match="step: must be positive metres"):
            simulate_searches(random_fleet(5, rng=1), step=step, rng=1)
