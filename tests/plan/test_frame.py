"""The pyramid frame (Eqs. 12-13): centroid origin, principal axis, skew-chosen direction."""

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fleetform.geometry import rot2
from fleetform.plan import PyramidFrame, pyramid_frame

fleets = st.integers(2, 12).flatmap(
    lambda n: st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=n, max_size=n)
)


@settings(max_examples=80, deadline=None)
@given(
    points=fleets,
    beta=st.floats(-math.pi, math.pi),
    origin=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
)
def test_the_frame_maps_back_and_forth_exactly(points, beta, origin):
    frame = PyramidFrame(origin=np.array(origin), beta=beta)
    p = np.array(points)
    np.testing.assert_allclose(frame.from_common(frame.to_common(p)), p, atol=1e-9)
    r = frame.rotation
    np.testing.assert_allclose(r.T @ r, np.eye(2), atol=1e-12)  # a rotation: lengths kept
    assert np.linalg.det(r) > 0
    # the pyramid's +y axis points along the heading offset (counter-clockwise from north)
    y_axis = frame.to_common(np.array([[0.0, 1.0]]))[0] - frame.origin
    h = frame.heading_offset
    np.testing.assert_allclose(y_axis, [-math.sin(h), math.cos(h)], atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(
    points=fleets,
    alpha=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-30, 30), st.floats(-30, 30)),
)
def test_the_frame_moves_with_the_fleet(points, alpha, shift):
    """Origin at the centroid; a turned and shifted fleet gets the frame turned and shifted with
    it (when its principal axis and skew are well defined)."""
    p = np.array(points)
    q = p - p.mean(axis=0)
    evals = np.linalg.eigvalsh(q.T @ q / len(p))
    assume(evals[1] > 1e-3 and evals[1] - evals[0] > 1e-3 * evals[1])
    axis = np.linalg.eigh(q.T @ q)[1][:, 1]
    assume(abs(np.mean((q @ axis) ** 3)) > 1e-3 * evals[1] ** 1.5)
    f = pyramid_frame(p)
    np.testing.assert_allclose(f.origin, p.mean(axis=0), atol=1e-9)
    moved = p @ rot2(alpha).T + np.array(shift)
    g = pyramid_frame(moved)
    np.testing.assert_allclose(g.origin, f.origin @ rot2(alpha).T + np.array(shift), atol=1e-7)
    turn = (g.beta - f.beta - alpha + math.pi) % (2 * math.pi) - math.pi
    assert abs(turn) < 1e-6


def test_an_isotropic_fleet_faces_north():
    square = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    assert pyramid_frame(square).beta == math.pi / 2
    assert pyramid_frame(np.array([[3.0, 4.0]])).beta == math.pi / 2  # one robot
