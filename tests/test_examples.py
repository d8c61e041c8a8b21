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


def _python_blocks(page: str) -> list[str]:
    """The ```python blocks of a page of the documentation."""
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / page).read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


@pytest.mark.parametrize(
    "page",
    [
        "docs/localize.md",
        "docs/montecarlo.md",
        "docs/plan.md",
        pytest.param("docs/sim.md", marks=pytest.mark.sim),
    ],
)
def test_the_python_blocks_of_the_documentation_run_as_shown(page):
    """docs/localize.md's block, copied, failed: simulate_searches was not imported;
    docs/montecarlo.md's imported run_study from a private module. docs/plan.md's was the
    README's, which nothing ran."""
    import re

    blocks = _python_blocks(page)
    assert blocks
    for block in blocks:
        assert not re.search(r"^from \S*\._|^import \S*\._", block, flags=re.M), "a private path"
        exec(compile(block, page, "exec"), {})
