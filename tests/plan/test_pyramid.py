import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.errors import InputError
from fleetform.plan import PyramidSpec, pyramid_frame, pyramid_pattern


@pytest.mark.parametrize("n", range(1, 201))
def test_every_child_at_spacing_and_angle_behind_its_parent(n):
    spec = PyramidSpec(spacing=2.0, angle_deg=30.0)
    pat = pyramid_pattern(n, spec)
    assert pat.slots.shape == (n, 2)
    assert pat.parent[0] == -1
    assert_allclose(pat.slots[0], [0.0, 0.0])
    for s in range(1, n):
        p = pat.parent[s]
        assert 0 <= p < s
        assert pat.layer[p] == pat.layer[s] - 1
        v = pat.slots[s] - pat.slots[p]
        assert math.hypot(*v) == pytest.approx(2.0)
        # angle from the backward axis (-y)
        assert math.degrees(math.atan2(abs(v[0]), -v[1])) == pytest.approx(30.0)


@pytest.mark.parametrize("n", [1, 3, 6, 10, 15, 21])
def test_full_layers_hold_k_plus_one_slots_numbered_left_to_right(n):
    pat = pyramid_pattern(n)
    for k in range(int(pat.layer.max()) + 1):
        xs = pat.slots[pat.layer == k, 0]
        assert xs.size == k + 1
        assert np.all(np.diff(xs) > 0)
        assert_allclose(xs, -xs[::-1], atol=1e-12)  # symmetric


@pytest.mark.parametrize("n,expected", [(4, [0.0]), (5, [-2.0, 0.0]), (8, [-1.0, 1.0])])
def test_partial_layer_fills_from_the_middle(n, expected):
    pat = pyramid_pattern(n, PyramidSpec(2.0, 30.0))
    last = pat.layer == pat.layer.max()
    assert_allclose(pat.slots[last, 0], expected, atol=1e-12)


@pytest.mark.parametrize(
    "spacing,angle",
    [(0.0, 30.0), (-1.0, 30.0), (2.0, 0.0), (2.0, 90.0), (2.0, 120.0), (float("nan"), 30.0)],
)
def test_bad_spec_is_refused(spacing, angle):
    with pytest.raises(InputError):
        PyramidSpec(spacing=spacing, angle_deg=angle)


def test_pyramid_frame_round_trip_and_eq13():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(20, 2)) * [4.0, 1.0] + [10.0, -3.0]
    f = pyramid_frame(p)
    assert_allclose(f.origin, p.mean(axis=0))
    assert_allclose(f.from_common(f.to_common(p)), p, atol=1e-12)
    # y_p is the principal axis: the pyramid-frame covariance is diagonal with var(y) >= var(x)
    q = f.from_common(p)
    cov = np.cov(q.T, bias=True)
    assert abs(cov[0, 1]) < 1e-9
    assert cov[1, 1] >= cov[0, 0]
    # Eq. (13): the pyramid +y axis is (cos beta, sin beta) in the common frame
    assert_allclose(
        f.to_common(np.array([[0.0, 1.0]])) - f.origin, [[math.cos(f.beta), math.sin(f.beta)]]
    )
    # sign rule: positive third moment along +y
    assert np.mean(q[:, 1] ** 3) > 0


def test_isotropic_or_single_robot_fleet_faces_north():
    assert pyramid_frame(np.array([[1.0, 2.0]])).beta == pytest.approx(math.pi / 2)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    assert pyramid_frame(square).beta == pytest.approx(math.pi / 2)
