"""The exact search (localize/_search.py) and the Eq. (9) candidates (localize/_check.py), directly."""

import numpy as np

from fleetform.localize import random_fleet, simulate_reports
from fleetform.localize._check import edges_from, eq9_candidates, eq9_errors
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
