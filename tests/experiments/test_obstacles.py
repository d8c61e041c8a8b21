"""The obstacle procedure's geometry (Section 5.1.2): the areas of the pattern, detours."""

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fleetform.experiments import classify_areas, shortest_path
from fleetform.geometry import segment_point_distance
from fleetform.plan import PyramidSpec, pyramid_pattern

coord = st.floats(-12.0, 12.0, allow_nan=False)
point = st.tuples(coord, coord)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 15),
    obstacles=st.lists(point, min_size=0, max_size=12),
    clearance=st.floats(0.0, 1.5),
)
def test_every_obstacle_is_in_one_area_and_the_areas_mirror(n, obstacles, clearance):
    spec = PyramidSpec()
    slots = pyramid_pattern(n, spec).slots
    angle = math.radians(spec.angle_deg)
    obs = np.array(obstacles, dtype=float).reshape(-1, 2)
    areas = classify_areas(obs, slots, angle, clearance)
    assert sorted(i for ids in areas.values() for i in ids) == list(range(obs.shape[0]))
    # the pattern is symmetric about the leader's axis: mirrored obstacles swap left and right
    mirrored = classify_areas(obs * [-1.0, 1.0], slots * [-1.0, 1.0], angle, clearance)
    on_axis = {i for i in range(obs.shape[0]) if obs[i, 0] == slots[0, 0]}
    for same in ("internal", "bottom"):
        assert set(mirrored[same]) == set(areas[same])
    assert set(mirrored["left"]) - on_axis == set(areas["right"]) - on_axis


def test_a_slot_is_always_internal():
    slots = pyramid_pattern(10).slots
    areas = classify_areas(slots, slots, math.radians(30.0), 0.0)
    assert areas["internal"] == list(range(10))


@settings(max_examples=80, deadline=None)
@given(
    start=point,
    goal=point,
    centres=st.lists(point, min_size=0, max_size=6),
    clearance=st.floats(0.2, 1.5),
)
def test_a_detour_keeps_its_clearance_and_ends_where_asked(start, goal, centres, clearance):
    s, g = np.array(start), np.array(goal)
    c = np.array(centres, dtype=float).reshape(-1, 2)
    # the precondition: start and goal are clear of every disc
    c = c[(np.hypot(*(c - s).T) > clearance) & (np.hypot(*(c - g).T) > clearance)]
    path = shortest_path(s, g, c, np.full(c.shape[0], clearance))
    assume(path is not None)  # no way round is allowed (discs may wall the start in), rarely
    assert np.array_equal(path[0], s) and np.array_equal(path[-1], g)
    if c.shape[0]:
        d, _ = segment_point_distance(path[:-1, None, :], path[1:, None, :], c[None, :, :])
        assert d.min() >= clearance * (1 - 1e-9)
    length = np.hypot(*np.diff(path, axis=0).T).sum()
    assert length >= np.hypot(*(g - s)) - 1e-9


def test_a_disc_in_the_way_is_walked_round():
    s, g, c = np.array([0.0, 0.0]), np.array([6.0, 0.0]), np.array([[3.0, 0.1]])
    path = shortest_path(s, g, c, np.array([1.0]))
    assert path is not None and path.shape[0] > 2  # not the straight line, which passes 0.1 m off
    d, _ = segment_point_distance(path[:-1], path[1:], c[0])
    assert d.min() >= 1.0
    assert shortest_path(s, g, np.zeros((0, 2)), np.zeros(0)).tolist() == [[0, 0], [6, 0]]
