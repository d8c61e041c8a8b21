"""Every stage's front door carries an Examples section, and it runs (as scikit-image's do)."""

import doctest

import pytest

from fleetform.control import go_to
from fleetform.experiments import simulate_mission
from fleetform.localize import localize
from fleetform.mission import run_mission
from fleetform.plan import plan_formation
from fleetform.sim import World
from fleetform.vision import recognize, search_neighbors


@pytest.mark.parametrize(
    "front_door",
    [
        pytest.param(World, marks=pytest.mark.sim),
        pytest.param(recognize, marks=pytest.mark.sim),
        pytest.param(search_neighbors, marks=pytest.mark.sim),
        localize,
        plan_formation,
        go_to,
        pytest.param(run_mission, marks=[pytest.mark.sim, pytest.mark.slow]),
        simulate_mission,
    ],
)
def test_the_examples_run(front_door):
    tests = doctest.DocTestFinder().find(front_door, front_door.__name__, globs={})
    examples = [e for t in tests for e in t.examples]
    assert examples, f"{front_door.__name__} has no Examples section"
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    for t in tests:
        runner.run(t)
    assert runner.failures == 0
