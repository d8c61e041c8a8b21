import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.experiments import WalkNoise, noisy_walk, shortest_path
from fleetform.experiments._obstacles import _segment_point_distance, classify_areas


def test_noiseless_walk_lands_where_commanded():
    end, walked, stopped = noisy_walk(
        np.array([1.0, 1.0]), math.pi / 2, 3.0, WalkNoise(0.0, 0.0), np.random.default_rng(0)
    )
    assert_allclose(end, [-2.0, 1.0], atol=1e-12)
    assert walked == 3.0 and not stopped


def test_walk_errors_stay_within_their_bounds_and_fill_them():
    rng = np.random.default_rng(1)
    noise = WalkNoise(0.2, 0.05)
    d_err, h_err = [], []
    for _ in range(2000):
        end, walked, _ = noisy_walk(np.zeros(2), 0.0, 2.0, noise, rng)
        d_err.append(walked - 2.0)
        h_err.append(math.atan2(-end[0], end[1]))
    d_err, h_err = np.array(d_err), np.array(h_err)
    assert np.abs(d_err).max() <= 0.2 and np.abs(d_err).max() > 0.19
    assert np.abs(h_err).max() <= 0.05 + 1e-12 and np.abs(h_err).max() > 0.049
    rel = WalkNoise(0.1, 0.0, relative=True)
    walks = [noisy_walk(np.zeros(2), 0.0, 0.5, rel, rng)[1] for _ in range(500)]
    assert max(abs(w - 0.5) for w in walks) <= 0.05


def test_guard_stops_the_walk_before_contact():
    obstacles = np.array([[0.0, 3.0]])
    end, walked, stopped = noisy_walk(
        np.zeros(2),
        0.0,
        5.0,
        WalkNoise(0.0, 0.0),
        np.random.default_rng(0),
        obstacles=obstacles,
        guard_clearance=0.42,
    )
    assert stopped
    assert walked == pytest.approx(3.0 - 0.42)
    assert np.hypot(*(end - obstacles[0])) == pytest.approx(0.42)


def test_shortest_path_goes_around_discs():
    centres = np.array([[0.0, 0.0], [0.0, 1.5]])
    clear = np.array([0.9, 0.9])
    wp = shortest_path(np.array([-3.0, 0.5]), np.array([3.0, 0.5]), centres, clear)
    assert wp is not None and len(wp) > 2
    d = _segment_point_distance(wp[:-1], wp[1:], centres)
    assert (d >= clear[None, :] - 1e-9).all()
    assert shortest_path(
        np.array([-3.0, 0.0]), np.array([3.0, 0.0]), np.zeros((0, 2)), np.zeros(0)
    ).shape == (2, 2)


def test_four_areas():
    slots = np.array([[0.0, 0.0], [-1.0, -1.732], [1.0, -1.732]])
    obst = np.array([[0.0, -1.0], [-3.0, -1.0], [3.0, 0.5], [0.0, -4.0]])
    areas = classify_areas(obst, slots, math.radians(30.0), 0.5)
    assert areas == {"internal": [0], "left": [1], "right": [2], "bottom": [3]}
