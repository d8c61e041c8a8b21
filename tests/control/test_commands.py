import math

import numpy as np
from numpy.testing import assert_allclose

from fleetform.control import correction_command, displacement, go_to, heading_of


def test_heading_follows_the_orientation_convention():
    # theta = 0 faces +y (north); +90 degrees faces west (-x).
    assert heading_of([0.0, 1.0]) == 0.0
    assert math.isclose(heading_of([-1.0, 0.0]), math.pi / 2)
    assert_allclose(displacement(math.pi / 2, 2.0), [-2.0, 0.0], atol=1e-12)


def test_go_to_lands_on_the_goal():
    rng = np.random.default_rng(3)
    for _ in range(50):
        a, b = rng.normal(size=2), rng.normal(size=2)
        theta = rng.uniform(-math.pi, math.pi)
        cmd = go_to(a, b, theta)
        assert_allclose(a + displacement(cmd.heading, cmd.walk), b, atol=1e-12)
        assert -math.pi <= cmd.rotate < math.pi
        assert math.isclose(
            math.remainder(theta + cmd.rotate - cmd.heading, 2 * math.pi), 0.0, abs_tol=1e-12
        )


def test_correction_puts_the_parent_where_the_pattern_wants_it():
    parent, child = np.array([1.0, 2.0]), np.array([0.2, 0.1])
    desired = np.array([1.0, math.sqrt(3.0)])  # parent relative to the child in the pattern
    cmd = correction_command(parent - child, desired)
    assert cmd is not None
    moved = child + displacement(cmd.heading, cmd.walk)
    assert_allclose(parent - moved, desired, atol=1e-12)
    assert correction_command(desired + 1e-4, desired, deadband=1e-3) is None


def test_correction_gain_walks_that_fraction_of_the_offset():
    import pytest

    from fleetform.errors import InputError

    measured, desired = np.array([1.3, 2.0]), np.array([1.0, math.sqrt(3.0)])
    full = correction_command(measured, desired)
    part = correction_command(measured, desired, gain=0.25)
    assert full is not None and part is not None
    assert math.isclose(part.heading, full.heading) and math.isclose(part.walk, 0.25 * full.walk)
    assert correction_command(measured, desired, gain=0.0) is None
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(InputError, match="gain"):
            correction_command(measured, desired, gain=bad)
