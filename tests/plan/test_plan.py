import math
import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.errors import InputError
from fleetform.geometry import jittered_fleet
from fleetform.plan import (
    PlanGuaranteeWarning,
    PlanSafetyWarning,
    closest_pair_names,
    plan_formation,
    plan_to_json,
    positions_at,
)


def test_single_robot_is_its_own_pyramid():
    plan = plan_formation([[1.0, 2.0]])
    assert plan.leader == 0
    assert_allclose(plan.goals, [[1.0, 2.0]])
    assert plan.stats.total_distance == 0.0
    assert plan.stats.safe


def test_trajectories_reach_the_slots_with_heading_and_distance():
    p = jittered_fleet(15, rng=1)
    plan = plan_formation(p)
    for t in plan.trajectories:
        direction = np.array([-math.sin(t.heading), math.cos(t.heading)])  # orientation convention
        assert_allclose(t.start + t.distance * direction, t.goal, atol=1e-9)
        assert_allclose(t.goal, plan.slots[plan.assignment[t.robot]])
        # heading_pyramid is the same direction seen from the pyramid frame
        d_pyr = plan.frame.from_common(t.goal[None]) - plan.frame.from_common(t.start[None])
        if t.distance > 0:
            assert math.atan2(-d_pyr[0, 0], d_pyr[0, 1]) == pytest.approx(t.heading_pyramid)
    assert_allclose(positions_at(plan, 0.0), p)
    assert_allclose(positions_at(plan, 1e9), plan.goals)


def test_synchronized_and_leader_first_schedules():
    p = jittered_fleet(10, rng=2)
    sync = plan_formation(p, max_speed=0.5)
    assert np.all(sync.start_times == 0)
    assert_allclose(sync.durations, sync.stats.max_distance / 0.5)
    lf = plan_formation(p, max_speed=0.5, schedule="leader-first")
    lead = lf.leader
    assert lf.start_times[lead] == 0
    t_lead = lf.durations[lead]
    assert t_lead == pytest.approx(lf.distances[lead] / 0.5)
    others = np.arange(10) != lead
    assert_allclose(lf.start_times[others], t_lead)


def test_leader_first_takes_another_leader_when_the_least_squares_one_walks_into_a_robot():
    """Six NAOs (a mission's map): min-squared made robot 5 the leader, and under leader-first
    its walk to slot 0 came 0.22 m from a standing robot (two bodies are 0.30 m); another
    leader, the followers matched as before, keeps 2 radii."""
    starts = [[0.0, 0.0], [-0.213, -0.845], [-0.68, 0.205], [0.985, 0.689], [0.118, -1.542],
              [1.029, -1.992]]  # fmt: skip
    kw = {"spacing": 0.8, "radius": 0.2, "max_speed": 0.1, "warn": False}
    together = plan_formation(starts, **kw)
    assert together.leader == 5 and together.stats.safe
    lf = plan_formation(starts, schedule="leader-first", **kw)
    assert lf.leader == 4 and lf.stats.safe and lf.stats.min_clearance >= 0.4
    assert sorted(lf.assignment.tolist()) == list(range(6)) and lf.assignment[4] == 0
    # a safe leader-first plan is left as the least squares give it
    safe = plan_formation(jittered_fleet(10, rng=2), schedule="leader-first", warn=False)
    assert safe.stats.safe
    assert_allclose(safe.assignment, plan_formation(jittered_fleet(10, rng=2)).assignment)


def test_obstacles_take_slots_and_stay():
    p = jittered_fleet(8, rng=4)
    obs = jittered_fleet(3, rng=5) + [30.0, 0.0]
    plan = plan_formation(p, obstacles=obs)
    assert plan.slots.shape == (11, 2)
    assert plan.obstacle_slots.shape == (3,)
    assert sorted([*plan.assignment, *plan.obstacle_slots]) == list(range(11))
    doc = plan_to_json(plan)
    assert doc["obstacle_slots"] == plan.obstacle_slots.tolist()


def test_unsafe_plan_says_so_loudly():
    # Two robots swapping places head-on along one line: no straight plan keeps them apart.
    # Starts 0.5 m apart are too close for CAPT's bound to reach 2 r = 0.48 m: said first.
    p = np.array([[0.0, 0.0], [0.5, 0.0]])
    with (
        pytest.warns(PlanSafetyWarning, match="NOT safe"),
        pytest.warns(PlanGuaranteeWarning, match="robot 0 and robot 1 start 0.500 m apart"),
    ):
        plan = plan_formation(p, radius=0.24, spacing=0.5, angle_deg=80.0)
    assert plan.stats.min_clearance < 0.48  # head-on: the discs of radius 0.24 must meet
    assert not plan.stats.safe
    assert plan.stats.guaranteed_clearance == pytest.approx(0.5 / math.sqrt(2))


def test_ids_name_the_robots_of_the_messages():
    # The rows are robots 70 and 90 (POSITIONS.json's ids): "robot 0 and robot 1" named nobody.
    p = np.array([[0.0, 0.0], [0.5, 0.0]])
    opts = {"radius": 0.24, "spacing": 0.5, "angle_deg": 80.0, "ids": [70, 90]}
    with (
        pytest.warns(PlanSafetyWarning, match="robot 70 and robot 90 come within"),
        pytest.warns(PlanGuaranteeWarning, match="robot 70 and robot 90 start"),
    ):
        plan = plan_formation(p, **opts)
    assert plan.stats.closest_pair == (0, 1) and plan.trajectories[1].robot == 1  # still rows
    assert closest_pair_names(plan, [70, 90]) == ["robot 70", "robot 90"]
    assert closest_pair_names(plan) == ["robot 0", "robot 1"]
    with pytest.raises(InputError, match="robot 70 and robot 90 are 0.100 m apart"):
        plan_formation([[0.0, 0.0], [0.1, 0.0]], ids=[70, 90])
    with pytest.raises(InputError, match="ids: 1 ids for 2 robots"):
        plan_formation(p, ids=[70])


@pytest.mark.parametrize("strategy", ["auto", "min-squared"])
def test_auto_is_safe_when_capt_condition_holds(strategy):
    # starts and slots at least 2 sqrt(2) r apart -> clearance >= 2 r
    r = 0.2
    for seed in range(30):
        p = jittered_fleet(15, cell=1.2, min_separation=2 * math.sqrt(2) * r, rng=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("error", PlanSafetyWarning)
            plan = plan_formation(p, radius=r, strategy=strategy)
        assert plan.stats.min_clearance >= 2 * r
        assert plan.stats.safe


@pytest.mark.parametrize(
    "positions,match",
    [
        ([[0.0, 0.0], [float("nan"), 1.0]], "finite"),
        ([[0.0, 0.0], [float("inf"), 1.0]], "finite"),
        ([[0.0, 0.0, 1.0]], "shape"),
        ([], "shape|empty"),
        ([[0.0, 0.0], [0.1, 0.0]], "robot 0 and robot 1"),
    ],
)
def test_bad_positions(positions, match):
    with pytest.raises(InputError, match=match):
        plan_formation(positions)


def test_bad_options():
    p = jittered_fleet(5, rng=0)
    with pytest.raises(InputError, match="slots"):
        plan_formation(p, spacing=0.3)
    with pytest.raises(InputError, match="angle"):
        plan_formation(p, angle_deg=95.0)
    with pytest.raises(InputError, match="strategy"):
        plan_formation(p, strategy="greedy")
    with pytest.raises(InputError, match="obstacle 0"):
        plan_formation(p, obstacles=[p[0] + 0.1])


def test_a_quiet_plan_says_it_in_its_stats_only():
    # The head-on swap of test_unsafe_plan_says_so_loudly, asked not to warn (warnings are errors
    # in this suite): the stats carry the same verdict.
    p = np.array([[0.0, 0.0], [0.5, 0.0]])
    plan = plan_formation(p, radius=0.24, spacing=0.5, angle_deg=80.0, warn=False)
    assert not plan.stats.safe and plan.stats.min_clearance < 0.48
    assert plan.stats.guaranteed_clearance == pytest.approx(0.5 / math.sqrt(2))


@pytest.mark.parametrize("n", [5, 300])
def test_two_plans_of_one_input_differ_only_in_their_planning_time(n):
    """What the README promises a user who diffs two PLAN.json files."""
    import json

    p = jittered_fleet(n, rng=n)
    one, two = (plan_to_json(plan_formation(p, obstacles=[[40.0, 40.0]])) for _ in range(2))
    assert one["stats"].pop("plan_seconds") >= 0 and two["stats"].pop("plan_seconds") >= 0
    assert json.dumps(one) == json.dumps(two)


def test_a_plan_keeps_its_own_copy_of_the_positions():
    """``plan.starts`` was the caller's array: changed after planning, the plan's starts and its
    PLAN.json changed with it, its goals and headings not."""
    from fleetform.plan import plan_formation, plan_to_json

    arr = np.array([[0.0, 0.0], [1.2, 0.4], [0.3, 1.5]])
    plan = plan_formation(arr)
    before = plan_to_json(plan)["trajectories"]
    arr[:] = 100.0
    assert plan_to_json(plan)["trajectories"] == before
