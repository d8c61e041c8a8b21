"""The exact search (localize/_search.py) and the Eq. (9) candidates (localize/_check.py), directly."""

import numpy as np

from fleetform.localize import DEFAULT_SENSING_RANGE, random_fleet, simulate_reports
from fleetform.localize._check import (
    consistent_check,
    edges_from,
    eq9_candidates,
    eq9_errors,
    paper_check,
)
from fleetform.localize._search import search_maps


def _arrays(reports):
    X = np.vstack([r.neighbors for r in reports])
    owner = np.repeat(np.arange(len(reports)), [r.count for r in reports])
    return X, owner


def _true_pairs(p, reports, X, owner):
    """Detection pairs (a < b) of robots that saw each other, from the ground truth."""
    start = np.concatenate([[0], np.cumsum([r.count for r in reports])])
    out = set()
    for a in range(X.shape[0]):
        i = int(owner[a])
        k = int(np.argmin(np.hypot(*(p - (p[i] + X[a])).T)))
        b = start[k] + int(np.argmin(np.hypot(*(X[owner == k] - (p[i] - p[k])).T)))
        out.add((min(a, b), max(a, b)))
    return out


def test_eq9_errors_are_the_gap_between_opposite_measurements():
    xa = np.array([[1.0, 2.0], [0.5, -1.0]])
    xb = np.array([[-1.0, -2.0], [-0.2, 1.4]])
    np.testing.assert_allclose(eq9_errors(xa, xb), [0.0, 0.5])
    np.testing.assert_allclose(eq9_errors(xa, xb), eq9_errors(xb, xa))


def test_candidates_are_other_robots_within_epsilon_best_first():
    p = random_fleet(12, rng=3)
    reports = simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=4)
    X, owner = _arrays(reports)
    cand, err = eq9_candidates(X, owner, 0.6)
    for a in range(X.shape[0]):
        row = cand[a][cand[a] >= 0]
        assert (owner[row] != owner[a]).all()
        e = eq9_errors(np.repeat(X[a][None], row.shape[0], axis=0), X[row])
        assert (e < 0.6).all() and (np.diff(e) >= -1e-12).all()
    assert err.shape == cand.shape


def test_the_search_finds_the_true_map_and_only_it():
    p = random_fleet(10, rng=7)
    reports = simulate_reports(p, position_noise=0.1, orientation_noise_deg=0.5, rng=8)
    X, owner = _arrays(reports)
    edges = edges_from(eq9_candidates(X, owner, 0.6)[0])
    res = search_maps(X, owner, 10, edges, 0.6, 3.625)
    assert res.complete and res.faults == 0
    assert len(res.solutions) == 1  # a spread fleet at low noise: one identification fits
    assert {tuple(map(int, ab)) for ab in res.solutions[0]} == _true_pairs(p, reports, X, owner)


def test_two_leaves_alike_give_two_maps():
    """Robots 0 and 2, 6 m apart and joined by robot 1, each see a leaf (3 and 4) along the same
    vector: the reports fit both ways round, and the search finds both."""
    p = np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [0.0, 2.5], [6.0, 2.5]])
    reports = simulate_reports(p, sensing_range=3.3)
    assert [r.count for r in reports] == [2, 2, 2, 1, 1]  # the precondition: two leaves
    X, owner = _arrays(reports)
    edges = edges_from(eq9_candidates(X, owner, 0.6)[0])
    res = search_maps(X, owner, 5, edges, 0.6, 3.3)
    assert res.complete and res.faults == 0 and len(res.solutions) == 2
    assert _true_pairs(p, reports, X, owner) in [
        {tuple(map(int, ab)) for ab in s} for s in res.solutions
    ]


def _is_matching(pairs, X, owner, epsilon):
    """Each detection in at most one pair, each robot pair at most once, the two detections of
    two different robots and within Eq. (9)'s epsilon of opposite."""
    flat = pairs.ravel().tolist()
    robots = {tuple(sorted((int(owner[a]), int(owner[b])))) for a, b in pairs}
    return (
        len(flat) == len(set(flat))
        and len(robots) == len(pairs)
        and all(a < b and owner[a] != owner[b] for a, b in pairs)
        and bool((eq9_errors(X[pairs[:, 0]], X[pairs[:, 1]]) <= epsilon).all())
    )


def test_the_consistent_check_finds_every_true_pair_at_the_papers_noise():
    # 20 spread fleets of 5-24 robots, 0.2 m discs and 1 degree compasses (the planner's scale):
    # one-to-one, within epsilon, and exactly the pairs of robots that saw each other.
    for seed in range(20):
        p = random_fleet(5 + seed, rng=seed)
        reports = simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=seed + 50)
        X, owner = _arrays(reports)
        pairs = consistent_check(X, owner, 0.6, sensing_range=DEFAULT_SENSING_RANGE)
        assert _is_matching(pairs, X, owner, 0.6), seed
        assert set(map(tuple, pairs.tolist())) == _true_pairs(p, reports, X, owner), seed


def test_the_consistent_check_gets_right_what_eq9_alone_gets_wrong():
    # 40 fleets of 12 at the paper's noise: Algorithm 2's mutual minimum misses or swaps a pair
    # in nearly every one (a neighbour's detection nearer the opposite of another's than its own),
    # the neighbourhood-consistent one-to-one matching in at most one (1 in 200 when written).
    paper_wrong = consistent_wrong = 0
    for seed in range(40):
        p = random_fleet(12, rng=seed)
        reports = simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=seed)
        X, owner = _arrays(reports)
        truth = _true_pairs(p, reports, X, owner)
        paper_wrong += set(map(tuple, paper_check(X, owner, 0.6).tolist())) != truth
        pairs = consistent_check(X, owner, 0.6, sensing_range=DEFAULT_SENSING_RANGE)
        assert _is_matching(pairs, X, owner, 0.6)
        consistent_wrong += set(map(tuple, pairs.tolist())) != truth
    assert paper_wrong >= 35
    assert consistent_wrong <= 1
