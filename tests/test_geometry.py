"""The angle wrap that records and state files use."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleetform.geometry import wrap_deg


@pytest.mark.parametrize(
    ("deg", "wrapped"),
    [(-180.0, 180.0), (180.0, 180.0), (540.0, 180.0), (-540.0, 180.0), (451.8, 91.8),
     (-190.0, 170.0), (0.0, 0.0), (12.345, 12.345), (-179.5, -179.5)],
)  # fmt: skip
def test_degrees_are_wrapped_into_the_half_open_range_the_docs_state(deg, wrapped):
    """The agent's wrap gave -180 for -180, out of docs/cli.md's (-180, 180] (`agent --state`)."""
    assert wrap_deg(deg) == pytest.approx(wrapped, abs=1e-9)


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_a_wrapped_angle_is_within_and_points_the_same_way(deg):
    w = wrap_deg(deg)
    assert -180.0 < w <= 180.0
    assert math.cos(math.radians(w - deg)) == pytest.approx(1.0, abs=1e-9)


def test_a_path_sample_and_fleet_ups_drawn_pose_give_theta_within_the_range():
    """fleet up's copy of the paths' pose row wrapped by atan2 (-180 for -pi), the mission's
    own by the other convention."""
    from fleetform.mission._fleet import pose_row

    assert pose_row(np.array([1.0, 2.0, -math.pi])) == [1.0, 2.0, 180.0]
    assert pose_row(np.array([0.0, 0.0, math.radians(-179.9999)])) == [0.0, 0.0, 180.0]
    assert pose_row(np.array([0.0, 0.0, math.radians(12.345)])) == [0.0, 0.0, 12.345]
