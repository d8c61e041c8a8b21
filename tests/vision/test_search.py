from __future__ import annotations

import math

import pytest

from fleetform.errors import InputError
from fleetform.vision import SearchParams, Sighting, merge_sightings


def _sighting(x: float, y: float, orientation: float, offset: float) -> Sighting:
    """A sighting of a neighbour at fixed-frame (x, y) by a robot at ``orientation`` degrees."""
    d = math.hypot(x, y)
    bearing = math.degrees(math.atan2(-x, y)) - orientation
    return Sighting(d, bearing, orientation, bearing, offset, 0.9, 0.0)


def test_the_same_neighbour_seen_in_several_frames_is_one_observation() -> None:
    sightings = [
        _sighting(0.8, 0.3, 0.0, 12.0),
        _sighting(0.82, 0.31, 0.0, -3.0),  # the most central: it stands for the neighbour
        _sighting(0.78, 0.28, 180.0, 9.0),  # seen again after the turn, compass slightly off
        _sighting(-1.0, -0.2, 180.0, 1.0),
        _sighting(-0.7, 0.2, 0.0, 2.0),  # another robot 0.3 m further round: kept apart
    ]
    obs, groups = merge_sightings(sightings, 0.3)
    assert len(obs) == 3
    assert sorted(len(g) for g in groups) == [1, 1, 3]
    first = obs[[len(g) for g in groups].index(3)]
    assert first.distance_m == pytest.approx(math.hypot(0.82, 0.31))
    assert first.orientation_deg == 0.0


def test_head_scan_covers_the_range_in_steps_smaller_than_the_centre_part() -> None:
    yaws = SearchParams().yaws()
    assert yaws[0] == -119.5 and yaws[-1] == 119.5
    steps = [b - a for a, b in zip(yaws, yaws[1:], strict=False)]
    assert max(steps) <= 24.0  # the centre part spans about 33 degrees at 320 x 240
    with pytest.raises(InputError):
        SearchParams(yaw_step_deg=0.0).yaws()


@pytest.mark.parametrize(
    "bad",
    [
        {"turn_step_deg": 180.0},
        {"turn_step_deg": 0.0},
        {"turn_tol_deg": float("nan")},
        {"max_turn_steps": 0},
        {"max_turn_steps": 2.5},
        {"merge_radius_m": -0.3},
        {"yaw_limit_deg": 200.0},
        {"turn_deg": float("inf")},
        {"bearing_mode": "degrees"},
        {"method": "best"},
    ],
)
def test_search_settings_out_of_range_are_refused_by_name(bad) -> None:
    (name,) = bad
    with pytest.raises(InputError, match=f"SearchParams: {name}"):
        SearchParams(**bad)


class _Untouchable:
    """A robot that must not be moved (nor asked anything)."""

    def __getattr__(self, name: str) -> object:
        raise AssertionError(f"the robot was used ({name})")


@pytest.mark.parametrize("orientation", [math.nan, math.inf, -math.inf])
def test_a_non_finite_orientation_is_refused_before_the_robot_moves(orientation: float) -> None:
    """search_neighbors(robot, orientation_deg=nan) turned the robot 450 degrees and gave NaN
    orientations; inf raised a bare ValueError."""
    from fleetform.vision import look, search_neighbors

    with pytest.raises(InputError, match="search_neighbors: orientation_deg"):
        search_neighbors(_Untouchable(), orientation_deg=orientation)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="look: orientation_deg"):
        look(_Untouchable(), [0.0], orientation)  # type: ignore[arg-type]
