"""The simulated NAO's walks: arcs, turning and walking errors, contacts (no PyBullet needed)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetform.sim import MotionErrorModel
from fleetform.sim._motion import arc_path, first_contact


@settings(max_examples=80, deadline=None)
@given(
    theta=st.floats(-math.pi, math.pi),
    length=st.floats(-3.0, 3.0).filter(lambda v: abs(v) > 1e-3),
    dtheta=st.floats(-1.5, 1.5),
)
def test_an_arc_keeps_its_length_and_turns_as_asked(theta, length, dtheta):
    s = np.linspace(0.0, abs(length), 2001)
    xy, heading = arc_path(1.0, -2.0, theta, length, dtheta, s)
    np.testing.assert_allclose(xy[0], [1.0, -2.0], atol=1e-12)
    assert heading[-1] == np.float64(theta + dtheta) or math.isclose(
        heading[-1], theta + dtheta, abs_tol=1e-12
    )
    walked = np.hypot(*np.diff(xy, axis=0).T).sum()
    assert math.isclose(walked, abs(length), rel_tol=1e-5)
    # the first step is along the start heading (forwards) or against it (backwards)
    ahead = np.array([-math.sin(theta), math.cos(theta)]) * math.copysign(1.0, length)
    first = xy[1] - xy[0]
    assert float(first @ ahead) > 0.99 * np.hypot(*first)


def test_a_straight_walk_north():
    xy, heading = arc_path(0.0, 0.0, 0.0, 2.0, 0.0, np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(xy, [[0, 0], [0, 1], [0, 2]], atol=1e-12)
    np.testing.assert_allclose(heading, 0.0)


def test_errors_vanish_with_the_model_and_are_seeded():
    quiet = MotionErrorModel(
        drift_rad=0.0,
        heading_sd_rad=0.0,
        sway_prob=0.0,
        turn_scale_sd=0.0,
        turn_sd_rad=0.0,
        turn_sway_prob=0.0,
    )
    rng = np.random.default_rng(0)
    assert quiet.walk_heading_error(1.0, 0.0, rng) == 0.0
    assert quiet.turn_error(0.7, rng) == 0.7
    m = MotionErrorModel()
    a = [m.walk_heading_error(0.8, 0.3, np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]  # the same seed, the same error
    # a robot's own curve grows as d^1.5 (Table 2: near zero for short walks)
    curve = MotionErrorModel(heading_sd_rad=0.0, sway_prob=0.0)
    assert curve.walk_heading_error(1.0, 0.4, rng) == 0.4
    assert math.isclose(curve.walk_heading_error(0.25, 0.4, rng), 0.4 * 0.125)


def test_the_first_contact_is_the_first_touch_and_backing_away_is_free():
    path = np.column_stack([np.linspace(0.0, 2.0, 21), np.zeros(21)])  # east along y = 0
    other = np.array([[1.5, 0.0]])
    k = first_contact(path, 0.2, 10.0, other, np.array([0.2]))
    # (touching, 0.4 m apart up to rounding, is not an overlap)
    assert np.hypot(*(path[k] - other[0])) < 0.4 - 1e-9 <= np.hypot(*(path[k - 1] - other[0]))
    assert first_contact(path, 0.2, 10.0, np.zeros((0, 2)), np.zeros(0)) == 21
    # a wall: the room is [-1.5, 1.5]^2, so the disc touches it past x = 1.3
    k = first_contact(path, 0.2, 1.5, np.zeros((0, 2)), np.zeros(0))
    assert path[k, 0] > 1.3 >= path[k - 1, 0]
    # starting in contact: walking away is free, walking deeper is not
    away = np.column_stack([1.2 - np.linspace(0.0, 2.0, 21), np.zeros(21)])  # from (1.2, 0) west
    assert first_contact(away, 0.2, 10.0, np.array([[1.5, 0.0]]), np.array([0.2])) == 21
    deeper = np.column_stack([np.linspace(1.2, 1.3, 5), np.zeros(5)])
    assert first_contact(deeper, 0.2, 10.0, np.array([[1.5, 0.0]]), np.array([0.2])) == 1
