"""Bad input through the library, not the CLI: one InputError naming the value, before any work
(a NaN tolerance ended a whole mission in an IndexError; bad noise bounds in numpy's errors deep
in the sound identification; a string radius in a TypeError; complex coordinates lost their
imaginary part with a warning)."""

from __future__ import annotations

import numpy as np
import pytest

from fleetform.control import ControlParams, correction_command, go_to, heading_of
from fleetform.errors import InputError
from fleetform.experiments import random_distribution
from fleetform.localize import (
    NoiseBounds,
    Report,
    eq9_bound,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
)
from fleetform.mission import MissionParams
from fleetform.plan import (
    assign_fast,
    assign_min_length,
    assign_min_squared,
    assign_paper,
    assign_swap_stable,
    capt_bound,
    min_clearance,
    plan_formation,
    pyramid_frame,
    pyramid_pattern,
    verify_motion,
)
from fleetform.sim import random_scene

P = np.array([[0.0, 0.0], [2.0, 1.0], [0.0, 3.0]])


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"tolerance_m": float("nan")}, "tolerance_m must be finite and > 0"),
        ({"tolerance_m": 0.0}, "tolerance_m must be finite and > 0"),
        ({"parent_gate_m": -0.1}, "parent_gate_m"),
        ({"step_aside_m": float("inf")}, "step_aside_m"),
        ({"correction_deadband_m": -0.01}, "correction_deadband_m must be finite and >= 0"),
        ({"tolerance_m": "0.1"}, "tolerance_m must be a number"),
    ],
)
def test_mission_params_refuse_lengths_that_are_not_lengths(kwargs, words):
    with pytest.raises(InputError, match=words):
        MissionParams(**kwargs)


@pytest.mark.parametrize(
    ("make", "kwargs", "words"),
    [
        # a truthy text ran closed loop, 1.5 rounds ran as 2, a dict failed deep inside
        ("params", {"closed_loop": "no"}, "mission: closed_loop must be True or False, got 'no'"),
        ("params", {"leader_first_fallback": 1}, "leader_first_fallback must be True or False"),
        ("params", {"rescan_rounds": 1.5}, "rescan_rounds must be a whole number, got 1.5"),
        ("params", {"correction_samples": 2.0}, "correction_samples must be a whole number"),
        ("params", {"control": {"kp": 1.0}}, "control must be a ControlParams, got dict"),
        ("params", {"search": "fast"}, "search must be a SearchParams, got str"),
        ("params", {"correction_gain": "1"}, "correction_gain must be a number"),
        ("config", {"closed_loop": "no"}, "mission config: closed_loop must be True or False"),
        ("config", {"noise": {"distance": 0.1}}, "noise must be a NoiseModel, got dict"),
        ("config", {"procedure": None}, "procedure must be an ObstacleProcedure, got NoneType"),
        ("procedure", {"relocalize": "false"}, "relocalize must be True or False, got 'false'"),
    ],
)
def test_mission_settings_refuse_flags_counts_and_parts_of_the_wrong_kind(make, kwargs, words):
    from fleetform.experiments import MissionConfig
    from fleetform.experiments._config import ObstacleProcedure

    cls = {"params": MissionParams, "config": MissionConfig, "procedure": ObstacleProcedure}[make]
    with pytest.raises(InputError, match=words):
        cls(**kwargs)


def test_mission_settings_take_numpys_flags_and_counts_as_pythons():
    import json

    p = MissionParams(closed_loop=np.bool_(False), rescan_rounds=np.int64(1))
    assert p.closed_loop is False and type(p.rescan_rounds) is int
    assert json.loads(json.dumps(p.to_json()))["closed_loop"] is False


def test_mission_params_keep_their_defaults_and_zero_deadband():
    assert MissionParams(correction_deadband_m=0.0).tolerance_m is None


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"position_noise": -1.0}, "position_noise must be finite and >= 0"),
        ({"position_noise": float("nan")}, "position_noise must be finite"),
        ({"orientation_noise_deg": -5}, "orientation_noise_deg"),
        ({"orientation_noise_deg": "1"}, "orientation_noise_deg must be a number"),
        ({"sharp_range": "yes"}, "sharp_range must be True or False"),
    ],
)
def test_noise_bounds_refuse_what_bounds_nothing(kwargs, words):
    with pytest.raises(InputError, match=words):
        NoiseBounds(**kwargs)


def test_localize_refuses_what_is_not_reports_or_noise_bounds():
    reports = simulate_reports(random_fleet(6, rng=0), rng=1)
    with pytest.raises(InputError, match="noise: a NoiseBounds or None"):
        localize(reports, noise="paper")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="reports: a list of Report"):
        localize(None)  # type: ignore[arg-type]
    assert localize(reports, noise=NoiseBounds(position_noise=0)).ids.shape == (6,)


@pytest.mark.parametrize(
    ("positions", "kwargs", "words"),
    [
        (P, {"radius": "0.2"}, "radius must be a number"),
        (P, {"max_speed": "1"}, "max_speed must be a number"),
        (P, {"radius": True}, "radius must be a number"),
        (P, {"spacing": None}, "spacing must be a number"),
        (P, {"spacing": "2"}, "spacing must be a number"),
        (np.array([[0, 0], [2, 1j]]), {}, "positions: not an array of numbers"),
        ([[True, False], [False, True]], {}, "positions: not an array of numbers"),
    ],
)
def test_plan_refuses_options_and_coordinates_of_the_wrong_type(positions, kwargs, words):
    with pytest.raises(InputError, match=words):
        plan_formation(positions, **kwargs)


def test_plan_takes_numpy_and_integer_numbers_and_writes_floats():
    plan = plan_formation(P.astype(np.int64), spacing=np.float32(2.0), radius=np.float64(0.2))
    assert type(plan.spec.spacing) is float and plan.stats.safe


def test_numpy_numbers_are_numbers_and_come_out_as_floats():
    """MissionParams refused np.float32 (plan_formation took it), PyramidSpec a 0-d array."""
    import json

    params = MissionParams(tolerance_m=np.float32(0.1), correction_deadband_m=np.int64(0))
    assert json.dumps(params.to_json())  # floats, not numpy's
    assert type(NoiseBounds(position_noise=np.float32(0.2)).position_noise) is float
    assert plan_formation(P, spacing=np.array(2.0)).spec.spacing == 2.0


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"robots": 2.5}, "robots: a whole number, got 2.5"),
        ({"robots": "5"}, "robots: a whole number, got '5'"),
        ({"obstacles": True}, "obstacles: a whole number"),
        ({"correction_samples": 1.5}, "correction_samples: a whole number"),
        ({"robots": 6, "obstacles": 101}, r"obstacles: must be within 0\.\.100 "),
        # the range named is the real one (it said 0..990 with 10 robots)
        ({"robots": 10, "obstacles": -1}, r"obstacles: must be within 0\.\.100 "),
        ({"robots": 995, "obstacles": 10}, r"obstacles: must be within 0\.\.5 \(with 995 robots"),
    ],
)
def test_a_study_config_refuses_counts_that_are_not_counts(kwargs, words):
    """MissionConfig(robots=2.5) was a TypeError; 500 obstacles ran out of memory (37 GiB in
    one array) and, bounded, would have taken hours."""
    from fleetform.experiments import MissionConfig

    with pytest.raises(InputError, match=words):
        MissionConfig(**kwargs)
    assert MissionConfig(robots=np.int64(6), obstacles=100).robots == 6


@pytest.mark.parametrize("bad", [0.2, 2.5, True, np.bool_(False), "1", None, float("nan"), -1])
def test_a_report_id_is_a_whole_number(bad):
    """Report(0.2) and Report(0.7) were both robot 0 (int() truncated them): two robots merged,
    ready, one paired with itself; Report(True) was robot 1, Report("a") a TypeError."""
    with pytest.raises(InputError, match="robot id must be"):
        Report(bad, [[0.0, 1.0]])


def test_a_report_id_is_taken_as_the_json_reports_take_it():
    from fleetform.localize import parse_reports

    assert type(Report(2.0, []).id) is int and Report(np.int64(3), []).id == 3
    assert parse_reports([{"id": 2.0, "count": 0, "neighbors": []}])[0].id == Report(2.0, []).id


def test_two_fractional_ids_no_longer_merge_two_robots():
    with pytest.raises(InputError, match="robot id must be a whole number, got 0.2"):
        localize([Report(0.2, [[0, 1.0]]), Report(0.7, [[0, -1.0]])])


@pytest.mark.parametrize(
    ("neighbors", "words"),
    [
        ([[10.0, 0.0]], r"neighbors.0': neighbour at 10 m is beyond the sensing range 3.625 m"),
        ([[0.0, 0.0]], r"neighbors.0': neighbour at \(0, 0\)"),
        ([[2.0, 0.0], [np.inf, 0.0]], r"neighbors.1': coordinates must be finite"),
    ],
)
def test_report_objects_get_the_checks_json_reports_get(neighbors, words):
    """A Report built in Python skipped parse_reports: a neighbour 10 m away (range 3.625 m) or at
    (0, 0) was accepted and the fleet ready, two robots on one spot."""
    objects = [Report(0, [[-2.0, 0.0]]), Report(1, neighbors)]
    with pytest.raises(InputError, match=r"robot 1: field '" + words):
        localize(objects)
    dicts = [r.to_json() for r in objects]
    with pytest.raises(InputError, match=r"robot 1\): field '" + words):
        localize(dicts)
    with pytest.raises(InputError, match=r"rescans\[0\] \(robot 1\): field '" + words):
        localize([Report(0, [[-2.0, 0.0]]), Report(1, [[2.0, 0.0]])], rescans=[objects[1]])


def test_report_neighbours_are_numbers_not_text():
    with pytest.raises(InputError, match="neighbors must be numbers"):
        Report(0, [["1", "0"]])
    with pytest.raises(InputError, match="neighbors must be numbers"):
        Report(0, [[True, False]])
    assert Report(0, np.array([[1, 0]], dtype=np.int32)).neighbors.dtype == np.float64


def test_the_range_check_can_still_be_turned_off():
    far = [Report(0, [[10.0, 0.0]]), Report(1, [[-10.0, 0.0]])]
    assert localize(far, sensing_range=None, noise=None).ready


@pytest.mark.parametrize("bad", [-1.0, 0.0, float("nan"), float("inf"), "3"])
@pytest.mark.parametrize("robots", [6, 45])
def test_localize_checks_the_sensing_range(bad, robots):
    """-1 was numpy's "negative dimensions" above 40 robots and nan "cannot convert float NaN";
    up to 40 robots -1, nan and 0 were taken silently."""
    reports = simulate_reports(random_fleet(robots, rng=0), rng=1)
    with pytest.raises(InputError, match="sensing_range: must be a positive number"):
        localize(reports, sensing_range=bad)


def test_simulated_reports_refuse_robots_on_one_spot():
    with pytest.raises(InputError, match=r"positions\[0\] and positions\[1\] are both at"):
        simulate_reports([[0, 0], [0, 0], [0, 2]])


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: neighbours_in_range(P, -1), "sensing_range: must be a positive number"),
        (lambda: eq9_bound(-1, 1, 3), "eq9_bound: position_noise must be"),
        (lambda: eq9_bound(0.2, 200, 3), "eq9_bound: orientation_noise_deg must be in"),
        (lambda: eq9_bound(0.2, 1, float("nan")), "eq9_bound: reach must be"),
        (lambda: NoiseBounds(orientation_noise_deg=200), "at most 180 degrees"),
        (lambda: simulate_reports(P, orientation_noise_deg=181), r"must be in \[0, 180\]"),
        (lambda: simulate_reports(P, rng=1.5), "rng: a numpy Generator, a whole-number seed"),
        (lambda: simulate_reports(P, rng=True), "rng: a numpy Generator"),
        (lambda: random_fleet(2.5), "n: a whole number, got 2.5"),
        (lambda: random_fleet(0), "n: must be >= 1"),
    ],
)
def test_localize_helpers_refuse_what_bounds_nothing(call, words):
    """neighbours_in_range(p, -1) returned everybody; eq9_bound(-1, 1, 3) -1.9; a compass bound
    of 200 degrees was taken; a seed of 1.5 and a fleet of 2.5 robots were numpy TypeErrors."""
    with pytest.raises(InputError, match=words):
        call()


def test_localize_helpers_keep_their_answers():
    assert eq9_bound(0.2, 1.0, 3.625) == pytest.approx(0.5265, abs=1e-4)
    assert neighbours_in_range(P, 3.0) == [[1, 2], [0, 2], [0, 1]]
    assert random_fleet(np.int64(3), rng=np.int64(0)).shape == (3, 2)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"seed": None}, "seed: a whole number, got None"),
        ({"seed": "1"}, "seed: a whole number, got '1'"),
        ({"seed": 1.5}, "seed: a whole number, got 1.5"),
        ({"seed": True}, "seed: a whole number"),
        ({"seed": -1}, "seed: must be >= 0"),
        ({"runs": 1.5}, "runs: a whole number, got 1.5"),
    ],
)
def test_a_study_refuses_seeds_and_counts_that_are_none(kwargs, words):
    """seed=None or "1" were TypeErrors in the range check, 1.5 one from SeedSequence."""
    from fleetform.experiments import MissionConfig, run_study

    with pytest.raises(InputError, match=words):
        run_study(MissionConfig(robots=3), **{"runs": 1, "seed": 1, **kwargs})


def test_a_study_refuses_a_config_that_is_none():
    """run_study("x", 1, 0) was an AttributeError: 'str' object has no attribute 'robots'."""
    from fleetform.experiments import run_study

    with pytest.raises(InputError, match="config: must be a MissionConfig, got dict"):
        run_study({"robots": 3}, 1, 0)  # type: ignore[arg-type]


@pytest.mark.sim
@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda sim: sim.World("x"), "world: config must be a WorldConfig or None, got str"),
        (lambda sim: sim.World(rng="a"), "world: rng: a numpy Generator"),
        (lambda sim: sim.WorldConfig(walk_errors="no"), "walk_errors must be True or False"),
        (lambda sim: sim.WorldConfig(room_size="5"), "room_size must be a number, got '5'"),
        (lambda sim: sim.WorldConfig(texture_seed=1.5), "texture_seed must be a whole number"),
        (lambda sim: sim.WorldConfig(motion={}), "motion must be a MotionErrorModel, got dict"),
    ],
)
def test_a_world_refuses_settings_of_the_wrong_kind_before_it_starts(make, words):
    """World("x") was an AttributeError ('str' object has no attribute 'check'), a text seed a
    TypeError from SeedSequence, and walk_errors="no" walked with errors."""
    from fleetform import sim

    with pytest.raises(InputError, match=words):
        made = make(sim)
        if isinstance(made, sim.WorldConfig):
            sim.World(made)


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: random_scene(3, seed=-1), "seed: must be >= 0"),
        (lambda: random_scene(2.5), "n_robots: a whole number"),
        (lambda: random_distribution(-1, 10, 1), "members: must be >= 0"),
        (lambda: random_distribution(3, float("nan"), 1), "side: must be"),
        (lambda: random_distribution(3, 10, 1, rng=1.5), "rng: a numpy Generator"),
    ],
)
def test_random_starts_refuse_bad_counts_and_seeds(call, words):
    """random_distribution(-1, ...) was numpy's "negative dimensions", random_scene(seed=-1)
    SeedSequence's ValueError."""
    with pytest.raises(InputError, match=words):
        call()


def test_a_mission_refuses_a_start_that_is_no_fleet():
    """NaN in `initial` said "profile 2d-study: sensing_range must be positive, got nan"; two
    overlapping robots gave a failure naming their noisy estimates, not an error."""
    from fleetform.experiments import MissionConfig, simulate_mission

    config = MissionConfig(robots=3)
    with pytest.raises(InputError, match=r"initial\[1\]: coordinates must be finite"):
        simulate_mission(config, 0, initial=[[0, 0], [np.nan, 0], [0, 2]])
    with pytest.raises(InputError, match=r"initial\[0\] and initial\[1\] are 0.100 m apart"):
        simulate_mission(config, 0, initial=[[0, 0], [0.1, 0], [0, 2]])
    with pytest.raises(InputError, match=r"initial/obstacles: 2 robots and 0 obstacles"):
        simulate_mission(config, 0, initial=[[0, 0], [0, 2]])
    assert simulate_mission(config, 0, initial=[[0, 0], [2, 0], [0, 2]]).failure == ""


def test_a_mission_config_says_what_a_mission_runs():
    """MissionConfig(robots=1) passed ("1..1000") and simulate_mission then refused it."""
    from fleetform.experiments import MissionConfig

    with pytest.raises(InputError, match=r"robots: must be within 2..1000"):
        MissionConfig(robots=1)
    assert MissionConfig(robots=1, obstacles=1).robots == 1  # one robot among obstacles runs
    with pytest.raises(InputError, match="success_threshold: must be a finite fraction >= 0"):
        MissionConfig(success_threshold=-1)


Z3 = np.zeros((3, 2))


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: verify_motion(Z3, np.zeros((2, 2)), np.zeros(3), np.zeros(3)), "goals: one per"),
        (lambda: verify_motion(P, P + [[0, 1], [np.nan, 1], [0, 1]], [0] * 3, [1] * 3), "goals"),
        (lambda: verify_motion(P, P + 1, [0] * 3, [1, -1, 1]), r"durations\[1\]: must be >= 0"),
        (lambda: verify_motion(P, P + 1, [0] * 3, [1] * 2), r"durations: expected shape \(3,\)"),
        (lambda: verify_motion(P, P, [0] * 3, [1] * 3, obstacles=[[np.inf, 0]]), "obstacles"),
        (lambda: min_clearance(P, P + 1, [0] * 3, [1, 1, -1]), "cannot end before it starts"),
        (lambda: assign_fast(Z3, np.zeros((2, 2))), "slots: one per member, got 3 starts and 2"),
        (lambda: assign_min_squared([[0, 0], [np.nan, 1]], P[:2]), r"starts\[1\]: coordinates"),
        (lambda: assign_min_length(P, P[:2]), "slots: one per member"),
        (lambda: assign_paper(P, P[:2]), "slots_pyramid: one per member"),
        (lambda: assign_swap_stable(P, P, reach=-1), "reach: must be"),
        (lambda: capt_bound(P, P[:2]), "slots: one per member"),
        (lambda: pyramid_frame(np.zeros((0, 2))), "p_common: empty"),
        (lambda: pyramid_pattern(2.5), "n: the number of slots must be a whole number, got 2.5"),
    ],
)
def test_plan_helpers_refuse_what_is_no_motion_or_assignment(call, words):
    """An IndexError (mismatched sizes), (nan, 0) for NaN goals, negative durations taken, plain
    lists a TypeError, 0.0 from capt_bound for mismatched sizes, a NaN pyramid origin, and
    pyramid_pattern(2.5) "needs at least one slot"."""
    with pytest.raises(InputError, match=words):
        call()


def test_plan_helpers_take_plain_lists_and_keep_their_answers():
    starts, goals = [[0.0, 0.0], [2.0, 0.0]], [[0.0, 1.0], [2.0, 1.0]]
    assert min_clearance(starts, goals, [0, 0], [1, 1]) == (2.0, (0, 1), 0.0)
    assert verify_motion(starts, goals, [0, 0], [1, 1]) == (2.0, 0)
    assert capt_bound(starts, goals) == pytest.approx(2.0 / np.sqrt(2.0))
    assert assign_fast(starts, goals).tolist() == [0, 1]
    assert pyramid_pattern(3.0).slots.shape == (3, 2)


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: go_to([0, 0], [np.nan, 1]), r"p_to: coordinates must be finite"),
        (lambda: go_to([0, 0], [1, 1, 1]), r"p_to: expected a \(2,\) vector.*shape \(3,\)"),
        (lambda: go_to([0, 0], [1, 1], orientation=np.inf), "orientation: must be a finite"),
        (lambda: correction_command([np.nan, 1], [0, 2]), "measured_parent: coordinates must"),
        (lambda: correction_command([0, 1], [0, 2], deadband=-1), "deadband: must be"),
        (lambda: heading_of([1, 2, 3]), r"vector: expected a \(2,\) vector"),
        (lambda: heading_of(["1", "2"]), r"vector: expected a \(2,\) vector of numbers"),
        (lambda: ControlParams(kp=float("nan")), "control: kp must be a finite number"),
        (lambda: ControlParams(kd="0.2"), "control: kd must be a finite number"),
        (lambda: ControlParams(max_turn_steps=2.5), "max_turn_steps must be a whole number"),
    ],
)
def test_motion_commands_refuse_what_is_no_position_or_gain(call, words):
    """go_to([0, 0], [nan, 1]) walked nan metres, heading_of([1, 2, 3]) used the first two
    numbers, go_to with a 3-vector was a numpy broadcast error, ControlParams(kp=nan) taken."""
    with pytest.raises(InputError, match=words):
        call()


def test_motion_commands_keep_their_answers():
    cmd = go_to([0, 0], [1, 1])
    assert round(np.degrees(cmd.rotate)) == -45 and cmd.walk == pytest.approx(np.sqrt(2))
    assert heading_of(np.array([0, 1])) == 0.0
    assert correction_command([0.0, 2.0], [0.0, 2.0]) is None


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"spacing": -1}, "spacing: must be positive, got -1"),
        ({"angle_deg": 200}, "angle_deg: must lie strictly between 0 and 90 degrees"),
        ({"radius": float("nan")}, "radius: must be a finite number, got nan"),
        ({"radius": "0.2"}, "radius: must be a number"),
        ({"obstacles": [[np.nan, 0.0]]}, r"obstacles\[0\]: coordinates must be finite"),
    ],
)
def test_positions_json_refuses_what_the_planner_would(kwargs, words):
    """spacing=-1, angle_deg=200, radius=nan and NaN obstacles went into POSITIONS.json (and
    json.dumps wrote NaN, which is no JSON)."""
    from fleetform.localize import positions_to_json
    from fleetform.plan import parse_plan_input

    loc = localize(simulate_reports(random_fleet(4, rng=0), rng=1))
    with pytest.raises(InputError, match=words):
        positions_to_json(loc, **kwargs)
    good = positions_to_json(loc, obstacles=[[9.0, 9.0]])
    assert parse_plan_input(good).obstacles == [(9.0, 9.0)]
