import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.experiments import FleetPath, Move, closest_approach, contact_report


def _dense_min(path: FleetPath, i: int, j: int) -> float:
    ts = np.linspace(path.times[0], path.times[-1], 200001)

    def at(k: int) -> np.ndarray:
        return np.stack(
            [np.interp(ts, path.times, path.positions[:, k, a]) for a in range(2)], axis=1
        )

    return float(np.hypot(*(at(i) - at(j)).T).min())


def test_crossing_pair_is_detected_during_the_motion_not_at_the_ends():
    # Two robots swap across a crossing point: far apart at start and end, they meet halfway.
    path = FleetPath(np.array([[-2.0, 0.0], [0.0, -2.0]]))
    path.add_phase(
        "formation",
        [
            Move(0, np.array([-2.0, 0.0]), np.array([2.0, 0.0]), 0.0, 40.0),
            Move(1, np.array([0.0, -2.0]), np.array([0.0, 2.0]), 0.0, 40.0),
        ],
    )
    c = contact_report(path, 0.2)
    assert c.collided and c.robot_collisions == [(0, 1)]
    assert c.min_robot_robot == pytest.approx(0.0, abs=1e-9)
    assert np.hypot(*(path.final[0] - path.final[1])) > 2.0


def test_same_paths_at_different_times_do_not_collide():
    path = FleetPath(np.array([[-2.0, 0.0], [0.0, -2.0]]))
    path.add_phase(
        "formation",
        [
            Move(0, np.array([-2.0, 0.0]), np.array([2.0, 0.0]), 0.0, 40.0),
            Move(1, np.array([0.0, -2.0]), np.array([0.0, 2.0]), 40.0, 80.0),
        ],
    )
    c = contact_report(path, 0.2)
    assert not c.collided
    assert c.min_robot_robot == pytest.approx(2.0)


def test_closest_approach_is_exact_against_dense_sampling():
    rng = np.random.default_rng(7)
    for _ in range(5):
        start = rng.uniform(-3, 3, size=(3, 2))
        path = FleetPath(start)
        ends = rng.uniform(-3, 3, size=(3, 2))
        t0 = rng.uniform(0, 5, size=3)
        t1 = t0 + rng.uniform(1, 10, size=3)
        path.add_phase("a", [Move(i, start[i], ends[i], t0[i], t1[i]) for i in range(3)])
        c = contact_report(path, 0.01)
        dense = min(_dense_min(path, 0, 1), _dense_min(path, 0, 2), _dense_min(path, 1, 2))
        assert c.min_robot_robot <= dense + 1e-12
        assert c.min_robot_robot == pytest.approx(dense, abs=1e-3)


def test_touching_is_not_overlapping_and_obstacles_count():
    path = FleetPath(np.array([[0.0, 0.0]]))
    path.add_phase("a", [Move(0, np.array([0.0, 0.0]), np.array([0.0, 2.0]), 0.0, 20.0)])
    touching = contact_report(path, 0.2, np.array([[0.4, 1.0]]))
    assert not touching.collided
    assert touching.min_robot_obstacle == pytest.approx(0.4)
    hit = contact_report(path, 0.2, np.array([[0.39, 1.0]]))
    assert hit.obstacle_collisions == [(0, 0)]


def test_phases_are_recorded_in_order():
    path = FleetPath(np.zeros((2, 2)) + [[0.0, 0.0], [5.0, 0.0]])
    path.add_phase("one", [Move(0, np.array([0.0, 0.0]), np.array([1.0, 0.0]), 2.0, 12.0)])
    path.add_phase("two", [Move(1, np.array([5.0, 0.0]), np.array([5.0, 1.0]), 0.0, 10.0)])
    assert [p[0] for p in path.phases] == ["one", "two"]
    assert_allclose(path.phase_positions("one"), [[1.0, 0.0], [5.0, 0.0]])
    assert_allclose(path.at(7.0), [[0.5, 0.0], [5.0, 0.0]])
    assert_allclose(path.final, [[1.0, 0.0], [5.0, 1.0]])
    assert closest_approach(path.times, path.positions[:, [0]], path.positions[:, [1]])[0] == (
        pytest.approx(4.0)
    )
