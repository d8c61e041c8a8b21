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


@pytest.mark.parametrize("where", ["a robot", "an obstacle", "the radius"])
def test_nan_is_refused_not_a_crash_or_a_silent_miss(where):
    """NaN used to give scipy's ValueError (robots) or a NaN distance and no collision."""
    from fleetform.errors import InputError

    start = np.array([[0.0, 0.0], [1.0, 0.0]])
    if where == "a robot":
        start[1, 0] = np.nan
    path = FleetPath(start)
    path.add_phase("a", [Move(0, np.array([0.0, 0.0]), np.array([0.0, 2.0]), 0.0, 20.0)])
    obstacles = np.array([[np.nan if where == "an obstacle" else 3.0, 1.0]])
    radius = np.nan if where == "the radius" else 0.2
    with pytest.raises(InputError, match="NaN|finite"):
        contact_report(path, radius, obstacles)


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


def _every_pair(path: FleetPath, radius: float) -> tuple[float, tuple[int, int], list]:
    """The closest approach and the contacts over every pair (what contact_report's look-up of
    nearby robots must find)."""
    ii, jj = np.triu_indices(path.n, k=1)
    d = closest_approach(path.times, path.positions[:, ii], path.positions[:, jj])
    k = int(np.argmin(d))
    hits = [(int(i), int(j)) for i, j, dk in zip(ii, jj, d, strict=True) if dk < 2 * radius - 1e-9]
    return float(d[k]), (int(ii[k]), int(jj[k])), hits


@pytest.mark.parametrize("seed", range(40))
def test_the_look_up_of_nearby_robots_finds_what_every_pair_finds(seed):
    """Random fleets where a half walk each phase (some far, some a step), two of them often
    swapping places (they meet halfway, their segments' midpoints far apart), a few starting
    in contact."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    path = FleetPath(rng.uniform(0.0, rng.uniform(2.0, 12.0), (n, 2)))
    for phase in range(int(rng.integers(1, 6))):
        now = path.end_time
        moves = []
        walkers = rng.permutation(n)[: n // 2]
        if walkers.shape[0] >= 2 and rng.random() < 0.5:  # two swap places: they meet halfway
            a, b = (int(x) for x in walkers[:2])
            t0, t1 = now + 1.0, now + rng.uniform(2.0, 10.0)
            moves += [Move(a, path.final[a], path.final[b], t0, t1)]
            moves += [Move(b, path.final[b], path.final[a], t0, t1)]
            walkers = walkers[2:]
        for i in walkers:
            start = path.final[i]
            goal = start + rng.normal(0.0, rng.choice([0.3, 3.0]), 2)
            t0 = now + rng.uniform(0.0, 5.0)
            moves.append(Move(int(i), start, goal, t0, t0 + rng.uniform(0.5, 10.0)))
        path.add_phase(f"phase {phase}", moves)
    c = contact_report(path, 0.3)
    closest, pair, hits = _every_pair(path, 0.3)
    assert c.min_robot_robot == closest and c.robot_pair == pair
    assert c.robot_collisions == hits
