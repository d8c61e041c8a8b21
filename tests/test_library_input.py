"""Bad input through the library, not the CLI: one InputError naming the value, before any work
(a NaN tolerance ended a whole mission in an IndexError; bad noise bounds in numpy's errors deep
in the sound identification; a string radius in a TypeError; complex coordinates lost their
imaginary part with a warning)."""

from __future__ import annotations

import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.localize import NoiseBounds, localize, random_fleet, simulate_reports
from fleetform.mission import MissionParams
from fleetform.plan import plan_formation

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
        ({"robots": 6, "obstacles": 101}, "obstacles: at most 100"),
    ],
)
def test_a_study_config_refuses_counts_that_are_not_counts(kwargs, words):
    """MissionConfig(robots=2.5) was a TypeError; 500 obstacles ran out of memory (37 GiB in
    one array) and, bounded, would have taken hours."""
    from fleetform.experiments import MissionConfig

    with pytest.raises(InputError, match=words):
        MissionConfig(**kwargs)
    assert MissionConfig(robots=np.int64(6), obstacles=100).robots == 6
