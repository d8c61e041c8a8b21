"""The kinematic control on a simulated NAO: turns end where asked, walks go straight in 20 cm steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleetform.control import ControlParams, Heading, rotate_to, run, walk_to
from fleetform.errors import InputError
from fleetform.sim import World

pytestmark = pytest.mark.sim


def _true_deg(world: World, k: int = 0) -> float:
    return world.true_pose(k)[2]


@pytest.mark.parametrize("target", [90.0, -135.0, 180.0])
def test_rotation_control_ends_within_tolerance_of_the_truth(target):
    with World(rng=4) as world:
        robot = world.add_robot(0.0, 0.0)
        heading = Heading(robot)
        outcome = run(rotate_to(heading, target))
        assert outcome.converged and abs(outcome.error_deg) <= 1.0
        true_error = (_true_deg(world) - target + 180.0) % 360.0 - 180.0
        assert abs(true_error) < 2.5  # the compass's own error
        # steps of at most 15 degrees (what a step really turns may stray: sways)
        assert len(heading.readings) >= math.ceil(abs(target) / 15.0)


def test_distance_control_walks_in_20_cm_steps_and_stays_on_course():
    with World(rng=5) as world:
        robot = world.add_robot(0.0, -1.0)
        heading = Heading(robot)
        events: list[str] = []
        motion = walk_to(heading, 0.0, 1.0)
        while True:
            try:
                events.append(next(motion))
            except StopIteration as stop:
                outcome = stop.value
                break
        assert events.count("walk") == 5 == outcome.steps
        assert events.count("ready") == 5  # robots walking together meet before every step
        x, y, _ = world.true_pose(0)
        # the straight line's end, within a few cm (walking errors; the heading kept by the compass)
        assert math.hypot(x, y) < 0.12
        assert not outcome.blocked


def test_equal_step_counts_for_robots_that_walk_together():
    with World(rng=6) as world:
        robot = world.add_robot(0.0, 0.0)
        outcome = run(walk_to(Heading(robot), 0.0, 0.3, steps=6))
        assert outcome.steps == 6


def test_a_walk_into_another_robot_stops_at_contact_and_says_so():
    with World(rng=7, config=None) as world:
        robot = world.add_robot(0.0, 0.0)
        world.add_robot(0.0, 0.5)
        outcome = run(walk_to(Heading(robot), 0.0, 1.0))
        assert outcome.blocked and outcome.walked_m < 0.3
        gap = np.hypot(*(np.array(world.true_pose(0)[:2]) - world.true_pose(1)[:2]))
        assert gap >= 0.3 - 1e-6  # touching, not overlapping


def test_a_blind_compass_falls_back_on_the_inertial_unit():
    class Blind:
        """A robot whose camera sees a blank wall: the compass refuses, the gyro stands in."""

        def __init__(self, robot):
            self._robot = robot

        def __getattr__(self, name):
            return getattr(self._robot, name)

        def capture(self):
            return np.full((240, 320, 3), 128, np.uint8)

    with World(rng=8) as world:
        robot = world.add_robot(0.0, 0.0)
        heading = Heading(Blind(robot))
        outcome = run(rotate_to(heading, 45.0))
        assert outcome.converged
        assert heading.refusals == len(heading.readings) > 0
        assert all("few_features" in r.flags for r in heading.readings)
        assert abs(_true_deg(world) - 45.0) < 4.0


def test_an_inertial_unit_without_readings_leaves_the_heading_as_it_was_on_a_walk():
    """A robot whose inertial unit answers NaN (the mission allows one: no reading) walked its
    heading into NaN, and every search after it refused the orientation."""

    class NoUnit:
        def __init__(self, robot):
            self._robot = robot

        def __getattr__(self, name):
            return getattr(self._robot, name)

        def imu_yaw(self):
            return float("nan")

    with World(rng=9) as world:
        heading = Heading(NoUnit(world.add_robot(0.0, 0.0)), orientation_deg=12.0)
        outcome = run(walk_to(heading, 0.0, 0.6))
        # it turned to face the goal (the compass), then walked: the heading is that turn's
        assert outcome.walked_m > 0.3 and abs(heading.orientation_deg) < 2.0


@pytest.mark.parametrize(
    "kwargs", [{"turn_step_deg": 45.0}, {"walk_step_m": 0.0}, {"max_turn_steps": 0}]
)
def test_bad_control_parameters_are_refused(kwargs):
    with pytest.raises(InputError):
        ControlParams(**kwargs)
